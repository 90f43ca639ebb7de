"""The SITL vehicle speaks MAVLink 2 the way the autopilots do (issue 3 point 7).

A ground-station client made of a UDP socket and pymavlink's MAVLink 2 codec talks to
vehicles started in-process on 127.0.0.1 (free ports). Read-only protocol behaviour shares one
fleet with one vehicle per profile; tests that change mode, arming or parameters get a fresh
vehicle.
"""

from __future__ import annotations

import itertools
import math
import socket
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from waiting import holds_within, scaled

from drivers.mavlink.profiles import (
    ARM_DISARM_FORCE_MAGIC,
    PROFILES,
    VELOCITY_2D_TYPE_MASK,
    VELOCITY_3D_TYPE_MASK,
    profile_by_name,
)
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig
from sim_hil.sitl_vehicle.transport import signing_timestamp

pytestmark = pytest.mark.timeout(60)

M = mavlink2
PROFILE_NAMES = tuple(PROFILES)


class Gcs:
    """A minimal ground station: one UDP socket, pymavlink's MAVLink 2 framing."""

    def __init__(
        self,
        port: int,
        system_id: int = 255,
        component_id: int = 190,
        key: bytes | None = None,
        target_system: int = 1,
    ) -> None:
        self.target_system = target_system
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.address = ("127.0.0.1", port)
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp()
        self.raw_frames: list[bytes] = []
        self.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # become a peer

    def close(self) -> None:
        self.sock.close()

    def send(self, message: Any) -> None:
        self.sock.sendto(message.pack(self.mav), self.address)

    def messages(self, timeout_s: float) -> Iterator[Any]:
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            self.sock.settimeout(remaining)
            try:
                datagram = self.sock.recv(65535)
            except TimeoutError:
                return
            yield from self._parse(datagram)

    def _parse(self, datagram: bytes) -> list[Any]:
        self.raw_frames.append(datagram)
        return [m for m in self.mav.parse_buffer(datagram) or () if m.get_type() != "BAD_DATA"]

    def recv(
        self, kind: str, timeout_s: float = 3.0, where: Callable[[Any], bool] | None = None
    ) -> Any:
        timeout_s = scaled(timeout_s)
        for message in self.messages(timeout_s):
            if message.get_type() == kind and (where is None or where(message)):
                return message
        raise AssertionError(f"no {kind} within {timeout_s:.1f} s")

    def drain(self) -> list[Any]:
        """Every message already waiting on the socket, read without waiting for more (a
        timed read would return early, leaving some, if this thread were descheduled)."""
        found = []
        self.sock.setblocking(False)
        try:
            while True:
                try:
                    datagram = self.sock.recv(65535)
                except BlockingIOError:
                    break
                found += self._parse(datagram)
        finally:
            self.sock.setblocking(True)
        return found

    def collect(self, kind: str, duration_s: float, until_count: int | None = None) -> list[Any]:
        """Every ``kind`` within ``duration_s`` (a window), or the first ``until_count`` of
        them (then ``duration_s`` is a deadline, scaled for a slow machine)."""
        if until_count is not None:
            duration_s = scaled(duration_s)
        found = []
        for message in self.messages(duration_s):
            if message.get_type() == kind:
                found.append(message)
                if until_count is not None and len(found) >= until_count:
                    break
        return found

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> Any:
        padded = [*params, *([0.0] * (7 - len(params)))]
        self.send(M.MAVLink_command_long_message(self.target_system, 1, command, 0, *padded))
        return self.recv("COMMAND_ACK", timeout_s, lambda m: m.command == command)

    def set_mode(self, profile_name: str, mode: str) -> Any:
        return self.command(176, *profile_by_name(profile_name).set_mode_params(mode))

    def velocity(self, north: float, east: float, mask: int, frame: int = 1) -> None:
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, frame, mask, 0, 0, 0, north, east, 0, 0, 0, 0, 0, 0
            )
        )

    def stream_velocity(self, north: float, east: float, mask: int, duration_s: float) -> None:
        """Stream targets at 20 Hz for ``duration_s`` (a window, not scaled)."""
        self._stream_velocity(north, east, mask, lambda: False, duration_s)

    def stream_velocity_until(
        self, north: float, east: float, mask: int, condition: Callable[[], bool], timeout_s: float
    ) -> bool:
        """Stream targets at 20 Hz until condition holds (checked right after a send), for
        at most the scaled ``timeout_s``."""
        return self._stream_velocity(north, east, mask, condition, scaled(timeout_s))

    def _stream_velocity(
        self, north: float, east: float, mask: int, condition: Callable[[], bool], window_s: float
    ) -> bool:
        deadline = time.monotonic() + window_s
        while time.monotonic() < deadline:
            self.velocity(north, east, mask)
            if condition():
                return True
            time.sleep(0.05)
        return False

    def set_param(self, name: str, value: float, param_type: int = 9) -> Any:
        self.send(M.MAVLink_param_set_message(1, 1, name.encode(), value, param_type))
        return self.recv("PARAM_VALUE", 3.0, lambda m: m.param_id == name)


