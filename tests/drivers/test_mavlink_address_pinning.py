"""The driver takes MAVLink only from its vehicle's address and system id once the link is up.

Found by an attacker: with signing off, a UDP datagram from a foreign local port carrying
LOCAL_POSITION_NED became the robot's own pose. Here real MAVLink bytes (pymavlink's codec,
the vehicle's system and component ids) are sent from another local port at a driver on a
SITL vehicle: the forged pose never becomes the driver's, the refusals are counted, and the
vehicle's own telemetry keeps flowing.
"""

from __future__ import annotations

import logging
import os
import socket

import pytest

from drivers.mavlink import wire
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.link import LinkState
from drivers.mavlink.link_io import fold_datagram
from drivers.mavlink.profiles import PROFILES
from drivers.mavlink.vehicle_state import VehicleState

FORGED_NORTH_M = 42.0


def _forged_frames(system_id: int, component_id: int = 1) -> bytes:
    """A vehicle HEARTBEAT and a LOCAL_POSITION_NED 42 m north, as the vehicle would send."""
    codec, _sink = wire.new_codec(system_id, component_id)
    heartbeat = codec.heartbeat_encode(10, 3, 0x81, 15, 4).pack(codec)
    position = codec.local_position_ned_encode(1000, FORGED_NORTH_M, 0.0, 0.0, 0, 0, 0)
    return bytes(heartbeat) + bytes(position.pack(codec))


def _forged_pose_seen(driver) -> bool:
    pose = driver.latest_pose()
    return pose is not None and abs(pose.north_m - FORGED_NORTH_M) < 1.0


@pytest.fixture
def attacker():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


def _free_udp_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    return port


def _flood_until_counted(driver, attacker, target, wait_for, minimum: int = 20) -> None:
    frames = _forged_frames(system_id=1)

    def sent_and_counted() -> bool:
        attacker.sendto(frames, target)
        assert not _forged_pose_seen(driver), "a forged LOCAL_POSITION_NED became the pose"
        return driver.health().foreign_address_rejected >= minimum

    wait_for(
        sent_and_counted,
        5.0,
        "forged datagrams counted",
        last_seen=lambda: driver.health().foreign_address_rejected,
    )


def _vehicle_data_still_flows(driver, wait_for) -> None:
    first = driver.telemetry.local_position
    assert first is not None
    wait_for(
        lambda: driver.telemetry.local_position.received_s > first.received_s,
        2.0,
        "the vehicle's LOCAL_POSITION_NED after the attack",
    )
    assert driver.link_state is LinkState.CONNECTED
    assert not _forged_pose_seen(driver)
    assert driver.io_errors == 0


def test_udpout_driver_drops_a_forged_pose_from_another_port(
    sitl, make_config, open_driver, attacker, wait_for
):
    vehicle = sitl("ardupilot_rover")
    driver = open_driver(make_config(vehicle, message_rates_hz={}))
    # The vehicle knows where the driver listens: it answers every peer that sent to it.
    (driver_address,) = vehicle.peers
    _flood_until_counted(driver, attacker, driver_address, wait_for)
    _vehicle_data_still_flows(driver, wait_for)


def test_udpin_driver_pins_the_vehicle_at_its_first_heartbeat(
    sitl, make_config, open_driver, attacker, wait_for
):
    port = _free_udp_port()
    vehicle = sitl("ardupilot_rover", udpout=(f"127.0.0.1:{port}",))
    driver = open_driver(
        make_config(vehicle, connection=f"udpin:127.0.0.1:{port}", message_rates_hz={})
    )
    _flood_until_counted(driver, attacker, ("127.0.0.1", port), wait_for)
    _vehicle_data_still_flows(driver, wait_for)


def _vehicle_state() -> VehicleState:
    profile = PROFILES["ardupilot_rover"]
    return VehicleState(
        profile,
        CommandTracker(lambda: 0.0),
        logging.getLogger("test"),
        connection="test",
        target_system=None,
        target_component=1,
        loss_heartbeats=3,
    )


def test_frames_from_another_system_id_are_refused_and_counted():
    state = _vehicle_state()
    codec, _sink = wire.new_codec(1, 1)
    parse = codec.parse_buffer
    heartbeat = bytes(codec.heartbeat_encode(10, 3, 0x81, 15, 4).pack(codec))
    assert fold_datagram(parse, state, heartbeat, 1.0, logging.getLogger("test"))
    assert state.target_system == 1
    impostor = _forged_frames(system_id=2)
    assert not fold_datagram(parse, state, impostor, 1.1, logging.getLogger("test"))
    assert state.counts["foreign_system"] == 2  # its heartbeat and its position
    assert state.telemetry.local_position is None
    assert state.telemetry.heartbeat is not None
    assert state.telemetry.heartbeat.system_id == 1


@pytest.fixture
def descriptors_past_1024():
    """Enough open descriptors that the driver's socket gets a number of 1024 or more (as in
    a process hosting several agents with their Zenoh links)."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if min(soft, hard) < 1200:
        pytest.skip(f"the open-file limit ({soft}) is below 1200")
    taken = []
    with open("/dev/null", "rb") as null:
        while not taken or taken[-1] < 1030:
            taken.append(os.dup(null.fileno()))
    yield
    for descriptor in taken:
        os.close(descriptor)


def test_the_link_works_on_a_socket_numbered_past_1024(
    sitl, make_config, open_driver, descriptors_past_1024, wait_for
):
    # select() raised "filedescriptor out of range" there: the link reopened in a loop and
    # the agent never saw a heartbeat (found with 10 agents in one SITL process).
    vehicle = sitl("ardupilot_rover")
    driver = open_driver(make_config(vehicle, message_rates_hz={}))
    assert driver.link_state is LinkState.CONNECTED
    wait_for(
        lambda: driver.telemetry.local_position is not None,
        5.0,
        "the vehicle's LOCAL_POSITION_NED",
    )
    assert driver.io_errors == 0
