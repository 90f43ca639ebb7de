"""Autopilot profiles: the facts about each flight stack that the driver and the SITL vehicle share.

A profile is what one autopilot firmware expects from, and shows to, an onboard computer that
wants to command horizontal velocity: the HEARTBEAT type and autopilot it sends, its flight-mode
numbers, which mode accepts velocity and which one holds, how velocity is commanded
(SET_POSITION_TARGET_LOCAL_NED or, on ArduPilot Blimp, RC_CHANNELS_OVERRIDE), the type_mask and
frame, the setpoint timeout it applies when the stream stops, and whether it needs setpoints
before it will switch (PX4 OFFBOARD).

The driver (drivers.mavlink.driver) takes control the way the profile says; the SITL vehicle
(sim_hil.sitl_vehicle) impersonates the profile with the same numbers. Keeping them in one place
means a wrong fact is wrong for both, and a test against the vehicle cannot pass by the two
disagreeing in compatible ways. Every fact names the firmware source it was read in.

This module is pure: no pymavlink import, no I/O. MAVLink enum values are written as integers
with their enum names beside them (common.xml).

The Blimp velocity bridge (ArduPilot Blimp has no GUIDED mode and no handler for
SET_POSITION_TARGET_*): in VELOCITY mode (2) the blimp flies the pilot's sticks as a velocity,
v = stick · LOIT_MAX_VEL{X,Y}, so the driver pretends to be the pilot with
RC_CHANNELS_OVERRIDE. ``blimp_velocity_to_pwm`` and ``blimp_pwm_to_velocity`` are that map and
its inverse, reused by the SITL vehicle to turn override PWM back into a velocity.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

# --- MAVLink enum values used below (common.xml / minimal.xml) ---------------------------------

MAV_TYPE_QUADROTOR = 2
MAV_TYPE_AIRSHIP = 7
MAV_TYPE_GROUND_ROVER = 10
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8

MAV_FRAME_LOCAL_NED = 1

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
ARM_DISARM_FORCE_MAGIC = 21196
"""param2 of MAV_CMD_COMPONENT_ARM_DISARM that skips the pre-arm checks (GCS_Common.cpp)."""

# --- SET_POSITION_TARGET_LOCAL_NED type_mask bits (POSITION_TARGET_TYPEMASK) -------------------

IGNORE_X, IGNORE_Y, IGNORE_Z = 1 << 0, 1 << 1, 1 << 2
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 1 << 3, 1 << 4, 1 << 5
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 1 << 6, 1 << 7, 1 << 8
FORCE_SET = 1 << 9
IGNORE_YAW, IGNORE_YAW_RATE = 1 << 10, 1 << 11

_IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z
_IGNORE_ACCEL = IGNORE_AX | IGNORE_AY | IGNORE_AZ
_IGNORE_YAW_ALL = IGNORE_YAW | IGNORE_YAW_RATE

VELOCITY_3D_TYPE_MASK = _IGNORE_POSITION | _IGNORE_ACCEL | _IGNORE_YAW_ALL
"""0x0DC7 = 3527: vx, vy, vz used; position, acceleration, yaw and yaw rate ignored
(the velocity-only mask ArduCopter/GCS_MAVLink_Copter.cpp and PX4 mavlink_receiver.cpp accept)."""

VELOCITY_2D_TYPE_MASK = VELOCITY_3D_TYPE_MASK | IGNORE_VZ
"""0x0DE7 = 3559: as VELOCITY_3D_TYPE_MASK with vz ignored too (Rover/GCS_MAVLink_Rover.cpp)."""

# --- PX4 custom_mode encoding -------------------------------------------------------------------

PX4_MAIN_MODE_MANUAL = 1
PX4_MAIN_MODE_ALTCTL = 2
PX4_MAIN_MODE_POSCTL = 3
PX4_MAIN_MODE_AUTO = 4
PX4_MAIN_MODE_ACRO = 5
PX4_MAIN_MODE_OFFBOARD = 6
PX4_MAIN_MODE_STABILIZED = 7

PX4_AUTO_SUB_MODE_TAKEOFF = 2
PX4_AUTO_SUB_MODE_LOITER = 3
PX4_AUTO_SUB_MODE_MISSION = 4
PX4_AUTO_SUB_MODE_RTL = 5
PX4_AUTO_SUB_MODE_LAND = 6


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's HEARTBEAT custom_mode: main mode in bits 16-23, sub mode in bits 24-31.

    (src/modules/commander/px4_custom_mode.h: union px4_custom_mode {reserved:16, main_mode:8,
    sub_mode:8}.) OFFBOARD is px4_custom_mode(6) = 0x00060000.
    """
    if not (0 <= main_mode <= 0xFF and 0 <= sub_mode <= 0xFF):
        raise ValueError(f"PX4 main/sub mode must be 0..255, got {main_mode}/{sub_mode}")
    return (main_mode << 16) | (sub_mode << 24)


