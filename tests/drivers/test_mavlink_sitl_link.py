"""The driver's link against the SITL vehicle: loss and restoration, TCP reconnection, signing.

Every vehicle and relay is on 127.0.0.1 with free ports, started and stopped by fixtures.
"""

from __future__ import annotations

import random
import re
import socket
import time
from typing import TYPE_CHECKING

import pytest
from sitl_motion import model_options, moving, speed

from drivers.mavlink.driver import MavlinkDriver
from drivers.mavlink.errors import CommandTimeoutError, HeartbeatTimeoutError
from drivers.mavlink.link import LinkState
from drivers.mavlink.profiles import PROFILES

if TYPE_CHECKING:
    from drivers.mavlink.transport import Transport

MAVLINK_PROFILES = tuple(PROFILES)
CUT_S = 4.5
"""The link cut: longer than the three missed heartbeats that declare it lost."""
KEY_HEX = "5a" * 32
OTHER_KEY_HEX = "a5" * 32


def test_silent_peer_is_a_heartbeat_timeout_naming_the_connection(sitl, make_config):
    vehicle = sitl("ardupilot_rover")
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # a port that is open but never answers
    try:
        connection = f"udpout:127.0.0.1:{silent.getsockname()[1]}"
        config = make_config(vehicle, connection=connection, timeouts={"heartbeat_wait_s": 0.5})
        started = time.monotonic()
        with pytest.raises(HeartbeatTimeoutError) as caught:
            MavlinkDriver(config).open()
        assert caught.value.connection == connection
        assert connection in str(caught.value)
        assert "nothing received" in str(caught.value)
        # heartbeat_wait_s honoured: well short of make_config's 5 s, with room for a slow
        # thread start and join on a loaded machine.
        assert time.monotonic() - started < 4.0
    finally:
        silent.close()


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_link_cut_is_detected_within_three_heartbeats_and_restored(
    profile, sitl, open_driver, make_config, wait_for
):
    vehicle = sitl(profile, **model_options(profile))
    driver = open_driver(make_config(vehicle, arm=True))
    driver.take_control()
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving")

    vehicle.cut_link(CUT_S)
    cut_s = time.monotonic()
    while driver.link_state is LinkState.CONNECTED:
        driver.send_velocity(0.2, 0.0)  # the agent keeps commanding through the outage
        # Declared once 3 heartbeat intervals pass in silence, 2..3 s after the cut: it must
        # be while the link is still cut, before the vehicle's heartbeats come back.
        assert time.monotonic() - cut_s < CUT_S - 0.1, "loss not detected during the cut"
        time.sleep(0.02)
    health = driver.health()  # one snapshot: the LOST state lasts only until the cut ends
    # Never declared early: three intervals of silence on the driver's own clock, timed
    # from the last heartbeat it received (however late before the cut that was).
    assert health.heartbeat_age_s >= 3.0
    assert (health.state, health.losses, health.in_control) == (LinkState.LOST, 1, False)

    wait_for(lambda: driver.link_state is LinkState.CONNECTED, 10.0, "the link restored")
    health = driver.health()
    assert (health.losses, health.reconnections) == (1, 1)
    # The vehicle stopped on its own timeout, and a velocity from before the outage is
    # not resumed: only a new command moves it.
    assert speed(vehicle) < 0.01
    if not driver.in_control:  # PX4 left OFFBOARD after COM_OF_LOSS_T
        driver.take_control()
    wait_for(moving(driver, vehicle, 0.0, 0.2), 5.0, "the vehicle moving after restoration")


