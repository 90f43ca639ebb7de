"""What the ground station knows about each robot: the latest values it heard, and when.

The ground station only listens. Everything here is built from messages the agents publish
(pose, telemetry, health) and from their liveliness tokens; nothing is ever asked of a
robot. Each value keeps the ground station's own monotonic receipt time, because the
question an operator asks is "how old is what I am looking at?", and a robot's clock is not
comparable with ours.

The model is plain data updated in place by the ingest thread and read by the views, which
take a snapshot (``RobotStatus.snapshot``) so rendering never races an update.
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass, field, replace

Vector2 = tuple[float, float]

# Positions kept per robot for the rerun trails, one per pose received: 15 s at the agents'
# 20 Hz pose rate, enough to see where a robot came from without growing without bound.
TRAIL_LENGTH = 300
# Loop-rate reports whose median makes a "sustained" rate: 2 s of telemetry at 10 Hz.
SUSTAINED_WINDOW = 20
# A restarted agent's first pose comes seconds after its last one (a new interpreter, a new
# session); two senders whose poses interleave within this window are two at once.
DUPLICATE_WINDOW_S = 1.0
# Sessions remembered per robot id: enough to see a duplicate, bounded against a flood.
MAX_SESSIONS_KEPT = 4


@dataclass
class RobotStatus:
    """The latest state of one robot as heard by the ground station.

    Times ending in ``_s`` without a qualifier are on the ground station's monotonic clock.
    Positions and velocities are in the swarm's shared frame (x = north, y = east).
    """

    robot_id: str
    first_heard_s: float
    last_heard_s: float
    messages_received: int = 0
    # Liveliness: True while the robot's token is present, False once it has been dropped,
    # None when no token was ever seen (a robot can publish before its token arrives).
    alive: bool | None = None
    liveliness_changed_s: float | None = None
    position_m: Vector2 | None = None
    velocity_mps: Vector2 | None = None
    altitude_band_m: Vector2 | None = None  # from its pose; None: not said
    pose_heard_s: float | None = None
    mode: str | None = None
    armed: bool | None = None
    # Age of the agent's last autopilot heartbeat, as the agent reported it at
    # ``telemetry_heard_s``; the current age adds the time since we heard it.
    autopilot_link_age_s: float | None = None
    autopilot_link_ok: bool | None = None
    loop_rate_hz: float | None = None
    # The rate this robot's loop should run at. The wire does not carry the configured
    # rate, so it is the best rate the loop has sustained: the largest median of
    # SUSTAINED_WINDOW consecutive reports (a median, so one fast report cannot raise it).
    target_loop_rate_hz: float | None = None
    overruns: int | None = None
    z: float | None = None
    n_hat: Vector2 | None = None
    q_hat: Vector2 | None = None
    neighbour_ids: tuple[str, ...] = ()
    # Conditions the agent reports in force (no_neighbours, holding, ...).
    flags: tuple[str, ...] = ()
    telemetry_heard_s: float | None = None
    # Neighbour poses this robot's agent refused, by reason (cumulative, from its telemetry),
    # and when the total last rose: an agent refusing poses is being fed implausible ones.
    pose_refusals: dict[str, int] = field(default_factory=dict)
    pose_refusals_rose_s: float | None = None
    # Pose senders (session ids) heard for this robot id, with when each was last heard:
    # two within DUPLICATE_WINDOW_S of each other are two processes claiming one id.
    pose_sessions: dict[str, float] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    trail_m: deque[Vector2] = field(default_factory=lambda: deque(maxlen=TRAIL_LENGTH))

    @property
    def speed_mps(self) -> float | None:
        if self.velocity_mps is None:
            return None
        return math.hypot(*self.velocity_mps)

    def link_age_s(self, now_s: float) -> float:
        """Seconds since the ground station last heard anything from this robot."""
        return max(0.0, now_s - self.last_heard_s)

    def autopilot_link_age_now_s(self, now_s: float) -> float | None:
        """The autopilot heartbeat's age now: as reported, plus how old the report is."""
        if self.autopilot_link_age_s is None or self.telemetry_heard_s is None:
            return None
        return self.autopilot_link_age_s + max(0.0, now_s - self.telemetry_heard_s)

    def duplicate_senders(self, now_s: float) -> tuple[str, ...]:
        """Session ids heard for this id within the last DUPLICATE_WINDOW_S, when two or more."""
        recent = tuple(
            sorted(
                sid
                for sid, heard_s in self.pose_sessions.items()
                if now_s - heard_s <= DUPLICATE_WINDOW_S
            )
        )
        return recent if len(recent) > 1 else ()

    def snapshot(self, trail: bool = True) -> RobotStatus:
        """A copy the views can read while the ingest thread goes on updating this one.

        ``trail=False`` leaves the copy's trail empty: copying 300 positions per robot is
        most of a snapshot's cost, wasted on a view that does not draw trails.
        """
        copied = deque(self.trail_m if trail else (), maxlen=TRAIL_LENGTH)
        return replace(
            self,
            trail_m=copied,
            pose_refusals=dict(self.pose_refusals),
            pose_sessions=dict(self.pose_sessions),
        )


def natural_sort_key(robot_id: str) -> tuple[object, ...]:
    """Sort ``blimp2`` before ``blimp10``: operators read ids as numbered names."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", robot_id))