def px4_split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main_mode, sub_mode) of a PX4 custom_mode; the inverse of px4_custom_mode."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


# --- Profile ------------------------------------------------------------------------------------


class VelocityCommand(enum.Enum):
    """How a profile's autopilot accepts a velocity from an onboard computer."""

    POSITION_TARGET_LOCAL_NED = "set_position_target_local_ned"
    RC_CHANNELS_OVERRIDE = "rc_channels_override"


class ModeParamStyle(enum.Enum):
    """How MAV_CMD_DO_SET_MODE carries a custom mode.

    ArduPilot: param2 = the mode number (GCS_Common.cpp handle_command_do_set_mode).
    PX4: param2 = main mode, param3 = sub mode (commander: handle_command VEHICLE_CMD_DO_SET_MODE).
    """

    ARDUPILOT = "ardupilot"
    PX4 = "px4"


@dataclass(frozen=True)
class SetpointTimeout:
    """What the autopilot does when velocity setpoints stop arriving.

    parameter: the parameter that sets the timeout, None when the firmware hard-codes it.
    default_s: the timeout with the firmware's default parameters.
    action: what the vehicle then does, in the firmware's words.
    """

    parameter: str | None
    default_s: float
    action: str


@dataclass(frozen=True)
class PreStream:
    """Setpoints the autopilot must already be receiving before it accepts the velocity mode.

    PX4 OFFBOARD: 'the vehicle must be already receiving a stream of MAVLink setpoint messages
    [...] for more than a second' and the stream must stay above 2 Hz
    (docs/en/flight_modes/offboard.md).
    """

    min_duration_s: float
    min_rate_hz: float


@dataclass(frozen=True)
class FenceSupport:
    """The autopilot's own geofence, as the driver uploads it and the SITL vehicle enforces it.

    ArduPilot (libraries/AC_Fence/AC_Fence.cpp, AC_Fence.h): FENCE_ENABLE, FENCE_TYPE (bit 0
    max altitude, Copter only; bit 2 polygons), FENCE_ACTION per vehicle, FENCE_ALT_MAX
    (Copter only). ``actions`` names each FENCE_ACTION value; ``action_modes`` is the mode a
    breach switches to (None: report only, or disarm for ``terminate``).
    """

    actions: Mapping[str, int]
    default_action: str
    action_modes: Mapping[int, str | None]
    type_default: int
    """FENCE_TYPE's firmware default (AC_FENCE_TYPE_DEFAULT)."""
    has_altitude_max: bool


