"""The SITL vehicle's heading and vertical models, pure, with values worked out by hand.

Heading: what each firmware does with a velocity target's yaw, yaw rate or neither
(heading.py, autopilot.py). Altitude: on the ground, takeoff, in the air, landing
(altitude.py). No sockets, no threads: times are passed in.
"""

from __future__ import annotations

import math

import pytest

from drivers.mavlink.profiles import (
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    VELOCITY_2D_TYPE_MASK,
    VELOCITY_3D_TYPE_MASK,
    profile_by_name,
)
from sim_hil.sitl_vehicle.altitude import (
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    AltitudeModel,
)
from sim_hil.sitl_vehicle.autopilot import AutopilotRules
from sim_hil.sitl_vehicle.autopilot_types import (
    MAV_FRAME_BODY_NED,
    MAV_FRAME_LOCAL_NED,
    PositionTarget,
)
from sim_hil.sitl_vehicle.firmware import profile_parameters
from sim_hil.sitl_vehicle.heading import HeadingModel
from sim_hil.sitl_vehicle.params import ParameterTable

DT_S = 0.01
WITH_YAW = VELOCITY_3D_TYPE_MASK & ~IGNORE_YAW  # 0x09C7: what MAVSDK's set_velocity_ned sends
WITH_YAW_RATE = VELOCITY_3D_TYPE_MASK & ~IGNORE_YAW_RATE  # 0x05C7: set_velocity_body


def table(profile: str, **parameters: float) -> ParameterTable:
    facts = profile_by_name(profile)
    params = ParameterTable(profile_parameters(facts, 1, 255), bytewise_integers=profile == "px4")
    params.override(parameters)
    return params


def flying(profile: str, **parameters: float) -> AutopilotRules:
    """Rules of an armed vehicle in its velocity mode, with a fresh offboard signal on PX4."""
    facts = profile_by_name(profile)
    rules = AutopilotRules(facts, table(profile, **parameters), now_s=0.0)
    if profile == "px4":
        rules.on_position_target(target(0.0, 0.0), 0.0, 0.0)
    assert rules.request_mode(facts.custom_mode(facts.velocity_mode), 0.0).accepted
    assert rules.request_arm(arm=True, force=False, now_s=0.0).accepted
    return rules


def target(
    vx: float,
    vy: float,
    mask: int = VELOCITY_3D_TYPE_MASK,
    frame: int = MAV_FRAME_LOCAL_NED,
    *,
    yaw: float = 0.0,
    yaw_rate: float = 0.0,
) -> PositionTarget:
    return PositionTarget(mask, frame, vx, vy, yaw, yaw_rate)


def run(model: HeadingModel, rules: AutopilotRules, start_s: float, seconds: float) -> float:
    """Step the heading with the rules' target for ``seconds``; returns the end time."""
    steps = round(seconds / DT_S)
    now_s = start_s
    for _ in range(steps):
        now_s += DT_S
        velocity = rules.velocity_setpoint(now_s, model.yaw_rad)
        model.step(DT_S, now_s, rules.heading_target(now_s), velocity, velocity)
    return now_s


# ---------------------------------------------------------------- ArduPilot Rover
@pytest.mark.parametrize(
    ("sent", "yaw_rad", "flown", "heading_rad"),
    [
        # Velocity only: speed |v| on heading atan2(vy, vx).
        (target(0.3, 0.4, VELOCITY_2D_TYPE_MASK), 0.0, (0.3, 0.4), math.atan2(0.4, 0.3)),
        # Velocity with a yaw: speed |v| = 0.5 on that heading (east), not along (vx, vy).
        (target(0.3, 0.4, WITH_YAW, yaw=math.pi / 2), 0.0, (0.0, 0.5), math.pi / 2),
        # ... and backwards when vx < 0 (speed_dir): facing north, driving south.
        (target(-0.3, 0.4, WITH_YAW, yaw=0.0), 0.0, (-0.5, 0.0), 0.0),
        # Body frame: the heading is relative to the rover's (facing east, forward is east).
        (
            target(1.0, 0.0, VELOCITY_2D_TYPE_MASK, MAV_FRAME_BODY_NED),
            math.pi / 2,
            (0.0, 1.0),
            math.pi / 2,
        ),
    ],
)
def test_rover_turns_a_velocity_target_into_speed_and_heading(
    sent: PositionTarget, yaw_rad: float, flown: tuple[float, float], heading_rad: float
) -> None:
    rules = flying("ardupilot_rover")
    assert rules.on_position_target(sent, yaw_rad, 0.0)
    assert rules.velocity_setpoint(0.01, yaw_rad) == pytest.approx(flown, abs=1e-12)
    held = rules.heading_target(0.01)
    assert held is not None
    assert held.yaw_rad == pytest.approx(heading_rad)


def test_rover_with_a_yaw_rate_turns_and_drives_along_its_heading() -> None:
    rules = flying("ardupilot_rover")
    model = HeadingModel(profile_by_name("ardupilot_rover"), rules.params, 0.0)
    rules.on_position_target(target(0.5, 0.0, WITH_YAW_RATE, yaw_rate=0.5), 0.0, 0.0)
    run(model, rules, 0.0, 1.0)
    assert model.yaw_rad == pytest.approx(0.5)
    north, east = rules.velocity_setpoint(1.0, model.yaw_rad)
    assert (north, east) == pytest.approx((0.5 * math.cos(0.5), 0.5 * math.sin(0.5)))


