"""What the autopilot rules speak in: MAV_RESULT and MAV_SEVERITY values, a command's outcome,
and velocity targets (SET_POSITION_TARGET_LOCAL_NED as received, and as the autopilot holds it).

Shared by the autopilot rules (autopilot.py), the per-firmware behaviour (firmware.py), the
command handler (commands.py) and the heading model (heading.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9
BODY_FRAMES = (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED)
ACCEPTED_FRAMES = (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED, *BODY_FRAMES)

IGNORE_VX, IGNORE_VY = 1 << 3, 1 << 4
IGNORE_ACCEL = (1 << 6) | (1 << 7) | (1 << 8)
IGNORE_YAW, IGNORE_YAW_RATE = 1 << 10, 1 << 11


@dataclass(frozen=True)
class CommandOutcome:
    """The COMMAND_ACK result of a request, and the STATUSTEXT that explains a refusal."""

    result: int
    statustext: str | None = None

    @property
    def accepted(self) -> bool:
        return self.result == MAV_RESULT_ACCEPTED


ACCEPTED = CommandOutcome(MAV_RESULT_ACCEPTED)


@dataclass(frozen=True)
class PositionTarget:
    """The fields of SET_POSITION_TARGET_LOCAL_NED the rules look at."""

    type_mask: int
    frame: int
    vx_mps: float
    vy_mps: float
    yaw_rad: float = math.nan
    yaw_rate_rps: float = math.nan

    @property
    def yaw_given(self) -> bool:
        return not self.type_mask & IGNORE_YAW and math.isfinite(self.yaw_rad)

    @property
    def yaw_rate_given(self) -> bool:
        return not self.type_mask & IGNORE_YAW_RATE and math.isfinite(self.yaw_rate_rps)


@dataclass(frozen=True)
class VelocityTarget:
    """A velocity target as the autopilot holds it: north/east [m/s] and when it came, with
    the heading it asks for: an absolute yaw [rad], a yaw rate [rad/s], or neither (None:
    the profile's default heading, see heading.py). ``forward_mps`` is set for a Rover
    turning at a yaw rate: it drives at that speed along whatever its heading is."""

    north_mps: float
    east_mps: float
    received_s: float
    yaw_rad: float | None = None
    yaw_rate_rps: float | None = None
    forward_mps: float | None = None


def to_north_east(target: PositionTarget, yaw_rad: float) -> tuple[float, float]:
    """The target's velocity in north/east: BODY frames rotated by the yaw at receipt, as
    ArduPilot (rotate_body_frame_to_NE) and PX4 do."""
    if target.frame not in BODY_FRAMES:
        return target.vx_mps, target.vy_mps
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return c * target.vx_mps - s * target.vy_mps, s * target.vx_mps + c * target.vy_mps
