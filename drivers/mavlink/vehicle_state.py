"""What the driver knows of its vehicle: who it is, its latest telemetry, how well it is heard.

Every frame the I/O thread decodes comes here. Frames that failed the signature check are
counted (unsigned apart from wrongly signed) and logged at most every few seconds; once the
vehicle is known, frames from other systems on the link (a ground station, another robot
behind the same radio, someone pretending) are refused and counted (``foreign_system``), as
are datagrams the transport dropped for coming from another address (``foreign_address``),
both logged at most every few seconds; the first autopilot HEARTBEAT fixes the target
system unless the config names one, and is checked against the profile (MAV_AUTOPILOT and
MAV_TYPE), so a driver configured for ArduPilot Rover refuses to command a Copter. Telemetry
from the target is validated into typed values (drivers.mavlink.telemetry; a non-finite
number refuses the message and counts it); COMMAND_ACK, PARAM_VALUE and STATUSTEXT go to
the CommandTracker that callers wait on.

State is read by other threads (the agent, the ground-station reporter) and waited on by the
driver's commands, all under one condition variable, ``lock``.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import replace

from drivers.mavlink import profiles as pf
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.errors import ProfileMismatchError, TelemetryRejectedError
from drivers.mavlink.fence import MISSION_MESSAGES, MissionInbox
from drivers.mavlink.geodesy import GeodeticOrigin
from drivers.mavlink.link import LinkMonitor, LinkState, RateMeter
from drivers.mavlink.telemetry import (
    Attitude,
    GlobalPosition,
    LocalPositionNed,
    StatusText,
    SystemStatus,
    TelemetrySnapshot,
    VehicleHeartbeat,
)
from drivers.mavlink.wire import (
    MAVLINK_IFLAG_SIGNED,
    Message,
    frame_was_signed,
    is_signature_rejection,
)

VEHICLE_HEARTBEAT_INTERVAL_S = 1.0
"""ArduPilot and PX4 both send HEARTBEAT at 1 Hz; loss is counted in these intervals."""
REJECTION_LOG_INTERVAL_S = 5.0
MAV_SEVERITY_WARNING = 4


def is_autopilot_heartbeat(message: Message) -> bool:
    """A HEARTBEAT from a flight controller, not from a GCS or another companion computer."""
    return bool(
        message.autopilot != pf.MAV_AUTOPILOT_INVALID
        and message.type not in (pf.MAV_TYPE_GCS, pf.MAV_TYPE_ONBOARD_CONTROLLER)
    )


def _carries_signature(message: Message) -> bool:
    header = getattr(message, "_header", None)
    flags = getattr(header, "incompat_flags", 0)
    return bool(isinstance(flags, int) and flags & MAVLINK_IFLAG_SIGNED)


class VehicleState:
    """The vehicle as heard over the link; fed by the I/O thread, read by everyone else."""

    def __init__(
        self,
        profile: pf.AutopilotProfile,
        commands: CommandTracker,
        log: logging.Logger,
        *,
        connection: str,
        target_system: int | None,
        target_component: int,
        loss_heartbeats: int,
        check_vehicle_type: bool = True,
    ) -> None:
        self.profile = profile
        self.lock = threading.Condition(threading.RLock())
        self.monitor = LinkMonitor(VEHICLE_HEARTBEAT_INTERVAL_S, loss_heartbeats)
        self.rates = RateMeter()
        self.telemetry = TelemetrySnapshot()
        self.target_system = target_system
        self.target_component = target_component
        self.profile_error: ProfileMismatchError | None = None
        self.counts = {
            "frames": 0,
            "unsigned": 0,
            "bad_signature": 0,
            "telemetry": 0,
            "malformed": 0,
            "foreign_address": 0,
            "foreign_system": 0,
        }
        self.frames_signed = False
        """Some frame of the link carried a signature (whether or not we check them)."""
        self.last_foreign_source: tuple[str, int] | None = None
        self.mission = MissionInbox(commands.monotonic)
        """Fence mission-protocol messages, for drivers.mavlink.fence.FenceClient."""
        self.ekf_origin: GeodeticOrigin | None = None
        """The vehicle's GPS_GLOBAL_ORIGIN (its LOCAL_POSITION_NED origin), once heard."""
        self._commands = commands
        self._log = log
        self._connection = connection
        self._check_vehicle_type = check_vehicle_type
        self._rejections_logged_s = -math.inf
        self._refusals_logged_s = -math.inf

    # --- read by other threads -------------------------------------------------------------

    @property
    def state(self) -> LinkState:
        with self.lock:
            return self.monitor.state

    def silence_detail(self) -> str:
        """Why no vehicle heartbeat was accepted, for HeartbeatTimeoutError."""
        unsigned, bad = self.counts["unsigned"], self.counts["bad_signature"]
        if unsigned or bad:
            return f"{unsigned} unsigned and {bad} wrongly signed frames rejected: check the key"
        foreign = self.counts["foreign_address"]
        if foreign and not self.counts["frames"]:
            return f"{foreign} datagrams from addresses other than the vehicle's dropped"
        frames, malformed = self.counts["frames"], self.counts["malformed"]
        if frames:
            wanted = (
                "an autopilot" if self.target_system is None else f"system {self.target_system}"
            )
            return f"{frames} frames heard, but no heartbeat from {wanted}"
        if malformed:
            return f"{malformed} malformed frames and nothing valid: check the baud rate"
        return "nothing received"

    # --- fed by the I/O thread -------------------------------------------------------------

    def update(self, now_s: float) -> tuple[LinkState, LinkState]:
        """Advance the link state machine; returns (before, after)."""
        with self.lock:
            before = self.monitor.state
            after = self.monitor.update(now_s)
            if after is not before:
                self.lock.notify_all()
        return before, after

    def transport_failed(self, now_s: float) -> None:
        with self.lock:
            self.monitor.on_transport_failed(now_s)
            self.lock.notify_all()

    def close(self) -> None:
        with self.lock:
            self.monitor.close()
            self.lock.notify_all()
        self.mission.close()

    def handle(self, message: Message, now_s: float) -> bool:
        """One decoded frame (or BAD_DATA) from the link; True if it was the vehicle's
        HEARTBEAT and was accepted (the link then pins the vehicle's address)."""
        message_type = message.get_type()
        if message_type == "BAD_DATA":
            self._on_bad_data(message, now_s)
            return False
        self.counts["frames"] += 1
        if not self.frames_signed and _carries_signature(message):
            self.frames_signed = True
        if (
            message_type == "HEARTBEAT"
            and self.target_system is None
            and is_autopilot_heartbeat(message)
        ):
            self.target_system = message.get_srcSystem()
            self._log.info("vehicle on %s is system %d", self._connection, self.target_system)
        if self.target_system is None:
            return False  # nothing is the vehicle's until its heartbeat says who it is
        if message.get_srcSystem() != self.target_system:
            # Another system on our link: a GCS sharing a router, or someone pretending to
            # be the vehicle. Neither may move our pose or our link state.
            self.counts["foreign_system"] += 1
            self._log_refusals(now_s)
            return False
        if message.get_srcComponent() != self.target_component:
            return False
        with self.lock:
            self.rates.record(message_type, now_s)
        try:
            self._dispatch(message_type, message, now_s)
        except TelemetryRejectedError as exc:
            self.counts["telemetry"] += 1
            self._log.debug("%s", exc)
            return False
        return message_type == "HEARTBEAT"

    def on_foreign_datagrams(
        self, dropped: int, source: tuple[str, int] | None, now_s: float
    ) -> None:
        """The transport dropped datagrams from an address other than the vehicle's."""
        self.counts["foreign_address"] += dropped
        self.last_foreign_source = source
        self._log_refusals(now_s)

    def _log_refusals(self, now_s: float) -> None:
        # Bounded: a flood must not turn into a flood of log lines.
        if now_s - self._refusals_logged_s < REJECTION_LOG_INTERVAL_S:
            return
        self._refusals_logged_s = now_s
        source = self.last_foreign_source
        self._log.warning(
            "MAVLink %s: refused %d datagrams from other addresses (last %s) and %d frames "
            "from other systems than vehicle %s so far",
            self._connection,
            self.counts["foreign_address"],
            "none" if source is None else f"{source[0]}:{source[1]}",
            self.counts["foreign_system"],
            self.target_system,
        )

    def _dispatch(self, message_type: str, message: Message, now_s: float) -> None:
        if message_type == "HEARTBEAT":
            self._on_heartbeat(VehicleHeartbeat.from_message(message, self.profile, now_s))
        elif message_type == "LOCAL_POSITION_NED":
            self._store(local_position=LocalPositionNed.from_message(message, now_s))
        elif message_type == "ATTITUDE":
            self._store(attitude=Attitude.from_message(message, now_s))
        elif message_type == "GLOBAL_POSITION_INT":
            self._store(global_position=GlobalPosition.from_message(message, now_s))
        elif message_type == "SYS_STATUS":
            self._store(system_status=SystemStatus.from_message(message, now_s))
        elif message_type == "STATUSTEXT":
            text = StatusText.from_message(message, now_s)
            level = logging.WARNING if text.severity <= MAV_SEVERITY_WARNING else logging.INFO
            self._log.log(level, "%s", text.log_line())
            self._commands.on_statustext(text)
        elif message_type == "COMMAND_ACK":
            self._commands.on_command_ack(int(message.command), int(message.result), now_s)
        elif message_type in MISSION_MESSAGES:
            self.mission.put(message)
        elif message_type == "GPS_GLOBAL_ORIGIN":
            self._on_gps_global_origin(message)
        elif message_type == "PARAM_VALUE":
            name = message.param_id
            if isinstance(name, bytes):
                name = name.decode("ascii", errors="replace")
            value = float(message.param_value)
            if not math.isfinite(value):
                raise TelemetryRejectedError("PARAM_VALUE", f"{name} is {value}")
            self._commands.on_param_value(str(name).rstrip("\x00"), value, now_s)

    def _on_gps_global_origin(self, message: Message) -> None:
        latitude_deg = int(message.latitude) / 1e7
        longitude_deg = int(message.longitude) / 1e7
        try:
            origin = GeodeticOrigin(latitude_deg, longitude_deg)
        except ValueError as exc:
            raise TelemetryRejectedError("GPS_GLOBAL_ORIGIN", str(exc)) from None
        with self.lock:
            self.ekf_origin = origin
            self.lock.notify_all()

    def _store(self, **latest: object) -> None:
        with self.lock:
            self.telemetry = replace(self.telemetry, **latest)  # type: ignore[arg-type]

    def _on_heartbeat(self, heartbeat: VehicleHeartbeat) -> None:
        if self._check_vehicle_type and self.profile_error is None:
            self.profile_error = self._check_profile(heartbeat)
            if self.profile_error is not None:
                self._log.error("%s", self.profile_error)
        with self.lock:
            previous = self.monitor.state
            self.telemetry = replace(self.telemetry, heartbeat=heartbeat)
            self.monitor.on_vehicle_heartbeat(heartbeat.received_s)
            self.lock.notify_all()
        if previous is LinkState.LOST:
            self._log.info("link %s restored (mode %s)", self._connection, heartbeat.mode_name)

    def _check_profile(self, heartbeat: VehicleHeartbeat) -> ProfileMismatchError | None:
        profile = self.profile
        if heartbeat.autopilot != profile.mav_autopilot:
            return ProfileMismatchError(
                profile.name,
                f"MAV_AUTOPILOT {profile.mav_autopilot}",
                f"MAV_AUTOPILOT {heartbeat.autopilot}",
            )
        types = profile.heartbeat_mav_types
        if types is not None and heartbeat.mav_type not in types:
            return ProfileMismatchError(
                profile.name, f"MAV_TYPE in {sorted(types)}", f"MAV_TYPE {heartbeat.mav_type}"
            )
        return None

    def _on_bad_data(self, message: Message, now_s: float) -> None:
        if not is_signature_rejection(message):
            self.counts["malformed"] += 1
            return
        self.counts["bad_signature" if frame_was_signed(message) else "unsigned"] += 1
        if now_s - self._rejections_logged_s >= REJECTION_LOG_INTERVAL_S:
            self._log.warning(
                "MAVLink signing: rejected %d unsigned and %d wrongly signed frames so far on %s",
                self.counts["unsigned"],
                self.counts["bad_signature"],
                self._connection,
            )
            self._rejections_logged_s = now_s
