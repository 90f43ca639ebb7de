"""The autopilot's rules: flight mode, arming, which velocity targets count, and the timeouts.

This is what makes the SITL vehicle behave as the profile it impersonates, apart from the
wire: a mode switch or arming is accepted or refused with a MAV_RESULT and the autopilot's
STATUSTEXT; a velocity target is used only where the firmware would use it; and when the
setpoints stop, the vehicle stops the way the firmware does. The numbers (mode numbers, the
velocity mode, the timeout parameter and its default) come from drivers.mavlink.profiles and
the Blimp stick maths from drivers.mavlink.rc_bridge, shared with the driver; where firmwares
differ the rules ask the vehicle's FirmwareBehaviour (sim_hil.sitl_vehicle.firmware). The
rules below are the vehicle's side, each with the firmware source it models:

- Velocity targets (SET_POSITION_TARGET_LOCAL_NED): ArduPilot Rover and Copter use them in
  GUIDED only and drop others silently; they drop a target whose acceleration is not masked
  out, with a STATUSTEXT; frames other than LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and
  BODY_OFFSET_NED are dropped silently (GCS_MAVLink_{Rover,Copter}.cpp). ArduPilot Blimp
  has no handler at all. PX4 counts every target towards the offboard signal and flies it
  in OFFBOARD only (mavlink_receiver.cpp, commander).
- Yaw of a velocity target (type_mask bits 10 yaw, 11 yaw rate ignored): ArduPilot Rover
  drives at speed |(vx, vy)| on heading atan2(vy, vx), or on the yaw field when it is
  given, turning at the yaw rate when that is given, backwards when vx < 0 with a yaw or a
  yaw rate (Rover/GCS_MAVLink_Rover.cpp handle_set_position_target_local_ned). Copter
  takes the yaw (relative to its heading in the BODY frames) or the yaw rate
  (ArduCopter/GCS_MAVLink_Copter.cpp); with both ignored the heading follows WP_YAW_BEHAVIOR
  (heading.py). PX4 takes yaw and yaw rate as given, NaN when ignored
  (mavlink_receiver.cpp handle_message_set_position_target_local_ned), and holds its heading
  on NaN.
- Timeouts: Rover stops 3 s after the last target ("target not received last 3secs,
  stopping", mode_guided.cpp); Copter zeroes the velocity target after GUID_TIMEOUT and holds;
  PX4 declares offboard loss after COM_OF_LOSS_T and switches by COM_OBL_RC_ACT; a Blimp's
  RC override lapses after RC_OVERRIDE_TIME and the sticks fall back to the (absent) radio.
- PX4 enters OFFBOARD only while its offboard signal is valid: an offboard setpoint received
  within COM_OF_LOSS_T (HealthAndArmingChecks/checks/offboardCheck.cpp: data_is_recent), so
  one setpoint and then the mode switch, MAVSDK's sequence, is enough. The docs' "more than
  a second of setpoints at 2 Hz" is advice to the client, not a check of the commander.
- Arming is refused in modes the firmware will not arm in (Copter: AUTO, RTL, LAND, BRAKE,
  CIRCLE, FLIP, SMART_RTL, AUTO_RTL, FOLLOW, AVOID_ADSB, AUTOROTATE, each mode's
  allows_arming(); Blimp: LAND, RTL; Rover: INITIALISING), and while a pre-arm check fails
  (inject one with ``fail_prearm``); force (param2 = 21196) skips pre-arm checks only.
- RC override is accepted only from the GCS system id (MAV_GCS_SYSID / SYSID_MYGCS),
  GCS_Common.cpp handle_rc_channels_override, and flown as a velocity in VELOCITY mode.
- GCS failsafe (ArduPilot, only with FS_GCS_ENABLE set, off by default): no HEARTBEAT from
  the GCS system id for FS_GCS_TIMEOUT while armed -> Blimp disarms, Copter and Rover RTL.

Outside its velocity mode, disarmed, or after a timeout the vehicle holds still: the SITL
vehicle flies no missions and no position targets. Its altitude is modelled apart
(sim_hil.sitl_vehicle.altitude): an aerial vehicle climbs to its hold altitude once armed,
so a Copter flies GUIDED velocity once armed without the takeoff a real one would need first.
"""