wait_until = holds_within


def vehicle_clock(vehicle: Any) -> Callable[[Any], float]:
    """A telemetry message's time_boot_ms on the vehicle's own clock, the one its
    applied_setpoints and rules use. Measuring with these stamps rather than with the test
    thread's clock keeps a measurement right when this thread is descheduled: the messages
    wait, stamped, in the socket."""
    boot_s = -vehicle.snapshot(0.0).time_boot_s  # time_boot_s is now_s - boot
    return lambda message: boot_s + message.time_boot_ms / 1000.0


def first_stop_s(gcs: Gcs, vehicle: Any, after: Any, timeout_s: float = 8.0) -> float:
    """When (vehicle clock) telemetry first shows the vehicle at rest after the applied
    setpoint ``after`` flew: never before it stopped, normally one message period (0.1 s)
    after. Consumes the messages before it."""
    stamp = vehicle_clock(vehicle)
    stopped = gcs.recv(
        "LOCAL_POSITION_NED",
        timeout_s,
        lambda m: stamp(m) > after.applied_s and m.vx == 0.0 and m.vy == 0.0,
    )
    return stamp(stopped)


def median_interval_ms(messages: list[Any]) -> float:
    """The median spacing of the messages' own time_boot_ms stamps."""
    stamps = [m.time_boot_ms for m in messages]
    return statistics.median(b - a for a, b in itertools.pairwise(stamps))


@pytest.fixture(scope="module")
def shared_fleet() -> Iterator[list[SitlFleet]]:
    """One untouched vehicle per profile, for tests that only read."""
    fleets = [
        SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=name),)))
        for name in PROFILE_NAMES
    ]
    try:
        for fleet in fleets:
            fleet.start()
        yield fleets
    finally:
        for fleet in fleets:
            fleet.stop()


@pytest.fixture
def fresh() -> Iterator[Callable[..., tuple[Any, Gcs]]]:
    started: list[tuple[SitlFleet, Gcs]] = []

    def start(profile: str, **overrides: Any) -> tuple[Any, Gcs]:
        fleet = SitlFleet(
            SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=profile, **overrides),))
        )
        fleet.start()
        gcs = Gcs(fleet.vehicles[0].port)
        started.append((fleet, gcs))
        return fleet.vehicles[0], gcs

    try:
        yield start
    finally:
        for fleet, gcs in started:
            gcs.close()
            fleet.stop()


def shared_vehicle(fleets: Any, profile: str) -> Any:
    return fleets[PROFILE_NAMES.index(profile)].vehicles[0]


