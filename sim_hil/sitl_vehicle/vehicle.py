"""One SITL vehicle: a simulated autopilot on a UDP port (and a TCP one), moved by a model.

SitlVehicle wires the pieces of this package together: the link (transport), the rules of
the profile it impersonates (autopilot), its parameters (params), commands (commands), the
minimal microservices (microservices), its telemetry (telemetry), its heading (heading) and
height (altitude), and a model from sim_hil.vehicles that it steps in real time. It does no
timing of its own: SitlFleet calls ``receive``, ``step`` and ``send_due`` from its real-time
loop, so several vehicles share one thread and one clock. The constructor opens nothing;
``open()`` binds the ports.

Test hooks, each modelled on a real fault: ``cut_link(seconds)`` (the radio goes quiet
both ways, the vehicle flies on under its own failsafes), ``fail_prearm(reason)`` (a pre-arm
check fails, so arming is refused with that reason unless forced), ``drop_fence_requests(n)``
(a lossy radio loses the next n fence item requests; the vehicle asks again) and
``ignore_fence_protocol()`` (firmware that never answers the fence protocol). ``applied_setpoints``
records when each command reached the physics, for the latency benchmark.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.mavlink.profiles import profile_by_name
from sim_hil.scenario import BlimpVehicle, IntegratorVehicle, UnicycleVehicle, VehicleConfig
from sim_hil.sitl_vehicle.altitude import AltitudeModel
from sim_hil.sitl_vehicle.autopilot import AutopilotRules
from sim_hil.sitl_vehicle.autopilot_types import (
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    PositionTarget,
)
from sim_hil.sitl_vehicle.commands import CommandHandler, Params
from sim_hil.sitl_vehicle.config import SitlVehicleConfig
from sim_hil.sitl_vehicle.fence import (
    BREACH_TEXT,
    MAV_MISSION_TYPE_FENCE,
    FenceMonitor,
    FenceStore,
    fence_flags,
)
from sim_hil.sitl_vehicle.firmware import behaviour_for
from sim_hil.sitl_vehicle.frame import SharedFrame
from sim_hil.sitl_vehicle.heading import HeadingModel
from sim_hil.sitl_vehicle.microservices import ftp_reply, mission_reply, timesync_reply
from sim_hil.sitl_vehicle.params import parameter_request
from sim_hil.sitl_vehicle.telemetry import MessageFactory, TelemetrySchedule, VehicleSnapshot
from sim_hil.sitl_vehicle.transport import (
    Address,
    MavlinkCodec,
    MavlinkMessage,
    TcpServerEndpoint,
    UdpEndpoint,
    client_host,
)
from sim_hil.vehicles import BlimpVehicles, IntegratorVehicles, UnicycleVehicles, VehicleModel

_LOG = logging.getLogger(__name__)

_SET_MODE_COMMAND_ID = 11  # ArduPilot ACKs SET_MODE as COMMAND_ACK(command = 11)
_APPLIED_SETPOINT_HISTORY = 20_000
_MAV_SEVERITY_WARNING = 4
_MAV_SEVERITY_NOTICE = 5
_SIGNING_ARMED_TEXT = "ERROR: Won't setup signing when armed"  # newer ArduPilot's words


def build_model(
    config: VehicleConfig, position_m: tuple[float, float], yaw_rad: float
) -> VehicleModel:
    """A one-vehicle model of the configured kind, at its start pose in the shared frame."""
    positions = np.array([position_m], dtype=np.float64)
    headings = np.array([yaw_rad])
    if isinstance(config, IntegratorVehicle):
        return IntegratorVehicles(positions, headings)
    if isinstance(config, BlimpVehicle):
        return BlimpVehicles(
            positions, config.time_constant_s, config.max_speed_mps, config.max_accel_mps2, headings
        )
    return UnicycleVehicles(
        positions,
        headings,
        config.projection_distance_m,
        config.max_speed_mps,
        config.max_turn_rate_rps,
    )


@dataclass(frozen=True)
class AppliedSetpoint:
    """A command reaching the physics: when it was received and first flown (monotonic
    clock, seconds), and its velocity: as commanded for a target, as flown for RC override."""

    received_s: float
    applied_s: float
    north_mps: float
    east_mps: float


class SitlVehicle:
    """A simulated autopilot (profile, parameters, rules, telemetry) around a vehicle model."""

    def __init__(
        self,
        config: SitlVehicleConfig,
        frame: SharedFrame,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.frame = frame
        self._clock = clock
        self.profile = profile_by_name(config.profile)
        now_s = clock()
        self._boot_s = now_s
        self.params = behaviour_for(self.profile).parameter_table(
            config.system_id, config.gcs_system_id
        )
        self.params.override(config.parameters)
        self.rules = AutopilotRules(self.profile, self.params, now_s, config.initial_mode)
        self.schedule = TelemetrySchedule(config.telemetry, now_s)
        self.factory = MessageFactory(self.profile, frame, config.system_id)
        self._model = build_model(config.model, config.start_position_m, config.start_yaw_rad)
        # A unicycle's heading is its physics (it steers to move); the point models' is the
        # autopilot's to choose (heading.py), not the lockstep models' direction of travel.
        self._physical_heading = isinstance(config.model, UnicycleVehicle)
        self.heading = HeadingModel(self.profile, self.params, config.start_yaw_rad)
        self.altitude = AltitudeModel(self.profile, self.params, config.altitude_m)
        self._commands = CommandHandler(self.rules, self.schedule, self.factory, self.altitude)
        self.codec = MavlinkCodec(config.system_id, config.component_id, config.signing_key)
        self._endpoint = UdpEndpoint(
            config.bind_host, config.port, config.udpout_addresses, clock=clock
        )
        self._tcp: TcpServerEndpoint | None = None
        if config.tcp_port is not None:
            self._tcp = TcpServerEndpoint(config.bind_host, config.tcp_port)
        # One decoder per peer and link: a TCP stream and a UDP peer are never mixed.
        self._decoders: dict[tuple[str, Address], Callable[[bytes], list[MavlinkMessage]]] = {}
        self._lock = threading.RLock()
        self._silent_until_s = -math.inf
        self._yaw_rate_rps = 0.0
        self._pending_command: tuple[float, tuple[float, float] | None] | None = None
        self._next_step_s = now_s
        self._applied: deque[AppliedSetpoint] = deque(maxlen=_APPLIED_SETPOINT_HISTORY)
        self._statustexts_sent: deque[str] = deque(maxlen=1000)
        self.handler_errors = 0
        self.ftp_requests = 0  # MAVFTP requests answered (all NAKed: see microservices)
        self.signing_setups = 0  # SETUP_SIGNING messages taken (a key set or signing off)
        self.fence = FenceStore()
        self.fence_monitor = FenceMonitor()
        self._handlers: dict[str, Callable[[MavlinkMessage, float], None]] = {
            "COMMAND_LONG": self._handle_command,
            "COMMAND_INT": self._handle_command,
            "SET_MODE": self._handle_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._handle_position_target,
            "RC_CHANNELS_OVERRIDE": self._handle_rc_override,
            "REQUEST_DATA_STREAM": self._handle_data_stream,
            "MISSION_REQUEST_LIST": self._handle_mission,
            "MISSION_COUNT": self._handle_mission,
            "MISSION_CLEAR_ALL": self._handle_mission,
            "MISSION_ITEM_INT": self._handle_mission,
            "MISSION_ITEM": self._handle_mission,
            "MISSION_REQUEST_INT": self._handle_mission,
            "MISSION_REQUEST": self._handle_mission,
            "MISSION_ACK": self._handle_mission,
            "FILE_TRANSFER_PROTOCOL": self._handle_ftp,
            "SETUP_SIGNING": self._handle_setup_signing,
            "TIMESYNC": lambda m, _t: self._reply_with(timesync_reply(m, time.monotonic_ns())),
        }

    # ---------------------------------------------------------------- lifecycle
    def open(self) -> int:
        """Bind the UDP port (and listen on the TCP one); returns the UDP port."""
        port = self._endpoint.open()
        if self._tcp is not None:
            try:
                self._tcp.open()
            except Exception:
                self._endpoint.close()
                raise
        return port

    def close(self) -> None:
        self._endpoint.close()
        if self._tcp is not None:
            self._tcp.close()

    def __enter__(self) -> SitlVehicle:
        self.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    def fileno(self) -> int:
        return self._endpoint.fileno()

    def filenos(self) -> list[int]:
        """Every descriptor the fleet's loop waits on for this vehicle."""
        return [self._endpoint.fileno()] + ([] if self._tcp is None else [self._tcp.fileno()])

    # ---------------------------------------------------------------- what tests read
    @property
    def port(self) -> int:
        return self._endpoint.port

    @property
    def tcp_port(self) -> int | None:
        return None if self._tcp is None else self._tcp.port

    @property
    def urls(self) -> dict[str, str]:
        """Connection strings a client on this machine can paste (pymavlink/MAVProxy form)."""
        host = client_host(self.config.bind_host)
        urls = {"url": f"udpout:{host}:{self.port}"}
        if self.tcp_port is not None:
            urls["tcp_url"] = f"tcp:{host}:{self.tcp_port}"
        return urls

    @property
    def system_id(self) -> int:
        return self.config.system_id

    @property
    def mode_name(self) -> str:
        return self.rules.mode_name

    @property
    def armed(self) -> bool:
        return self.rules.armed

    @property
    def position_ned_m(self) -> tuple[float, float, float]:
        with self._lock:
            north, east = (float(v) for v in self._model.positions_m[0])
            height = self.altitude.state.height_m
        return north, east, 0.0 - height

    @property
    def velocity_ned_mps(self) -> tuple[float, float, float]:
        with self._lock:
            vn, ve = (float(v) for v in self._model.velocities_mps[0])
            climb = self.altitude.state.climb_mps
        return vn, ve, 0.0 - climb

    @property
    def yaw_rad(self) -> float:
        if self._physical_heading:
            return float(self._model.headings_rad[0])
        return self.heading.yaw_rad

    @property
    def yaw_rate_rps(self) -> float:
        return self._yaw_rate_rps if self._physical_heading else self.heading.yaw_rate_rps

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE of EXTENDED_SYS_STATE (altitude.py)."""
        return self.altitude.state.landed_state

    @property
    def applied_setpoints(self) -> list[AppliedSetpoint]:
        """Every command that reached the physics (latest 20 000), oldest first."""
        with self._lock:
            return list(self._applied)

    @property
    def statustexts_sent(self) -> list[str]:
        """The STATUSTEXTs the vehicle has sent (latest 1000), oldest first."""
        with self._lock:
            return list(self._statustexts_sent)

    @property
    def rejected_signature_count(self) -> int:
        return self.codec.counters.rejected_signature

    @property
    def peers(self) -> tuple[Address, ...]:
        tcp = () if self._tcp is None else self._tcp.peers
        return self._endpoint.peers + tcp

    # ---------------------------------------------------------------- faults
    def cut_link(self, duration_s: float) -> None:
        """Go silent both ways for duration_s: nothing sent, everything received dropped."""
        with self._lock:
            self._silent_until_s = self._clock() + max(0.0, duration_s)

    @property
    def link_cut(self) -> bool:
        return self._clock() < self._silent_until_s

    def fail_prearm(self, reason: str | None) -> None:
        """Make a pre-arm check fail with this reason (None: all checks pass again)."""
        with self._lock:
            self.rules.prearm_failure = reason

    def drop_fence_requests(self, count: int) -> None:
        """Lose the next ``count`` fence item requests (the vehicle re-requests after 1 s)."""
        with self._lock:
            self.fence.drop_requests = count

    def ignore_fence_protocol(self, ignore: bool = True) -> None:
        """Answer no fence mission message at all."""
        with self._lock:
            self.fence.silent = ignore

    # ---------------------------------------------------------------- the fence
    def _fence_flags(self) -> tuple[bool, bool, bool]:
        return fence_flags(self.profile, self.params, self.fence)

    def _check_fence(self, now_s: float) -> None:
        if self.profile.fence is None:
            return
        for reply in self.fence.update(now_s):
            self._send(reply)
        _present, checked, _enabled = self._fence_flags()
        north, east, down = self.position_ned_m
        position = self.frame.to_geodetic(north, east, down)
        time_boot_ms = int((now_s - self._boot_s) * 1000)
        polygons = self.fence.inclusion_polygons() if checked else []
        if self.fence_monitor.check(
            (position.latitude_deg, position.longitude_deg), polygons, checked, time_boot_ms
        ):
            self.rules.on_fence_breach(int(self.params.get("FENCE_ACTION", 0)))
            self.rules.statustexts.append((_MAV_SEVERITY_NOTICE, BREACH_TEXT))
            self._send(self.fence_monitor.fence_status())

    # ---------------------------------------------------------------- the loop's calls
    def snapshot(self, now_s: float) -> VehicleSnapshot:
        present, _checked, enabled = self._fence_flags()
        return VehicleSnapshot(
            time_boot_s=now_s - self._boot_s,
            position_ned_m=self.position_ned_m,
            velocity_ned_mps=self.velocity_ned_mps,
            yaw_rad=self.yaw_rad,
            yaw_rate_rps=self.yaw_rate_rps,
            armed=self.rules.armed,
            custom_mode=self.rules.custom_mode,
            in_velocity_mode=self.rules.in_velocity_mode,
            prearm_ok=self.rules.prearm_failure is None,
            fence_present=present,
            fence_enabled=enabled,
            fence_breached=self.fence_monitor.breached,
            landed_state=self.landed_state,
        )

    @property
    def next_step_s(self) -> float:
        return self._next_step_s

    def step_due(self, now_s: float) -> None:
        """Advance the physics by whole steps up to now (the fixed physics rate)."""
        dt_s = 1.0 / self.config.physics_rate_hz
        with self._lock:
            if now_s - self._next_step_s > 1.0:
                # The process stalled (debugger, overloaded host): resume rather than
                # replaying a second of physics in a burst.
                self._next_step_s = now_s
            stepped = False
            while self._next_step_s <= now_s:
                self._step(dt_s, self._next_step_s, now_s)
                self._next_step_s += dt_s
                stepped = True
            if stepped:
                self._check_fence(now_s)
            self._flush_statustexts()

    def _step(self, dt_s: float, step_s: float, now_s: float) -> None:
        yaw_before = self.yaw_rad
        north, east = self.rules.velocity_setpoint(step_s, yaw_before)
        self._model.step(np.array([[north, east]]), dt_s)
        if self._physical_heading:
            turn = math.atan2(
                math.sin(self.yaw_rad - yaw_before), math.cos(self.yaw_rad - yaw_before)
            )
            self._yaw_rate_rps = turn / dt_s
        else:
            velocity = self.velocity_ned_mps
            self.heading.step(
                dt_s, step_s, self.rules.heading_target(step_s), (north, east), velocity[:2]
            )
        if self.altitude.step(dt_s, self.rules.armed, self.rules.mode_name):
            self.rules.request_arm(arm=False, force=False, now_s=step_s)  # landed: disarm
        if self._pending_command is not None:
            # The command reached the physics in this step. An earlier one superseded
            # within the same step never flew and is not recorded.
            received_s, commanded = self._pending_command
            self._pending_command = None
            flown = commanded if commanded is not None else (north, east)
            self._applied.append(AppliedSetpoint(received_s, now_s, *flown))

    def send_due(self, now_s: float) -> None:
        """Send every telemetry message whose interval has come round."""
        with self._lock:
            names = self.schedule.due(now_s)
            if names:
                snapshot = self.snapshot(now_s)
                for name in names:
                    self._send(self.factory.build(name, snapshot))
                if "SYS_STATUS" in names and self._fence_flags()[1]:
                    # ArduPilot streams FENCE_STATUS with SYS_STATUS while a fence is enabled.
                    self._send(self.fence_monitor.fence_status())

    def receive(self, now_s: float) -> None:
        """Read and handle every datagram (and TCP bytes) waiting on the links."""
        received = [("udp", chunk) for chunk in self._endpoint.receive()]
        if self._tcp is not None:
            received += [("tcp", chunk) for chunk in self._tcp.receive()]
        with self._lock:
            if now_s < self._silent_until_s:
                return
            for link, (datagram, sender) in received:
                decoder = self._decoders.get((link, sender))
                if decoder is None:
                    decoder = self._decoders[(link, sender)] = self.codec.new_decoder()
                for message in decoder(datagram):
                    try:
                        self._handle(message, now_s)
                    except Exception:  # one bad message must not stop the vehicle
                        self.handler_errors += 1
                        _LOG.exception("vehicle %d: handling %s failed", self.system_id, message)
            self._flush_statustexts()

    # ---------------------------------------------------------------- sending
    def _send(self, message: MavlinkMessage) -> None:
        if self._clock() < self._silent_until_s:
            return
        frame = self.codec.encode(message)
        self._endpoint.send(frame)
        if self._tcp is not None:
            self._tcp.send(frame)

    def _flush_statustexts(self) -> None:
        while self.rules.statustexts:
            severity, text = self.rules.statustexts.popleft()
            self._statustexts_sent.append(text)
            _LOG.info("vehicle %d: %s", self.system_id, text)
            self._send(mavlink2.MAVLink_statustext_message(severity, text.encode()))

    # ---------------------------------------------------------------- handling
    def _for_us(self, message: MavlinkMessage) -> bool:
        target_system = getattr(message, "target_system", 0)
        target_component = getattr(message, "target_component", 0)
        return target_system in (0, self.system_id) and target_component in (
            0,
            self.config.component_id,
        )

    def _handle(self, message: MavlinkMessage, now_s: float) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT":
            self.rules.on_heartbeat(message.get_srcSystem(), now_s)
            return
        if kind == "RADIO_STATUS" or not self._for_us(message):
            return
        handler = self._handlers.get(kind)
        if handler is None and kind.startswith("PARAM_"):
            handler = self._handle_param
        if handler is not None:
            handler(message, now_s)

    def _reply_with(self, reply: MavlinkMessage | None) -> None:
        if reply is not None:
            self._send(reply)

    def _handle_set_mode(self, message: MavlinkMessage, now_s: float) -> None:
        if not message.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            result = MAV_RESULT_DENIED
        else:
            result = self.rules.request_mode(message.custom_mode, now_s).result
        self._ack(message, _SET_MODE_COMMAND_ID, result)

    def _handle_position_target(self, message: MavlinkMessage, now_s: float) -> None:
        taken = self.rules.on_position_target(
            PositionTarget(
                type_mask=message.type_mask,
                frame=message.coordinate_frame,
                vx_mps=message.vx,
                vy_mps=message.vy,
                yaw_rad=message.yaw,
                yaw_rate_rps=message.yaw_rate,
            ),
            self.yaw_rad,
            now_s,
        )
        if taken:
            self._pending_command = (now_s, (float(message.vx), float(message.vy)))

    def _handle_rc_override(self, message: MavlinkMessage, now_s: float) -> None:
        channels = [getattr(message, f"chan{i}_raw") for i in range(1, 9)]
        if self.rules.on_rc_override(message.get_srcSystem(), channels, now_s):
            self._pending_command = (now_s, None)  # recorded as the velocity it flies

    def _handle_setup_signing(self, message: MavlinkMessage, _now_s: float) -> None:
        """A new signing key, as ArduPilot takes it (GCS_Signing.cpp): refused while armed,
        otherwise active at once on the whole link; an all-zero key with timestamp 0 turns
        signing off. No ACK exists for SETUP_SIGNING; a refusal is a STATUSTEXT. Once keyed,
        an unsigned SETUP_SIGNING never gets here (the decoder drops it), so changing the
        key needs the current one; ArduPilot also takes it unsigned on its USB port
        (channel 0), which this UDP vehicle does not have."""
        if self.rules.armed:
            self.rules.statustexts.append((_MAV_SEVERITY_WARNING, _SIGNING_ARMED_TEXT))
            return
        key = bytes(message.secret_key)
        timestamp = int(message.initial_timestamp)
        disable = timestamp == 0 and not any(key)
        self.codec.set_signing_key(None if disable else key, timestamp)
        self._decoders.clear()  # every peer's next datagram is checked with the new key
        self.signing_setups += 1
        _LOG.info("vehicle %d: signing %s", self.system_id, "off" if disable else "key set")

    def _handle_mission(self, message: MavlinkMessage, now_s: float) -> None:
        fence = int(getattr(message, "mission_type", 0)) == MAV_MISSION_TYPE_FENCE
        if fence and self.profile.fence is not None:
            for reply in self.fence.handle(message, now_s):
                self._send(reply)
        else:
            self._reply_with(mission_reply(message))

    def _handle_ftp(self, message: MavlinkMessage, _now_s: float) -> None:
        self.ftp_requests += 1
        self._reply_with(ftp_reply(message))

    def _handle_data_stream(self, message: MavlinkMessage, now_s: float) -> None:
        rate_hz = float(message.req_message_rate)
        start = bool(message.start_stop)
        self.schedule.request_data_stream(message.req_stream_id, rate_hz, start, now_s)

    def _ack(self, request: MavlinkMessage, command: int, result: int) -> None:
        self._send(
            mavlink2.MAVLink_command_ack_message(
                command, result, 0, 0, request.get_srcSystem(), request.get_srcComponent()
            )
        )

    def _handle_command(self, message: MavlinkMessage, now_s: float) -> None:
        if message.get_type() == "COMMAND_INT":
            params: Params = (
                message.param1,
                message.param2,
                message.param3,
                message.param4,
                float(message.x),
                float(message.y),
                message.z,
            )
        else:
            params = (
                message.param1,
                message.param2,
                message.param3,
                message.param4,
                message.param5,
                message.param6,
                message.param7,
            )
        try:
            reply = self._commands.handle(message.command, params, now_s)
        except Exception:
            # Every command is ACKed, even one that breaks the handler: a client waiting
            # on the ACK must learn that it failed, not time out.
            self._ack(message, message.command, MAV_RESULT_FAILED)
            raise
        self._ack(message, message.command, reply.outcome.result)
        if reply.message_interval is not None:
            self._send(mavlink2.MAVLink_message_interval_message(*reply.message_interval))
        if reply.followups:
            snapshot = self.snapshot(now_s)
            for name in reply.followups:
                self._send(self.factory.build(name, snapshot))

    def _handle_param(self, message: MavlinkMessage, _now_s: float = 0.0) -> None:
        def refused(text: str) -> None:
            self.rules.statustexts.append((_MAV_SEVERITY_WARNING, text[:50]))

        for value in parameter_request(self.params, message, refused):
            self._send(
                mavlink2.MAVLink_param_value_message(
                    value.name.encode(),
                    value.wire_value,
                    value.param_type,
                    value.count,
                    value.index,
                )
            )
