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

The constructor opens nothing; open() (or entering the context) does. A ``traffic_log``
(drivers.mavlink.tlog.TlogWriter, opened by its owner) records every packet of the link,
both directions, as a .tlog.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

from drivers.mavlink import profiles as pf
from drivers.mavlink.blimp_bridge import bridge_from_vehicle
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.config import MavlinkConfig
from drivers.mavlink.errors import (
    FenceUploadError,
    HeartbeatTimeoutError,
    LinkNotUpError,
    MavlinkError,
    ModeNotReachedError,
)
from drivers.mavlink.fence import (
    MAV_PARAM_TYPE_REAL32,
    FenceClient,
    VerifiedFence,
    fence_parameters,
    polygon_to_vertices,
)
from drivers.mavlink.geodesy import GeodeticOrigin, geodetic_to_local_ne
from drivers.mavlink.link import LinkHealth, LinkState
from drivers.mavlink.link_io import LinkIO, TrafficLog, TransportFactory
from drivers.mavlink.rc_bridge import BlimpRcBridge
from drivers.mavlink.setpoints import (
    SetpointHold,
    blimp_sticks_for,
    send_rc_override,
    send_velocity_target,
)
from drivers.mavlink.telemetry import StatusText, TelemetrySnapshot, VehicleHeartbeat
from drivers.mavlink.transport import open_transport
from drivers.mavlink.vehicle_state import VehicleState
from drivers.mavlink.wire import Codec, enable_signing, message_id, new_codec
from onboard.interfaces import Clock, Pose2D

RELEASE_OVERRIDE_REPEATS = 3
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
IMMEDIATE_SEND_MAX_RATE_HZ = 50.0
"""A new command is sent at once (not at the next stream tick) at most this often."""