# ---------------------------------------------------------------- identity and status
@pytest.mark.slow
def test_heartbeat_identifies_the_profile_in_mavlink2_at_1hz(shared_fleet: Any) -> None:
    clients = [Gcs(shared_vehicle(shared_fleet, name).port) for name in PROFILE_NAMES]
    try:
        time.sleep(2.5)  # a measurement window: every vehicle streams into its client's buffer
        for profile, gcs in zip(PROFILE_NAMES, clients, strict=True):
            vehicle = shared_vehicle(shared_fleet, profile)
            received = gcs.drain()
            # The window is timed by the vehicle: from its first to its last LOCAL_POSITION_NED
            # (10 Hz, stamped) in the buffer; a 1 Hz heartbeat fits floor or ceil of its length.
            local = [i for i, m in enumerate(received) if m.get_type() == "LOCAL_POSITION_NED"]
            window_s = (received[local[-1]].time_boot_ms - received[local[0]].time_boot_ms) / 1e3
            beats = [m for m in received[local[0] : local[-1]] if m.get_type() == "HEARTBEAT"]
            facts = profile_by_name(profile)
            assert window_s > 1.5, profile  # long enough for the rate to show
            assert window_s - 1 <= len(beats) <= window_s + 1, (profile, window_s)
            beat = beats[-1]
            assert (beat.type, beat.autopilot) == (facts.mav_type, facts.mav_autopilot)
            assert beat.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert beat.custom_mode == facts.custom_mode(vehicle.mode_name)
            assert beat.system_status == M.MAV_STATE_STANDBY
            assert all(frame[0] == 0xFD for frame in gcs.raw_frames)  # MAVLink 2 magic
    finally:
        for gcs in clients:
            gcs.close()


@pytest.mark.parametrize("profile", PROFILE_NAMES)
def test_sys_status_reports_sensors_present_enabled_and_healthy(
    shared_fleet: Any, profile: str
) -> None:
    gcs = Gcs(shared_vehicle(shared_fleet, profile).port)
    try:
        status = gcs.recv("SYS_STATUS", 3.0)
        gps_and_ahrs = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS
        assert status.onboard_control_sensors_present & gps_and_ahrs == gps_and_ahrs
        assert status.onboard_control_sensors_enabled == status.onboard_control_sensors_present
        assert status.onboard_control_sensors_health & status.onboard_control_sensors_present == (
            status.onboard_control_sensors_present
        )
        assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE
    finally:
        gcs.close()


@pytest.mark.parametrize("profile", PROFILE_NAMES)
def test_autopilot_version_on_request_message_and_on_the_old_request(
    shared_fleet: Any, profile: str
) -> None:
    gcs = Gcs(shared_vehicle(shared_fleet, profile).port)
    try:
        for command, params in ((512, (148,)), (520, (1,))):
            ack = gcs.command(command, *params)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            version = gcs.recv("AUTOPILOT_VERSION", 2.0)
            assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            encoding = (
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                if profile == "px4"
                else M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            )
            assert version.capabilities & encoding
    finally:
        gcs.close()


def test_home_position_and_every_command_acked(shared_fleet: Any) -> None:
    gcs = Gcs(shared_vehicle(shared_fleet, "ardupilot_rover").port)
    try:
        assert gcs.command(410).result == M.MAV_RESULT_ACCEPTED
        home = gcs.recv("HOME_POSITION", 2.0)
        assert home.latitude == round(-35.363262 * 1e7)
        assert gcs.command(512, 242).result == M.MAV_RESULT_ACCEPTED
        gcs.recv("HOME_POSITION", 2.0)
        assert gcs.command(31999).result == M.MAV_RESULT_UNSUPPORTED  # unknown: still ACKed
        gcs.send(M.MAVLink_command_int_message(1, 1, 0, 31998, 0, 0, 0, 0, 0, 0, 0, 0, 0))
        ack = gcs.recv("COMMAND_ACK", 2.0, lambda m: m.command == 31998)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        assert ack.target_system == 255  # the ACK is addressed to who asked
        nan = float("nan")
        assert gcs.command(512, 148, nan, nan, nan, nan, nan, nan).result == M.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    ("profile", "expected"),
    [
        ("ardupilot_copter", {"GUID_TIMEOUT": 3.0, "SYSID_THISMAV": 1.0, "SYSID_MYGCS": 255.0}),
        ("ardupilot_rover", {"SYSID_THISMAV": 1.0}),
        (
            "ardupilot_blimp",
            {"LOIT_MAX_VELX": 0.5, "MAV_GCS_SYSID": 255.0, "RC_OVERRIDE_TIME": 3.0},
        ),
        ("px4", {"COM_OF_LOSS_T": 1.0}),
    ],
)
def test_param_request_list_streams_every_parameter_with_index_and_count(
    shared_fleet: Any, profile: str, expected: dict[str, float]
) -> None:
    vehicle = shared_vehicle(shared_fleet, profile)
    gcs = Gcs(vehicle.port)
    try:
        gcs.send(M.MAVLink_param_request_list_message(1, 1))
        streamed = gcs.collect("PARAM_VALUE", 2.0, until_count=len(vehicle.params))
        values = {m.param_index: m for m in streamed}
        assert set(values) == set(range(len(vehicle.params)))
        assert {m.param_count for m in values.values()} == {len(vehicle.params)}
        by_name = {m.param_id: m.param_value for m in values.values()}
        for name, value in expected.items():
            assert by_name[name] == pytest.approx(value)
    finally:
        gcs.close()