@dataclass(frozen=True)
class AutopilotProfile:
    """One flight stack as the driver drives it and the SITL vehicle impersonates it."""

    name: str
    description: str
    mav_type: int
    mav_autopilot: int
    modes: Mapping[str, int]
    """Every mode the vehicle advertises: name -> HEARTBEAT custom_mode."""
    velocity_mode: str
    hold_mode: str
    velocity_command: VelocityCommand
    velocity_type_mask: int | None
    velocity_frame: int
    setpoint_timeout: SetpointTimeout
    mode_param_style: ModeParamStyle
    pre_stream: PreStream | None = None
    gcs_sysid_parameter: str | None = None
    """Parameter naming the only system id whose RC override is accepted (Blimp bridge)."""
    stop_needs_heading: bool = False
    """Velocity (0, 0) alone is read as 'heading north at speed 0' (atan2(0, 0) = 0), which
    turns a skid-steer vehicle in place: a stop must carry the current yaw instead."""
    parameters: Mapping[str, float] = field(default_factory=lambda: MappingProxyType({}))
    """Default values of the parameters this profile's behaviour depends on."""
    fence: FenceSupport | None = None
    """The autopilot's own fence, None where the driver does not upload one."""
    no_fence_reason: str = ""
    """Why ``fence`` is None, in one line (logged at start)."""

    def custom_mode(self, mode_name: str) -> int:
        """HEARTBEAT custom_mode of a named mode; KeyError names the known modes."""
        try:
            return self.modes[mode_name]
        except KeyError:
            known = ", ".join(self.modes)
            raise KeyError(f"{self.name} has no mode {mode_name!r} (modes: {known})") from None

    def mode_name(self, custom_mode: int) -> str | None:
        """Name of the mode a HEARTBEAT custom_mode shows, None for one this profile lacks."""
        for name, number in self.modes.items():
            if number == custom_mode:
                return name
        return None

    def set_mode_params(self, mode_name: str) -> tuple[float, float, float]:
        """param1..param3 of MAV_CMD_DO_SET_MODE that selects a named mode."""
        custom_mode = self.custom_mode(mode_name)
        base_mode = float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.mode_param_style is ModeParamStyle.PX4:
            main_mode, sub_mode = px4_split_custom_mode(custom_mode)
            return base_mode, float(main_mode), float(sub_mode)
        return base_mode, float(custom_mode), 0.0

    def custom_mode_from_set_mode_params(self, param2: float, param3: float) -> int:
        """The custom_mode a MAV_CMD_DO_SET_MODE asks for (the vehicle's side of the above)."""
        if self.mode_param_style is ModeParamStyle.PX4:
            return px4_custom_mode(int(param2), int(param3))
        return int(param2)


def _modes(**numbers: int) -> Mapping[str, int]:
    return MappingProxyType(dict(numbers))


ARDUPILOT_ROVER = AutopilotProfile(
    name="ardupilot_rover",
    description="ArduPilot Rover: GUIDED velocity via SET_POSITION_TARGET_LOCAL_NED",
    mav_type=MAV_TYPE_GROUND_ROVER,
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    # Rover/mode.h enum class Number.
    modes=_modes(
        MANUAL=0,
        ACRO=1,
        STEERING=3,
        HOLD=4,
        LOITER=5,
        FOLLOW=6,
        SIMPLE=7,
        DOCK=8,
        CIRCLE=9,
        AUTO=10,
        RTL=11,
        SMART_RTL=12,
        GUIDED=15,
        INITIALISING=16,
    ),
    velocity_mode="GUIDED",
    hold_mode="HOLD",
    velocity_command=VelocityCommand.POSITION_TARGET_LOCAL_NED,
    # Rover turns (vx, vy) into speed |v| and heading atan2(vy, vx); acceleration must be
    # masked or the message is dropped with a STATUSTEXT (Rover/GCS_MAVLink_Rover.cpp).
    # With yaw not masked it takes the heading from the yaw field instead, which is how a
    # stop keeps the current heading (set_desired_heading_and_speed(yaw, 0)).
    velocity_type_mask=VELOCITY_2D_TYPE_MASK,
    stop_needs_heading=True,
    velocity_frame=MAV_FRAME_LOCAL_NED,
    # Rover/mode_guided.cpp: 'stop vehicle if target not updated within 3 seconds'.
    setpoint_timeout=SetpointTimeout(
        parameter=None, default_s=3.0, action="target not received last 3secs, stopping"
    ),
    mode_param_style=ModeParamStyle.ARDUPILOT,
    # Rover/fence.cpp (FailsafeAction) and AC_Fence.cpp FENCE_ACTION{Rover}; no FENCE_ALT_MAX
    # (a Copter/Sub/Plane-only parameter); FENCE_TYPE default circle | polygon.
    fence=FenceSupport(
        actions=_modes(
            report_only=0,
            rtl_or_hold=1,
            hold=2,
            smart_rtl_or_rtl_or_hold=3,
            smart_rtl_or_hold=4,
            terminate=5,
            loiter_or_hold=6,
        ),
        default_action="hold",
        action_modes=MappingProxyType(
            {0: None, 1: "RTL", 2: "HOLD", 3: "SMART_RTL", 4: "SMART_RTL", 5: None, 6: "LOITER"}
        ),
        type_default=6,
        has_altitude_max=False,
    ),
)

