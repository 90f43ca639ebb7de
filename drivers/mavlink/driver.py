"""MavlinkDriver: the onboard agent's flight controller over MAVLink 2.

It implements onboard.interfaces.SetpointSink (send_velocity, hold) and OwnPoseSource
(latest_pose) for ArduPilot Rover, Copter, Blimp and PX4, chosen by the config's profile
(drivers.mavlink.profiles says how each takes velocity control).

One I/O thread owns the link: it reads and parses every frame, sends our HEARTBEAT at
heartbeat_rate_hz, streams the velocity setpoint at setpoint_rate_hz (the Blimp's RC
override at blimp.override_rate_hz), watches the vehicle's heartbeat and reopens the
transport after a failure. Callers on other threads (the agent) only store commands and read
snapshots, so a slow agent never delays the stream and a silent vehicle never blocks the
agent. Commands (mode, arming, parameters) are sent from the caller's thread under the codec
lock and wait for their answer on CommandTracker.

    with MavlinkDriver(config) as fc:      # opens the link, waits for the vehicle's heartbeat
        fc.take_control()                  # profile-specific: pre-stream, mode, optional arming
        fc.send_velocity(0.2, 0.0)         # north 0.2 m/s, streamed until replaced
        pose = fc.latest_pose()
        if fc.link_state is not LinkState.CONNECTED: ...   # hold, report
    # leaving: hold mode (or override released), thread stopped, transport closed

The constructor opens nothing; open() (or entering the context) does.
"""

from __future__ import annotations

import logging
import math
import select
import threading
import time
from collections.abc import Callable
from dataclasses import replace

from drivers.mavlink import profiles as pf
from drivers.mavlink.blimp_bridge import bridge_from_vehicle
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.config import MavlinkConfig
from drivers.mavlink.errors import (
    HeartbeatTimeoutError,
    LinkNotUpError,
    MavlinkError,
    ModeNotReachedError,
    ProfileMismatchError,
    TelemetryRejectedError,
)
from drivers.mavlink.geodesy import GeodeticOrigin, geodetic_to_local_ne
from drivers.mavlink.link import LinkHealth, LinkMonitor, LinkState, RateMeter
from drivers.mavlink.setpoints import (
    SetpointHold,
    blimp_sticks_for,
    send_rc_override,
    send_velocity_target,
)
from drivers.mavlink.telemetry import (
    Attitude,
    GlobalPosition,
    LocalPositionNed,
    StatusText,
    SystemStatus,
    TelemetrySnapshot,
    VehicleHeartbeat,
)
from drivers.mavlink.transport import (
    ConnectionSpec,
    Transport,
    TransportClosedError,
    open_transport,
)
from drivers.mavlink.wire import (
    Codec,
    Message,
    enable_signing,
    frame_was_signed,
    is_signature_rejection,
    message_id,
    new_codec,
)
from onboard.interfaces import Clock, Pose2D

VEHICLE_HEARTBEAT_INTERVAL_S = 1.0
"""ArduPilot and PX4 both send HEARTBEAT at 1 Hz; loss is counted in these intervals."""
MAV_STATE_ACTIVE = 4
MAX_READS_PER_WAKE = 64
REJECTION_LOG_INTERVAL_S = 5.0
RELEASE_OVERRIDE_REPEATS = 3
MAV_CMD_SET_MESSAGE_INTERVAL = 511
STREAM_TRANSPORTS = ("tcp", "serial")
"""Transports that are reopened while the link is lost (a UDP socket needs no reopening)."""

# HEARTBEAT types each profile may report: Copter's depends on the frame, Rover's on boat or
# rover, PX4's on the airframe (MAV_TYPE in common.xml).
_ACCEPTED_MAV_TYPES: dict[str, frozenset[int] | None] = {
    "ardupilot_rover": frozenset({10, 11}),
    "ardupilot_copter": frozenset({2, 3, 4, 7, 13, 14, 15, 29}),
    "ardupilot_blimp": frozenset({7}),
    "px4": None,
}
_TELEMETRY_TYPES = ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS")


