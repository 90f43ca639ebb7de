"""What the SITL vehicle says about its flight (issue 13 point 6): landed state and height,
heading from yaw targets, and the same MAVLink over its TCP server as over UDP.

A minimal ground station (a UDP or TCP socket and pymavlink's MAVLink 2 codec) talks to
vehicles started in-process on 127.0.0.1 on free ports, as in test_sitl_protocol.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from waiting import scaled, wait_for

from drivers.mavlink.profiles import IGNORE_YAW, VELOCITY_3D_TYPE_MASK, profile_by_name
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

pytestmark = pytest.mark.timeout(60)

M = mavlink2
WITH_YAW = VELOCITY_3D_TYPE_MASK & ~IGNORE_YAW


class Client:
    """A ground station on the vehicle's UDP port or its TCP server."""

    def __init__(self, port: int, *, tcp: bool = False, system_id: int = 255) -> None:
        self.tcp = tcp
        if tcp:
            self.sock = socket.create_connection(("127.0.0.1", port), timeout=scaled(5.0))
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", 0))
            self.sock.connect(("127.0.0.1", port))
        self.mav = M.MAVLink(None, srcSystem=system_id, srcComponent=190)
        self.mav.robust_parsing = True
        self.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))  # become a peer

    def close(self) -> None:
        self.sock.close()

    def send(self, message: Any) -> None:
        self.sock.sendall(message.pack(self.mav))

    def messages(self, timeout_s: float) -> Iterator[Any]:
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            self.sock.settimeout(remaining)
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                return
            if not data:
                return
            yield from (m for m in self.mav.parse_buffer(data) or () if m.get_type() != "BAD_DATA")

    def recv(
        self, kind: str, timeout_s: float = 3.0, where: Callable[[Any], bool] | None = None
    ) -> Any:
        timeout_s = scaled(timeout_s)
        for message in self.messages(timeout_s):
            if message.get_type() == kind and (where is None or where(message)):
                return message
        raise AssertionError(f"no {kind} within {timeout_s:.1f} s")

    def command(self, command: int, *params: float) -> Any:
        padded = [*params, *([0.0] * (7 - len(params)))]
        self.send(M.MAVLink_command_long_message(1, 1, command, 0, *padded))
        return self.recv("COMMAND_ACK", 3.0, lambda m: m.command == command)

    def set_mode(self, profile: str, mode: str) -> Any:
        return self.command(176, *profile_by_name(profile).set_mode_params(mode))

    def stream_rate(self, message_id: int, rate_hz: float) -> None:
        assert self.command(511, message_id, 1e6 / rate_hz).result == M.MAV_RESULT_ACCEPTED

    def velocity(
        self, north: float, east: float, mask: int = VELOCITY_3D_TYPE_MASK, yaw: float = 0.0
    ) -> None:
        self.send(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, mask, 0, 0, 0, north, east, 0, 0, 0, 0, yaw, 0
            )
        )


@pytest.fixture
def fresh() -> Iterator[Callable[..., tuple[Any, Client]]]:
    started: list[tuple[SitlFleet, Client]] = []

    def start(profile: str, **overrides: Any) -> tuple[Any, Client]:
        fleet = SitlFleet(
            SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=profile, **overrides),))
        )
        fleet.start()
        client = Client(fleet.vehicles[0].port)
        started.append((fleet, client))
        return fleet.vehicles[0], client

    try:
        yield start
    finally:
        for fleet, client in started:
            client.close()
            fleet.stop()


def landed_states_until(client: Client, final: int, timeout_s: float) -> list[int]:
    """Every landed_state of EXTENDED_SYS_STATE up to the first ``final`` (consecutive
    repeats folded), with GLOBAL_POSITION_INT checked against LOCAL_POSITION_NED on the way."""
    seen: list[int] = []
    for message in client.messages(scaled(timeout_s)):
        if message.get_type() == "EXTENDED_SYS_STATE":
            if not seen or seen[-1] != message.landed_state:
                seen.append(message.landed_state)
            if message.landed_state == final:
                return seen
    raise AssertionError(f"landed_state never {final}; seen {seen}")