# ---------------------------------------------------------------- ArduPilot Copter
def test_copter_without_yaw_looks_along_velocity_only_above_5_percent_of_wpnav_speed() -> None:
    rules = flying("ardupilot_copter")  # WP_YAW_BEHAVIOR 2, WPNAV_SPEED 1000 cm/s: 0.5 m/s
    model = HeadingModel(profile_by_name("ardupilot_copter"), rules.params, 0.0)
    rules.on_position_target(target(0.0, 0.4), 0.0, 0.0)  # the swarm's speeds: held
    now_s = run(model, rules, 0.0, 1.0)
    assert model.yaw_rad == 0.0
    rules.on_position_target(target(0.0, 1.0), 0.0, now_s)  # east, 1 m/s
    now_s = run(model, rules, now_s, 1.0)
    # ATC_SLEW_YAW 6000 cdeg/s: 60 degrees in the first second, then there (90) at 1.5 s.
    assert math.degrees(model.yaw_rad) == pytest.approx(60.0, abs=0.7)
    assert math.degrees(model.yaw_rate_rps) == pytest.approx(60.0)
    rules.on_position_target(target(0.0, 1.0), 0.0, now_s)
    run(model, rules, now_s, 0.6)
    assert math.degrees(model.yaw_rad) == pytest.approx(90.0)
    assert model.yaw_rate_rps == 0.0


def test_copter_wp_yaw_behavior_0_holds_the_heading() -> None:
    rules = flying("ardupilot_copter", WP_YAW_BEHAVIOR=0)
    model = HeadingModel(profile_by_name("ardupilot_copter"), rules.params, 0.3)
    rules.on_position_target(target(0.0, 2.0), 0.0, 0.0)
    run(model, rules, 0.0, 1.0)
    assert model.yaw_rad == pytest.approx(0.3)


def test_copter_body_frame_yaw_is_relative_to_its_heading() -> None:
    rules = flying("ardupilot_copter")
    model = HeadingModel(profile_by_name("ardupilot_copter"), rules.params, 0.5)
    rules.on_position_target(target(0.0, 0.0, WITH_YAW, MAV_FRAME_BODY_NED, yaw=0.2), 0.5, 0.0)
    run(model, rules, 0.0, 1.0)
    assert model.yaw_rad == pytest.approx(0.7)


# ---------------------------------------------------------------- PX4
def test_px4_holds_its_heading_on_nan_and_follows_yaw_and_yaw_rate() -> None:
    rules = flying("px4")
    model = HeadingModel(profile_by_name("px4"), rules.params, -1.0)
    rules.on_position_target(target(1.0, 1.0, yaw=math.nan), 0.0, 0.0)  # yaw NaN: hold
    now_s = run(model, rules, 0.0, 0.5)
    assert model.yaw_rad == pytest.approx(-1.0)
    rules.on_position_target(target(1.0, 1.0, WITH_YAW, yaw=0.5), 0.0, now_s)
    now_s = run(model, rules, now_s, 0.9)  # 1.5 rad at MC_YAWRATE_MAX 200 deg/s: 0.43 s
    assert model.yaw_rad == pytest.approx(0.5)
    rules.on_position_target(target(0.0, 0.0, WITH_YAW_RATE, yaw_rate=-0.4), 0.0, now_s)
    run(model, rules, now_s, 0.5)
    assert model.yaw_rad == pytest.approx(0.3)
    assert model.yaw_rate_rps == pytest.approx(-0.4)


def test_heading_is_held_once_the_target_times_out() -> None:
    rules = flying("ardupilot_copter", GUID_TIMEOUT=0.5)
    model = HeadingModel(profile_by_name("ardupilot_copter"), rules.params, 0.0)
    rules.on_position_target(target(0.0, 0.0, WITH_YAW_RATE, yaw_rate=1.0), 0.0, 0.0)
    run(model, rules, 0.0, 2.0)
    assert model.yaw_rad == pytest.approx(0.5, abs=0.011)  # turned for GUID_TIMEOUT only


# ---------------------------------------------------------------- altitude
def test_aerial_vehicle_takes_off_when_armed_and_lands_and_disarms_in_land() -> None:
    model = AltitudeModel(profile_by_name("ardupilot_copter"), table("ardupilot_copter"), 1.0)
    assert model.state.landed_state == MAV_LANDED_STATE_ON_GROUND
    model.step(DT_S, armed=False, mode_name="GUIDED")
    assert model.state.height_m == 0.0
    for _ in range(20):  # 0.2 s at WPNAV_SPEED_UP 2.5 m/s
        model.step(DT_S, armed=True, mode_name="GUIDED")
    assert model.state.height_m == pytest.approx(0.5)
    assert model.state.climb_mps == pytest.approx(2.5)
    assert model.state.landed_state == MAV_LANDED_STATE_TAKEOFF
    for _ in range(20):
        model.step(DT_S, armed=True, mode_name="GUIDED")
    assert model.state.height_m == pytest.approx(1.0)
    assert model.state.landed_state == MAV_LANDED_STATE_IN_AIR
    landed = [model.step(DT_S, armed=True, mode_name="LAND") for _ in range(150)]
    assert model.state.landed_state == MAV_LANDED_STATE_LANDING
    assert model.state.height_m == pytest.approx(0.25)  # LAND_SPEED 50 cm/s for 1.5 s
    assert model.state.climb_mps == pytest.approx(-0.5)
    landed += [model.step(DT_S, armed=True, mode_name="LAND") for _ in range(60)]
    assert landed.count(True) == 1  # touched down: the caller disarms once
    assert model.state.landed_state == MAV_LANDED_STATE_ON_GROUND


def test_ground_rover_stays_on_the_ground() -> None:
    model = AltitudeModel(profile_by_name("ardupilot_rover"), table("ardupilot_rover"), None)
    for _ in range(100):
        model.step(DT_S, armed=True, mode_name="GUIDED")
    assert (model.state.height_m, model.state.landed_state) == (0.0, MAV_LANDED_STATE_ON_GROUND)