ARDUPILOT_COPTER = AutopilotProfile(
    name="ardupilot_copter",
    description="ArduPilot Copter (or a blimp on Copter firmware): GUIDED velocity",
    mav_type=MAV_TYPE_QUADROTOR,
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    # ArduCopter/mode.h enum class Number.
    modes=_modes(
        STABILIZE=0,
        ACRO=1,
        ALT_HOLD=2,
        AUTO=3,
        GUIDED=4,
        LOITER=5,
        RTL=6,
        CIRCLE=7,
        LAND=9,
        DRIFT=11,
        SPORT=13,
        FLIP=14,
        AUTOTUNE=15,
        POSHOLD=16,
        BRAKE=17,
        THROW=18,
        AVOID_ADSB=19,
        GUIDED_NOGPS=20,
        SMART_RTL=21,
        FLOWHOLD=22,
        FOLLOW=23,
        ZIGZAG=24,
        SYSTEMID=25,
        AUTOROTATE=26,
        AUTO_RTL=27,
        TURTLE=28,
    ),
    velocity_mode="GUIDED",
    hold_mode="BRAKE",
    velocity_command=VelocityCommand.POSITION_TARGET_LOCAL_NED,
    # vz is used and sent as 0: Copter's guided velocity controller then holds altitude.
    velocity_type_mask=VELOCITY_3D_TYPE_MASK,
    velocity_frame=MAV_FRAME_LOCAL_NED,
    # ArduCopter/Parameters.cpp GUID_TIMEOUT (default 3 s); mode_guided.cpp then sets the
    # velocity target to zero and the vehicle stops and holds.
    setpoint_timeout=SetpointTimeout(
        parameter="GUID_TIMEOUT", default_s=3.0, action="velocity target zeroed: stop and hold"
    ),
    mode_param_style=ModeParamStyle.ARDUPILOT,
    parameters=MappingProxyType({"GUID_TIMEOUT": 3.0}),
    # ArduCopter/fence.cpp and AC_Fence.cpp FENCE_ACTION{Copter}; FENCE_TYPE default
    # max altitude | circle | polygon.
    fence=FenceSupport(
        actions=_modes(
            report_only=0,
            rtl_or_land=1,
            land=2,
            smart_rtl_or_rtl_or_land=3,
            brake_or_land=4,
            smart_rtl_or_land=5,
        ),
        default_action="brake_or_land",
        action_modes=MappingProxyType(
            {0: None, 1: "RTL", 2: "LAND", 3: "SMART_RTL", 4: "BRAKE", 5: "SMART_RTL"}
        ),
        type_default=7,
        has_altitude_max=True,
    ),
)

ARDUPILOT_BLIMP = AutopilotProfile(
    name="ardupilot_blimp",
    description="ArduPilot Blimp: VELOCITY mode flown by RC_CHANNELS_OVERRIDE (no GUIDED)",
    mav_type=MAV_TYPE_AIRSHIP,
    mav_autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
    # Blimp/mode.h Number and Blimp/mode.cpp mode_from_mode_num (the modes it can enter).
    modes=_modes(LAND=0, MANUAL=1, VELOCITY=2, LOITER=3, RTL=4),
    velocity_mode="VELOCITY",
    hold_mode="LOITER",
    velocity_command=VelocityCommand.RC_CHANNELS_OVERRIDE,
    # Blimp/GCS_MAVLink_Blimp.cpp has no SET_POSITION_TARGET_* handler although it advertises
    # the capability bit: a target would be accepted silently and ignored.
    velocity_type_mask=None,
    velocity_frame=MAV_FRAME_LOCAL_NED,
    # libraries/RC_Channel/RC_Channels.cpp RC_OVERRIDE_TIME (default 3 s): an override not
    # refreshed within it lapses back to the radio; with FS_THR enabled and override active,
    # Blimp/radio.cpp declares radio failsafe after 1 s (FS_RADIO_RC_OVERRIDE_TIMEOUT_MS) -> LAND.
    setpoint_timeout=SetpointTimeout(
        parameter="RC_OVERRIDE_TIME",
        default_s=3.0,
        action="override lapses to the radio (radio failsafe -> LAND if FS_THR is enabled)",
    ),
    mode_param_style=ModeParamStyle.ARDUPILOT,
    # AC_Fence_config.h / AC_Fence.cpp: Blimp builds AC_Fence's dummy methods only.
    no_fence_reason="ArduPilot Blimp has no fence: AC_Fence is built as dummy methods, no FENCE_*",
    # GCS_Common.cpp handle_rc_channels_override: 'if (msg.sysid != sysid_my_gcs()) return;'.
    # The parameter is SYSID_MYGCS up to 4.6 and MAV_GCS_SYSID from 4.7, default 255.
    gcs_sysid_parameter="MAV_GCS_SYSID",
    parameters=MappingProxyType(
        {
            "LOIT_MAX_VELX": 0.5,
            "LOIT_MAX_VELY": 0.5,
            "LOIT_MAX_VELZ": 0.4,
            "LOIT_MAX_VELYAW": 0.5,
            "SIMPLE": 0.0,
            "RC_OVERRIDE_TIME": 3.0,
            "MAV_GCS_SYSID": 255.0,
            "SYSID_MYGCS": 255.0,
            "RCMAP_ROLL": 1.0,
            "RCMAP_PITCH": 2.0,
            "RCMAP_THROTTLE": 3.0,
            "RCMAP_YAW": 4.0,
        }
    ),
)