def test_param_read_by_name_and_index_and_unknown_name_unanswered(shared_fleet: Any) -> None:
    vehicle = shared_vehicle(shared_fleet, "ardupilot_copter")
    gcs = Gcs(vehicle.port)
    try:
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"GUID_TIMEOUT", -1))
        by_name = gcs.recv("PARAM_VALUE", 2.0)
        assert (by_name.param_id, by_name.param_value) == ("GUID_TIMEOUT", pytest.approx(3.0))
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"", by_name.param_index))
        assert gcs.recv("PARAM_VALUE", 2.0).param_id == "GUID_TIMEOUT"
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH_PARAM", -1))
        assert gcs.collect("PARAM_VALUE", 0.5) == []
    finally:
        gcs.close()


def test_param_set_is_echoed_and_out_of_range_keeps_the_old_value(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_copter")
    assert gcs.set_param("GUID_TIMEOUT", 1.5).param_value == pytest.approx(1.5)
    assert vehicle.params["GUID_TIMEOUT"] == pytest.approx(1.5)
    assert gcs.set_param("GUID_TIMEOUT", 99.0).param_value == pytest.approx(1.5)


def test_px4_integer_parameters_travel_bytewise(fresh: Any) -> None:
    import struct

    vehicle, gcs = fresh("px4")
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"COM_OBL_RC_ACT", -1))
    reply = gcs.recv("PARAM_VALUE", 2.0)
    assert reply.param_type == M.MAV_PARAM_TYPE_INT32
    wire = struct.unpack("<f", struct.pack("<i", 5))[0]
    echo = gcs.set_param("COM_OBL_RC_ACT", wire, M.MAV_PARAM_TYPE_INT32)
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 5
    assert vehicle.params["COM_OBL_RC_ACT"] == 5.0


# ---------------------------------------------------------------- mission, FTP, streams
def of_mission_type(mission_type: int) -> Callable[[Any], bool]:
    return lambda message: bool(message.mission_type == mission_type)


def test_mission_fence_and_rally_lists_are_empty(shared_fleet: Any) -> None:
    gcs = Gcs(shared_vehicle(shared_fleet, "ardupilot_rover").port)
    try:
        for mission_type in (0, 1, 2):
            gcs.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
            count = gcs.recv("MISSION_COUNT", 2.0, of_mission_type(mission_type))
            assert count.count == 0
    finally:
        gcs.close()


def test_mavftp_requests_are_nacked_so_clients_fall_back(shared_fleet: Any) -> None:
    import struct

    gcs = Gcs(shared_vehicle(shared_fleet, "ardupilot_rover").port)
    try:
        name = b"@PARAM/param.pck"
        header = struct.pack("<HBBBBBBI", 7, 0, 4, len(name), 0, 0, 0, 0)
        payload = list((header + name).ljust(251, b"\0"))
        gcs.send(M.MAVLink_file_transfer_protocol_message(0, 1, 1, payload))
        reply = gcs.recv("FILE_TRANSFER_PROTOCOL", 2.0)
        seq, _, opcode, size, req_opcode, *_ = struct.unpack_from("<HBBBBBBI", bytes(reply.payload))
        assert (seq, opcode, size, req_opcode) == (8, 129, 1, 4)  # NAK of OpenFileRO
        assert reply.payload[12] == 10  # FileNotFound
    finally:
        gcs.close()