class SystemClock:
    """The host's monotonic clock (onboard.interfaces.Clock)."""

    def monotonic(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        time.sleep(max(0.0, deadline_s - time.monotonic()))


class MavlinkDriver:
    """A flight controller over MAVLink 2; a context manager owning its link and I/O thread."""

    def __init__(
        self,
        config: MavlinkConfig,
        clock: Clock | None = None,
        transport_factory: TransportFactory = open_transport,
        logger: logging.Logger | None = None,
        wall_time_s: Callable[[], float] = time.time,
        *,
        traffic_log: TrafficLog | None = None,
    ) -> None:
        self.config = config
        self.profile = config.autopilot_profile
        self._spec = config.connection_spec
        self._clock = clock or SystemClock()
        self._transport_factory = transport_factory
        self._log = logger or logging.getLogger("drivers.mavlink")
        self._wall_time_s = wall_time_s
        self._traffic_log = traffic_log
        self._stop = threading.Event()
        self._io: LinkIO | None = None
        self._closed = False
        self._commands = CommandTracker(self._clock.monotonic)
        self._vehicle = VehicleState(
            self.profile,
            self._commands,
            self._log,
            connection=self._spec.text,
            target_system=config.target_system,
            target_component=config.target_component,
            loss_heartbeats=config.timeouts.loss_heartbeats,
            check_vehicle_type=config.check_vehicle_type,
        )
        self._lock = self._vehicle.lock
        self._setpoints = SetpointHold(config.max_speed_mps, config.timeouts.setpoint_stale_s)
        self._sent_setpoints = 0
        self._streaming = False
        self._bridge: BlimpRcBridge | None = None
        self._last_stream_reason = "no_command"
        self._opened_s = 0.0
        self._interval_failures: list[MavlinkError] = []
        self._origin = (
            GeodeticOrigin(config.pose.origin.latitude_deg, config.pose.origin.longitude_deg)
            if config.pose.origin is not None
            else None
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
        if self._io is not None or self._closed:
            raise RuntimeError("a MavlinkDriver opens once; make a new one to reconnect")
        key = self.config.signing.load_key() if self.config.signing is not None else None
        codec, sink = new_codec(self.config.system_id, self.config.component_id)
        if key is not None and self.config.signing is not None:
            enable_signing(
                codec,
                key,
                self.config.signing.link_id,
                [message_id(n) for n in self.config.signing.allow_unsigned],
                self._wall_time_s,
            )
        blimp = self.profile.velocity_command is pf.VelocityCommand.RC_CHANNELS_OVERRIDE
        stream_rate_hz = (
            self.config.blimp.override_rate_hz if blimp else self.config.setpoint_rate_hz
        )
        self._io = LinkIO(
            self._spec,
            codec,
            sink,
            self._vehicle,
            monotonic=self._clock.monotonic,
            log=self._log,
            transport_factory=self._transport_factory,
            connect_timeout_s=self.config.timeouts.connect_s,
            reconnect_interval_s=self.config.timeouts.reconnect_interval_s,
            heartbeat_rate_hz=self.config.heartbeat_rate_hz,
            stream_rate_hz=stream_rate_hz,
            # The Blimp's override is never sent faster than its configured rate.
            immediate_max_rate_hz=min(stream_rate_hz, IMMEDIATE_SEND_MAX_RATE_HZ)
            if blimp
            else IMMEDIATE_SEND_MAX_RATE_HZ,
            on_stream_tick=self._stream,
            on_link_change=self._forget_command,
            traffic=self._traffic_log,
        )
        self._opened_s = self._clock.monotonic()
        try:
            self._io.start()
        except BaseException:
            self._io = None
            raise
        try:
            self._wait_for_vehicle()
            self._request_message_rates()
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Hand the vehicle back (hold mode / override released), stop the thread, close."""
        if self._io is None:
            return
        try:
            if self.config.hold_on_close and self._streaming:
                self.release_control()
        except MavlinkError as exc:
            self._log.warning("closing without a clean hand-back: %s", exc)
        finally:
            self._set_streaming(False)
            self._stop.set()
            self._io.stop()
            self._io = None
            self._closed = True
            self._vehicle.close()
            self._commands.close()

    @property
    def io_errors(self) -> int:
        """Unexpected exceptions caught in the I/O loop (logged with their traceback)."""
        return 0 if self._io is None else self._io.io_errors

    # --- taking and giving back control ----------------------------------------------------

    def take_control(self) -> None:
        """Put the vehicle in its velocity mode the profile's way, arming if configured.

        Zero setpoints stream first (PX4 requires it for over pre_stream_s; elsewhere it
        makes the first thing the mode sees a stop). The Blimp bridge is set up from the
        vehicle's parameters. Raises CommandRefusedError with the vehicle's reason,
        CommandTimeoutError, ModeNotReachedError, BridgeMismatchError or LinkNotUpError;
        on failure streaming stops again.

        It does not take off: ArduCopter in GUIDED does not fly velocity targets while
        landed, so a Copter-firmware vehicle must already be airborne (taken off by the pilot
        or a takeoff command) before the agent streams; Rover and Blimp move from rest.
        """
        self._require_connected()
        if self.profile.velocity_command is pf.VelocityCommand.RC_CHANNELS_OVERRIDE:
            self._bridge = bridge_from_vehicle(
                self.read_parameter, self.config.system_id, self.config.blimp, self._log
            )
        with self._lock:
            self._setpoints.forget()
        self._set_streaming(True)
        try:
            if self.profile.pre_stream is not None:
                self._log.info("pre-streaming setpoints for %.1f s", self.config.pre_stream_s)
                if self._stop.wait(self.config.pre_stream_s):
                    raise LinkNotUpError(self._spec.text, "closed")
                self._require_connected()
            self.set_mode(self.profile.velocity_mode)
            heartbeat = self._vehicle.telemetry.heartbeat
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

    def _set_streaming(self, streaming: bool) -> None:
        self._streaming = streaming
        if self._io is not None:
            self._io.streaming = streaming

    def _forget_command(self) -> None:
        with self._lock:
            self._setpoints.forget()

    def _stop_streaming(self) -> None:
        was_streaming = self._streaming
        self._set_streaming(False)
        if was_streaming and self._bridge is not None:
            # Hand the sticks back to the radio; without one, the blimp's own radio
            # failsafe decides (FS_THR), as it would for a pilot who switched off.
            for _ in range(RELEASE_OVERRIDE_REPEATS):
                self._send(
                    lambda c: send_rc_override(
                        c,
                        target_system=self._target(),
                        target_component=self.config.target_component,
                        sticks=None,
                        bridge=self._bridge_or_default(),
                    )
                )

    # --- SetpointSink ----------------------------------------------------------------------

    def send_velocity(self, vn_mps: float, ve_mps: float) -> None:
        """Command a horizontal velocity in local NED; clamped to max_speed_mps, streamed."""
        with self._lock:
            self._setpoints.command(vn_mps, ve_mps, self._clock.monotonic())
        if self._io is not None:
            self._io.wake()

    def hold(self) -> None:
        """Zero velocity, still streamed (the vehicle stays in its velocity mode)."""
        self.send_velocity(0.0, 0.0)

    # --- OwnPoseSource and telemetry -------------------------------------------------------

    def latest_pose(self) -> Pose2D | None:
        """Own pose in the shared frame, None if unknown or older than pose.max_age_s."""
        now_s = self._clock.monotonic()
        snapshot = self._vehicle.telemetry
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
        return self._vehicle.telemetry

    @property
    def link_state(self) -> LinkState:
        return self._vehicle.state

    @property
    def heartbeat_age_s(self) -> float | None:
        """Seconds since the vehicle's last HEARTBEAT (cheaper than health() per tick)."""
        with self._lock:
            return self._vehicle.monitor.heartbeat_age_s(self._clock.monotonic())

    @property
    def in_control(self) -> bool:
        """Streaming, and the vehicle's HEARTBEAT shows the velocity mode (armed if arming)."""
        heartbeat = self._vehicle.telemetry.heartbeat
        return (
            self._streaming
            and self._link_up()
            and heartbeat is not None
            and heartbeat.mode_name == self.profile.velocity_mode
            and (heartbeat.armed or not self.config.arm)
        )

    @property
    def message_interval_failures(self) -> tuple[MavlinkError, ...]:
        """The SET_MESSAGE_INTERVAL requests of open() the vehicle refused or never ACKed."""
        return tuple(self._interval_failures)

    def status_texts(self) -> list[StatusText]:
        return self._commands.recent_statustexts()

    def health(self) -> LinkHealth:
        now_s = self._clock.monotonic()
        vehicle = self._vehicle
        with self._lock:
            monitor, counts = vehicle.monitor, vehicle.counts
            return LinkHealth(
                connection=self._spec.text,
                state=monitor.state,
                heartbeat_age_s=monitor.heartbeat_age_s(now_s),
                message_rates_hz=vehicle.rates.rates_hz(now_s),
                losses=monitor.losses,
                reconnections=monitor.reconnections,
                transport_reopens=monitor.transport_reopens,
                unsigned_rejected=counts["unsigned"],
                bad_signature_rejected=counts["bad_signature"],
                telemetry_rejected=counts["telemetry"],
                malformed_frames=counts["malformed"],
                sent_setpoints=self._sent_setpoints,
                in_control=self.in_control,
                foreign_address_rejected=counts["foreign_address"],
                foreign_system_rejected=counts["foreign_system"],
                vehicle_signs=vehicle.frames_signed,
                message_interval_failures=tuple(str(e) for e in self._interval_failures),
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
            lambda: self._send(
                lambda c: c.param_request_read_send(
                    self._target(), self.config.target_component, name.encode("ascii"), -1
                )
            ),
            timeouts.parameter_s,
            timeouts.command_attempts,
        )

    def set_parameter(
        self, name: str, value: float, param_type: int = MAV_PARAM_TYPE_REAL32
    ) -> float:
        """PARAM_SET until the vehicle's PARAM_VALUE echo; returns the value it now holds
        (which may differ: the vehicle refuses out-of-range values by echoing the old one)."""
        self._require_connected()
        timeouts = self.config.timeouts
        return self._commands.read_parameter(
            name,
            lambda: self._send(
                lambda c: c.param_set_send(
                    self._target(),
                    self.config.target_component,
                    name.encode("ascii"),
                    float(value),
                    param_type,
                )
            ),
            timeouts.parameter_s,
            timeouts.command_attempts,
        )

    def upload_fence(
        self,
        polygon_ne_m: Sequence[tuple[float, float]],
        altitude_max_m: float | None = None,
        action: str | None = None,
    ) -> VerifiedFence:
        """Upload an inclusion polygon (north/east metres in the swarm's frame) as the
        autopilot's fence, read it back, and set FENCE_TYPE, FENCE_ACTION, FENCE_ENABLE = 1
        (and FENCE_ALT_MAX). Raises FenceUploadError naming the step that failed."""
        support = self.profile.fence
        if support is None:
            raise FenceUploadError("unsupported", self.profile.no_fence_reason or self.profile.name)
        try:
            self._require_connected()
        except LinkNotUpError as exc:
            raise FenceUploadError("upload", str(exc)) from None
        action_name, parameters = fence_parameters(support, action, altitude_max_m)
        origin = self._fence_origin()
        vertices = polygon_to_vertices(polygon_ne_m, origin)
        fence = self.config.fence
        client = FenceClient(
            self._send,
            self._vehicle.mission,
            self._clock.monotonic,
            target_system=self._target(),
            target_component=self.config.target_component,
            own_system=self.config.system_id,
            own_component=self.config.component_id,
            item_timeout_s=fence.item_timeout_s,
            transfer_timeout_s=fence.transfer_timeout_s,
        )
        client.upload_and_enable(vertices, parameters, self.set_parameter)
        return VerifiedFence(
            tuple((float(n), float(e)) for n, e in polygon_ne_m),
            vertices,
            origin,
            parameters,
            action_name,
        )

    def _fence_origin(self) -> GeodeticOrigin:
        """The geodetic origin of the frame the swarm's polygon is in: the configured shared
        origin for GPS poses, else the vehicle's EKF origin (GPS_GLOBAL_ORIGIN, asked for)."""
        if self.config.pose.source == "global_position_int" and self._origin is not None:
            return self._origin
        if self._vehicle.ekf_origin is None:
            try:
                self._command(
                    "REQUEST_MESSAGE GPS_GLOBAL_ORIGIN",
                    MAV_CMD_REQUEST_MESSAGE,
                    float(message_id("GPS_GLOBAL_ORIGIN")),
                )
            except MavlinkError as exc:
                raise FenceUploadError("origin", f"vehicle has no EKF origin: {exc}") from None
        deadline_s = self._clock.monotonic() + self.config.timeouts.parameter_s
        with self._lock:
            while self._vehicle.ekf_origin is None:
                remaining_s = deadline_s - self._clock.monotonic()
                if remaining_s <= 0:
                    raise FenceUploadError(
                        "origin", "no GPS_GLOBAL_ORIGIN from the vehicle: set its EKF origin first"
                    )
                self._lock.wait(remaining_s)
            return self._vehicle.ekf_origin

    def _command(
        self, name: str, command: int, *params: float, attempts: int | None = None
    ) -> None:
        self._require_connected()
        values = (list(params) + [0.0] * 7)[:7]

        def send(confirmation: int) -> None:
            self._send(
                lambda c: c.command_long_send(
                    self._target(), self.config.target_component, command, confirmation, *values
                )
            )

        self._commands.run_command(
            name,
            command,
            send,
            self.config.timeouts.command_ack_s,
            self.config.timeouts.command_attempts if attempts is None else attempts,
        )

    def _wait_heartbeat(self, condition: Callable[[VehicleHeartbeat], bool], what: str) -> None:
        timeout_s = self.config.timeouts.mode_confirm_s
        deadline_s = self._clock.monotonic() + timeout_s
        with self._lock:
            while True:
                heartbeat = self._vehicle.telemetry.heartbeat
                if heartbeat is not None and condition(heartbeat):
                    return
                remaining_s = deadline_s - self._clock.monotonic()
                if remaining_s <= 0 or self._vehicle.monitor.state is LinkState.CLOSED:
                    heard = None if heartbeat is None else heartbeat.mode_name
                    raise ModeNotReachedError(what, heard, timeout_s)
                self._lock.wait(remaining_s)

    def set_message_interval(self, name: str, rate_hz: float, attempts: int | None = None) -> None:
        """Ask the vehicle to stream ``name`` at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL).

        Raises CommandRefusedError or CommandTimeoutError: a vehicle that requires signing
        drops an unsigned command without a word, so a timeout is also how a missing or
        wrong key shows up on an otherwise healthy link.
        """
        self._command(
            f"SET_MESSAGE_INTERVAL {name}",
            MAV_CMD_SET_MESSAGE_INTERVAL,
            float(message_id(name)),
            1e6 / rate_hz,
            attempts=attempts,
        )

    def send_setup_signing(self, key: bytes, initial_timestamp: int) -> None:
        """Send SETUP_SIGNING: the vehicle's new MAVLink 2 signing key and timestamp.

        There is no answer: ArduPilot refuses it only with a STATUSTEXT (while armed) and
        activates the key at once; whether it took is seen by the next signed command being
        ACKed (``swarm fc-check --install-signing-key`` does both). The key crosses the
        link in clear, so send it over the robot's own cable, never a radio.
        """
        self._require_connected()
        self._send(
            lambda c: c.setup_signing_send(
                self._target(), self.config.target_component, list(key), initial_timestamp
            )
        )

    def _request_message_rates(self) -> None:
        """Ask for the telemetry we use at useful rates (best effort: logged and kept in
        health().message_interval_failures, not fatal here; fc-check makes it a problem).

        One attempt each: firmware that does not answer SET_MESSAGE_INTERVAL (streams set by
        SRn_* parameters instead) costs one ack timeout per message, not three.
        """
        for name, rate_hz in self.config.message_rates_hz.items():
            try:
                self.set_message_interval(name, rate_hz, attempts=1)
            except MavlinkError as exc:
                self._interval_failures.append(exc)
                self._log.warning("could not set %s to %.1f Hz: %s", name, rate_hz, exc)

    # --- link plumbing ---------------------------------------------------------------------

    def _target(self) -> int:
        target = self._vehicle.target_system
        return target if target is not None else 1

    def _bridge_or_default(self) -> BlimpRcBridge:
        return self._bridge if self._bridge is not None else self.config.blimp.rc_bridge()

    def _link_up(self) -> bool:
        return self._vehicle.state is LinkState.CONNECTED

    def _require_connected(self) -> None:
        state = self._vehicle.state
        if state is not LinkState.CONNECTED:
            raise LinkNotUpError(self._spec.text, state.value)

    def _send(self, build: Callable[[Codec], None]) -> None:
        if self._io is not None:
            self._io.send(build)

    def _wait_for_vehicle(self) -> None:
        timeout_s = self.config.timeouts.heartbeat_wait_s
        deadline_s = self._clock.monotonic() + timeout_s
        vehicle = self._vehicle
        with self._lock:
            while (
                vehicle.profile_error is None and vehicle.monitor.state is not LinkState.CONNECTED
            ):
                now_s = self._clock.monotonic()
                if now_s >= deadline_s:
                    detail = vehicle.silence_detail()
                    raise HeartbeatTimeoutError(self._spec.text, timeout_s, detail)
                self._lock.wait(deadline_s - now_s)
            if vehicle.profile_error is not None:
                raise vehicle.profile_error

    # --- the setpoint stream (called by the I/O thread at the stream rate) ---------------

    def _stream(self, now_s: float) -> None:
        with self._lock:
            value = self._setpoints.value(now_s, self._vehicle.monitor.state is LinkState.CONNECTED)
        if value.reason != self._last_stream_reason:
            if value.reason == "stale":
                self._log.warning(
                    "no setpoint for %.2f s: streaming zero velocity",
                    self.config.timeouts.setpoint_stale_s,
                )
            self._last_stream_reason = value.reason
        if self._bridge is not None:
            sticks = blimp_sticks_for(
                value.vn_mps, value.ve_mps, self._fresh_yaw_rad(now_s), self._bridge
            )
            self._send(
                lambda c: send_rc_override(
                    c,
                    target_system=self._target(),
                    target_component=self.config.target_component,
                    sticks=sticks,
                    bridge=self._bridge_or_default(),
                )
            )
        else:
            time_boot_ms = int((now_s - self._opened_s) * 1000.0)
            yaw_rad = self._fresh_yaw_rad(now_s)
            self._send(
                lambda c: send_velocity_target(
                    c,
                    profile=self.profile,
                    target_system=self._target(),
                    target_component=self.config.target_component,
                    time_boot_ms=time_boot_ms,
                    vn_mps=value.vn_mps,
                    ve_mps=value.ve_mps,
                    yaw_rad=yaw_rad,
                )
            )
        self._sent_setpoints += 1

    def _fresh_yaw_rad(self, now_s: float) -> float | None:
        """The vehicle's yaw from ATTITUDE if recent enough to steer by, else None."""
        attitude = self._vehicle.telemetry.attitude
        if attitude is None or now_s - attitude.received_s > self.config.attitude_max_age_s:
            return None
        return attitude.yaw_rad
