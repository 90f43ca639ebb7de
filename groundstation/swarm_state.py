"""The swarm as the ground station hears it: decoded wire messages folded into robot statuses.

The ingest thread calls ``apply`` for every decoded message and ``set_alive`` for every
liveliness change; the views call ``snapshot`` at their own rate. One lock guards the map;
updates are a handful of attribute writes, so the views never hold the ingest up for long.

Warnings shown per robot are the telemetry's current ``flags`` plus the events of severity
warning or worse heard in the last ``event_memory_s`` (an operator glancing at the screen
must still see a warning that came and went a few seconds ago).
"""

from __future__ import annotations

import statistics
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final

from drivers.zenoh_link.messages import EventMessage, PoseMessage, TelemetryMessage, WireMessage
from groundstation.robot_status import MAX_SESSIONS_KEPT, SUSTAINED_WINDOW, RobotStatus

SERIOUS_SEVERITIES = frozenset({"warning", "error", "critical"})
# Whether the autopilot link is up, by the state telemetry reports. "stale" and "unknown"
# decide nothing by themselves: the reported age does (alarms.autopilot_link_lost).
LINK_OK: Final[Mapping[str, bool]] = MappingProxyType({"ok": True, "lost": False})


@dataclass(frozen=True)
class RecentEvent:
    heard_s: float
    text: str


MAX_ROBOTS = 256
"""Robots the ground station keeps at most without a roster: a flood of invented ids must
not grow it without bound or bury the real robots (those heard first are kept)."""


class SwarmState:
    """Robot statuses keyed by robot id, safe to update and read from different threads.

    ``roster``: the swarm's robot ids (a secured network's); any other id is ignored and
    counted in ``ignored_ids``. Without one, at most ``max_robots`` ids are kept.
    """

    def __init__(
        self,
        event_memory_s: float = 10.0,
        *,
        roster: tuple[str, ...] | None = None,
        max_robots: int = MAX_ROBOTS,
    ) -> None:
        self._lock = threading.Lock()
        self._robots: dict[str, RobotStatus] = {}
        self._events: dict[str, deque[RecentEvent]] = {}
        self._loop_rates: dict[str, deque[float]] = {}
        self._event_memory_s = event_memory_s
        self._roster = frozenset(roster) if roster is not None else None
        self._max_robots = max_robots
        self.ignored_ids = 0
        """Messages and tokens for ids outside the roster, or past max_robots: not kept."""

    def _robot(self, robot_id: str, now_s: float) -> RobotStatus | None:
        status = self._robots.get(robot_id)
        if status is None:
            if (self._roster is not None and robot_id not in self._roster) or (
                len(self._robots) >= self._max_robots
            ):
                self.ignored_ids += 1
                return None
            status = RobotStatus(robot_id=robot_id, first_heard_s=now_s, last_heard_s=now_s)
            self._robots[robot_id] = status
        return status

    def apply(self, message: WireMessage, received_s: float) -> bool:
        """Fold one validated message in; ``received_s`` is the ground station's clock.

        False when its robot id is not kept (outside the roster, or past max_robots).
        """
        with self._lock:
            status = self._robot(message.robot_id, received_s)
            if status is None:
                return False
            status.last_heard_s = max(status.last_heard_s, received_s)
            status.messages_received += 1
            if isinstance(message, PoseMessage):
                status.position_m = (message.north_m, message.east_m)
                status.velocity_mps = (message.vn_mps, message.ve_mps)
                status.altitude_band_m = message.altitude_band_m
                status.pose_heard_s = received_s
                status.trail_m.append(status.position_m)
                self._note_session(status, message.session_id, received_s)
            elif isinstance(message, TelemetryMessage):
                self._apply_telemetry(status, message, received_s)
            elif isinstance(message, EventMessage):
                self._apply_event(status, message, received_s)
            return True

    @staticmethod
    def _note_session(status: RobotStatus, session_id: str | None, received_s: float) -> None:
        if session_id is None:
            return
        sessions = status.pose_sessions
        sessions[session_id] = received_s
        while len(sessions) > MAX_SESSIONS_KEPT:
            del sessions[min(sessions, key=sessions.__getitem__)]

    def _track_sustained_rate(self, status: RobotStatus, rate_hz: float) -> None:
        recent = self._loop_rates.get(status.robot_id)
        if recent is None:  # not setdefault: that would build a deque for every message
            recent = self._loop_rates[status.robot_id] = deque(maxlen=SUSTAINED_WINDOW)
        recent.append(rate_hz)
        if len(recent) < SUSTAINED_WINDOW:
            return
        median_hz = statistics.median(recent)
        if status.target_loop_rate_hz is None or median_hz > status.target_loop_rate_hz:
            status.target_loop_rate_hz = median_hz

    def _apply_telemetry(
        self, status: RobotStatus, message: TelemetryMessage, received_s: float
    ) -> None:
        status.telemetry_heard_s = received_s
        status.mode = message.autopilot_mode
        status.armed = message.armed
        status.autopilot_link_age_s = message.autopilot_link_age_s
        status.autopilot_link_ok = LINK_OK.get(message.autopilot_link_state)
        status.loop_rate_hz = message.loop_rate_hz
        self._track_sustained_rate(status, message.loop_rate_hz)
        status.overruns = message.deadline_overruns
        # The z the control law used, falling back to the raw reading without a filter.
        status.z = message.z_filtered if message.z_filtered is not None else message.z_measured
        status.n_hat = message.n
        status.q_hat = message.q
        status.neighbour_ids = message.neighbour_ids
        status.flags = message.flags
        if message.pose_refusals is not None:
            if sum(message.pose_refusals.values()) > sum(status.pose_refusals.values()):
                status.pose_refusals_rose_s = received_s
            status.pose_refusals = dict(message.pose_refusals)

    def _apply_event(self, status: RobotStatus, message: EventMessage, received_s: float) -> None:
        if message.severity not in SERIOUS_SEVERITIES:
            return
        recent = self._events.setdefault(status.robot_id, deque(maxlen=8))
        recent.append(RecentEvent(received_s, f"{message.code}: {message.text}"))

    def set_alive(self, robot_id: str, alive: bool, now_s: float) -> None:
        """A liveliness token appeared (True) or was dropped (False)."""
        with self._lock:
            status = self._robot(robot_id, now_s)
            if status is None:
                return
            status.alive = alive
            status.liveliness_changed_s = now_s
            if alive:
                # A token is a sign of life too: a restarted robot is not silent meanwhile.
                status.last_heard_s = max(status.last_heard_s, now_s)

    def snapshot(self, now_s: float, trails: bool = True) -> list[RobotStatus]:
        """Copies of every robot's status, with warnings as of ``now_s`` (and trails if asked)."""
        with self._lock:
            copies = []
            for robot_id, status in self._robots.items():
                copy = status.snapshot(trail=trails)
                events = self._events.get(robot_id, ())
                recent = tuple(e.text for e in events if now_s - e.heard_s <= self._event_memory_s)
                copy.warnings = tuple(status.flags) + recent
                copies.append(copy)
            return copies

    def __len__(self) -> int:
        with self._lock:
            return len(self._robots)