@pytest.mark.slow
def test_tcp_stream_broken_is_reopened_and_the_vehicle_heard_again(
    sitl, tcp_relay, open_driver, make_config, wait_for
):
    vehicle = sitl("ardupilot_copter")
    relay = tcp_relay(vehicle)
    driver = open_driver(
        make_config(
            vehicle,
            connection=f"tcp:127.0.0.1:{relay.port}",
            arm=True,
            timeouts={"reconnect_interval_s": 0.2},
        )
    )
    driver.take_control()
    relay.break_connection()
    # The loss is counted rather than its state watched: LOST lasts only until the reopened
    # stream brings a heartbeat (0.2..1.2 s), which a slow poll could miss entirely.
    wait_for(lambda: driver.health().losses >= 1, 5.0, "EOF seen as a loss")
    wait_for(lambda: driver.link_state is LinkState.CONNECTED, 10.0, "the TCP link reopened")
    health = driver.health()
    assert health.transport_reopens >= 1
    assert relay.connections >= 2
    assert driver.in_control  # GUIDED survived the short outage
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving over the new stream")


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_signed_link_with_the_same_key_is_accepted(
    profile, sitl, open_driver, make_config, wait_for
):
    vehicle = sitl(profile, signing_key_hex=KEY_HEX, **model_options(profile))
    driver = open_driver(make_config(vehicle, arm=True, signing={"key_hex": KEY_HEX}))
    driver.take_control()
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving on a signed link")
    health = driver.health()
    assert (health.unsigned_rejected, health.bad_signature_rejected) == (0, 0)
    assert vehicle.rejected_signature_count == 0


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_wrongly_signed_vehicle_is_rejected_and_counted(profile, sitl, make_config):
    vehicle = sitl(profile, signing_key_hex=OTHER_KEY_HEX)
    config = make_config(vehicle, signing={"key_hex": KEY_HEX}, timeouts={"heartbeat_wait_s": 1.5})
    with pytest.raises(HeartbeatTimeoutError, match="wrongly signed frames rejected"):
        MavlinkDriver(config).open()
    assert vehicle.rejected_signature_count > 0  # and it rejected ours


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_unsigned_vehicle_is_rejected_when_signing_is_required(profile, sitl, make_config):
    vehicle = sitl(profile)
    config = make_config(vehicle, signing={"key_hex": KEY_HEX}, timeouts={"heartbeat_wait_s": 1.5})
    with pytest.raises(HeartbeatTimeoutError, match="unsigned") as caught:
        MavlinkDriver(config).open()
    # The count itself, not the text "0 unsigned" (which "50 unsigned" also contains).
    rejected = re.search(r"(\d+) unsigned", str(caught.value))
    assert rejected is not None, str(caught.value)
    assert int(rejected.group(1)) > 0


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_unsigned_driver_cannot_command_a_signing_vehicle(profile, sitl, open_driver, make_config):
    vehicle = sitl(profile, signing_key_hex=KEY_HEX)
    # Without a key pymavlink accepts signed frames, so the driver hears the vehicle...
    driver = open_driver(
        make_config(vehicle, timeouts={"command_ack_s": 0.3, "command_attempts": 1})
    )
    # ...but the vehicle drops every unsigned command.
    with pytest.raises(CommandTimeoutError):
        driver.set_mode(PROFILES[profile].hold_mode)
    assert vehicle.rejected_signature_count > 0


class NoisyTransport:
    """A real transport whose reads suffer line noise (a marginal radio): stray bytes between
    frames, and flipped bits inside frames."""

    def __init__(self, inner: Transport) -> None:
        self.inner = inner
        # One read in ten hit, at random: a heartbeat is lost one time in ten, never three
        # in a row in practice (10^-3), so the link must stay up.
        self.rng = random.Random(7)

    def fileno(self) -> int:
        return self.inner.fileno()

    def read(self) -> bytes:
        data = self.inner.read()
        if data and self.rng.random() < 0.1:
            if self.rng.random() < 0.5:
                return b"\x00\x13\x37\x42" + data  # noise before the frame: skipped
            corrupt = bytearray(data)
            corrupt[len(corrupt) // 2] ^= 0x5A  # a flipped byte: the CRC rejects the frame
            return bytes(corrupt)
        return data

    def write(self, frame: bytes) -> None:
        self.inner.write(frame)

    def close(self) -> None:
        self.inner.close()


@pytest.mark.slow
def test_line_noise_is_counted_and_the_link_stays_up(sitl, make_config, wait_for):
    from drivers.mavlink.transport import open_transport

    vehicle = sitl("ardupilot_copter")
    config = make_config(vehicle, arm=True)
    with MavlinkDriver(
        config, transport_factory=lambda spec, t: NoisyTransport(open_transport(spec, t))
    ) as driver:
        driver.take_control()
        wait_for(moving(driver, vehicle), 5.0, "the vehicle moving through the noise")
        wait_for(lambda: driver.health().malformed_frames > 5, 10.0, "malformed frames counted")
        assert driver.link_state is LinkState.CONNECTED
        assert driver.io_errors == 0
