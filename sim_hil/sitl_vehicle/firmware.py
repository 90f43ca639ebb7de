"""How each firmware behaves, as one strategy object per vehicle, chosen once by behaviour_for.

The facts a firmware shows (mode numbers, the velocity mode, timeouts, type masks) are in
drivers.mavlink.profiles, shared with the driver. What the SITL vehicle does differently per
firmware is here: the STATUSTEXT and MAV_RESULT of a refusal, whether PX4's offboard signal
gates a mode or arming, how a velocity target's yaw is read, the GCS failsafe, the parameter
set, the heading and altitude rates. The rest of the vehicle (autopilot.py, commands.py,
heading.py, altitude.py, telemetry.py) asks its behaviour and never the profile's name;
behaviour_for is the only place that looks at it.

    FirmwareBehaviour            the defaults, and the interface
    ├── ArduPilotBehaviour       ArduPilot's shared answers and parameters
    │   ├── ArduRoverBehaviour   speed-and-heading targets, 3 s stop text
    │   ├── ArduCopterBehaviour  yaw targets, WP_YAW_BEHAVIOR, climb and landing speeds
    │   └── ArduBlimpBehaviour   RC-override only, disarms on GCS failsafe
    └── Px4Behaviour             offboard signal, TEMPORARILY_REJECTED, bytewise parameters
"""

from __future__ import annotations

import math
from typing import ClassVar

from drivers.mavlink.profiles import AutopilotProfile
from drivers.mavlink.rc_bridge import RcChannelCalibration
from sim_hil.sitl_vehicle.autopilot_types import (
    BODY_FRAMES,
    IGNORE_ACCEL,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    PositionTarget,
    VelocityTarget,
    to_north_east,
)
from sim_hil.sitl_vehicle.params import (
    MAV_PARAM_TYPE_INT8,
    MAV_PARAM_TYPE_INT16,
    MAV_PARAM_TYPE_INT32,
    ParameterSpec,
    ParameterTable,
    int_parameter,
    real_parameter,
)

# Version numbers the vehicle claims: ArduPilot 4.6.0 and PX4 1.15.0, official releases.
_ARDUPILOT_VERSION = (4, 6, 0)
_PX4_VERSION = (1, 15, 0)

BLIMP_VERTICAL_SPEED_MPS = 0.5
"""Blimp climb and landing rates are this model's choice: ArduPilot Blimp has no takeoff and
its LAND mode only stops the motors (altitude.py)."""

# COM_OBL_RC_ACT (PX4 commander_params.c): 0 position, 1 altitude, 2 manual, 3 return,
# 4 land, 5 hold, 6 terminate, 7 disarm.
_PX4_OFFBOARD_LOSS_MODES = {
    0: "POSCTL",
    1: "ALTCTL",
    2: "MANUAL",
    3: "AUTO_RTL",
    4: "AUTO_LAND",
    5: "AUTO_LOITER",
}


