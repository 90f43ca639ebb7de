"""The summary of a recorded run: robots, duration, per-topic rates, gaps and losses, metrics.

What a team reads first after a flight, computed from the merged records alone:

- robots and the recording's time span (MCAP log times, the recorder's wall clock);
- per topic: messages, the swarm's aggregate rate, and the per-robot rate range;
- gaps: on each robot's periodic topic (pose, telemetry; events come when something
  happens, so silence there means nothing), every interval without a message longer than
  ``gap_threshold_s`` (a robot out of range, a stalled process, a ground station restart);
- losses: messages missing by sequence number (``seq`` rises by one per message per robot
  and topic, so a jump of k means k − 1 never arrived; a fall means the agent restarted);
- mission figures from the poses and telemetry: the swarm centre's start and end and the
  distance it travelled, the largest speed, each robot's first and last z; any metadata
  the recorders stored; and the mission's metrics when the run has them: the
  ``metrics.json`` that ``swarm sim``/``swarm sitl`` write beside the recordings (same
  keys in both modes), or a metadata record named ``mission_metrics``.

Pure functions over ``ReplayRecord``s, so it is tested on hand-made records.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from drivers.zenoh_link.messages import PoseMessage, TelemetryMessage
from groundstation.replay.recording import FileReport, ReplayRecord
from groundstation.robot_status import natural_sort_key

NS_PER_S = 1e9
PERIODIC_TOPICS = frozenset({"pose", "telemetry"})


@dataclass(frozen=True)
class Gap:
    robot_id: str
    topic: str
    start_s: float  # seconds from the start of the recording
    length_s: float


@dataclass(frozen=True)
class TopicFigures:
    topic: str
    messages: int
    rate_hz: float
    robot_rate_min_hz: float
    robot_rate_max_hz: float
    lost_by_seq: int
    restarts: int


@dataclass(frozen=True)
class MissionFigures:
    centre_start_m: tuple[float, float] | None
    centre_end_m: tuple[float, float] | None
    centre_travel_m: float
    max_speed_mps: float
    z_first_last: Mapping[str, tuple[float, float]]


@dataclass(frozen=True)
class RunSummary:
    files: tuple[FileReport, ...]
    robots: tuple[str, ...]
    start_ns: int | None
    end_ns: int | None
    topics: tuple[TopicFigures, ...]
    gaps: tuple[Gap, ...]
    mission: MissionFigures
    metadata: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    mission_metrics: Mapping[str, object] | None = None

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / NS_PER_S


@dataclass
class _Stream:
    """Running figures of one robot's topic."""

    first_ns: int
    last_ns: int
    messages: int = 0
    last_seq: int | None = None
    lost: int = 0
    restarts: int = 0


def summarise(
    records: Iterable[ReplayRecord],
    files: Iterable[FileReport] = (),
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    gap_threshold_s: float = 1.0,
    mission_metrics: Mapping[str, object] | None = None,
) -> RunSummary:
    """One pass over records in time order (as ``load_recordings`` merges them)."""
    streams: dict[tuple[str, str], _Stream] = {}
    gaps: list[tuple[str, str, int, int]] = []
    start_ns: int | None = None
    end_ns: int | None = None
    mission = _MissionAccumulator()
    threshold_ns = int(gap_threshold_s * NS_PER_S)
    for record in records:
        t_ns = record.log_time_ns
        start_ns = t_ns if start_ns is None else min(start_ns, t_ns)
        end_ns = t_ns if end_ns is None else max(end_ns, t_ns)
        key = (record.robot_id, record.topic)
        stream = streams.get(key)
        if stream is None:
            stream = streams[key] = _Stream(first_ns=t_ns, last_ns=t_ns)
        elif record.topic in PERIODIC_TOPICS and t_ns - stream.last_ns > threshold_ns:
            gaps.append((record.robot_id, record.topic, stream.last_ns, t_ns))
        stream.last_ns = max(stream.last_ns, t_ns)
        stream.messages += 1
        seq = record.message.seq
        if stream.last_seq is not None:
            if seq > stream.last_seq + 1:
                stream.lost += seq - stream.last_seq - 1
            elif seq <= stream.last_seq:
                # Either the agent restarted (seq from 0 again) or two files overlap and
                # deliver the same message twice; both are "not a loss".
                stream.restarts += 1 if seq < stream.last_seq else 0
        stream.last_seq = seq
        mission.add(record)
    duration_s = 0.0 if start_ns is None or end_ns is None else (end_ns - start_ns) / NS_PER_S
    origin_ns = start_ns or 0
    return RunSummary(
        files=tuple(files),
        robots=tuple(sorted({r for r, _ in streams}, key=natural_sort_key)),
        start_ns=start_ns,
        end_ns=end_ns,
        topics=_topic_figures(streams, duration_s),
        gaps=tuple(
            Gap(robot, topic, (a - origin_ns) / NS_PER_S, (b - a) / NS_PER_S)
            for robot, topic, a, b in sorted(gaps, key=lambda g: (g[2], g[0], g[1]))
        ),
        mission=mission.result(),
        metadata=dict(metadata or {}),
        mission_metrics=mission_metrics
        if mission_metrics is not None
        else (metadata or {}).get("mission_metrics"),
    )


