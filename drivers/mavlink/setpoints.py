"""The velocity setpoint stream: what the driver sends at each tick, and how, per profile.

The agent calls send_velocity at its own control rate; the autopilot wants a steady stream
(PX4 drops OFFBOARD below 2 Hz, ArduPilot stops after GUID_TIMEOUT). So the latest command
is held here and re-sent at the configured rate by the driver's I/O thread, with two
watchdogs that decide a safe value instead of repeating a stale one:

- the agent's command is older than setpoint_stale_s: stream zero velocity (logged once per
  episode), so a hung agent brings the vehicle to a stop while the link stays healthy;
- the link is not CONNECTED: stream zero velocity, and forget the command, so that a
  restored link does not resume a velocity decided before the outage.

2-D with altitude held: vz is 0 (Copter, PX4: the velocity controller holds altitude) or
ignored by the type_mask (Rover); the Blimp's up stick stays at trim.

Speed limit: |(vn, ve)| is clamped to max_speed_mps keeping the direction (the paper's
speed-limited control law saturates the same way, onboard.core.control.limit_speed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.mavlink.profiles import IGNORE_YAW, AutopilotProfile
from drivers.mavlink.rc_bridge import (
    BlimpRcBridge,
    BlimpSticks,
    blimp_velocity_to_pwm,
    rc_override_channels,
)
from drivers.mavlink.wire import Codec


def clamp_speed(vn_mps: float, ve_mps: float, max_speed_mps: float) -> tuple[float, float]:
    """(vn, ve) scaled down to max_speed_mps if faster, direction kept."""
    speed_mps = math.hypot(vn_mps, ve_mps)
    if speed_mps <= max_speed_mps:
        return vn_mps, ve_mps
    scale = max_speed_mps / speed_mps
    return vn_mps * scale, ve_mps * scale


@dataclass(frozen=True)
class CommandedVelocity:
    """A velocity the agent asked for, and when (driver clock)."""

    vn_mps: float
    ve_mps: float
    commanded_s: float


@dataclass(frozen=True)
class StreamValue:
    """What to send now, and why (for logs and tests)."""

    vn_mps: float
    ve_mps: float
    reason: str
    """'command', 'no_command', 'stale' or 'link_down'."""


class SetpointHold:
    """Holds the agent's latest command and decides the value each tick streams."""

    def __init__(self, max_speed_mps: float, stale_after_s: float) -> None:
        self.max_speed_mps = max_speed_mps
        self.stale_after_s = stale_after_s
        self._command: CommandedVelocity | None = None

    def command(self, vn_mps: float, ve_mps: float, now_s: float) -> CommandedVelocity:
        """Store a command (validated, clamped); returns what was stored."""
        if not (math.isfinite(vn_mps) and math.isfinite(ve_mps)):
            raise ValueError(f"velocity must be finite, got ({vn_mps}, {ve_mps})")
        vn_mps, ve_mps = clamp_speed(vn_mps, ve_mps, self.max_speed_mps)
        self._command = CommandedVelocity(vn_mps, ve_mps, now_s)
        return self._command

    def forget(self) -> None:
        self._command = None

    def value(self, now_s: float, link_up: bool) -> StreamValue:
        if not link_up:
            self._command = None
            return StreamValue(0.0, 0.0, "link_down")
        command = self._command
        if command is None:
            return StreamValue(0.0, 0.0, "no_command")
        if now_s - command.commanded_s > self.stale_after_s:
            return StreamValue(0.0, 0.0, "stale")
        return StreamValue(command.vn_mps, command.ve_mps, "command")


STOP_SPEED_MPS = 0.005
"""Below this a command is a stop (for profiles whose stop must carry the heading)."""


def send_velocity_target(
    codec: Codec,
    *,
    profile: AutopilotProfile,
    target_system: int,
    target_component: int,
    time_boot_ms: int,
    vn_mps: float,
    ve_mps: float,
    yaw_rad: float | None = None,
) -> None:
    """SET_POSITION_TARGET_LOCAL_NED with the profile's velocity-only type_mask and frame.

    For a profile whose stop needs a heading (Rover) a near-zero velocity is sent as zero
    with the current yaw (yaw no longer masked), so the vehicle stops where it points
    instead of turning north; without a yaw it is sent as it is.
    """
    assert profile.velocity_type_mask is not None
    type_mask, yaw_field = profile.velocity_type_mask, 0.0
    if (
        profile.stop_needs_heading
        and yaw_rad is not None
        and math.hypot(vn_mps, ve_mps) < STOP_SPEED_MPS
    ):
        type_mask &= ~IGNORE_YAW
        vn_mps, ve_mps, yaw_field = 0.0, 0.0, yaw_rad
    codec.set_position_target_local_ned_send(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        profile.velocity_frame,
        type_mask,
        0.0,  # x, y, z: ignored by the mask
        0.0,
        0.0,
        vn_mps,  # velocity; vz = 0 holds altitude (Copter, PX4) or is masked (Rover)
        ve_mps,
        0.0,
        0.0,  # acceleration: ignored (Rover drops the message otherwise)
        0.0,
        0.0,
        yaw_field,  # yaw: masked unless a stop carries the heading
        0.0,  # yaw rate: ignored
    )


def blimp_sticks_for(
    vn_mps: float, ve_mps: float, yaw_rad: float | None, bridge: BlimpRcBridge
) -> BlimpSticks:
    """Sticks for a velocity; with body-frame sticks and no fresh yaw, all sticks at trim."""
    if yaw_rad is None and not bridge.simple_mode:
        return blimp_velocity_to_pwm(0.0, 0.0, 0.0, bridge)
    return blimp_velocity_to_pwm(vn_mps, ve_mps, yaw_rad or 0.0, bridge)


def send_rc_override(
    codec: Codec,
    *,
    target_system: int,
    target_component: int,
    sticks: BlimpSticks | None,
    bridge: BlimpRcBridge,
) -> None:
    """RC_CHANNELS_OVERRIDE of the four stick channels; sticks=None releases them."""
    codec.rc_channels_override_send(
        target_system, target_component, *rc_override_channels(sticks, bridge)
    )
