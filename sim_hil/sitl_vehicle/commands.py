"""MAVLink commands (COMMAND_LONG and COMMAND_INT) as the SITL vehicle answers them.

Every command addressed to the vehicle gets exactly one COMMAND_ACK, with
MAV_RESULT_UNSUPPORTED for commands it does not know, because ground software waits for the
ACK (MAVSDK gives up after about 2 s and reports a timeout, which hides the real answer).
A refusal carries its reason twice: in the ACK's result and in a STATUSTEXT, which is how
ArduPilot and PX4 explain themselves and what the driver's refusal reporting reads.

Handled: MAV_CMD_DO_SET_MODE (176), MAV_CMD_COMPONENT_ARM_DISARM (400, force = 21196),
MAV_CMD_NAV_RETURN_TO_LAUNCH (20) and MAV_CMD_NAV_LAND (21) as mode changes,
MAV_CMD_NAV_TAKEOFF (22: armed, it sets the altitude the vehicle climbs to, param7 above home
on ArduPilot, AMSL on PX4, NaN or 0 keeps it; altitude.py climbs on arming), MAV_CMD_DO_REPOSITION
(192; the Blimp ACKs and ignores it), MAV_CMD_SET_MESSAGE_INTERVAL (511),
MAV_CMD_GET_MESSAGE_INTERVAL (510), MAV_CMD_REQUEST_MESSAGE (512),
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (520), MAV_CMD_REQUEST_PROTOCOL_VERSION (519) and
MAV_CMD_GET_HOME_POSITION (410).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.mavlink.profiles import (
    ARM_DISARM_FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
)
from sim_hil.sitl_vehicle.altitude import AltitudeModel
from sim_hil.sitl_vehicle.autopilot import AutopilotRules
from sim_hil.sitl_vehicle.autopilot_types import (
    ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    CommandOutcome,
)
from sim_hil.sitl_vehicle.telemetry import MessageFactory, TelemetrySchedule

MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_GET_HOME_POSITION = 410
MAV_CMD_GET_MESSAGE_INTERVAL = 510
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

Params = tuple[float, float, float, float, float, float, float]


@dataclass
class CommandReply:
    """The ACK's outcome, then what to send after it: messages by name, MESSAGE_INTERVAL."""

    outcome: CommandOutcome
    followups: list[str] = field(default_factory=list)
    message_interval: tuple[int, int] | None = None


def message_name(message_id: float) -> str | None:
    """The MAVLink name of a message id given as a command parameter, None if unknown."""
    if not math.isfinite(message_id) or message_id < 0:
        return None
    message_class = mavlink2.mavlink_map.get(int(message_id))
    return None if message_class is None else str(message_class.msgname)


