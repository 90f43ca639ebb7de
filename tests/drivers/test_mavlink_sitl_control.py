"""The driver against the SITL vehicle, every profile: connect, mode, arming, velocity, stops.

Each test starts its own vehicle on 127.0.0.1 (free port) and its own driver; both are
stopped by fixtures. Positions are checked against the vehicle model's prediction from the
commanded velocity, using the pose the driver reports.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest
from sitl_motion import model_options, moving, speed

from drivers.mavlink.driver import SystemClock
from drivers.mavlink.errors import (
    BridgeMismatchError,
    CommandRefusedError,
    ProfileMismatchError,
)
from drivers.mavlink.link import LinkState
from drivers.mavlink.profiles import PROFILES
from sim_hil.vehicles import BlimpVehicles

if TYPE_CHECKING:
    from drivers.mavlink.telemetry import LocalPositionNed
    from drivers.mavlink.transport import Transport
    from sim_hil.sitl_vehicle.vehicle import AppliedSetpoint

MAVLINK_PROFILES = tuple(PROFILES)


def _flown_speed(applied: AppliedSetpoint) -> float:
    return math.hypot(applied.north_mps, applied.east_mps)


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_connects_and_reads_telemetry(profile, sitl, open_driver, make_config, wait_for):
    vehicle = sitl(profile, start_position_m=(3.0, -2.0))
    driver = open_driver(make_config(vehicle))
    assert driver.link_state is LinkState.CONNECTED
    assert 0.0 <= driver.heartbeat_age_s < 3.0  # fresh: younger than the 3 s loss threshold
    assert driver.telemetry.heartbeat.mode_name == vehicle.mode_name
    pose = wait_for(driver.latest_pose, 5.0, "a pose")
    assert (pose.north_m, pose.east_m) == pytest.approx((3.0, -2.0), abs=1e-3)

    def position_rate_hz() -> float:
        return driver.health().message_rates_hz.get("LOCAL_POSITION_NED", 0.0)

    # The rate window is 2 s: once it has filled, the vehicle's 10 Hz shows. The band allows
    # a stalled vehicle loop (a few catch-up messages, or some skipped) and bunched receipt
    # at the window's edges; a halved or doubled rate still falls outside it.
    assert wait_for(lambda: position_rate_hz() >= 6.0, 10.0, "LOCAL_POSITION_NED at 10 Hz")
    assert position_rate_hz() <= 13.0


def test_gps_pose_about_the_shared_origin_agrees_with_local_ned(
    sitl, open_driver, make_config, wait_for
):
    vehicle = sitl("ardupilot_rover", start_position_m=(12.0, -7.5))
    home = {"latitude_deg": -35.363262, "longitude_deg": 149.165237}  # the fleet's default
    driver = open_driver(
        make_config(vehicle, pose={"source": "global_position_int", "origin": home})
    )
    pose = wait_for(driver.latest_pose, 5.0, "a GPS pose")
    # GLOBAL_POSITION_INT carries 1e-7 degree (about 1 cm) resolution.
    assert (pose.north_m, pose.east_m) == pytest.approx((12.0, -7.5), abs=0.03)


@pytest.mark.slow
def test_wrong_profile_is_refused_at_connect(sitl, open_driver, make_config):
    vehicle = sitl("ardupilot_copter")
    with pytest.raises(ProfileMismatchError, match="MAV_TYPE"):
        open_driver(make_config(vehicle, profile="ardupilot_rover"))
    px4 = sitl("px4")
    with pytest.raises(ProfileMismatchError, match="MAV_AUTOPILOT"):
        open_driver(make_config(px4, profile="ardupilot_copter"))


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_take_control_sets_the_velocity_mode_and_arms_only_when_asked(
    profile, sitl, open_driver, make_config
):
    velocity_mode = PROFILES[profile].velocity_mode
    vehicle = sitl(profile)
    driver = open_driver(make_config(vehicle, arm=False))
    driver.take_control()
    assert (vehicle.mode_name, vehicle.armed) == (velocity_mode, False)
    driver.arm()
    assert vehicle.armed
    assert driver.telemetry.heartbeat.armed
    assert driver.in_control


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_streamed_velocity_moves_the_vehicle_as_the_integrator_predicts(
    profile, sitl, open_driver, make_config, wait_for
):
    vehicle = sitl(profile, **model_options(profile))
    # The stale watchdog (tested below) off: a test-thread stall between two sends must not
    # zero the stream in the middle of the measurement.
    driver = open_driver(make_config(vehicle, arm=True, timeouts={"setpoint_stale_s": 30.0}))
    driver.take_control()
    start = wait_for(driver.latest_pose, 5.0, "a pose")
    command = (0.2, -0.1)
    commanded_s = time.monotonic()
    samples = []  # LOCAL_POSITION_NED as reported, each stamped with the vehicle's boot time
    while time.monotonic() - commanded_s < 2.0:
        driver.send_velocity(*command)
        samples.append(driver.telemetry.local_position)
        time.sleep(0.05)
    pose = driver.latest_pose()
    # Whole run on the driver's clock: the displacement is the integrated setpoint, within
    # one stream interval (50 ms, Blimp override 100 ms), a physics step and the delays of
    # the first command and the last report on a loaded machine (0.12 m: 0.6 s at 0.2 m/s).
    # The exact check is the steady state below, on the vehicle's own clock.
    expected = np.array(command) * (pose.timestamp_s - commanded_s)
    moved = np.array([pose.north_m - start.north_m, pose.east_m - start.east_m])
    assert moved == pytest.approx(expected, abs=0.12)
    assert (pose.vn_mps, pose.ve_mps) == pytest.approx(command, abs=0.01)
    # Steady state on the vehicle's own clock (time_boot_ms), free of any link delay:
    # dr/dt = u to the millimetre from 1 s in to the end of the run.
    first = next(s for s in samples if s.received_s >= commanded_s + 1.0)

    def steady_end() -> LocalPositionNed | None:
        # Streaming on until the reports span half a second of the vehicle's clock, however
        # slowly the loop above ran.
        driver.send_velocity(*command)
        last = driver.telemetry.local_position
        return last if last.time_boot_s - first.time_boot_s > 0.5 else None

    last = wait_for(steady_end, 5.0, "half a second of steady-state reports")
    dt_s = last.time_boot_s - first.time_boot_s
    steady = np.array([last.north_m - first.north_m, last.east_m - first.east_m])
    assert steady == pytest.approx(np.array(command) * dt_s, abs=0.003)


@pytest.mark.slow
def test_blimp_body_frame_bridge_flies_the_blimp_model_as_predicted(
    sitl, open_driver, make_config, wait_for
):
    model = {"kind": "blimp", "time_constant_s": 1.0, "max_speed_mps": 0.3, "max_accel_mps2": 0.5}
    vehicle = sitl("ardupilot_blimp", model=model, start_yaw_rad=0.7)
    # The stale watchdog off, as above: a stall between sends must not zero the sticks.
    driver = open_driver(make_config(vehicle, arm=True, timeouts={"setpoint_stale_s": 30.0}))
    driver.take_control()
    wait_for(lambda: driver.telemetry.attitude, 5.0, "attitude (yaw for body-frame sticks)")
    start = wait_for(driver.latest_pose, 5.0, "a pose")
    command = (0.15, 0.1)
    commanded_s = time.monotonic()
    while time.monotonic() - commanded_s < 2.5:
        driver.send_velocity(*command)
        time.sleep(0.05)
    pose = driver.latest_pose()
    prediction = BlimpVehicles(
        np.array([[0.0, 0.0]]), time_constant_s=1.0, max_speed_mps=0.3, max_accel_mps2=0.5
    )
    for _ in range(round((pose.timestamp_s - commanded_s) / 0.01)):
        prediction.step(np.array([command]), 0.01)
    moved = np.array([pose.north_m - start.north_m, pose.east_m - start.east_m])
    # Allowance: the override is sent at 10 Hz (up to 0.1 s late), quantised to 1 µs, and
    # the first override and the last report may be late on a loaded machine. Sticks in
    # the wrong frame (the 0.7 rad yaw ignored) are off by 0.16 m north or 0.19 m east.
    assert moved == pytest.approx(prediction.positions_m[0], abs=0.08)
    assert (pose.vn_mps, pose.ve_mps) == pytest.approx(prediction.velocities_mps[0], abs=0.02)


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_hold_and_a_silent_agent_both_stop_the_vehicle(
    profile, sitl, open_driver, make_config, wait_for
):
    velocity_mode = PROFILES[profile].velocity_mode
    vehicle = sitl(profile, **model_options(profile))
    driver = open_driver(make_config(vehicle, arm=True, timeouts={"setpoint_stale_s": 0.5}))
    driver.take_control()
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving")
    driver.hold()
    wait_for(lambda: speed(vehicle) < 0.01, 5.0, "the vehicle stopped by hold()")
    assert vehicle.mode_name == velocity_mode

    sent_s: list[float] = []
    wait_for(moving(driver, vehicle, sent_s=sent_s), 5.0, "the vehicle moving again")
    last_command_s = sent_s[-1]  # the agent is silent from here on
    wait_for(lambda: speed(vehicle) < 0.01, 5.0, "the vehicle stopped by the stale watchdog")
    # The stop is the driver's zero setpoint, timed by the vehicle's receipt of it: the first
    # zero after the last moving setpoint. Not before the command is 0.5 s old; well within
    # the vehicles' own 3 s timeouts. PX4's 1 s offboard loss would stop it too, but by
    # leaving OFFBOARD: the zero stream keeps the velocity mode.
    applied = vehicle.applied_setpoints
    last_moving = max(i for i, a in enumerate(applied) if _flown_speed(a) > 0.15)
    stop = next((a for a in applied[last_moving + 1 :] if _flown_speed(a) < 0.01), None)
    assert stop is not None, "no zero setpoint reached the vehicle: not the driver's watchdog"
    assert 0.5 <= stop.received_s - last_command_s < 2.5
    assert vehicle.mode_name == velocity_mode


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_vehicle_stops_within_its_own_timeout_when_setpoints_stop(
    profile, sitl, open_driver, make_config, wait_for
):
    timeout_s = PROFILES[profile].setpoint_timeout.default_s
    vehicle = sitl(profile, **model_options(profile))
    driver = open_driver(
        make_config(vehicle, arm=True, hold_on_close=False, timeouts={"setpoint_stale_s": 30.0})
    )
    driver.take_control()
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving")
    driver.close()  # the stream stops dead: no hold, no mode change, no override release
    wait_for(lambda: speed(vehicle) < 0.01, timeout_s + 5.0, "the vehicle's own timeout")
    stopped_after_s = time.monotonic() - vehicle.applied_setpoints[-1].received_s
    # Timed from the last setpoint the vehicle received (its own stamp, so a slow close()
    # does not count): not before its timeout (less a 10 ms physics step), and within it
    # plus scheduling slack.
    assert timeout_s - 0.02 <= stopped_after_s < timeout_s + 2.0


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_refused_arming_is_reported_with_the_vehicles_reason(
    profile, sitl, open_driver, make_config
):
    vehicle = sitl(profile)
    vehicle.fail_prearm("Battery 1 below minimum voltage")
    driver = open_driver(make_config(vehicle, arm=True))
    with pytest.raises(CommandRefusedError) as caught:
        driver.take_control()
    error = caught.value
    assert error.command == "ARM"
    assert error.result_name in (
        "MAV_RESULT_FAILED",
        "MAV_RESULT_DENIED",
        "MAV_RESULT_TEMPORARILY_REJECTED",
    )
    assert any("Battery 1 below minimum voltage" in line for line in error.reason)
    assert not vehicle.armed
    assert not driver.in_control


@pytest.mark.slow
def test_px4_refuses_offboard_without_the_pre_stream(sitl, open_driver, make_config):
    vehicle = sitl("px4")
    driver = open_driver(make_config(vehicle))
    with pytest.raises(CommandRefusedError) as caught:
        driver.set_mode("OFFBOARD")  # no setpoints streamed yet
    assert caught.value.command == "DO_SET_MODE OFFBOARD"
    driver.take_control()  # pre-streams for pre_stream_s first
    assert vehicle.mode_name == "OFFBOARD"


def test_blimp_bridge_refuses_a_blimp_whose_gcs_is_someone_else(sitl, open_driver, make_config):
    vehicle = sitl("ardupilot_blimp", gcs_system_id=200)
    driver = open_driver(make_config(vehicle))
    with pytest.raises(BridgeMismatchError, match="MAV_GCS_SYSID") as caught:
        driver.take_control()
    assert caught.value.vehicle == 200
    assert vehicle.mode_name != "VELOCITY"


@pytest.mark.slow
@pytest.mark.parametrize("profile", MAVLINK_PROFILES)
def test_close_hands_the_vehicle_back_in_its_hold_mode(
    profile, sitl, open_driver, make_config, wait_for
):
    vehicle = sitl(profile, **model_options(profile))
    driver = open_driver(make_config(vehicle, arm=True))
    driver.take_control()
    wait_for(moving(driver, vehicle), 5.0, "the vehicle moving")
    driver.close()
    assert vehicle.mode_name == PROFILES[profile].hold_mode
    wait_for(lambda: speed(vehicle) < 0.01, 5.0, "the vehicle holding")


class StampingClock(SystemClock):
    """The system clock, remembering on each thread the last time it told that thread.

    The I/O thread reads the clock once per tick and streams with that time, so a frame it
    writes can be stamped with the tick the driver decided to send it at, free of any delay
    (a lost GIL, a preempted thread) between that decision and the write.
    """

    def __init__(self) -> None:
        self._told = threading.local()

    def monotonic(self) -> float:
        self._told.now_s = super().monotonic()
        return self._told.now_s

    def last_told_s(self) -> float:
        return getattr(self._told, "now_s", time.monotonic())


class RecordingTransport:
    """A real transport that also keeps every frame the driver writes, with its time."""

    def __init__(self, inner: Transport, stamp: Callable[[], float] = time.monotonic) -> None:
        self.inner = inner
        self.stamp = stamp
        self.written: list[tuple[float, bytes]] = []

    def fileno(self) -> int:
        return self.inner.fileno()

    def read(self) -> bytes:
        return self.inner.read()

    def write(self, frame: bytes) -> None:
        self.written.append((self.stamp(), frame))
        self.inner.write(frame)

    def close(self) -> None:
        self.inner.close()


def _sent(recording: RecordingTransport, message_type: str) -> list[tuple[float, Any]]:
    from drivers.mavlink.wire import new_codec

    codec, _sink = new_codec(1, 1)
    decoded = []
    for sent_s, frame in recording.written:
        for message in codec.parse_buffer(frame) or []:
            if message.get_type() == message_type:
                decoded.append((sent_s, message))
    return decoded


@pytest.mark.slow
def test_blimp_override_is_rate_limited_and_released_on_hand_back(sitl, make_config, wait_for):
    from drivers.mavlink.driver import MavlinkDriver
    from drivers.mavlink.transport import open_transport

    vehicle = sitl("ardupilot_blimp", **model_options("ardupilot_blimp"))
    clock = StampingClock()
    recordings: list[RecordingTransport] = []

    def recording_factory(spec, timeout_s):
        recordings.append(RecordingTransport(open_transport(spec, timeout_s), clock.last_told_s))
        return recordings[-1]

    config = make_config(vehicle, arm=True, blimp={"override_rate_hz": 10.0})
    with MavlinkDriver(config, clock=clock, transport_factory=recording_factory) as driver:
        driver.take_control()
        started_s = time.monotonic()
        while time.monotonic() - started_s < 2.0:  # the agent at 50 Hz, faster than allowed
            driver.send_velocity(0.2, 0.0)
            time.sleep(0.02)
        end_s = time.monotonic()
        streamed = [
            s for s, _m in _sent(recordings[0], "RC_CHANNELS_OVERRIDE") if started_s <= s < end_s
        ]
        # 10 Hz over the window, not the agent's 50 Hz: at most one override per 0.1 s (and
        # the one at the window's start). Fewer only if the I/O thread was starved.
        assert 5 <= len(streamed) <= (end_s - started_s) * 10.0 + 1
        assert min(b - a for a, b in itertools.pairwise(streamed)) >= 0.099
        driver.release_control()
        assert vehicle.mode_name == "LOITER"
    last = _sent(recordings[0], "RC_CHANNELS_OVERRIDE")[-1][1]
    sticks = [last.chan1_raw, last.chan2_raw, last.chan3_raw, last.chan4_raw]
    assert sticks == [0, 0, 0, 0]  # released: back to the radio and the blimp's failsafe
    assert [last.chan5_raw, last.chan8_raw] == [0xFFFF, 0xFFFF]
    assert last.get_srcSystem() == 255  # sent as the blimp's GCS system id