class SystemClock:
    """The host's monotonic clock (onboard.interfaces.Clock)."""

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        time.sleep(max(0.0, deadline_s - time.monotonic()))


TransportFactory = Callable[[ConnectionSpec, float], Transport]


class MavlinkDriver:
    """A flight controller over MAVLink 2; a context manager owning its link and I/O thread."""

    def __init__(
        self,
        config: MavlinkConfig,
        clock: Clock | None = None,
        transport_factory: TransportFactory = open_transport,
        logger: logging.Logger | None = None,
        wall_time_s: Callable[[], float] = time.time,
    ) -> None:
        self.config = config
        self.profile = config.autopilot_profile
        self._spec = config.connection_spec
        self._clock = clock or SystemClock()
        self._transport_factory = transport_factory
        self._log = logger or logging.getLogger("drivers.mavlink")
        self._wall_time_s = wall_time_s
        self._lock = threading.Condition(threading.RLock())
        self._codec_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._codec: Codec | None = None
        self._sink_write: Callable[[Callable[[bytes], None] | None], None] | None = None
        self._transport: Transport | None = None
        self._monitor = LinkMonitor(VEHICLE_HEARTBEAT_INTERVAL_S, config.timeouts.loss_heartbeats)
        self._rates = RateMeter()
        self._commands = CommandTracker(self._clock.monotonic)
        self._setpoints = SetpointHold(config.max_speed_mps, config.timeouts.setpoint_stale_s)
        self._target_system = config.target_system
        self._telemetry = TelemetrySnapshot()
        self._profile_error: ProfileMismatchError | None = None
        self._pending_failure: BaseException | None = None
        self._streaming = False
        self._bridge: pf.BlimpRcBridge | None = None
        self._last_stream_reason = "no_command"
        self._opened_s = 0.0
        self._counts = {"unsigned": 0, "bad_signature": 0, "telemetry": 0, "malformed": 0,
                        "setpoints": 0}
        self._rejections_logged = (0, -math.inf)
        self._origin = (
            GeodeticOrigin(config.pose.origin.latitude_deg, config.pose.origin.longitude_deg)
            if config.pose.origin is not None else None
        )

    # --- lifecycle -------------------------------------------------------------------------

    def __enter__(self) -> MavlinkDriver:
        self.open()
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def open(self) -> None:
        """Open the link, start the I/O thread and wait for the vehicle's heartbeat.

        Raises ConnectionOpenError, SigningKeyError, HeartbeatTimeoutError (naming the
        connection) or ProfileMismatchError; the driver is closed again when it raises.
        """
        if self._thread is not None:
            raise RuntimeError("MavlinkDriver is already open")
        key = self.config.signing.load_key() if self.config.signing is not None else None
        codec, sink = new_codec(self.config.system_id, self.config.component_id)
        if key is not None and self.config.signing is not None:
            enable_signing(
                codec, key, self.config.signing.link_id,
                [message_id(n) for n in self.config.signing.allow_unsigned], self._wall_time_s,
            )
        self._codec = codec

        def plug(write: Callable[[bytes], None] | None) -> None:
            sink.write_frame = write

        self._sink_write = plug
        self._attach(self._transport_factory(self._spec, self.config.timeouts.connect_s))
        self._opened_s = self._clock.monotonic()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mavlink-io", daemon=True)
        self._thread.start()
        try:
            self._wait_for_vehicle()
            self._request_message_rates()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Hand the vehicle back (hold mode / override released), stop the thread, close."""
        if self._thread is None:
            return
        try:
            if self.config.hold_on_close and self._streaming:
                self.release_control()
        except MavlinkError as exc:
            self._log.warning("closing without a clean hand-back: %s", exc)
        finally:
            self._streaming = False
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._thread = None
            with self._lock:
                self._monitor.close()
                self._lock.notify_all()
            self._commands.close()
            self._detach()

    # --- taking and giving back control ----------------------------------------------------

    def take_control(self) -> None:
        """Put the vehicle in its velocity mode the profile's way, arming if configured.

        Zero setpoints stream first (PX4 requires it for over pre_stream_s; elsewhere it
        makes the first thing the mode sees a stop). The Blimp bridge is set up from the
        vehicle's parameters. Raises CommandRefusedError with the vehicle's reason,
        CommandTimeoutError, ModeNotReachedError, BridgeMismatchError or LinkNotUpError;
        on failure streaming stops again.
        """
        self._require_connected()
        if self.profile.velocity_command is pf.VelocityCommand.RC_CHANNELS_OVERRIDE:
            self._bridge = bridge_from_vehicle(
                self.read_parameter, self.config.system_id, self.config.blimp, self._log
            )
        with self._lock:
            self._setpoints.forget()
            self._streaming = True
        try:
            if self.profile.pre_stream is not None:
                self._log.info("pre-streaming setpoints for %.1f s", self.config.pre_stream_s)
                if self._stop.wait(self.config.pre_stream_s):
                    raise LinkNotUpError(self._spec.text, "closed")
                self._require_connected()
            self.set_mode(self.profile.velocity_mode)
            heartbeat = self._telemetry.heartbeat
            if self.config.arm and (heartbeat is None or not heartbeat.armed):
                self.arm()
        except BaseException:
            self._stop_streaming()
            raise
        self._log.info("in control: %s in %s", self.profile.name, self.profile.velocity_mode)

    def release_control(self) -> None:
        """Switch to the hold mode and stop streaming (Blimp: release the RC override)."""
        try:
            with self._lock:
                self._setpoints.forget()
            if self._link_up():
                self.set_mode(self.config.effective_hold_mode)
        finally:
            self._stop_streaming()

    def _stop_streaming(self) -> None:
        with self._lock:
            was_streaming, self._streaming = self._streaming, False
        if was_streaming and self._bridge is not None:
            # Hand the sticks back to the radio; without one, the blimp's own radio
            # failsafe decides (FS_THR), as it would for a pilot who switched off.
            for _ in range(RELEASE_OVERRIDE_REPEATS):
                self._send(lambda c: send_rc_override(
                    c, target_system=self._target(), target_component=self.config.target_component,
                    sticks=None, bridge=self._bridge_or_default()))

    # --- SetpointSink ----------------------------------------------------------------------

    def send_velocity(self, vn_mps: float, ve_mps: float) -> None:
        """Command a horizontal velocity in local NED; clamped to max_speed_mps, streamed."""
        with self._lock:
            self._setpoints.command(vn_mps, ve_mps, self._clock.monotonic())

    def hold(self) -> None:
        """Zero velocity, still streamed (the vehicle stays in its velocity mode)."""
        self.send_velocity(0.0, 0.0)

    # --- OwnPoseSource and telemetry -------------------------------------------------------

    def latest_pose(self) -> Pose2D | None:
        """Own pose in the shared frame, None if unknown or older than pose.max_age_s."""
        now_s = self._clock.monotonic()
        snapshot = self._telemetry
        if self.config.pose.source == "local_position_ned":
            local = snapshot.local_position
            if local is None or now_s - local.received_s > self.config.pose.max_age_s:
                return None
            return Pose2D(local.north_m, local.east_m, local.vn_mps, local.ve_mps, local.received_s)
        gps = snapshot.global_position
        max_age_s = self.config.pose.max_age_s
        if gps is None or self._origin is None or now_s - gps.received_s > max_age_s:
            return None
        north_m, east_m = geodetic_to_local_ne(gps.latitude_deg, gps.longitude_deg, self._origin)
        return Pose2D(north_m, east_m, gps.vn_mps, gps.ve_mps, gps.received_s)

    @property
    def telemetry(self) -> TelemetrySnapshot:
        return self._telemetry

    @property
    def link_state(self) -> LinkState:
        with self._lock:
            return self._monitor.state

    @property
    def in_control(self) -> bool:
        """Streaming, and the vehicle's HEARTBEAT shows the velocity mode (armed if arming)."""
        heartbeat = self._telemetry.heartbeat
        return (
            self._streaming and self._link_up() and heartbeat is not None
            and heartbeat.mode_name == self.profile.velocity_mode
            and (heartbeat.armed or not self.config.arm)
        )

    def status_texts(self) -> list[StatusText]:
        return self._commands.recent_statustexts()

    def health(self) -> LinkHealth:
        now_s = self._clock.monotonic()
        with self._lock:
            return LinkHealth(
                connection=self._spec.text, state=self._monitor.state,
                heartbeat_age_s=self._monitor.heartbeat_age_s(now_s),
                message_rates_hz=self._rates.rates_hz(now_s), losses=self._monitor.losses,
                reconnections=self._monitor.reconnections,
                transport_reopens=self._monitor.transport_reopens,
                unsigned_rejected=self._counts["unsigned"],
                bad_signature_rejected=self._counts["bad_signature"],
                telemetry_rejected=self._counts["telemetry"],
                malformed_frames=self._counts["malformed"],
                sent_setpoints=self._counts["setpoints"], in_control=self.in_control,
            )

    # --- commands --------------------------------------------------------------------------

    def set_mode(self, mode_name: str) -> None:
        """MAV_CMD_DO_SET_MODE, then wait for the HEARTBEAT to show the mode."""
        params = self.profile.set_mode_params(mode_name)
        custom_mode = self.profile.custom_mode(mode_name)
        self._command(f"DO_SET_MODE {mode_name}", pf.MAV_CMD_DO_SET_MODE, *params)
        self._wait_heartbeat(lambda hb: hb.custom_mode == custom_mode, mode_name)

    def arm(self) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM(1); waits for the HEARTBEAT to show armed."""
        self._command("ARM", pf.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        self._wait_heartbeat(lambda hb: hb.armed, "armed")

    def disarm(self) -> None:
        self._command("DISARM", pf.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
        self._wait_heartbeat(lambda hb: not hb.armed, "disarmed")

    def read_parameter(self, name: str) -> float:
        """One parameter's value (PARAM_REQUEST_READ); ParameterTimeoutError if unanswered."""
        self._require_connected()
        timeouts = self.config.timeouts
        return self._commands.read_parameter(
            name,
            lambda: self._send(lambda c: c.param_request_read_send(
                self._target(), self.config.target_component, name.encode("ascii"), -1)),
            timeouts.parameter_s, timeouts.command_attempts,
        )

    def _command(self, name: str, command: int, *params: float) -> None:
        self._require_connected()
        values = (list(params) + [0.0] * 7)[:7]

        def send(confirmation: int) -> None:
            self._send(lambda c: c.command_long_send(
                self._target(), self.config.target_component, command, confirmation, *values))

        self._commands.run_command(
            name, command, send, self.config.timeouts.command_ack_s,
            self.config.timeouts.command_attempts,
        )

    def _wait_heartbeat(self, condition: Callable[[VehicleHeartbeat], bool], what: str) -> None:
        timeout_s = self.config.timeouts.mode_confirm_s
        deadline_s = self._clock.monotonic() + timeout_s
        with self._lock:
            while True:
                heartbeat = self._telemetry.heartbeat
                if heartbeat is not None and condition(heartbeat):
                    return
                remaining_s = deadline_s - self._clock.monotonic()
                if remaining_s <= 0 or self._monitor.state is LinkState.CLOSED:
                    heard = None if heartbeat is None else heartbeat.mode_name
                    raise ModeNotReachedError(what, heard, timeout_s)
                self._lock.wait(remaining_s)

    def _request_message_rates(self) -> None:
        """Ask for the telemetry we use at useful rates (best effort: logged, not fatal)."""
        for name, rate_hz in self.config.message_rates_hz.items():
            try:
                self._command(f"SET_MESSAGE_INTERVAL {name}", MAV_CMD_SET_MESSAGE_INTERVAL,
                              float(message_id(name)), 1e6 / rate_hz)
            except MavlinkError as exc:
                self._log.warning("could not set %s to %.1f Hz: %s", name, rate_hz, exc)

    # --- link plumbing ---------------------------------------------------------------------

    def _attach(self, transport: Transport) -> None:
        self._transport = transport
        assert self._sink_write is not None
        self._sink_write(transport.write)

    def _detach(self) -> None:
        if self._sink_write is not None:
            self._sink_write(None)
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()

    def _target(self) -> int:
        return self._target_system if self._target_system is not None else 1

    def _bridge_or_default(self) -> pf.BlimpRcBridge:
        return self._bridge if self._bridge is not None else self.config.blimp.rc_bridge()

    def _link_up(self) -> bool:
        with self._lock:
            return self._monitor.state is LinkState.CONNECTED

    def _require_connected(self) -> None:
        with self._lock:
            state = self._monitor.state
        if state is not LinkState.CONNECTED:
            raise LinkNotUpError(self._spec.text, state.value)

    def _send(self, build: Callable[[Codec], None]) -> None:
        """Pack and write one message under the codec lock (the codec is not thread-safe)."""
        codec = self._codec
        if codec is None:
            return
        try:
            with self._codec_lock:
                build(codec)
        except TransportClosedError as exc:
            # Handled by the I/O thread, which owns the transport.
            self._pending_failure = exc

    def _wait_for_vehicle(self) -> None:
        timeout_s = self.config.timeouts.heartbeat_wait_s
        deadline_s = self._clock.monotonic() + timeout_s
        with self._lock:
            while self._monitor.state is not LinkState.CONNECTED and self._profile_error is None:
                remaining_s = deadline_s - self._clock.monotonic()
                if remaining_s <= 0:
                    raise HeartbeatTimeoutError(self._spec.text, timeout_s, self._silence_detail())
                self._lock.wait(remaining_s)
            if self._profile_error is not None:
                raise self._profile_error

    def _silence_detail(self) -> str:
        unsigned, bad = self._counts["unsigned"], self._counts["bad_signature"]
        if unsigned or bad:
            return f"{unsigned} unsigned and {bad} wrongly signed frames rejected: check the key"
        if self._rates.rates_hz(self._clock.monotonic()):
            return f"frames heard, but no autopilot heartbeat from system {self._target_system}"
        return "nothing received"

    # --- the I/O thread --------------------------------------------------------------------

    def _run(self) -> None:
        heartbeat_interval_s = 1.0 / self.config.heartbeat_rate_hz
        stream_rate_hz = (
            self.config.blimp.override_rate_hz
            if self.profile.velocity_command is pf.VelocityCommand.RC_CHANNELS_OVERRIDE
            else self.config.setpoint_rate_hz
        )
        stream_interval_s = 1.0 / stream_rate_hz
        now_s = self._clock.monotonic()
        next_heartbeat_s, next_stream_s, next_reopen_s = now_s, now_s, now_s
        while not self._stop.is_set():
            now_s = self._clock.monotonic()
            wait_s = max(0.0, min(next_heartbeat_s, next_stream_s, now_s + 0.05) - now_s)
            self._poll(wait_s)
            if self._pending_failure is not None:
                failure, self._pending_failure = self._pending_failure, None
                self._on_transport_failed(failure)
            now_s = self._clock.monotonic()
            self._update_link(now_s)
            if now_s >= next_heartbeat_s:
                self._send(lambda c: c.heartbeat_send(
                    pf.MAV_TYPE_ONBOARD_CONTROLLER, pf.MAV_AUTOPILOT_INVALID, 0, 0,
                    MAV_STATE_ACTIVE))
                next_heartbeat_s = max(next_heartbeat_s + heartbeat_interval_s, now_s)
            if now_s >= next_stream_s:
                if self._streaming:
                    self._stream(now_s)
                # Keep the phase (a steady rate), but never try to catch up a backlog.
                next_stream_s = max(next_stream_s + stream_interval_s, now_s)
            if now_s >= next_reopen_s and self._needs_reopen():
                self._reopen()
                next_reopen_s = now_s + self.config.timeouts.reconnect_interval_s

    def _poll(self, wait_s: float) -> None:
        transport = self._transport
        if transport is None:
            self._stop.wait(wait_s)
            return
        try:
            readable, _, _ = select.select([transport.fileno()], [], [], wait_s)
            if not readable:
                return
            for _ in range(MAX_READS_PER_WAKE):
                data = transport.read()
                if not data:
                    break
                with self._codec_lock:
                    messages = self._codec.parse_buffer(data) or []  # type: ignore[union-attr]
                now_s = self._clock.monotonic()
                for message in messages:
                    self._handle(message, now_s)
        except (TransportClosedError, OSError, ValueError) as exc:
            self._on_transport_failed(exc)

    def _on_transport_failed(self, exc: BaseException) -> None:
        with self._lock:
            self._monitor.on_transport_failed(self._clock.monotonic())
            self._setpoints.forget()
            self._lock.notify_all()
        self._log.warning("MAVLink transport %s failed: %s", self._spec.text, exc)
        if self._sink_write is not None:
            self._sink_write(None)
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()

    def _needs_reopen(self) -> bool:
        if self._transport is None:
            return True
        return self._spec.kind in STREAM_TRANSPORTS and self.link_state is LinkState.LOST

    def _reopen(self) -> None:
        self._detach()
        try:
            self._attach(self._transport_factory(self._spec, self.config.timeouts.connect_s))
        except MavlinkError as exc:
            self._log.info("reconnect to %s failed: %s", self._spec.text, exc)
            return
        with self._lock:
            self._monitor.on_transport_reopened()
        self._log.info("reopened %s; waiting for the vehicle's heartbeat", self._spec.text)

    def _update_link(self, now_s: float) -> None:
        with self._lock:
            before = self._monitor.state
            after = self._monitor.update(now_s)
            if after is not before:
                self._setpoints.forget()
                self._lock.notify_all()
        if before is LinkState.CONNECTED and after is LinkState.LOST:
            self._log.warning(
                "link %s lost: no heartbeat for %.1f s; streaming zero velocity, reconnecting",
                self._spec.text, self._monitor.loss_after_s)

    def _stream(self, now_s: float) -> None:
        with self._lock:
            value = self._setpoints.value(now_s, self._monitor.state is LinkState.CONNECTED)
        if value.reason != self._last_stream_reason:
            if value.reason == "stale":
                self._log.warning("no setpoint for %.2f s: streaming zero velocity",
                                  self.config.timeouts.setpoint_stale_s)
            self._last_stream_reason = value.reason
        if self._bridge is not None:
            attitude = self._telemetry.attitude
            fresh = attitude is not None and (
                now_s - attitude.received_s <= self.config.blimp.attitude_max_age_s)
            sticks = blimp_sticks_for(
                value.vn_mps, value.ve_mps, attitude.yaw_rad if fresh and attitude else None,
                self._bridge)
            self._send(lambda c: send_rc_override(
                c, target_system=self._target(), target_component=self.config.target_component,
                sticks=sticks, bridge=self._bridge_or_default()))
        else:
            time_boot_ms = int((now_s - self._opened_s) * 1000.0)
            self._send(lambda c: send_velocity_target(
                c, profile=self.profile, target_system=self._target(),
                target_component=self.config.target_component, time_boot_ms=time_boot_ms,
                vn_mps=value.vn_mps, ve_mps=value.ve_mps))
        self._counts["setpoints"] += 1

    # --- incoming messages -----------------------------------------------------------------

    def _handle(self, message: Message, now_s: float) -> None:
        message_type = message.get_type()
        if message_type == "BAD_DATA":
            self._on_bad_data(message, now_s)
            return
        if (message_type == "HEARTBEAT" and self._target_system is None
                and self._is_autopilot_heartbeat(message)):
                self._target_system = message.get_srcSystem()
                self._log.info("vehicle is system %d", self._target_system)
        if (message.get_srcSystem() != self._target_system
                or message.get_srcComponent() != self.config.target_component):
            return
        with self._lock:
            self._rates.record(message_type, now_s)
        try:
            self._dispatch(message_type, message, now_s)
        except TelemetryRejectedError as exc:
            self._counts["telemetry"] += 1
            self._log.debug("%s", exc)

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
            level = logging.WARNING if text.severity <= 4 else logging.INFO
            self._log.log(level, "%s", text.log_line())
            self._commands.on_statustext(text)
        elif message_type == "COMMAND_ACK":
            self._commands.on_command_ack(int(message.command), int(message.result), now_s)
        elif message_type == "PARAM_VALUE":
            name = message.param_id
            if isinstance(name, bytes):
                name = name.decode("ascii", errors="replace")
            self._commands.on_param_value(
                str(name).rstrip("\x00"), float(message.param_value), now_s)

    def _store(self, **latest: object) -> None:
        with self._lock:
            self._telemetry = replace(self._telemetry, **latest)  # type: ignore[arg-type]

    def _on_heartbeat(self, heartbeat: VehicleHeartbeat) -> None:
        if self.config.check_vehicle_type and self._profile_error is None:
            self._profile_error = self._check_profile(heartbeat)
            if self._profile_error is not None:
                self._log.error("%s", self._profile_error)
        with self._lock:
            previous = self._monitor.state
            self._telemetry = replace(self._telemetry, heartbeat=heartbeat)
            self._monitor.on_vehicle_heartbeat(heartbeat.received_s)
            self._lock.notify_all()
        if previous is LinkState.LOST:
            self._log.info("link %s restored (mode %s)", self._spec.text, heartbeat.mode_name)

    def _check_profile(self, heartbeat: VehicleHeartbeat) -> ProfileMismatchError | None:
        types = _ACCEPTED_MAV_TYPES.get(self.profile.name)
        if heartbeat.autopilot != self.profile.mav_autopilot:
            return ProfileMismatchError(
                self.profile.name, f"MAV_AUTOPILOT {self.profile.mav_autopilot}",
                f"MAV_AUTOPILOT {heartbeat.autopilot}")
        if types is not None and heartbeat.mav_type not in types:
            return ProfileMismatchError(
                self.profile.name, f"MAV_TYPE in {sorted(types)}", f"MAV_TYPE {heartbeat.mav_type}")
        return None

    @staticmethod
    def _is_autopilot_heartbeat(message: Message) -> bool:
        return bool(
            message.autopilot != pf.MAV_AUTOPILOT_INVALID
            and message.type not in (pf.MAV_TYPE_GCS, pf.MAV_TYPE_ONBOARD_CONTROLLER)
        )

    def _on_bad_data(self, message: Message, now_s: float) -> None:
        if not is_signature_rejection(message):
            self._counts["malformed"] += 1
            return
        self._counts["bad_signature" if frame_was_signed(message) else "unsigned"] += 1
        total = self._counts["unsigned"] + self._counts["bad_signature"]
        logged_total, logged_s = self._rejections_logged
        if logged_total == 0 or now_s - logged_s >= REJECTION_LOG_INTERVAL_S:
            self._log.warning(
                "MAVLink signing: rejected %d unsigned and %d wrongly signed frames so far on %s",
                self._counts["unsigned"], self._counts["bad_signature"], self._spec.text)
            self._rejections_logged = (total, now_s)