class FirmwareBehaviour:
    """What one firmware does where firmwares differ; the base holds the common answers.

    Stateless apart from the profile it serves: the vehicle's state stays in the rules and
    models that ask.
    """

    initial_mode: ClassVar[str]
    """The mode the vehicle boots in."""
    not_armable_modes: ClassVar[frozenset[str]]
    """Modes the firmware will not arm in (each mode's allows_arming())."""
    arming_refusal_result: ClassVar[int] = MAV_RESULT_FAILED
    """COMMAND_ACK result of a refused arming."""
    prearm_prefix: ClassVar[str] = "PreArm: "
    """STATUSTEXT prefix of a failing pre-arm check."""
    needs_offboard_signal: ClassVar[bool] = False
    """PX4: every target counts towards an offboard signal that the velocity mode needs."""
    mode_entry_clears_target: ClassVar[bool] = True
    """Entering a mode starts from a stop (ArduPilot's mode init)."""
    setpoint_timeout_text: ClassVar[str | None] = None
    """STATUSTEXT sent when the velocity setpoints time out, None: none."""
    has_gcs_failsafe: ClassVar[bool] = False
    """FS_GCS_ENABLE / FS_GCS_TIMEOUT are modelled."""
    gcs_failsafe_mode: ClassVar[str | None] = None
    """The mode a GCS failsafe switches to; None: it disarms."""
    land_mode: ClassVar[str] = "LAND"
    """The mode MAV_CMD_NAV_LAND switches to."""
    return_mode: ClassVar[str] = "RTL"
    """The mode MAV_CMD_NAV_RETURN_TO_LAUNCH switches to."""
    acks_reposition: ClassVar[bool] = False
    """MAV_CMD_DO_REPOSITION is ACKed (and not flown) rather than UNSUPPORTED."""
    yaw_rate_moves_yaw_target: ClassVar[bool] = False
    """Yaw and yaw rate both given: the yaw target moves on at the rate (Copter ANGLE_RATE)."""
    follows_wp_yaw_behavior: ClassVar[bool] = False
    """No yaw nor yaw rate: the heading follows WP_YAW_BEHAVIOR (Copter auto_yaw)."""
    bytewise_parameters: ClassVar[bool] = False
    """Integer parameters travel bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE)."""
    answers_protocol_version: ClassVar[bool] = False
    """MAV_CMD_REQUEST_MESSAGE(PROTOCOL_VERSION) is answered."""
    firmware_version: ClassVar[tuple[int, int, int]]
    """The (major, minor, patch) AUTOPILOT_VERSION claims."""

    def __init__(self, profile: AutopilotProfile) -> None:
        self.profile = profile

    # ---------------------------------------------------------------- modes and arming
    def unknown_mode_text(self, custom_mode: int) -> str:
        """STATUSTEXT answering a mode number the firmware does not have."""
        return f"Unknown mode {custom_mode}"

    def not_armable_text(self, mode_name: str) -> str:
        """STATUSTEXT refusing to arm in a mode that does not allow it."""
        return f"Arm: {mode_name} mode not armable"

    def offboard_loss_mode(self, action: int) -> str | None:
        """The mode offboard loss switches to by COM_OBL_RC_ACT; None: disarm, then hold."""
        return None

    # ---------------------------------------------------------------- velocity targets
    def target_refusal(self, target: PositionTarget, in_velocity_mode: bool) -> str | None:
        """Why a velocity target in an accepted frame is dropped: None if it is not, '' when
        silently, else the STATUSTEXT sent."""
        return None

    def velocity_target(
        self, target: PositionTarget, yaw_rad: float, now_s: float
    ) -> VelocityTarget:
        """What the autopilot holds of an accepted target, at the vehicle's yaw ``yaw_rad``."""
        north, east = to_north_east(target, yaw_rad)
        heading = target.yaw_rad if target.yaw_given else None
        rate = target.yaw_rate_rps if target.yaw_rate_given else None
        return VelocityTarget(north, east, now_s, heading, rate)

    # ---------------------------------------------------------------- commands
    def takeoff_height_m(self, param7_m: float, home_amsl_m: float) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 (0: unused) as a height above home (0: keep).

        ArduCopter: param7 is the altitude above home (Mode::do_user_takeoff)."""
        return param7_m

    # ---------------------------------------------------------------- heading and altitude
    def max_yaw_rate_rps(self, params: ParameterTable) -> float:
        """The fastest the autopilot turns to a heading or at a yaw rate."""
        return math.inf

    def climb_rate_mps(self, params: ParameterTable) -> float:
        """Takeoff climb rate to the hold altitude."""
        return BLIMP_VERTICAL_SPEED_MPS

    def landing_rate_mps(self, params: ParameterTable) -> float:
        """Descent rate in the landing mode."""
        return BLIMP_VERTICAL_SPEED_MPS

    # ---------------------------------------------------------------- parameters
    def parameter_specs(self, system_id: int, gcs_system_id: int) -> list[ParameterSpec]:
        """The parameter set a vehicle impersonating the profile carries, with its defaults."""
        raise NotImplementedError

    def parameter_table(self, system_id: int, gcs_system_id: int) -> ParameterTable:
        """A fresh parameter table with the firmware's defaults and integer encoding."""
        return ParameterTable(
            self.parameter_specs(system_id, gcs_system_id),
            bytewise_integers=self.bytewise_parameters,
        )


