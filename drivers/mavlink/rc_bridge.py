"""The ArduPilot Blimp velocity bridge's maths: stick PWM <-> velocity, RC_CHANNELS_OVERRIDE.

ArduPilot Blimp has no GUIDED mode and no handler for SET_POSITION_TARGET_* (see
drivers.mavlink.profiles.ARDUPILOT_BLIMP): in VELOCITY mode (2) the blimp flies the pilot's
sticks as a velocity, v = stick · LOIT_MAX_VEL{X,Y}, so the driver pretends to be the pilot
with RC_CHANNELS_OVERRIDE. ``blimp_velocity_to_pwm`` and ``blimp_pwm_to_velocity`` are that
map and its inverse, reused by the SITL vehicle to turn override PWM back into a velocity.
drivers.mavlink.blimp_bridge builds a BlimpRcBridge from the vehicle's own parameters.

This module is pure: no pymavlink import, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

RC_OVERRIDE_CHANNEL_COUNT = 18
RC_OVERRIDE_IGNORE_LOW = 0xFFFF
"""chan1..chan8 of RC_CHANNELS_OVERRIDE: UINT16_MAX leaves the channel alone, 0 releases it."""
RC_OVERRIDE_RELEASE_LOW = 0
RC_OVERRIDE_IGNORE_HIGH = 0
"""chan9..chan18: 0 or UINT16_MAX leave the channel alone, UINT16_MAX - 1 releases it."""
RC_OVERRIDE_RELEASE_HIGH = 0xFFFE


@dataclass(frozen=True)
class RcChannelCalibration:
    """RCn_TRIM/MIN/MAX/DZ/REVERSED of one stick channel (libraries/RC_Channel/RC_Channel.cpp).

    Blimp/radio.cpp default_dead_zones: right, front and yaw 20 µs, up (throttle) 30 µs.
    """

    trim_pwm: int = 1500
    min_pwm: int = 1100
    max_pwm: int = 1900
    dead_zone_pwm: int = 20
    reversed: bool = False

    def __post_init__(self) -> None:
        low_edge = self.trim_pwm - self.dead_zone_pwm
        high_edge = self.trim_pwm + self.dead_zone_pwm
        if not (self.min_pwm < low_edge <= high_edge < self.max_pwm) or self.dead_zone_pwm < 0:
            raise ValueError(
                "RC calibration needs min < trim - dz <= trim + dz < max, got "
                f"min={self.min_pwm} trim={self.trim_pwm} dz={self.dead_zone_pwm} "
                f"max={self.max_pwm}"
            )


def stick_from_pwm(pwm: int, calibration: RcChannelCalibration) -> float:
    """The stick deflection in [-1, 1] a channel reports for a PWM.

    ArduPilot's RC_Channel::pwm_to_angle_dz_trim, divided by its range: zero inside
    trim ± dz, linear from the dead-zone edge to max (or min), clamped at the ends.
    """
    high_edge = calibration.trim_pwm + calibration.dead_zone_pwm
    low_edge = calibration.trim_pwm - calibration.dead_zone_pwm
    if pwm > high_edge:
        stick = (pwm - high_edge) / (calibration.max_pwm - high_edge)
    elif pwm < low_edge:
        stick = (pwm - low_edge) / (low_edge - calibration.min_pwm)
    else:
        stick = 0.0
    stick = max(-1.0, min(1.0, stick))
    return -stick if calibration.reversed else stick


def pwm_from_stick(stick: float, calibration: RcChannelCalibration) -> int:
    """The PWM that makes a channel report a stick deflection; the inverse of stick_from_pwm.

    Zero maps to trim; any non-zero deflection starts at the dead-zone edge, so small
    velocities are not swallowed by the dead zone. Rounded to the nearest microsecond.
    """
    if not math.isfinite(stick):
        raise ValueError(f"stick deflection must be finite, got {stick}")
    stick = max(-1.0, min(1.0, -stick if calibration.reversed else stick))
    high_edge = calibration.trim_pwm + calibration.dead_zone_pwm
    low_edge = calibration.trim_pwm - calibration.dead_zone_pwm
    span_pwm = calibration.max_pwm - high_edge if stick > 0.0 else low_edge - calibration.min_pwm
    # Less than half a microsecond of travel is zero (rounding noise such as cos(π/2) must
    # not push the stick to the dead-zone edge).
    if abs(stick) * span_pwm < 0.5:
        return calibration.trim_pwm
    if stick > 0.0:
        return round(high_edge + stick * span_pwm)
    return round(low_edge + stick * span_pwm)


@dataclass(frozen=True)
class BlimpRcBridge:
    """The blimp's stick mapping and speed limits the bridge must agree with.

    Channels (Blimp/radio.cpp init_rc_in): right = the roll channel (RCMAP_ROLL, default 1),
    front = pitch (RCMAP_PITCH, 2), up = throttle (RCMAP_THROTTLE, 3), yaw (RCMAP_YAW, 4).
    Speeds (Blimp/Loiter.cpp): LOIT_MAX_VELX (front) and LOIT_MAX_VELY (right), 0.5 m/s each by
    default. Frame (Blimp/mode_velocity.cpp): with SIMPLE = 0 the sticks are body-frame
    (front/right of the envelope) and the blimp rotates them to north/east by its yaw; with
    SIMPLE != 0 front is north and right is east.
    """

    right_channel: int = 1
    front_channel: int = 2
    up_channel: int = 3
    yaw_channel: int = 4
    right: RcChannelCalibration = field(default_factory=RcChannelCalibration)
    front: RcChannelCalibration = field(default_factory=RcChannelCalibration)
    up: RcChannelCalibration = field(default_factory=lambda: RcChannelCalibration(dead_zone_pwm=30))
    yaw: RcChannelCalibration = field(default_factory=RcChannelCalibration)
    max_vel_x_mps: float = 0.5
    max_vel_y_mps: float = 0.5
    simple_mode: bool = False

    def __post_init__(self) -> None:
        channels = (self.right_channel, self.front_channel, self.up_channel, self.yaw_channel)
        if len(set(channels)) != 4 or not all(1 <= c <= 8 for c in channels):
            raise ValueError(f"stick channels must be four distinct channels 1..8, got {channels}")
        if not (self.max_vel_x_mps > 0 and self.max_vel_y_mps > 0):
            raise ValueError("LOIT_MAX_VELX and LOIT_MAX_VELY must be positive")


@dataclass(frozen=True)
class BlimpSticks:
    """PWM of the four stick channels; up and yaw at trim mean hold altitude and heading."""

    right_pwm: int
    front_pwm: int
    up_pwm: int
    yaw_pwm: int


def _ned_to_body(vn_mps: float, ve_mps: float, yaw_rad: float) -> tuple[float, float]:
    cos_yaw, sin_yaw = math.cos(yaw_rad), math.sin(yaw_rad)
    return vn_mps * cos_yaw + ve_mps * sin_yaw, -vn_mps * sin_yaw + ve_mps * cos_yaw


def _body_to_ned(front_mps: float, right_mps: float, yaw_rad: float) -> tuple[float, float]:
    cos_yaw, sin_yaw = math.cos(yaw_rad), math.sin(yaw_rad)
    return front_mps * cos_yaw - right_mps * sin_yaw, front_mps * sin_yaw + right_mps * cos_yaw


def blimp_velocity_to_pwm(
    vn_mps: float, ve_mps: float, yaw_rad: float, bridge: BlimpRcBridge
) -> BlimpSticks:
    """Stick PWM that makes a Blimp in VELOCITY mode fly (vn, ve) in local NED.

    front_stick = v_front / LOIT_MAX_VELX, right_stick = v_right / LOIT_MAX_VELY, with
    (v_front, v_right) the velocity rotated into the body frame by yaw unless SIMPLE is set.
    A velocity beyond the blimp's limits is scaled down as a whole (direction kept), as the
    blimp would clip each axis separately and bend the path. Up and yaw stay at trim.
    """
    if not all(math.isfinite(v) for v in (vn_mps, ve_mps, yaw_rad)):
        raise ValueError(f"velocity and yaw must be finite, got {vn_mps}, {ve_mps}, {yaw_rad}")
    if bridge.simple_mode:
        front_mps, right_mps = vn_mps, ve_mps
    else:
        front_mps, right_mps = _ned_to_body(vn_mps, ve_mps, yaw_rad)
    front_stick = front_mps / bridge.max_vel_x_mps
    right_stick = right_mps / bridge.max_vel_y_mps
    largest = max(abs(front_stick), abs(right_stick))
    if largest > 1.0:
        front_stick, right_stick = front_stick / largest, right_stick / largest
    return BlimpSticks(
        right_pwm=pwm_from_stick(right_stick, bridge.right),
        front_pwm=pwm_from_stick(front_stick, bridge.front),
        up_pwm=bridge.up.trim_pwm,
        yaw_pwm=bridge.yaw.trim_pwm,
    )


def blimp_pwm_to_velocity(
    right_pwm: int, front_pwm: int, yaw_rad: float, bridge: BlimpRcBridge
) -> tuple[float, float]:
    """The (vn, ve) target a Blimp in VELOCITY mode derives from the stick PWM.

    Blimp/mode_velocity.cpp: target = (front_stick · LOIT_MAX_VELX, right_stick · LOIT_MAX_VELY),
    rotated body -> NE by yaw when SIMPLE = 0.
    """
    front_mps = stick_from_pwm(front_pwm, bridge.front) * bridge.max_vel_x_mps
    right_mps = stick_from_pwm(right_pwm, bridge.right) * bridge.max_vel_y_mps
    if bridge.simple_mode:
        return front_mps, right_mps
    return _body_to_ned(front_mps, right_mps, yaw_rad)


def rc_override_channels(sticks: BlimpSticks | None, bridge: BlimpRcBridge) -> list[int]:
    """chan1_raw..chan18_raw of RC_CHANNELS_OVERRIDE for these sticks, or releasing them.

    Only the four stick channels are touched; every other channel is 'ignore' so the pilot's
    mode switch and aux channels stay with the radio. sticks=None releases the four channels
    (0 on chan1-8), handing them back to the radio and the vehicle's own failsafes.
    """
    values = [RC_OVERRIDE_IGNORE_LOW] * 8 + [RC_OVERRIDE_IGNORE_HIGH] * 10
    assignments = {
        bridge.right_channel: None if sticks is None else sticks.right_pwm,
        bridge.front_channel: None if sticks is None else sticks.front_pwm,
        bridge.up_channel: None if sticks is None else sticks.up_pwm,
        bridge.yaw_channel: None if sticks is None else sticks.yaw_pwm,
    }
    for channel, pwm in assignments.items():
        values[channel - 1] = RC_OVERRIDE_RELEASE_LOW if pwm is None else pwm
    return values