from __future__ import annotations

import math
from collections import deque

from drivers.mavlink.profiles import AutopilotProfile, VelocityCommand
from drivers.mavlink.rc_bridge import BlimpRcBridge, RcChannelCalibration, blimp_pwm_to_velocity
from sim_hil.sitl_vehicle.autopilot_types import (
    ACCEPTED,
    ACCEPTED_FRAMES,
    IGNORE_VX,
    IGNORE_VY,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_WARNING,
    CommandOutcome,
    PositionTarget,
    VelocityTarget,
)
from sim_hil.sitl_vehicle.firmware import FirmwareBehaviour, behaviour_for
from sim_hil.sitl_vehicle.params import ParameterTable

_RC_STICK_AXES = ("ROLL", "PITCH", "THROTTLE", "YAW")
RC_OVERRIDE_IGNORE = 0xFFFF


class AutopilotRules:
    """Mode, arming and velocity targets of one vehicle, governed by its profile's rules.

    Pure state: the caller passes the time and the vehicle's yaw in; STATUSTEXTs the
    autopilot would send collect in ``statustexts`` for the vehicle to transmit.
    """

    def __init__(
        self,
        profile: AutopilotProfile,
        params: ParameterTable,
        now_s: float,
        initial_mode: str | None = None,
    ) -> None:
        self.profile = profile
        self.behaviour: FirmwareBehaviour = behaviour_for(profile)
        self.params = params
        self.mode_name = initial_mode or self.behaviour.initial_mode
        profile.custom_mode(self.mode_name)  # KeyError names the modes if the name is wrong
        self.armed = False
        self.prearm_failure: str | None = None
        self.statustexts: deque[tuple[int, str]] = deque(maxlen=64)
        self._target: VelocityTarget | None = None
        self._target_timed_out = False
        # PX4 offboard signal: when the last offboard setpoint came (the timestamp of PX4's
        # offboard_control_mode topic, which mavlink_receiver publishes for every one).
        self._last_stream_s: float | None = None
        self._rc_override_pwm: dict[int, int] = {}
        self._rc_override_s: float | None = None
        self.rc_override_rejected = 0
        self._gcs_heartbeat_s: float | None = None
        self._gcs_failsafe_active = False
        self.targets_dropped = 0
        self._now_s = now_s

    # ---------------------------------------------------------------- state
    @property
    def custom_mode(self) -> int:
        return self.profile.custom_mode(self.mode_name)

    @property
    def in_velocity_mode(self) -> bool:
        return self.mode_name == self.profile.velocity_mode

    def _say(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text[:50]))

    def offboard_signal_valid(self, now_s: float) -> bool:
        """PX4's offboard signal: a setpoint received within COM_OF_LOSS_T
        (offboardCheck.cpp: hrt_absolute_time() < timestamp + COM_OF_LOSS_T)."""
        last_s = self._last_stream_s
        return last_s is not None and now_s - last_s < self._setpoint_timeout_s()

    def _setpoint_timeout_s(self) -> float:
        timeout = self.profile.setpoint_timeout
        if timeout.parameter is None:
            return timeout.default_s
        return self.params.get(timeout.parameter, timeout.default_s)

    # ---------------------------------------------------------------- modes
    def request_mode(self, custom_mode: int, now_s: float) -> CommandOutcome:
        """MAV_CMD_DO_SET_MODE / SET_MODE: switch if the profile's rules allow it."""
        name = self.profile.mode_name(custom_mode)
        if name is None:
            text = self.behaviour.unknown_mode_text(custom_mode)
            self._say(MAV_SEVERITY_WARNING, text)
            return CommandOutcome(MAV_RESULT_FAILED, text)
        if name == self.mode_name:
            return ACCEPTED
        if (
            self.behaviour.needs_offboard_signal
            and name == self.profile.velocity_mode
            and not self.offboard_signal_valid(now_s)
        ):
            # OFFBOARD's mode requirement is offboard_control_signal_lost == false, nothing
            # more (offboardCheck.cpp); the hysteresis COM_OF_LOSS_T is on losing it.
            text = "Switching to Offboard is currently not available"
            self._say(MAV_SEVERITY_CRITICAL, text)
            return CommandOutcome(MAV_RESULT_TEMPORARILY_REJECTED, text)
        self._enter_mode(name)
        return ACCEPTED

    def _enter_mode(self, name: str) -> None:
        self.mode_name = name
        # Entering GUIDED starts from a stop, as ArduPilot's mode init does; PX4 enters
        # OFFBOARD flying the stream it already has.
        if self.behaviour.mode_entry_clears_target:
            self._target = None
        self._target_timed_out = False

    # ---------------------------------------------------------------- arming
    def request_arm(self, arm: bool, force: bool, now_s: float) -> CommandOutcome:
        """MAV_CMD_COMPONENT_ARM_DISARM with the profile's arming rules."""
        if not arm:
            self.armed = False
            self._target = None
            return ACCEPTED
        if self.armed:
            return ACCEPTED
        # ArduPilot answers a failed arming FAILED; PX4's commander TEMPORARILY_REJECTED
        # (Commander.cpp: arming_res == TRANSITION_DENIED).
        behaviour = self.behaviour
        refused = behaviour.arming_refusal_result
        if self.mode_name in behaviour.not_armable_modes:
            text = behaviour.not_armable_text(self.mode_name)
            self._say(MAV_SEVERITY_CRITICAL, text)
            return CommandOutcome(refused, text)
        if (
            behaviour.needs_offboard_signal
            and self.in_velocity_mode
            and not self.offboard_signal_valid(now_s)
        ):
            text = "Arming denied: no offboard signal"
            self._say(MAV_SEVERITY_CRITICAL, text)
            return CommandOutcome(refused, text)
        if self.prearm_failure is not None and not force:
            text = behaviour.prearm_prefix + self.prearm_failure
            self._say(MAV_SEVERITY_CRITICAL, text)
            return CommandOutcome(refused, text)
        self.armed = True
        return ACCEPTED

    # ---------------------------------------------------------------- velocity targets
    def on_position_target(self, target: PositionTarget, yaw_rad: float, now_s: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED; returns whether the target was taken."""
        if not self._target_acceptable(target, now_s):
            self.targets_dropped += 1
            return False
        # Rover: a speed and a heading; Copter: yaw relative to the heading in the BODY
        # frames; PX4: yaw as given (firmware.py).
        self._target = self.behaviour.velocity_target(target, yaw_rad, now_s)
        self._target_timed_out = False
        return True

    def _target_acceptable(self, target: PositionTarget, now_s: float) -> bool:
        if self.profile.velocity_command is not VelocityCommand.POSITION_TARGET_LOCAL_NED:
            return False  # ArduPilot Blimp: no handler, silently ignored
        if target.frame not in ACCEPTED_FRAMES:
            return False
        if self.behaviour.needs_offboard_signal:
            # Every target counts towards the offboard signal, whatever the mode.
            self._last_stream_s = now_s
        refusal = self.behaviour.target_refusal(target, self.in_velocity_mode)
        if refusal is not None:
            if refusal:
                self._say(MAV_SEVERITY_WARNING, refusal)
            return False
        if target.type_mask & (IGNORE_VX | IGNORE_VY):
            return False  # position-only targets: not simulated
        return math.isfinite(target.vx_mps) and math.isfinite(target.vy_mps)

    # ---------------------------------------------------------------- RC override (Blimp)
    def gcs_system_id(self) -> int:
        name = self.profile.gcs_sysid_parameter or "SYSID_MYGCS"
        return int(self.params.get(name, self.params.get("SYSID_MYGCS", 255)))

    def on_rc_override(self, sender_system_id: int, channels_pwm: list[int], now_s: float) -> bool:
        """RC_CHANNELS_OVERRIDE chan1..chan8; returns whether it was accepted."""
        if self.profile.velocity_command is not VelocityCommand.RC_CHANNELS_OVERRIDE:
            return False
        if sender_system_id != self.gcs_system_id():
            self.rc_override_rejected += 1
            return False
        for channel, pwm in enumerate(channels_pwm[:8], start=1):
            if pwm == RC_OVERRIDE_IGNORE:
                continue
            if pwm == 0:
                self._rc_override_pwm.pop(channel, None)
            else:
                self._rc_override_pwm[channel] = int(pwm)
        self._rc_override_s = now_s
        return True

    def blimp_bridge(self) -> BlimpRcBridge:
        """The stick mapping the vehicle's parameters describe (RCMAP_*, RCn_*, LOIT_MAX_VEL*)."""
        channels = [
            int(self.params.get(f"RCMAP_{axis}", default))
            for default, axis in enumerate(_RC_STICK_AXES, start=1)
        ]
        calibrations = [self._calibration(channel) for channel in channels]
        return BlimpRcBridge(
            right_channel=channels[0],
            front_channel=channels[1],
            up_channel=channels[2],
            yaw_channel=channels[3],
            right=calibrations[0],
            front=calibrations[1],
            up=calibrations[2],
            yaw=calibrations[3],
            max_vel_x_mps=self.params.get("LOIT_MAX_VELX", 0.5),
            max_vel_y_mps=self.params.get("LOIT_MAX_VELY", 0.5),
            simple_mode=self.params.get("SIMPLE", 0.0) != 0.0,
        )

    def _calibration(self, channel: int) -> RcChannelCalibration:
        default = RcChannelCalibration()
        return RcChannelCalibration(
            trim_pwm=int(self.params.get(f"RC{channel}_TRIM", default.trim_pwm)),
            min_pwm=int(self.params.get(f"RC{channel}_MIN", default.min_pwm)),
            max_pwm=int(self.params.get(f"RC{channel}_MAX", default.max_pwm)),
            dead_zone_pwm=int(self.params.get(f"RC{channel}_DZ", default.dead_zone_pwm)),
            reversed=self.params.get(f"RC{channel}_REVERSED", 0.0) != 0.0,
        )

    def _rc_override_live(self, now_s: float) -> bool:
        if self._rc_override_s is None or not self._rc_override_pwm:
            return False
        timeout_s = self.params.get("RC_OVERRIDE_TIME", self.profile.setpoint_timeout.default_s)
        return timeout_s < 0 or now_s - self._rc_override_s <= timeout_s

    # ---------------------------------------------------------------- the tick
    def velocity_setpoint(self, now_s: float, yaw_rad: float) -> tuple[float, float]:
        """The horizontal velocity (north, east) [m/s] the autopilot flies now.

        Call once per physics step: it also runs the setpoint timeouts, which may change the
        mode (PX4) and queue the firmware's STATUSTEXT.
        """
        self._now_s = now_s
        self._check_gcs_failsafe(now_s)
        if self.profile.velocity_command is VelocityCommand.RC_CHANNELS_OVERRIDE:
            return self._blimp_velocity(now_s, yaw_rad)
        if self.behaviour.needs_offboard_signal and self.in_velocity_mode and self.armed:
            last_s = self._last_stream_s
            if last_s is None or now_s - last_s > self._setpoint_timeout_s():
                self._offboard_lost()
                return 0.0, 0.0
        if not (self.armed and self.in_velocity_mode) or self._target is None:
            return 0.0, 0.0
        if now_s - self._target.received_s > self._setpoint_timeout_s():
            if not self._target_timed_out:
                self._target_timed_out = True
                text = self.behaviour.setpoint_timeout_text
                if text is not None:
                    self._say(MAV_SEVERITY_WARNING, text)
            return 0.0, 0.0
        forward = self._target.forward_mps
        if forward is not None:  # Rover at a turn rate: along the heading it has now
            return forward * math.cos(yaw_rad), forward * math.sin(yaw_rad)
        return self._target.north_mps, self._target.east_mps

    def heading_target(self, now_s: float) -> VelocityTarget | None:
        """The target being flown now, for its heading; None while the vehicle holds
        (disarmed, outside the velocity mode, no target, or timed out). Call after
        velocity_setpoint in the same step."""
        target = self._target
        if (
            target is None
            or self._target_timed_out
            or not (self.armed and self.in_velocity_mode)
            or now_s - target.received_s > self._setpoint_timeout_s()
        ):
            return None
        return target

    # ---------------------------------------------------------------- GCS failsafe
    def on_heartbeat(self, sender_system_id: int, now_s: float) -> None:
        """A HEARTBEAT: only the GCS system id's keeps the GCS failsafe at bay."""
        if sender_system_id == self.gcs_system_id():
            self._gcs_heartbeat_s = now_s

    def _check_gcs_failsafe(self, now_s: float) -> None:
        # ArduPilot with FS_GCS_ENABLE set: no heartbeat from the GCS system id for
        # FS_GCS_TIMEOUT while armed, having heard one. Blimp disarms; Copter and Rover
        # return (RTL). PX4's data-link-loss action (NAV_DLL_ACT) is off by default and is
        # not modelled.
        if not self.behaviour.has_gcs_failsafe or self._gcs_heartbeat_s is None:
            return
        if now_s - self._gcs_heartbeat_s <= self.params.get("FS_GCS_TIMEOUT", 5.0):
            self._gcs_failsafe_active = False
            return
        enabled = self.params.get("FS_GCS_ENABLE", 0.0) != 0.0
        if self._gcs_failsafe_active or not self.armed or not enabled:
            return
        self._gcs_failsafe_active = True
        self._say(MAV_SEVERITY_CRITICAL, "GCS Failsafe")
        mode = self.behaviour.gcs_failsafe_mode
        if mode is None:
            self.armed = False
            self._rc_override_pwm.clear()
        elif mode in self.profile.modes:
            self._enter_mode(mode)

    def on_fence_breach(self, action: int) -> None:
        """A new fence breach while armed: FENCE_ACTION's mode (profiles.FenceSupport), or
        disarm for Rover's terminate; report only does nothing (ArduCopter/fence.cpp,
        Rover/fence.cpp). A breach while disarmed is only reported."""
        support = self.profile.fence
        if support is None or not self.armed:
            return
        mode = support.action_modes.get(action)
        if mode is not None:
            self._enter_mode(mode)
        elif support.actions.get("terminate") == action:
            self.armed = False
            self._target = None

    def _offboard_lost(self) -> None:
        action = int(self.params.get("COM_OBL_RC_ACT", 0.0))
        mode = self.behaviour.offboard_loss_mode(action)
        self._say(MAV_SEVERITY_CRITICAL, "Failsafe activated: no offboard signal")
        if mode is None:
            self.armed = False
            mode = "AUTO_LOITER"
        self._enter_mode(mode)

    def _blimp_velocity(self, now_s: float, yaw_rad: float) -> tuple[float, float]:
        if not (self.armed and self.in_velocity_mode and self._rc_override_live(now_s)):
            return 0.0, 0.0
        bridge = self.blimp_bridge()
        right = self._rc_override_pwm.get(bridge.right_channel, bridge.right.trim_pwm)
        front = self._rc_override_pwm.get(bridge.front_channel, bridge.front.trim_pwm)
        return blimp_pwm_to_velocity(right, front, yaw_rad, bridge)
