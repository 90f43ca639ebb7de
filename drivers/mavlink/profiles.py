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

The Blimp velocity bridge's stick maths (RC_CHANNELS_OVERRIDE PWM <-> velocity) is behaviour,
not a fact, and lives in drivers.mavlink.rc_bridge.
"""

from __future__ import annotations

import enum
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
    heartbeat_mav_types: frozenset[int] | None = None
    """HEARTBEAT types the vehicle may report (MAV_TYPE in common.xml), None: any type.
    Copter's depends on the frame, Rover's on boat or rover, PX4's on the airframe."""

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
    # MAV_TYPE 10 GROUND_ROVER or 11 SURFACE_BOAT, by FRAME_CLASS.
    heartbeat_mav_types=frozenset({10, 11}),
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
    # MAV_TYPE by frame: 2 QUADROTOR, 3 COAXIAL, 4 HELICOPTER, 7 AIRSHIP, 13 HEXAROTOR,
    # 14 OCTOROTOR, 15 TRICOPTER, 29 DODECAROTOR.
    heartbeat_mav_types=frozenset({2, 3, 4, 7, 13, 14, 15, 29}),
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
    heartbeat_mav_types=frozenset({7}),  # MAV_TYPE_AIRSHIP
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