def _topic_figures(
    streams: Mapping[tuple[str, str], _Stream], duration_s: float
) -> tuple[TopicFigures, ...]:
    figures = []
    for topic in sorted({t for _, t in streams}):
        mine = [s for (_, t), s in streams.items() if t == topic]
        rates = [_stream_rate_hz(s) for s in mine]
        messages = sum(s.messages for s in mine)
        figures.append(
            TopicFigures(
                topic=topic,
                messages=messages,
                rate_hz=messages / duration_s if duration_s > 0 else 0.0,
                robot_rate_min_hz=min(rates),
                robot_rate_max_hz=max(rates),
                lost_by_seq=sum(s.lost for s in mine),
                restarts=sum(s.restarts for s in mine),
            )
        )
    return tuple(figures)


def _stream_rate_hz(stream: _Stream) -> float:
    """n messages over the span from the first to the last: (n − 1) intervals."""
    span_s = (stream.last_ns - stream.first_ns) / NS_PER_S
    return (stream.messages - 1) / span_s if span_s > 0 and stream.messages > 1 else 0.0


class _MissionAccumulator:
    """Swarm centre path, the largest speed and each robot's z, from poses and telemetry."""

    def __init__(self) -> None:
        self._latest_m: dict[str, tuple[float, float]] = {}
        self._centre_start_m: tuple[float, float] | None = None
        self._centre_m: tuple[float, float] | None = None
        self._travel_m = 0.0
        self._max_speed_mps = 0.0
        self._z: dict[str, tuple[float, float]] = {}
        self._robots_seen = 0

    def add(self, record: ReplayRecord) -> None:
        message = record.message
        if isinstance(message, PoseMessage):
            self._latest_m[message.robot_id] = (message.north_m, message.east_m)
            self._max_speed_mps = max(
                self._max_speed_mps, math.hypot(message.vn_mps, message.ve_mps)
            )
            self._update_centre()
        elif isinstance(message, TelemetryMessage):
            z = message.z_filtered if message.z_filtered is not None else message.z_measured
            if z is not None:
                first = self._z.get(message.robot_id, (z, z))[0]
                self._z[message.robot_id] = (first, z)

    def _update_centre(self) -> None:
        count = len(self._latest_m)
        centre = (
            sum(p[0] for p in self._latest_m.values()) / count,
            sum(p[1] for p in self._latest_m.values()) / count,
        )
        # The centre jumps when a robot first appears; count travel only while the set of
        # robots is unchanged, and restart the start point until every robot is placed.
        if count != self._robots_seen:
            self._robots_seen = count
            self._centre_start_m = centre if self._travel_m == 0.0 else self._centre_start_m
        elif self._centre_m is not None:
            self._travel_m += math.dist(self._centre_m, centre)
        self._centre_m = centre

    def result(self) -> MissionFigures:
        return MissionFigures(
            centre_start_m=self._centre_start_m,
            centre_end_m=self._centre_m,
            centre_travel_m=self._travel_m,
            max_speed_mps=self._max_speed_mps,
            z_first_last=dict(sorted(self._z.items(), key=lambda kv: natural_sort_key(kv[0]))),
        )


METRICS_FILE = "metrics.json"


def mission_metrics_beside(paths: Iterable[Path]) -> tuple[Path, dict[str, object]] | None:
    """The ``metrics.json`` in the directory of a recording (or the one above, for a
    ground station's own sub-directory), if there is one that holds a JSON object."""
    seen: set[Path] = set()
    for path in paths:
        for directory in (path.parent, path.parent.parent):
            candidate = (directory / METRICS_FILE).resolve()
            if candidate in seen or not candidate.is_file():
                continue
            seen.add(candidate)
            try:
                loaded = json.loads(candidate.read_text())
            except (OSError, ValueError):
                continue
            if isinstance(loaded, dict):
                return candidate, loaded
    return None