@pytest.mark.slow
def test_set_message_interval_and_request_data_stream_change_rates(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_rover")
    stamp = vehicle_clock(vehicle)
    local_position_ned = 32
    # The rate applied is the one the vehicle reports (MESSAGE_INTERVAL); the rate streamed is
    # read from the messages' own stamps (default 10 Hz: 100 ms apart) over a long window.
    # Everything after the ACK was sent after the change.
    assert gcs.command(511, local_position_ned, 20_000).result == M.MAV_RESULT_ACCEPTED
    gcs.command(510, local_position_ned)
    assert gcs.recv("MESSAGE_INTERVAL", 5.0).interval_us == 20_000
    fast = gcs.collect("LOCAL_POSITION_NED", 10.0, until_count=101)  # 2 s at 50 Hz
    assert len(fast) == 101
    assert_streamed_at(fast, interval_ms=20.0, slower_than_ms=100.0)
    gcs.send(M.MAVLink_request_data_stream_message(1, 1, 6, 0, 0))  # POSITION group off
    assert wait_until(lambda: vehicle.schedule.interval_us("GLOBAL_POSITION_INT") == -1, 5.0)
    off_s = time.monotonic()
    # Messages sent before the switch may still wait in the socket; none may be sent after.
    late = [m for m in gcs.collect("GLOBAL_POSITION_INT", 0.5) if stamp(m) >= off_s]
    assert late == []
    gcs.send(M.MAVLink_request_data_stream_message(1, 1, 6, 20, 1))
    assert wait_until(lambda: vehicle.schedule.interval_us("GLOBAL_POSITION_INT") == 50_000, 5.0)
    slow = gcs.collect("GLOBAL_POSITION_INT", 15.0, until_count=41)  # 2 s at 20 Hz
    assert len(slow) == 41
    assert_streamed_at(slow, interval_ms=50.0, slower_than_ms=1000.0 / 3.0)


def assert_streamed_at(messages: list[Any], interval_ms: float, slower_than_ms: float) -> None:
    """The messages' mean spacing on the vehicle's own clock is the interval asked for.

    A vehicle starved of CPU sends late, never early, and over a 2 s window one late pass
    cannot move the mean much: so the mean may not be shorter than the interval (a halved
    interval or a doubled rate fails), and a sustained starvation may stretch it by up to
    half before the test fails; the rate it had before (``slower_than_ms``) stays far out.
    """
    stamps = [m.time_boot_ms for m in messages]
    mean_ms = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
    assert interval_ms * 0.95 <= mean_ms <= min(interval_ms * 1.5, slower_than_ms * 0.6), (
        mean_ms,
        median_interval_ms(messages),
    )


# ---------------------------------------------------------------- modes and arming
def test_mode_change_by_command_and_by_set_mode(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_rover")
    assert gcs.set_mode("ardupilot_rover", "GUIDED").result == M.MAV_RESULT_ACCEPTED
    assert vehicle.mode_name == "GUIDED"
    beat = gcs.recv("HEARTBEAT", 5.0, lambda m: m.custom_mode == 15)
    assert beat.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
    gcs.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert gcs.recv("COMMAND_ACK", 2.0, lambda m: m.command == 11).result == 0
    assert vehicle.mode_name == "HOLD"
    refused = gcs.command(176, 1, 77)
    assert refused.result == M.MAV_RESULT_FAILED
    assert vehicle.mode_name == "HOLD"


def test_arming_refused_in_a_mode_that_forbids_it_with_the_reason(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_copter", initial_mode="RTL")
    ack = gcs.command(400, 1)
    assert ack.result == M.MAV_RESULT_FAILED
    text = gcs.recv("STATUSTEXT", 2.0).text
    assert "RTL mode not armable" in text
    assert not vehicle.armed


@pytest.mark.slow
def test_failing_prearm_check_refuses_arming_unless_forced(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_blimp")
    vehicle.fail_prearm("Battery below minimum")
    assert gcs.command(400, 1).result == M.MAV_RESULT_FAILED
    assert gcs.recv("STATUSTEXT", 2.0).text == "PreArm: Battery below minimum"
    status = gcs.recv("SYS_STATUS", 2.0)
    assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert gcs.command(400, 1, ARM_DISARM_FORCE_MAGIC).result == M.MAV_RESULT_ACCEPTED
    assert vehicle.armed
    beat = gcs.recv("HEARTBEAT", 5.0, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert beat.system_status == M.MAV_STATE_ACTIVE
    assert gcs.command(400, 0).result == M.MAV_RESULT_ACCEPTED
    assert not vehicle.armed


# ---------------------------------------------------------------- velocity and timeouts
@pytest.mark.slow
def test_rover_flies_velocity_only_in_guided_and_stops_after_3s(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_rover")
    gcs.command(400, 1)
    gcs.stream_velocity(1.0, 0.0, VELOCITY_2D_TYPE_MASK, 0.3)
    assert vehicle.position_ned_m[0] == 0.0  # MANUAL: targets dropped silently
    gcs.set_mode("ardupilot_rover", "GUIDED")
    gcs.velocity(0.5, 0.0, VELOCITY_2D_TYPE_MASK & ~(1 << 6))  # acceleration used: dropped
    assert "accel" in gcs.recv("STATUSTEXT", 2.0).text
    gcs.stream_velocity(0.5, -0.5, VELOCITY_2D_TYPE_MASK, 1.0)
    assert wait_until(lambda: vehicle.applied_setpoints, 5.0)
    first = vehicle.applied_setpoints[0]  # the first target flown (the others were dropped)
    # The velocity flown, from two stamped LOCAL_POSITION_NED 1 s apart while the target is
    # live (it stays live 3 s after the last one).
    stamp = vehicle_clock(vehicle)
    a = gcs.recv("LOCAL_POSITION_NED", 5.0, lambda m: stamp(m) > first.applied_s)
    b = gcs.recv("LOCAL_POSITION_NED", 5.0, lambda m: stamp(m) >= stamp(a) + 1.0)
    assert stamp(b) < vehicle.applied_setpoints[-1].received_s + 3.0
    dt_s = (b.time_boot_ms - a.time_boot_ms) / 1000.0
    velocity = ((b.x - a.x) / dt_s, (b.y - a.y) / dt_s)
    assert velocity == pytest.approx((0.5, -0.5), abs=0.025)
    stopped = gcs.recv("STATUSTEXT", 8.0, lambda m: "stopping" in m.text)
    assert stopped.text == "target not received last 3secs, stopping"
    last = vehicle.applied_setpoints[-1]
    assert 2.99 < first_stop_s(gcs, vehicle, last) - last.received_s < 5.0
    assert vehicle.velocity_ned_mps[:2] == (0.0, 0.0)


def test_copter_stops_after_guid_timeout(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_copter", parameters={"GUID_TIMEOUT": 0.5})
    gcs.set_mode("ardupilot_copter", "GUIDED")
    gcs.command(400, 1)
    gcs.stream_velocity(0.4, 0.0, VELOCITY_3D_TYPE_MASK, 0.5)
    assert wait_until(lambda: vehicle.applied_setpoints and vehicle.velocity_ned_mps[0] == 0.0, 5.0)
    last = vehicle.applied_setpoints[-1]
    assert last.north_mps == pytest.approx(0.4)
    assert vehicle.position_ned_m[0] > 0.0  # the stream flew
    # From the last target's arrival to the first telemetry at rest, on the vehicle's clock:
    # past GUID_TIMEOUT (0.5 s), and well short of the 3 s default a vehicle ignoring it uses.
    assert 0.49 < first_stop_s(gcs, vehicle, last) - last.received_s < 2.0
    assert vehicle.mode_name == "GUIDED"


@pytest.mark.slow
def test_px4_offboard_needs_a_fresh_setpoint_and_fails_safe_when_they_stop(fresh: Any) -> None:
    """As PX4's commander (offboardCheck.cpp): OFFBOARD is refused without an offboard
    setpoint received within COM_OF_LOSS_T and accepted right after one (no pre-stream);
    losing the stream for COM_OF_LOSS_T while armed triggers COM_OBL_RC_ACT."""
    vehicle, gcs = fresh("px4", parameters={"COM_OF_LOSS_T": 1.5})
    mask = VELOCITY_3D_TYPE_MASK
    refused = gcs.set_mode("px4", "OFFBOARD")
    assert refused.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Offboard" in gcs.recv("STATUSTEXT", 2.0).text
    gcs.velocity(0.3, 0.0, mask)  # one setpoint, as MAVSDK's offboard.start() sequence
    assert gcs.set_mode("px4", "OFFBOARD").result == M.MAV_RESULT_ACCEPTED
    gcs.velocity(0.3, 0.0, mask)  # a fresh offboard signal for arming, however slow the ACK
    assert gcs.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    gcs.stream_velocity(0.3, 0.0, mask, 0.5)
    assert gcs.recv("STATUSTEXT", 8.0, lambda m: "no offboard signal" in m.text)
    assert wait_until(lambda: vehicle.mode_name == "POSCTL", 5.0)  # COM_OBL_RC_ACT = 0
    last = vehicle.applied_setpoints[-1]
    assert vehicle.position_ned_m[0] > 0.0  # it flew the stream in OFFBOARD
    # Failsafe COM_OF_LOSS_T (1.5 s) after the last setpoint, not at the 1 s default.
    assert 1.49 < first_stop_s(gcs, vehicle, last) - last.received_s < 3.5
    assert vehicle.velocity_ned_mps[:2] == (0.0, 0.0)


def test_blimp_rc_override_only_from_the_gcs_sysid_drives_velocity_mode(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_blimp", parameters={"RC_OVERRIDE_TIME": 0.5})
    gcs.set_mode("ardupilot_blimp", "VELOCITY")
    gcs.command(400, 1)
    gcs.stream_velocity(0.3, 0.0, VELOCITY_3D_TYPE_MASK, 0.2)
    assert vehicle.velocity_ned_mps[0] == 0.0  # no SET_POSITION_TARGET handler on Blimp
    front_full = [1500, 1900, 1500, 1500, 0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF]
    stranger = Gcs(vehicle.port, system_id=42)
    try:
        stranger.send(M.MAVLink_rc_channels_override_message(1, 1, *front_full))
        assert wait_until(lambda: vehicle.rules.rc_override_rejected >= 1, 5.0)
        assert vehicle.velocity_ned_mps[0] == 0.0
        assert vehicle.applied_setpoints == []  # neither the targets nor the stranger flew
    finally:
        stranger.close()
    gcs.send(M.MAVLink_rc_channels_override_message(1, 1, *front_full))
    # Full front stick flies LOIT_MAX_VELX forward (yaw 0: forward is north).
    assert wait_until(lambda: vehicle.applied_setpoints, 5.0)
    flown = vehicle.applied_setpoints[-1]
    assert (flown.north_mps, flown.east_mps) == pytest.approx((0.5, 0.0))
    # The override lapses RC_OVERRIDE_TIME (0.5 s) after it came, not at the 3 s default.
    assert 0.49 < first_stop_s(gcs, vehicle, flown) - flown.received_s < 2.0
    assert vehicle.velocity_ned_mps[0] == 0.0


# ---------------------------------------------------------------- link, peers, signing
def test_every_peer_and_every_udpout_target_is_answered(fresh: Any) -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(3.0)
    try:
        target = f"127.0.0.1:{listener.getsockname()[1]}"
        vehicle, first = fresh("px4", udpout=(target,))
        second = Gcs(vehicle.port, system_id=250)
        try:
            first.recv("HEARTBEAT", 5.0)  # 1 Hz
            second.recv("HEARTBEAT", 5.0)
            frame = listener.recv(65535)  # the target never sent anything
            assert frame[0] == 0xFD
        finally:
            second.close()
    finally:
        listener.close()


@pytest.mark.slow
def test_cut_link_silences_the_vehicle_then_it_resumes(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_rover")
    gcs.recv("HEARTBEAT", 5.0)
    # Long enough that a descheduled test thread still listens inside the silence.
    vehicle.cut_link(4.0)
    gcs.drain()  # sent before the cut
    assert list(gcs.messages(1.0)) == []  # no telemetry at all (10 Hz LOCAL_POSITION_NED)
    with pytest.raises(AssertionError):
        gcs.command(400, 1, timeout_s=0.3)  # commands are lost too, as on a cut radio
    assert wait_until(lambda: not vehicle.link_cut, 10.0)
    assert not vehicle.armed  # the arm command was dropped, not just unanswered
    assert gcs.command(400, 1, timeout_s=5.0).result == M.MAV_RESULT_ACCEPTED
    gcs.recv("HEARTBEAT", 5.0)


KEY = bytes(range(32))


@pytest.mark.slow
def test_signing_rejects_unsigned_and_wrongly_signed_and_answers_signed(fresh: Any) -> None:
    vehicle, _ = fresh("ardupilot_rover", signing_key_hex=KEY.hex())
    unsigned = Gcs(vehicle.port)
    wrong = Gcs(vehicle.port, system_id=254, key=bytes(32))
    signed = Gcs(vehicle.port, system_id=253, key=KEY)
    try:
        for gcs in (unsigned, wrong):
            with pytest.raises(AssertionError):
                gcs.command(400, 1, timeout_s=0.5)
        assert not vehicle.armed
        # Two heartbeats, two commands.
        assert wait_until(lambda: vehicle.rejected_signature_count >= 4, 5.0)
        assert signed.command(400, 1, timeout_s=5.0).result == M.MAV_RESULT_ACCEPTED
        assert vehicle.armed
        assert signed.raw_frames[-1][2] & M.MAVLINK_IFLAG_SIGNED  # replies are signed
    finally:
        for gcs in (unsigned, wrong, signed):
            gcs.close()


def test_vehicles_of_a_fleet_share_one_frame() -> None:
    config = SitlFleetConfig(
        vehicles=(
            SitlVehicleConfig(profile="ardupilot_blimp", system_id=1, start_position_m=(0.0, 0.0)),
            SitlVehicleConfig(profile="ardupilot_blimp", system_id=2, start_position_m=(3.0, 4.0)),
        )
    )
    with SitlFleet(config) as fleet:
        gcs = [Gcs(v.port, target_system=v.system_id) for v in fleet.vehicles]
        try:
            local = [g.recv("LOCAL_POSITION_NED", 2.0) for g in gcs]
            assert (local[1].x - local[0].x, local[1].y - local[0].y) == pytest.approx((3.0, 4.0))
            glob = [g.recv("GLOBAL_POSITION_INT", 2.0) for g in gcs]
            north_m = math.radians((glob[1].lat - glob[0].lat) * 1e-7) * 6_378_100
            east_m = (
                math.radians((glob[1].lon - glob[0].lon) * 1e-7)
                * 6_378_100
                * math.cos(math.radians(glob[0].lat * 1e-7))
            )
            assert (north_m, east_m) == pytest.approx((3.0, 4.0), abs=0.02)
            homes = [g.command(410) and g.recv("HOME_POSITION", 2.0) for g in gcs]
            assert homes[0].latitude == homes[1].latitude
        finally:
            for g in gcs:
                g.close()


def test_blimp_sticks_are_body_frame_and_heading_is_held(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_blimp", start_yaw_rad=math.pi / 2)  # nose east
    gcs.set_mode("ardupilot_blimp", "VELOCITY")
    gcs.command(400, 1)
    right_full = [1900, 1500, 1500, 1500, 0xFFFF, 0xFFFF, 0xFFFF, 0xFFFF]
    gcs.send(M.MAVLink_rc_channels_override_message(1, 1, *right_full))
    # Right of an east-facing blimp is south: LOIT_MAX_VELY (0.5 m/s) towards -north.
    assert wait_until(lambda: vehicle.applied_setpoints, 5.0)
    flown = vehicle.applied_setpoints[-1]
    assert (flown.north_mps, flown.east_mps) == pytest.approx((-0.5, 0.0), abs=1e-9)
    # Attitude after it started flying south: the yaw stick is centred, so heading is held.
    stamp = vehicle_clock(vehicle)
    attitude = gcs.recv("ATTITUDE", 5.0, lambda m: stamp(m) > flown.applied_s + 0.05)
    assert attitude.yaw == pytest.approx(math.pi / 2, abs=1e-6)