PX4 = AutopilotProfile(
    name="px4",
    description="PX4: OFFBOARD velocity via SET_POSITION_TARGET_LOCAL_NED, pre-streamed",
    mav_type=MAV_TYPE_QUADROTOR,
    mav_autopilot=MAV_AUTOPILOT_PX4,
    # src/modules/commander/px4_custom_mode.h main and AUTO sub modes.
    modes=_modes(
        MANUAL=px4_custom_mode(PX4_MAIN_MODE_MANUAL),
        ALTCTL=px4_custom_mode(PX4_MAIN_MODE_ALTCTL),
        POSCTL=px4_custom_mode(PX4_MAIN_MODE_POSCTL),
        AUTO_TAKEOFF=px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_TAKEOFF),
        AUTO_LOITER=px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_LOITER),
        AUTO_MISSION=px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_MISSION),
        AUTO_RTL=px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_RTL),
        AUTO_LAND=px4_custom_mode(PX4_MAIN_MODE_AUTO, PX4_AUTO_SUB_MODE_LAND),
        ACRO=px4_custom_mode(PX4_MAIN_MODE_ACRO),
        OFFBOARD=px4_custom_mode(PX4_MAIN_MODE_OFFBOARD),
        STABILIZED=px4_custom_mode(PX4_MAIN_MODE_STABILIZED),
    ),
    velocity_mode="OFFBOARD",
    hold_mode="AUTO_LOITER",
    velocity_command=VelocityCommand.POSITION_TARGET_LOCAL_NED,
    velocity_type_mask=VELOCITY_3D_TYPE_MASK,
    velocity_frame=MAV_FRAME_LOCAL_NED,
    # src/modules/commander/commander_params.c COM_OF_LOSS_T (default 1.0 s), then the
    # action COM_OBL_RC_ACT (default: position mode, falling back to hold/land).
    setpoint_timeout=SetpointTimeout(
        parameter="COM_OF_LOSS_T", default_s=1.0, action="offboard loss: COM_OBL_RC_ACT"
    ),
    mode_param_style=ModeParamStyle.PX4,
    pre_stream=PreStream(min_duration_s=1.0, min_rate_hz=2.0),
    parameters=MappingProxyType({"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0}),
    no_fence_reason="PX4 geofence (GF_ACTION) not yet supported by the driver (docs/firmware.md)",
)

PROFILES: Mapping[str, AutopilotProfile] = MappingProxyType(
    {p.name: p for p in (ARDUPILOT_ROVER, ARDUPILOT_COPTER, ARDUPILOT_BLIMP, PX4)}
)


def profile_by_name(name: str) -> AutopilotProfile:
    """The profile of that name; KeyError lists the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        known = ", ".join(PROFILES)
        raise KeyError(f"unknown autopilot profile {name!r} (known: {known})") from None


# --- ArduPilot Blimp RC-override velocity bridge ------------------------------------------------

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
