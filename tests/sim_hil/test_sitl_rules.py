"""The SITL vehicle's pure parts, with times and values worked out by hand: the autopilot
rules (PX4 offboard signal, timeouts, mode and arming refusals), the parameter table and
the shared frame. No sockets, no threads: the clock is passed in."""

from __future__ import annotations

import math

import pytest

from drivers.mavlink.profiles import (
    VELOCITY_2D_TYPE_MASK,
    VELOCITY_3D_TYPE_MASK,
    profile_by_name,
)
from sim_hil.sitl_vehicle.autopilot import AutopilotRules
from sim_hil.sitl_vehicle.autopilot_types import (
    MAV_FRAME_BODY_NED,
    MAV_FRAME_LOCAL_NED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    PositionTarget,
)
from sim_hil.sitl_vehicle.config import HomeConfig
from sim_hil.sitl_vehicle.firmware import profile_parameters
from sim_hil.sitl_vehicle.frame import EARTH_RADIUS_M, GeodeticPosition, SharedFrame
from sim_hil.sitl_vehicle.params import ParameterError, ParameterTable


def rules_for(profile: str, **parameters: float) -> AutopilotRules:
    facts = profile_by_name(profile)
    table = ParameterTable(profile_parameters(facts, 1, 255), bytewise_integers=profile == "px4")
    table.override(parameters)
    return AutopilotRules(facts, table, now_s=0.0)


def velocity(
    vx: float, vy: float, mask: int = VELOCITY_3D_TYPE_MASK, frame: int = 1
) -> PositionTarget:
    return PositionTarget(type_mask=mask, frame=frame, vx_mps=vx, vy_mps=vy)


def test_px4_enters_offboard_on_one_fresh_setpoint_and_loses_it_after_com_of_loss_t() -> None:
    """PX4's commander (offboardCheck.cpp): OFFBOARD needs a setpoint within COM_OF_LOSS_T,
    nothing more; the hysteresis is on losing it. MAVSDK sends one, then switches."""
    rules = rules_for("px4")
    offboard = rules.profile.custom_mode("OFFBOARD")
    assert rules.request_mode(offboard, 0.0).result == MAV_RESULT_TEMPORARILY_REJECTED
    rules.on_position_target(velocity(0.1, 0.0), 0.0, 1.0)  # one setpoint
    assert rules.offboard_signal_valid(1.99)
    assert not rules.offboard_signal_valid(2.0)  # COM_OF_LOSS_T = 1 s after it
    assert rules.request_mode(offboard, 2.0).result == MAV_RESULT_TEMPORARILY_REJECTED
    rules.on_position_target(velocity(0.1, 0.0), 0.0, 2.5)
    assert rules.request_mode(offboard, 2.5).accepted  # at once, no stream needed
    assert rules.request_arm(arm=True, force=False, now_s=2.6).accepted
    for t in (2.8, 3.1, 3.4):  # 3.3 Hz
        rules.on_position_target(velocity(0.1, 0.0), 0.0, t)
    assert rules.velocity_setpoint(3.5, 0.0) == (0.1, 0.0)
    # COM_OF_LOSS_T = 1 s after the last target at 3.4 s, COM_OBL_RC_ACT = 0: position mode.
    assert rules.velocity_setpoint(4.39, 0.0) == (0.1, 0.0)
    assert rules.velocity_setpoint(4.41, 0.0) == (0.0, 0.0)
    assert rules.mode_name == "POSCTL"


def test_px4_arming_in_offboard_needs_a_fresh_setpoint() -> None:
    rules = rules_for("px4", COM_OF_LOSS_T=0.5)
    rules.on_position_target(velocity(0.1, 0.0), 0.0, 0.0)
    assert rules.request_mode(rules.profile.custom_mode("OFFBOARD"), 0.1).accepted
    refused = rules.request_arm(arm=True, force=False, now_s=0.6)
    assert refused.statustext == "Arming denied: no offboard signal"


def test_copter_guid_timeout_zeroes_the_target_and_a_new_target_resumes() -> None:
    rules = rules_for("ardupilot_copter", GUID_TIMEOUT=0.5)
    rules.request_mode(rules.profile.custom_mode("GUIDED"), 0.0)
    rules.request_arm(arm=True, force=False, now_s=0.0)
    assert rules.on_position_target(velocity(0.2, -0.1), 0.0, 1.0)
    assert rules.velocity_setpoint(1.5, 0.0) == (0.2, -0.1)
    assert rules.velocity_setpoint(1.51, 0.0) == (0.0, 0.0)
    rules.on_position_target(velocity(0.3, 0.0), 0.0, 2.0)
    assert rules.velocity_setpoint(2.01, 0.0) == (0.3, 0.0)
    assert not rules.statustexts  # Copter stops silently; Rover says so


def test_rover_timeout_is_3s_with_its_statustext_once() -> None:
    rules = rules_for("ardupilot_rover")
    rules.request_mode(rules.profile.custom_mode("GUIDED"), 0.0)
    rules.request_arm(arm=True, force=False, now_s=0.0)
    rules.on_position_target(velocity(1.0, 0.0, VELOCITY_2D_TYPE_MASK), 0.0, 0.0)
    assert rules.velocity_setpoint(3.0, 0.0) == (1.0, 0.0)
    assert rules.velocity_setpoint(3.01, 0.0) == (0.0, 0.0)
    rules.velocity_setpoint(3.02, 0.0)
    assert list(rules.statustexts) == [(4, "target not received last 3secs, stopping")]


