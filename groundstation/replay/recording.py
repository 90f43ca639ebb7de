"""Recorded runs read back: several MCAP files, merged by time, whatever state they are in.

Files come from the ground station (gcs_0000.mcap, ...) and from the robots' black boxes.
Each is read with drivers.mcap_log's tolerant reader (indexed when intact, streaming after
a kill), and every message is decoded with the wire types, exactly as the live ingest
decodes. What cannot be used is counted and explained per file, never fatal:

- a file that is not MCAP (a foreign or empty file): reported, nothing read from it;
- a truncated file (a killed writer) or a damaged one: everything before the damage used;
- messages on channels that are not ours, or that do not decode as our wire messages (a
  foreign MCAP with other topics, another version): skipped and counted.

A black box's own channels (``/<robot>/tick``, ``/<robot>/config``: schemas named
``swarm_seek.*`` that are not wire topics) are kept aside, in time order, as
``Recordings.blackbox``: they are what re-execution of an agent consumes.

A message present in two files (the ground station's recording and the robot's black box
both hold the robot's telemetry) is kept once: same robot, topic and seq, in the same run.

Records are merged by log time (each recorder's wall clock), so several machines' files
interleave correctly as far as their clocks agree (NTP on the field network).

``RecordingSet`` streams: each pass reads the files again and holds one message per file,
so replay's memory does not grow with the length of the run (200k messages: about 120 MB,
most of it the interpreter). ``load_recordings`` keeps a whole run in memory, for tests
and small runs.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from drivers.mcap_log.errors import LogReadError
from drivers.mcap_log.reader import LoggedMessage, McapLogReader
from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.keys import TOPICS, Topic
from drivers.zenoh_link.messages import MESSAGE_TYPES, WireMessage

# Every schema this project writes is named swarm_seek.<Name> (wire messages, black box).
OUR_SCHEMA_PREFIX = "swarm_seek."


@dataclass(frozen=True)
class ReplayRecord:
    """One decoded message of a recording, with the bytes as recorded."""

    log_time_ns: int
    robot_id: str
    topic: Topic
    message: WireMessage
    payload: bytes


@dataclass(frozen=True)
class FileReport:
    """What could be read from one file, and what was wrong with it, for the operator."""

    path: str
    mode: str | None
    messages_read: int
    messages_used: int
    foreign_messages: int
    undecodable_messages: int
    problem: str | None
    first_undecodable: str | None = None

    @property
    def complete(self) -> bool:
        return (
            self.problem is None and not self.foreign_messages and not (self.undecodable_messages)
        )


@dataclass
class Recordings:
    """The merged records of several files, all in memory, and a report per file."""

    records: list[ReplayRecord] = field(default_factory=list)
    files: list[FileReport] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    # Our own channels that are not wire messages (a black box's per-step ``tick`` and its
    # ``config``), in log-time order: the input of re-execution (issue 4, point 11).
    blackbox: list[LoggedMessage] = field(default_factory=list)

    @property
    def robots(self) -> list[str]:
        return sorted({r.robot_id for r in self.records})


def decode_logged(message: LoggedMessage) -> ReplayRecord | str | None:
    """A ReplayRecord; None for a channel that is not ours; an error text if it will not decode."""
    if message.robot_id is None or message.topic not in TOPICS:
        return None
    if message.message_encoding != "json":
        return None
    topic: Topic = message.topic
    try:
        decoded = MESSAGE_TYPES[topic].decode(message.data)
    except WireError as exc:
        return f"{message.channel_topic}: {exc}"
    if decoded.robot_id != message.robot_id:
        return f"{message.channel_topic}: payload robot_id {decoded.robot_id!r}"
    return ReplayRecord(message.log_time_ns, decoded.robot_id, topic, decoded, message.data)


def is_blackbox_channel(message: LoggedMessage) -> bool:
    """One of our channels that is not a wire topic: a black box's tick or config record."""
    return (
        message.robot_id is not None
        and message.topic not in TOPICS
        and (message.schema_name or "").startswith(OUR_SCHEMA_PREFIX)
    )


