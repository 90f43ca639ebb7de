"""Alarms the ground station raises for an operator: pure functions of a robot's status.

Eight conditions matter on a flight day; the first three are each a watchdog on one link:

- a silent robot: nothing heard from it for ``silent_after_s``, or its liveliness token was
  dropped (the Zenoh session closed or the process died). Liveliness is the faster signal;
  the message timeout catches a robot whose process hangs with its session still open.
- a low loop rate: the agent's measured control-loop rate below ``min_loop_rate_hz`` when
  the operator set one, else below ``min_loop_rate_fraction`` of the robot's target rate
  (RobotStatus.target_loop_rate_hz: the best rate it has sustained). A slow loop means
  stale setpoints and a filter fed irregularly.
- a lost autopilot link: the agent reports its autopilot link down, or the heartbeat age it
  reported, plus the age of that report, exceeds ``autopilot_link_timeout_s``.
- a duplicate robot id: poses for one id from two senders (session ids) at once, a second
  process started with a robot's config or credentials;
- poses refused: the robot's agent refused neighbour poses (outside the arena, impossible
  speed, poisoned sequence, unknown id) within the last ``refusals_memory_s``;
- in a real room (when set): a close approach, two robots' latest poses nearer than
  ``min_separation_m``, and a fence breach, a robot outside the ``fence`` polygon;
- the robot's own safety filter (docs/safety.md) says it is outside the fence, nearer than
  its separation to another robot, or boxed in (no velocity meets every constraint), or the
  robot flies without a safety filter at all: its telemetry flags ``safety_*``.

They are functions of (status, now, thresholds) and nothing else, so they are tested by
hand-worked cases, and the terminal view, the rerun view and a recorded replay all agree.
A silent robot's other values are stale, so it raises only the silence alarm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from groundstation.robot_status import RobotStatus
from onboard.arena import Arena


class AlarmKind(StrEnum):
    SILENT = "silent"
    LOW_LOOP_RATE = "low loop rate"
    AUTOPILOT_LINK_LOST = "autopilot link lost"
    DUPLICATE_ID = "duplicate robot id"
    POSES_REFUSED = "poses refused"
    CLOSE_APPROACH = "close approach"
    FENCE_BREACH = "fence breach"
    SAFETY = "safety filter"


@dataclass(frozen=True)
class Alarm:
    """One alarm on one robot, with a one-line explanation for the operator."""

    kind: AlarmKind
    robot_id: str
    detail: str


@dataclass(frozen=True)
class AlarmThresholds:
    """When each alarm fires. Defaults suit agents publishing telemetry at 5 Hz or more."""

    silent_after_s: float = 1.5
    min_loop_rate_fraction: float = 0.8
    min_loop_rate_hz: float | None = None
    autopilot_link_timeout_s: float = 2.0
    refusals_memory_s: float = 10.0
    min_separation_m: float | None = None
    """Two robots' latest poses closer than this raise a close approach on both."""
    fence: Arena | None = None
    """A robot whose latest pose is outside this polygon raises a fence breach."""

    def __post_init__(self) -> None:
        if self.silent_after_s <= 0 or self.autopilot_link_timeout_s <= 0:
            raise ValueError("alarm timeouts must be positive")
        if not 0 < self.min_loop_rate_fraction <= 1:
            raise ValueError("min_loop_rate_fraction must be in (0, 1]")
        if self.min_loop_rate_hz is not None and self.min_loop_rate_hz <= 0:
            raise ValueError("min_loop_rate_hz must be positive")


def silent_robot(status: RobotStatus, now_s: float, thresholds: AlarmThresholds) -> Alarm | None:
    """Raised when the liveliness token is gone or nothing was heard for silent_after_s."""
    if status.alive is False:
        return Alarm(AlarmKind.SILENT, status.robot_id, "liveliness token lost")
    age_s = status.link_age_s(now_s)
    if age_s > thresholds.silent_after_s:
        return Alarm(AlarmKind.SILENT, status.robot_id, f"nothing heard for {age_s:.1f} s")
    return None


def low_loop_rate(status: RobotStatus, thresholds: AlarmThresholds) -> Alarm | None:
    """Raised below the operator's floor if one is set, else below the fraction of target."""
    rate_hz = status.loop_rate_hz
    if rate_hz is None:
        return None
    if thresholds.min_loop_rate_hz is not None:
        if rate_hz < thresholds.min_loop_rate_hz:
            return Alarm(
                AlarmKind.LOW_LOOP_RATE,
                status.robot_id,
                f"loop at {rate_hz:.1f} Hz, below {thresholds.min_loop_rate_hz:.1f} Hz",
            )
        return None
    target_hz = status.target_loop_rate_hz
    if target_hz is not None and rate_hz < thresholds.min_loop_rate_fraction * target_hz:
        return Alarm(
            AlarmKind.LOW_LOOP_RATE,
            status.robot_id,
            f"loop at {rate_hz:.1f} Hz of {target_hz:.1f} Hz",
        )
    return None


def autopilot_link_lost(
    status: RobotStatus, now_s: float, thresholds: AlarmThresholds
) -> Alarm | None:
    """Raised when the agent says its autopilot link is down or its heartbeat is too old."""
    if status.autopilot_link_ok is False:
        return Alarm(AlarmKind.AUTOPILOT_LINK_LOST, status.robot_id, "agent reports link down")
    age_s = status.autopilot_link_age_now_s(now_s)
    if age_s is not None and age_s > thresholds.autopilot_link_timeout_s:
        return Alarm(
            AlarmKind.AUTOPILOT_LINK_LOST,
            status.robot_id,
            f"no autopilot heartbeat for {age_s:.1f} s",
        )
    return None