def test_body_frame_targets_are_rotated_by_yaw() -> None:
    rules = rules_for("ardupilot_copter")
    rules.request_mode(rules.profile.custom_mode("GUIDED"), 0.0)
    rules.request_arm(arm=True, force=False, now_s=0.0)
    rules.on_position_target(velocity(1.0, 0.0, frame=MAV_FRAME_BODY_NED), math.pi / 2, 0.0)
    north, east = rules.velocity_setpoint(0.01, math.pi / 2)
    assert (north, east) == (pytest.approx(0.0, abs=1e-12), pytest.approx(1.0))


@pytest.mark.parametrize(
    ("mask", "frame", "why"),
    [
        (VELOCITY_3D_TYPE_MASK & ~(1 << 7), MAV_FRAME_LOCAL_NED, "acceleration used"),
        (VELOCITY_3D_TYPE_MASK, 6, "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: not a local frame"),
        (VELOCITY_3D_TYPE_MASK | (1 << 3), MAV_FRAME_LOCAL_NED, "vx ignored: not a velocity"),
    ],
)
def test_ardupilot_drops_targets_it_cannot_fly(mask: int, frame: int, why: str) -> None:
    rules = rules_for("ardupilot_copter")
    rules.request_mode(rules.profile.custom_mode("GUIDED"), 0.0)
    assert not rules.on_position_target(velocity(0.2, 0.0, mask, frame), 0.0, 0.0), why


def test_refusals_carry_the_reason() -> None:
    blimp = rules_for("ardupilot_blimp")
    blimp.request_mode(blimp.profile.custom_mode("LAND"), 0.0)
    refused = blimp.request_arm(arm=True, force=True, now_s=0.0)
    assert (refused.result, refused.statustext) == (MAV_RESULT_FAILED, "Arm: LAND mode not armable")
    unknown = blimp.request_mode(99, 0.0)
    assert unknown.result == MAV_RESULT_FAILED
    assert unknown.statustext == "Unknown mode 99"


def test_parameters_are_typed_and_bounded() -> None:
    table = ParameterTable(
        profile_parameters(profile_by_name("ardupilot_blimp"), 3, 200), bytewise_integers=False
    )
    assert table["SYSID_THISMAV"] == 3
    assert table["SYSID_MYGCS"] == table["MAV_GCS_SYSID"] == 200
    assert table.set("RC2_TRIM", 1499.6) == 1500.0  # integers are rounded
    table.set("MAV_GCS_SYSID", 250)
    assert table["SYSID_MYGCS"] == 250  # one value under both of its names
    with pytest.raises(ParameterError, match="RC2_DZ"):
        table.set("RC2_DZ", 500)
    with pytest.raises(ParameterError, match="no such parameter"):
        table.set("GUID_TIMEOUT", 1.0)


def test_shared_frame_maps_offsets_the_ardupilot_way_and_back() -> None:
    frame = SharedFrame(HomeConfig(latitude_deg=60.0, longitude_deg=10.0, altitude_amsl_m=100.0))
    position = frame.to_geodetic(north_m=100.0, east_m=50.0, down_m=-2.0)
    assert position.latitude_deg - 60.0 == pytest.approx(math.degrees(100.0 / EARTH_RADIUS_M))
    # At 60° latitude a degree of longitude is half as long as at the equator.
    assert position.longitude_deg - 10.0 == pytest.approx(math.degrees(2 * 50.0 / EARTH_RADIUS_M))
    assert position.altitude_amsl_m == 102.0
    back = frame.to_local(GeodeticPosition(position.latitude_deg, position.longitude_deg, 102.0))
    assert back == pytest.approx((100.0, 50.0, -2.0))


def test_gcs_failsafe_only_when_enabled_and_only_the_gcs_heartbeat_counts() -> None:
    quiet = rules_for("ardupilot_blimp")  # FS_GCS_ENABLE = 0, as shipped
    quiet.request_arm(arm=True, force=False, now_s=0.0)
    quiet.on_heartbeat(255, 0.0)
    quiet.velocity_setpoint(60.0, 0.0)
    assert quiet.armed

    blimp = rules_for("ardupilot_blimp", FS_GCS_ENABLE=1, FS_GCS_TIMEOUT=5.0)
    blimp.request_arm(arm=True, force=False, now_s=0.0)
    blimp.on_heartbeat(255, 0.0)
    blimp.on_heartbeat(42, 4.0)  # not the GCS system id: does not count
    blimp.velocity_setpoint(5.0, 0.0)
    assert blimp.armed
    blimp.velocity_setpoint(5.01, 0.0)
    assert not blimp.armed
    assert (2, "GCS Failsafe") in blimp.statustexts

    copter = rules_for("ardupilot_copter", FS_GCS_ENABLE=1)
    copter.request_mode(copter.profile.custom_mode("GUIDED"), 0.0)
    copter.request_arm(arm=True, force=False, now_s=0.0)
    copter.on_heartbeat(255, 0.0)
    copter.velocity_setpoint(5.5, 0.0)
    assert (copter.mode_name, copter.armed) == ("RTL", True)