class ArduPilotBehaviour(FirmwareBehaviour):
    """ArduPilot's common answers: FAILED and 'PreArm: ', GUIDED-only targets, GCS failsafe."""

    # GCS failsafe (ArduPilot, only with FS_GCS_ENABLE set, off by default): Copter and Rover
    # return (RTL).
    has_gcs_failsafe = True
    gcs_failsafe_mode: ClassVar[str | None] = "RTL"
    firmware_version = _ARDUPILOT_VERSION

    def target_refusal(self, target: PositionTarget, in_velocity_mode: bool) -> str | None:
        # Used in GUIDED only, others dropped silently; a target whose acceleration is not
        # masked out is dropped with a STATUSTEXT (GCS_MAVLink_{Rover,Copter}.cpp).
        if not in_velocity_mode:
            return ""
        if target.type_mask & IGNORE_ACCEL != IGNORE_ACCEL:
            return "Ignoring SET_POSITION_TARGET: accel not supported"
        return None

    def velocity_target(
        self, target: PositionTarget, yaw_rad: float, now_s: float
    ) -> VelocityTarget:
        held = super().velocity_target(target, yaw_rad, now_s)
        if held.yaw_rad is not None and target.frame in BODY_FRAMES:
            # Copter: yaw relative to the heading (yaw_relative)
            return VelocityTarget(
                held.north_mps, held.east_mps, now_s, held.yaw_rad + yaw_rad, held.yaw_rate_rps
            )
        return held

    def parameter_specs(self, system_id: int, gcs_system_id: int) -> list[ParameterSpec]:
        shared = dict(self.profile.parameters)
        specs = _ardupilot_common(system_id, gcs_system_id)
        fence = self.profile.fence
        if fence is not None:
            # AC_Fence.cpp var_info: ENABLE 0, TYPE AC_FENCE_TYPE_DEFAULT, ACTION 1 (RTL), and
            # ALT_MAX 100 m (10..1000) on Copter only.
            specs += [
                ParameterSpec("FENCE_ENABLE", MAV_PARAM_TYPE_INT8, 0, 0, 1),
                ParameterSpec("FENCE_TYPE", MAV_PARAM_TYPE_INT8, fence.type_default, 0, 15),
                ParameterSpec(
                    "FENCE_ACTION", MAV_PARAM_TYPE_INT8, 1, 0, max(fence.actions.values())
                ),
            ]
            if fence.has_altitude_max:
                specs.append(real_parameter("FENCE_ALT_MAX", 100.0, 10.0, 1000.0))
        specs += self._vehicle_parameters(shared, gcs_system_id)
        known = {spec.name for spec in specs}
        # Anything else the profile declares is carried as a float, so no shared fact is lost.
        specs += [
            real_parameter(name, value) for name, value in shared.items() if name not in known
        ]
        return specs

    def _vehicle_parameters(
        self, shared: dict[str, float], gcs_system_id: int
    ) -> list[ParameterSpec]:
        """The vehicle's own parameters; takes the profile defaults it uses out of ``shared``."""
        return []