def duplicate_id(status: RobotStatus, now_s: float) -> Alarm | None:
    """Raised while two senders (session ids) publish poses for this one robot id."""
    senders = status.duplicate_senders(now_s)
    if not senders:
        return None
    return Alarm(
        AlarmKind.DUPLICATE_ID,
        status.robot_id,
        f"{len(senders)} processes publish as {status.robot_id}",
    )


def poses_refused(status: RobotStatus, now_s: float, thresholds: AlarmThresholds) -> Alarm | None:
    """Raised for refusals_memory_s after this robot's agent last refused a neighbour pose."""
    rose_s = status.pose_refusals_rose_s
    if rose_s is None or now_s - rose_s > thresholds.refusals_memory_s:
        return None
    worst = max(status.pose_refusals, key=status.pose_refusals.__getitem__)
    return Alarm(
        AlarmKind.POSES_REFUSED,
        status.robot_id,
        f"{sum(status.pose_refusals.values())} refused, most {worst}",
    )


# The agent's safety flags an operator must see (telemetry ``flags``), in the words shown.
SAFETY_FLAGS = {
    "safety_filter_off": "flying without a safety filter",
    "safety_fence_breach": "outside its fence, holding",
    "safety_infeasible": "boxed in: no velocity keeps every distance",
    "safety_too_close": "nearer than its separation to another robot",
}


def safety_filter(status: RobotStatus) -> Alarm | None:
    """Raised while the robot's telemetry carries one of SAFETY_FLAGS (all of them named)."""
    said = [text for flag, text in SAFETY_FLAGS.items() if flag in status.flags]
    if not said:
        return None
    return Alarm(AlarmKind.SAFETY, status.robot_id, "; ".join(said))


def robot_alarms(
    status: RobotStatus, now_s: float, thresholds: AlarmThresholds
) -> tuple[Alarm, ...]:
    """Every alarm on one robot; a silent robot raises only the silence alarm."""
    silent = silent_robot(status, now_s, thresholds)
    if silent is not None:
        return (silent,)
    found = (
        low_loop_rate(status, thresholds),
        autopilot_link_lost(status, now_s, thresholds),
        duplicate_id(status, now_s),
        poses_refused(status, now_s, thresholds),
        safety_filter(status),
    )
    return tuple(alarm for alarm in found if alarm is not None)


def fence_breach(status: RobotStatus, fence: Arena | None) -> Alarm | None:
    """Raised while the robot's latest pose is outside the fence polygon."""
    if fence is None or status.position_m is None:
        return None
    if fence.inside_polygon(np.array([status.position_m]))[0]:
        return None
    north, east = status.position_m
    return Alarm(
        AlarmKind.FENCE_BREACH,
        status.robot_id,
        f"at ({north:.2f}, {east:.2f}) m, outside the fence",
    )


def close_approaches(
    statuses: list[RobotStatus], now_s: float, thresholds: AlarmThresholds
) -> dict[str, Alarm]:
    """For each robot of a pair closer than min_separation_m (both not silent, their altitude
    bands not known to be apart: a blimp over a ground robot is no close approach), the alarm
    naming its nearest such neighbour."""
    limit = thresholds.min_separation_m
    if limit is None:
        return {}
    placed = [
        s
        for s in statuses
        if s.position_m is not None and silent_robot(s, now_s, thresholds) is None
    ]
    nearest: dict[str, tuple[float, str]] = {}
    for i, a in enumerate(placed):
        for b in placed[i + 1 :]:
            if bands_apart(a.altitude_band_m, b.altitude_band_m):
                continue
            gap = math.dist(a.position_m, b.position_m)  # type: ignore[arg-type]
            if gap < limit:
                for one, other in ((a, b), (b, a)):
                    if one.robot_id not in nearest or gap < nearest[one.robot_id][0]:
                        nearest[one.robot_id] = (gap, other.robot_id)
    return {
        robot_id: Alarm(
            AlarmKind.CLOSE_APPROACH, robot_id, f"{gap:.2f} m from {other} (minimum {limit:.2f} m)"
        )
        for robot_id, (gap, other) in nearest.items()
    }


def bands_apart(a: tuple[float, float] | None, b: tuple[float, float] | None) -> bool:
    """Whether two robots' altitude bands are known not to overlap (as onboard.safety)."""
    return a is not None and b is not None and (a[1] < b[0] or b[1] < a[0])


def swarm_alarms(
    statuses: list[RobotStatus], now_s: float, thresholds: AlarmThresholds
) -> dict[str, tuple[Alarm, ...]]:
    """Alarms of every robot, keyed by robot id (robots without alarms map to ())."""
    close = close_approaches(statuses, now_s, thresholds)
    alarms = {}
    for status in statuses:
        found = robot_alarms(status, now_s, thresholds)
        if found and found[0].kind is AlarmKind.SILENT:
            alarms[status.robot_id] = found
            continue
        extra = (close.get(status.robot_id), fence_breach(status, thresholds.fence))
        alarms[status.robot_id] = found + tuple(a for a in extra if a is not None)
    return alarms