class CommandHandler:
    """Turns one command into its outcome, acting on the autopilot rules and the streams."""

    def __init__(
        self,
        rules: AutopilotRules,
        schedule: TelemetrySchedule,
        factory: MessageFactory,
        altitude: AltitudeModel | None = None,
    ) -> None:
        self.rules = rules
        self.schedule = schedule
        self.factory = factory
        self.altitude = altitude

    def handle(self, command: int, params: Params, now_s: float) -> CommandReply:
        """The outcome of one command; UNSUPPORTED for any the vehicle does not know."""
        handlers = {
            MAV_CMD_DO_SET_MODE: self._set_mode,
            MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            MAV_CMD_NAV_RETURN_TO_LAUNCH: self._named_mode,
            MAV_CMD_NAV_LAND: self._named_mode,
            MAV_CMD_NAV_TAKEOFF: self._takeoff,
            MAV_CMD_DO_REPOSITION: self._reposition,
            MAV_CMD_SET_MESSAGE_INTERVAL: self._message_interval,
            MAV_CMD_GET_MESSAGE_INTERVAL: self._message_interval,
            MAV_CMD_REQUEST_MESSAGE: self._request_message,
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_message,
            MAV_CMD_REQUEST_PROTOCOL_VERSION: self._request_message,
            MAV_CMD_GET_HOME_POSITION: self._request_message,
        }
        handler = handlers.get(command)
        if handler is None:
            return CommandReply(CommandOutcome(MAV_RESULT_UNSUPPORTED))
        # NaN marks an unused parameter (MAVSDK sends it for every one it leaves out);
        # treat it as the parameter's default, 0, rather than let it reach int().
        cleaned = tuple(p if math.isfinite(p) else 0.0 for p in params)
        return handler(command, cleaned, now_s)  # type: ignore[arg-type]

    def _set_mode(self, _command: int, params: Params, now_s: float) -> CommandReply:
        if not int(params[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            text = "Mode change needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
            return CommandReply(CommandOutcome(MAV_RESULT_DENIED, text))
        custom_mode = self.rules.profile.custom_mode_from_set_mode_params(params[1], params[2])
        return CommandReply(self.rules.request_mode(custom_mode, now_s))

    def _arm_disarm(self, _command: int, params: Params, now_s: float) -> CommandReply:
        if params[0] not in (0.0, 1.0):
            return CommandReply(CommandOutcome(MAV_RESULT_DENIED, "param1 must be 0 or 1"))
        force = round(params[1]) == ARM_DISARM_FORCE_MAGIC
        return CommandReply(self.rules.request_arm(params[0] == 1.0, force, now_s))

    def _takeoff(self, _command: int, params: Params, _now_s: float) -> CommandReply:
        if not self.rules.armed:
            return CommandReply(CommandOutcome(MAV_RESULT_FAILED, "Takeoff: not armed"))
        # ArduCopter: param7 is the altitude above home (Mode::do_user_takeoff); PX4's
        # VEHICLE_CMD_NAV_TAKEOFF: param7 is AMSL. NaN (cleaned to 0) keeps the altitude.
        altitude_m = self.rules.behaviour.takeoff_height_m(
            params[6], self.factory.frame.home.altitude_amsl_m
        )
        if self.altitude is not None and not self.altitude.ground and altitude_m > 0.0:
            self.altitude.hold_altitude_m = altitude_m
        return CommandReply(ACCEPTED)

    def _reposition(self, _command: int, _params: Params, _now_s: float) -> CommandReply:
        if self.rules.behaviour.acks_reposition:
            return CommandReply(ACCEPTED)  # Blimp/GCS_MAVLink_Blimp.cpp: ACKed, not flown
        return CommandReply(CommandOutcome(MAV_RESULT_UNSUPPORTED))

    def _request_message(self, command: int, params: Params, _now_s: float) -> CommandReply:
        fixed = {
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "AUTOPILOT_VERSION",
            MAV_CMD_REQUEST_PROTOCOL_VERSION: "PROTOCOL_VERSION",
            MAV_CMD_GET_HOME_POSITION: "HOME_POSITION",
        }
        name = fixed.get(command) or message_name(params[0])
        if name is None or not self.factory.can_build(name):
            result = (
                MAV_RESULT_FAILED if command == MAV_CMD_REQUEST_MESSAGE else MAV_RESULT_UNSUPPORTED
            )
            return CommandReply(CommandOutcome(result))
        return CommandReply(ACCEPTED, [name])

    def _named_mode(self, command: int, _params: Params, now_s: float) -> CommandReply:
        behaviour = self.rules.behaviour
        name = behaviour.land_mode if command == MAV_CMD_NAV_LAND else behaviour.return_mode
        if name not in self.rules.profile.modes:
            return CommandReply(CommandOutcome(MAV_RESULT_UNSUPPORTED))
        return CommandReply(self.rules.request_mode(self.rules.profile.custom_mode(name), now_s))

    def _message_interval(self, command: int, params: Params, now_s: float) -> CommandReply:
        p1, p2 = params[0], params[1]
        name = message_name(p1)
        if name is None:
            return CommandReply(CommandOutcome(MAV_RESULT_FAILED))
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            if not math.isfinite(p2) or not self.schedule.set_interval_us(name, p2, now_s):
                return CommandReply(CommandOutcome(MAV_RESULT_FAILED))
            return CommandReply(ACCEPTED)
        interval_us = self.schedule.interval_us(name)
        # MESSAGE_INTERVAL: 0 means 'not available' for a message the vehicle never streams.
        reported_us = 0 if interval_us is None else interval_us
        return CommandReply(ACCEPTED, message_interval=(int(p1), reported_us))