class ArduRoverBehaviour(ArduPilotBehaviour):
    """ArduPilot Rover: a target is a speed and a heading; it stops 3 s after the last one."""

    initial_mode = "MANUAL"
    not_armable_modes = frozenset({"INITIALISING"})
    # Rover/mode_guided.cpp: 'stop vehicle if target not updated within 3 seconds'.
    setpoint_timeout_text = "target not received last 3secs, stopping"

    def velocity_target(
        self, target: PositionTarget, yaw_rad: float, now_s: float
    ) -> VelocityTarget:
        """What ArduPilot Rover makes of a velocity target (Rover/GCS_MAVLink_Rover.cpp
        handle_set_position_target_local_ned): a speed |(vx, vy)| and a heading. Velocity
        alone: heading atan2(vy, vx) (plus the yaw in the BODY frames), forward. With a yaw:
        that heading; with a yaw rate: turning at it; either way backwards when vx < 0
        (speed_dir). The speed limit (WP_SPEED) is not modelled."""
        body = target.frame in BODY_FRAMES
        speed = math.hypot(target.vx_mps, target.vy_mps)
        heading = math.atan2(target.vy_mps, target.vx_mps) + (yaw_rad if body else 0.0)
        if not (target.yaw_given or target.yaw_rate_given):
            return VelocityTarget(
                speed * math.cos(heading), speed * math.sin(heading), now_s, heading
            )
        signed = -speed if target.vx_mps < 0.0 else speed
        if target.yaw_given:
            heading = target.yaw_rad + (yaw_rad if body else 0.0)
            return VelocityTarget(
                signed * math.cos(heading), signed * math.sin(heading), now_s, heading
            )
        # Yaw rate (and no yaw): turn at it, driving along the heading as it turns.
        return VelocityTarget(0.0, 0.0, now_s, None, target.yaw_rate_rps, forward_mps=signed)

    def _vehicle_parameters(
        self, shared: dict[str, float], gcs_system_id: int
    ) -> list[ParameterSpec]:
        return [real_parameter("CRUISE_SPEED", 2.0, 0.0, 100.0)]