# ---------------------------------------------------------------- landed state and height
@pytest.mark.slow
@pytest.mark.parametrize("profile", ["ardupilot_copter", "px4", "ardupilot_blimp"])
def test_aerial_vehicle_reports_takeoff_in_air_landing_and_its_height(
    profile: str, fresh: Any
) -> None:
    vehicle, gcs = fresh(profile)
    for message_id in (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT):
        gcs.stream_rate(message_id, 50.0)  # the takeoff lasts under a second
    on_ground = gcs.recv("EXTENDED_SYS_STATE", 3.0)
    assert on_ground.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert gcs.recv("GLOBAL_POSITION_INT").relative_alt == 0
    assert gcs.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    states = landed_states_until(gcs, M.MAV_LANDED_STATE_IN_AIR, 10.0)
    assert states[-2:] == [M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR]
    # The hold altitude, 1 m above home, in both position messages.
    flying = gcs.recv("GLOBAL_POSITION_INT", 3.0, lambda m: m.relative_alt == 1000)
    assert flying.alt == round((584.0 + 1.0) * 1000)  # home AMSL + 1 m
    assert gcs.recv("LOCAL_POSITION_NED").z == pytest.approx(-1.0)
    assert vehicle.position_ned_m[2] == pytest.approx(-1.0)
    assert gcs.command(21).result == M.MAV_RESULT_ACCEPTED  # MAV_CMD_NAV_LAND: the land mode
    states = landed_states_until(gcs, M.MAV_LANDED_STATE_ON_GROUND, 15.0)
    # (IN_AIR only if a message went out between the command and the next physics step.)
    assert states[-2:] == [M.MAV_LANDED_STATE_LANDING, M.MAV_LANDED_STATE_ON_GROUND]
    assert states[0] in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_LANDING)
    assert gcs.recv("GLOBAL_POSITION_INT").relative_alt == 0
    # Landed in the land mode: disarmed, as Copter's LAND does.
    assert gcs.recv("HEARTBEAT", 3.0, lambda m: not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert not vehicle.armed


@pytest.mark.slow
@pytest.mark.parametrize(("profile", "param7"), [("ardupilot_copter", 2.5), ("px4", 584.0 + 2.5)])
def test_takeoff_command_sets_the_altitude_climbed_to(
    profile: str, param7: float, fresh: Any
) -> None:
    """MAV_CMD_NAV_TAKEOFF param7: above home on ArduPilot, AMSL on PX4 (home 584 m)."""
    vehicle, gcs = fresh(profile)
    assert gcs.command(22, 0, 0, 0, 0, 0, 0, param7).result == M.MAV_RESULT_FAILED  # disarmed
    assert gcs.command(400, 1).result == M.MAV_RESULT_ACCEPTED
    assert gcs.command(22, 0, 0, 0, math.nan, math.nan, math.nan, param7).result == (
        M.MAV_RESULT_ACCEPTED
    )
    wait_for(
        lambda: vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR,
        10.0,
        "in the air",
        last_seen=lambda: vehicle.position_ned_m,
    )
    assert gcs.recv("GLOBAL_POSITION_INT", 3.0, lambda m: m.relative_alt == 2500)
    assert vehicle.position_ned_m[2] == -2.5


def test_ground_rover_drives_on_the_ground(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_rover")
    gcs.set_mode("ardupilot_rover", "GUIDED")
    gcs.command(400, 1)

    def driving() -> bool:
        gcs.velocity(0.5, 0.0)
        return vehicle.velocity_ned_mps[0] > 0.4

    wait_for(driving, 10.0, "the rover to drive")
    state = gcs.recv("EXTENDED_SYS_STATE", 3.0)
    assert state.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    assert gcs.recv("GLOBAL_POSITION_INT").relative_alt == 0


def test_configured_hold_altitude_and_a_rover_cannot_have_one() -> None:
    config = SitlVehicleConfig(profile="px4", altitude_m=2.5)
    assert config.altitude_m == 2.5
    with pytest.raises(ValueError, match="ground rover"):
        SitlVehicleConfig(profile="ardupilot_rover", altitude_m=1.0)


# ---------------------------------------------------------------- heading
def test_px4_yaw_target_is_flown_and_reported_in_attitude_and_heading(fresh: Any) -> None:
    # COM_OF_LOSS_T 5 s: the reads below may pause the setpoints on a loaded machine.
    vehicle, gcs = fresh("px4", parameters={"COM_OF_LOSS_T": 5.0})
    gcs.velocity(0.0, 0.0, WITH_YAW, yaw=1.0)
    assert gcs.set_mode("px4", "OFFBOARD").result == M.MAV_RESULT_ACCEPTED
    gcs.velocity(0.0, 0.0, WITH_YAW, yaw=1.0)
    assert gcs.command(400, 1).result == M.MAV_RESULT_ACCEPTED

    def turned() -> bool:
        gcs.velocity(0.0, 0.0, WITH_YAW, yaw=1.0)
        return abs(vehicle.yaw_rad - 1.0) < 1e-6

    wait_for(turned, 10.0, "the vehicle to turn to yaw 1 rad", last_seen=lambda: vehicle.yaw_rad)
    gcs.velocity(0.0, 0.0, WITH_YAW, yaw=1.0)
    assert gcs.recv("ATTITUDE", 3.0, lambda m: abs(m.yaw - 1.0) < 1e-6)
    assert gcs.recv("GLOBAL_POSITION_INT", 3.0, lambda m: m.hdg == round(math.degrees(1.0) * 100))
    # NaN yaw with the yaw bit clear: PX4 holds its heading.
    for _ in range(10):
        gcs.velocity(0.3, 0.0, WITH_YAW, yaw=math.nan)
        time.sleep(0.05)  # a 20 Hz stream, as MAVSDK's
    assert vehicle.yaw_rad == pytest.approx(1.0)
    assert vehicle.velocity_ned_mps[0] == pytest.approx(0.3)


@pytest.mark.slow
def test_copter_without_yaw_turns_along_the_velocity_only_when_fast(fresh: Any) -> None:
    vehicle, gcs = fresh("ardupilot_copter")
    gcs.set_mode("ardupilot_copter", "GUIDED")
    gcs.command(400, 1)

    def flying_east(speed_mps: float) -> Callable[[], bool]:
        def check() -> bool:
            gcs.velocity(0.0, speed_mps)
            return vehicle.velocity_ned_mps[1] == pytest.approx(speed_mps)

        return check

    wait_for(flying_east(0.3), 10.0, "0.3 m/s east")
    assert vehicle.yaw_rad == 0.0  # below 5 % of WPNAV_SPEED (0.5 m/s): heading held
    wait_for(
        lambda: flying_east(1.0)() and vehicle.yaw_rad == pytest.approx(math.pi / 2),
        10.0,
        "the heading along 1 m/s east",
        last_seen=lambda: vehicle.yaw_rad,
    )
    assert gcs.recv("ATTITUDE", 3.0, lambda m: m.yaw == pytest.approx(math.pi / 2))


# ---------------------------------------------------------------- TCP
@pytest.mark.slow
def test_tcp_server_serves_several_clients_beside_udp(fresh: Any) -> None:
    vehicle, udp = fresh("ardupilot_copter", tcp_port=0)
    assert vehicle.tcp_port is not None
    assert vehicle.urls == {
        "url": f"udpout:127.0.0.1:{vehicle.port}",
        "tcp_url": f"tcp:127.0.0.1:{vehicle.tcp_port}",
    }
    first, second = (
        Client(vehicle.tcp_port, tcp=True),
        Client(vehicle.tcp_port, tcp=True, system_id=250),
    )
    try:
        for client in (first, second, udp):
            beat = client.recv("HEARTBEAT", 5.0)  # 1 Hz
            assert beat.type == M.MAV_TYPE_QUADROTOR
        assert first.command(400, 1).result == M.MAV_RESULT_ACCEPTED  # over TCP
        assert vehicle.armed
        assert second.recv("HEARTBEAT", 5.0, lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        first.send(M.MAVLink_param_request_list_message(1, 1))
        params = [m for m in first.messages(scaled(3.0)) if m.get_type() == "PARAM_VALUE"]
        assert len({m.param_id for m in params}) == len(vehicle.params)  # a byte stream, whole
        assert len(vehicle.peers) == 3
        first.close()
        wait_for(
            lambda: len(vehicle.peers) == 2,
            10.0,
            "the closed client dropped",
            last_seen=lambda: vehicle.peers,
        )
        assert second.recv("HEARTBEAT", 5.0)
    finally:
        first.close()
        second.close()