class _FileTally:
    """What one pass found in one file, turned into its FileReport at the end."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.read = self.used = self.foreign = self.undecodable = 0
        self.first_bad: str | None = None
        self.problem: str | None = None
        self.mode: str | None = None

    def report(self) -> FileReport:
        return FileReport(
            path=str(self.path),
            mode=self.mode,
            messages_read=self.read,
            messages_used=self.used,
            foreign_messages=self.foreign,
            undecodable_messages=self.undecodable,
            problem=self.problem,
            first_undecodable=self.first_bad,
        )


Item = ReplayRecord | LoggedMessage


class RecordingSet:
    """Several recordings read on demand and merged by log time; each pass reads them again.

    A pass holds one message per file and the identities of the last ``DEDUPE_WINDOW_S`` of
    messages (to drop the copies two files share), never the whole run: an hour of a large
    swarm replays in bounded memory. After a complete pass ``files`` holds a report per
    file and ``metadata`` the files' metadata records.
    """

    def __init__(self, paths: Iterable[Path]) -> None:
        self.paths = tuple(Path(p) for p in paths)
        self.files: list[FileReport] = []
        self.metadata: dict[str, dict[str, str]] = {}

    def items(self) -> Iterator[Item]:
        """Wire records and black-box messages of every file, in one log-time order."""
        tallies = [_FileTally(path) for path in self.paths]
        metadata: dict[str, dict[str, str]] = {}
        streams = [self._read(tally, metadata) for tally in tallies]
        yield from _without_duplicates(heapq.merge(*streams, key=_log_time))
        self.files = [tally.report() for tally in tallies]
        self.metadata = metadata

    def records(self) -> Iterator[ReplayRecord]:
        """The wire records (pose, telemetry, event) of every file, merged by log time."""
        return (item for item in self.items() if isinstance(item, ReplayRecord))

    def blackbox(self) -> Iterator[LoggedMessage]:
        """The black-box channels (tick, config) of every file, merged by log time."""
        return (item for item in self.items() if isinstance(item, LoggedMessage))

    @staticmethod
    def _read(tally: _FileTally, metadata: dict[str, dict[str, str]]) -> Iterator[Item]:
        try:
            stream = tally.path.open("rb")
        except OSError as exc:
            tally.problem = f"cannot open: {exc.strerror or exc}"
            return
        with stream:
            reader = McapLogReader(stream, source=str(tally.path))
            try:
                for logged in reader.messages():
                    tally.read += 1
                    item = _classify(logged, tally)
                    if item is not None:
                        tally.used += 1
                        yield item
            except LogReadError as problem:
                tally.problem = str(problem)
            finally:
                tally.mode = reader.mode
                _merge_metadata(metadata, reader.metadata, tally.path)


def _classify(logged: LoggedMessage, tally: _FileTally) -> Item | None:
    if is_blackbox_channel(logged):
        return logged
    outcome = decode_logged(logged)
    if outcome is None:
        tally.foreign += 1
        return None
    if isinstance(outcome, str):
        tally.undecodable += 1
        tally.first_bad = tally.first_bad or outcome
        return None
    return outcome


def _merge_metadata(
    into: dict[str, dict[str, str]], found: dict[str, dict[str, str]], path: Path
) -> None:
    for name, values in found.items():
        # The same record name in several files (every part of a rotated recording repeats
        # it) is shown once; differing contents are kept apart by file.
        if into.setdefault(name, values) != values:
            into[f"{name} [{path.name}]"] = values


# Two files hold the same message at log times that differ by the link's latency and the
# machines' clock offset: seconds at most. Identities older than this are forgotten.
DEDUPE_WINDOW_S = 60.0


def _without_duplicates(items: Iterator[Item]) -> Iterator[Item]:
    window_ns = int(DEDUPE_WINDOW_S * 1e9)
    seen: set[tuple[object, ...]] = set()
    order: deque[tuple[int, tuple[object, ...]]] = deque()
    for item in items:
        identity = _identity(item)
        while order and item.log_time_ns - order[0][0] > window_ns:
            seen.discard(order.popleft()[1])
        if identity in seen:
            continue
        seen.add(identity)
        order.append((item.log_time_ns, identity))
        yield item


def _identity(item: Item) -> tuple[object, ...]:
    if isinstance(item, ReplayRecord):
        # seq restarts with the agent; its monotonic timestamp tells two runs apart.
        message = item.message
        return (item.robot_id, item.topic, message.seq, message.timestamp_s)
    return (item.robot_id, item.topic, item.log_time_ns, item.data)


def load_recordings(paths: Iterable[Path]) -> Recordings:
    """Everything in memory, in one pass (small runs, tests); RecordingSet streams."""
    recording_set = RecordingSet(paths)
    result = Recordings()
    for item in recording_set.items():
        if isinstance(item, ReplayRecord):
            result.records.append(item)
        else:
            result.blackbox.append(item)
    result.files = recording_set.files
    result.metadata = recording_set.metadata
    return result


def _log_time(item: Item) -> int:
    return item.log_time_ns


def describe(report: FileReport) -> str:
    """One line per file: how it was read and what was wrong."""
    text = f"{report.path}: {report.messages_used} messages used"
    if report.mode:
        text += f" ({report.mode} read)"
    if report.foreign_messages:
        text += f", {report.foreign_messages} on channels that are not ours (skipped)"
    if report.undecodable_messages:
        text += (
            f", {report.undecodable_messages} that do not decode (first: "
            f"{report.first_undecodable})"
        )
    if report.problem:
        text += f"; PROBLEM: {report.problem}"
    return text