class ArduCopterBehaviour(ArduPilotBehaviour):
    """ArduPilot Copter: yaw targets and WP_YAW_BEHAVIOR, ATC_SLEW_YAW, climb and land speeds."""

    initial_mode = "STABILIZE"
    not_armable_modes = frozenset(
        {
            "AUTO",
            "RTL",
            "LAND",
            "BRAKE",
            "CIRCLE",
            "FLIP",
            "SMART_RTL",
            "AUTO_RTL",
            "FOLLOW",
            "AVOID_ADSB",
            "AUTOROTATE",
        }
    )
    yaw_rate_moves_yaw_target = True
    follows_wp_yaw_behavior = True

    def max_yaw_rate_rps(self, params: ParameterTable) -> float:
        return math.radians(params.get("ATC_SLEW_YAW", 6000.0) / 100.0)

    def climb_rate_mps(self, params: ParameterTable) -> float:
        return params.get("WPNAV_SPEED_UP", 250.0) / 100.0

    def landing_rate_mps(self, params: ParameterTable) -> float:
        return params.get("LAND_SPEED", 50.0) / 100.0

    def _vehicle_parameters(
        self, shared: dict[str, float], gcs_system_id: int
    ) -> list[ParameterSpec]:
        return [
            real_parameter("GUID_TIMEOUT", shared.pop("GUID_TIMEOUT", 3.0), 0.1, 5.0),
            real_parameter("WPNAV_SPEED", 1000.0, 10.0, 2000.0),
            # Heading and the vertical model (heading.py, altitude.py), Copter 4.x defaults:
            # WP_YAW_BEHAVIOR 2 look at next waypoint except RTL (ArduCopter/Parameters.cpp),
            # ATC_SLEW_YAW 6000 cdeg/s (AC_AttitudeControl.h), WPNAV_SPEED_UP 250 cm/s
            # (AC_WPNav.cpp), LAND_SPEED 50 cm/s (ArduCopter/Parameters.cpp).
            ParameterSpec("WP_YAW_BEHAVIOR", MAV_PARAM_TYPE_INT8, 2, 0, 3),
            real_parameter("ATC_SLEW_YAW", 6000.0, 500.0, 18000.0),
            real_parameter("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0),
            ParameterSpec("LAND_SPEED", MAV_PARAM_TYPE_INT16, 50, 30, 200),
        ]


class ArduBlimpBehaviour(ArduPilotBehaviour):
    """ArduPilot Blimp: flown by RC override only; disarms on GCS failsafe."""

    initial_mode = "MANUAL"
    not_armable_modes = frozenset({"LAND", "RTL"})
    # GCS failsafe: Blimp disarms.
    gcs_failsafe_mode = None
    # Blimp/GCS_MAVLink_Blimp.cpp: ACKed, not flown
    acks_reposition = True

    def _vehicle_parameters(
        self, shared: dict[str, float], gcs_system_id: int
    ) -> list[ParameterSpec]:
        specs = [
            real_parameter(name, shared.pop(name), 0.0, 10.0)
            for name in ("LOIT_MAX_VELX", "LOIT_MAX_VELY", "LOIT_MAX_VELZ", "LOIT_MAX_VELYAW")
        ]
        specs.append(ParameterSpec("SIMPLE", MAV_PARAM_TYPE_INT8, shared.pop("SIMPLE", 0.0), 0, 1))
        specs.append(
            real_parameter("RC_OVERRIDE_TIME", shared.pop("RC_OVERRIDE_TIME", 3.0), -1.0, 120.0)
        )
        # The profile lists both names of the GCS id (SYSID_MYGCS up to 4.6, MAV_GCS_SYSID
        # from 4.7); the vehicle keeps them equal so either firmware's client finds it.
        shared.pop("SYSID_MYGCS", None)
        shared.pop("MAV_GCS_SYSID", None)
        specs.append(ParameterSpec("MAV_GCS_SYSID", MAV_PARAM_TYPE_INT16, gcs_system_id, 1, 255))
        for axis in ("ROLL", "PITCH", "THROTTLE", "YAW"):
            name = f"RCMAP_{axis}"
            specs.append(ParameterSpec(name, MAV_PARAM_TYPE_INT8, shared.pop(name), 1, 8))
        return specs + _blimp_rc_calibration()


class Px4Behaviour(FirmwareBehaviour):
    """PX4: the offboard signal, commander's refusals, absolute yaw, bytewise parameters."""

    initial_mode = "POSCTL"
    not_armable_modes = frozenset({"AUTO_LAND", "AUTO_RTL"})
    # ArduPilot answers a failed arming FAILED; PX4's commander TEMPORARILY_REJECTED
    # (Commander.cpp: arming_res == TRANSITION_DENIED).
    arming_refusal_result = MAV_RESULT_TEMPORARILY_REJECTED
    prearm_prefix = "Preflight Fail: "
    needs_offboard_signal = True
    # PX4 enters OFFBOARD flying the stream it already has.
    mode_entry_clears_target = False
    land_mode = "AUTO_LAND"
    return_mode = "AUTO_RTL"
    bytewise_parameters = True
    # ArduPilot answers MAV_CMD_REQUEST_MESSAGE(PROTOCOL_VERSION) as unsupported.
    answers_protocol_version = True
    firmware_version = _PX4_VERSION

    def unknown_mode_text(self, custom_mode: int) -> str:
        return "Unknown mode"

    def not_armable_text(self, mode_name: str) -> str:
        return f"Arming denied: not armable in {mode_name}"

    def offboard_loss_mode(self, action: int) -> str | None:
        return _PX4_OFFBOARD_LOSS_MODES.get(action)

    def takeoff_height_m(self, param7_m: float, home_amsl_m: float) -> float:
        # PX4's VEHICLE_CMD_NAV_TAKEOFF: param7 is AMSL.
        return param7_m - home_amsl_m if param7_m != 0.0 else param7_m

    def max_yaw_rate_rps(self, params: ParameterTable) -> float:
        limit_deg = params.get("MC_YAWRATE_MAX", 200.0)
        return math.radians(limit_deg) if limit_deg > 0 else math.inf

    def climb_rate_mps(self, params: ParameterTable) -> float:
        return params.get("MPC_TKO_SPEED", 1.5)

    def landing_rate_mps(self, params: ParameterTable) -> float:
        return params.get("MPC_LAND_SPEED", 0.7)

    def parameter_specs(self, system_id: int, gcs_system_id: int) -> list[ParameterSpec]:
        shared = dict(self.profile.parameters)
        # PX4 parameter reference: MAV_SYS_ID, COM_OF_LOSS_T [s], COM_OBL_RC_ACT (0: position
        # mode), MPC_XY_VEL_MAX [m/s]; all INT32 or FLOAT.
        return [
            ParameterSpec("MAV_SYS_ID", MAV_PARAM_TYPE_INT32, system_id, 1, 250),
            int_parameter("MAV_COMP_ID", 1, MAV_PARAM_TYPE_INT32),
            real_parameter("COM_OF_LOSS_T", shared.pop("COM_OF_LOSS_T", 1.0), 0.0, 60.0),
            ParameterSpec(
                "COM_OBL_RC_ACT", MAV_PARAM_TYPE_INT32, shared.pop("COM_OBL_RC_ACT", 0.0), 0, 7
            ),
            real_parameter("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0),
            # Heading and the vertical model (heading.py, altitude.py): mc_att_control's
            # MC_YAWRATE_MAX [deg/s], mc_pos_control's MPC_TKO_SPEED and MPC_LAND_SPEED [m/s].
            real_parameter("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0),
            real_parameter("MPC_TKO_SPEED", 1.5, 1.0, 5.0),
            real_parameter("MPC_LAND_SPEED", 0.7, 0.6, 10.0),
            int_parameter("SYS_AUTOSTART", 10016, MAV_PARAM_TYPE_INT32),
        ]


_BEHAVIOURS: dict[str, type[FirmwareBehaviour]] = {
    "ardupilot_rover": ArduRoverBehaviour,
    "ardupilot_copter": ArduCopterBehaviour,
    "ardupilot_blimp": ArduBlimpBehaviour,
    "px4": Px4Behaviour,
}


def behaviour_for(profile: AutopilotProfile) -> FirmwareBehaviour:
    """The behaviour of the firmware a profile describes: the one place names are compared."""
    try:
        behaviour = _BEHAVIOURS[profile.name]
    except KeyError:
        known = ", ".join(_BEHAVIOURS)
        raise KeyError(f"no firmware behaviour for profile {profile.name!r} ({known})") from None
    return behaviour(profile)


def profile_parameters(
    profile: AutopilotProfile, system_id: int, gcs_system_id: int
) -> list[ParameterSpec]:
    """The parameter set a vehicle impersonating ``profile`` carries, with its defaults."""
    return behaviour_for(profile).parameter_specs(system_id, gcs_system_id)


def _ardupilot_common(system_id: int, gcs_system_id: int) -> list[ParameterSpec]:
    # Every ArduPilot vehicle: ids (AP_Vehicle / GCS_MAVLink parameters), arming checks.
    return [
        int_parameter("FORMAT_VERSION", 0),
        ParameterSpec("SYSID_THISMAV", MAV_PARAM_TYPE_INT16, system_id, 1, 255),
        ParameterSpec("SYSID_MYGCS", MAV_PARAM_TYPE_INT16, gcs_system_id, 1, 255),
        int_parameter("ARMING_CHECK", 1, MAV_PARAM_TYPE_INT32),
        # GCS failsafe: off by default, as shipped; FS_GCS_TIMEOUT [s] (ArduCopter/Rover 4.x).
        ParameterSpec("FS_GCS_ENABLE", MAV_PARAM_TYPE_INT8, 0, 0, 7),
        real_parameter("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0),
    ]


def _blimp_rc_calibration() -> list[ParameterSpec]:
    # RC1..RC4 stick calibration, defaults as drivers.mavlink.rc_bridge.RcChannelCalibration
    # (libraries/RC_Channel defaults; Blimp's dead zones 20 us, 30 us on throttle).
    specs = []
    for channel in range(1, 5):
        calibration = RcChannelCalibration(dead_zone_pwm=30 if channel == 3 else 20)
        specs += [
            ParameterSpec(f"RC{channel}_MIN", MAV_PARAM_TYPE_INT16, calibration.min_pwm, 800, 2200),
            ParameterSpec(
                f"RC{channel}_TRIM", MAV_PARAM_TYPE_INT16, calibration.trim_pwm, 800, 2200
            ),
            ParameterSpec(f"RC{channel}_MAX", MAV_PARAM_TYPE_INT16, calibration.max_pwm, 800, 2200),
            ParameterSpec(
                f"RC{channel}_DZ", MAV_PARAM_TYPE_INT16, calibration.dead_zone_pwm, 0, 200
            ),
            ParameterSpec(f"RC{channel}_REVERSED", MAV_PARAM_TYPE_INT8, 0, 0, 1),
        ]
    return specs
