"""Telemetry parsing into typed values, GPS to the shared frame, and the setpoint stream."""

from __future__ import annotations

import math

import pytest

from drivers.mavlink import profiles as pf
from drivers.mavlink.errors import TelemetryRejectedError
from drivers.mavlink.geodesy import GeodeticOrigin, geodetic_to_local_ne, local_ne_to_geodetic
from drivers.mavlink.setpoints import SetpointHold, clamp_speed, send_velocity_target
from drivers.mavlink.telemetry import (
    Attitude,
    GlobalPosition,
    LocalPositionNed,
    StatusText,
    SystemStatus,
    VehicleHeartbeat,
)
from drivers.mavlink.wire import mavlink2, new_codec


def _decoded(message):
    """Pack and parse, so fields come back as a receiver sees them."""
    codec, _sink = new_codec(7, 1)
    return codec.parse_buffer(message.pack(codec))[0]


def test_local_position_ned_in_metres_and_seconds():
    message = _decoded(
        mavlink2.MAVLink_local_position_ned_message(12_500, 1.5, -2.0, -3.0, 0.1, 0.2, 0.0)
    )
    local = LocalPositionNed.from_message(message, received_s=42.0)
    assert (local.north_m, local.east_m, local.down_m) == pytest.approx((1.5, -2.0, -3.0))
    assert (local.vn_mps, local.ve_mps) == pytest.approx((0.1, 0.2))
    assert (local.time_boot_s, local.received_s) == (12.5, 42.0)


def test_nan_position_is_rejected_not_passed_on():
    message = _decoded(mavlink2.MAVLink_local_position_ned_message(0, math.nan, 0, 0, 0, 0, 0))
    with pytest.raises(TelemetryRejectedError, match="x is nan"):
        LocalPositionNed.from_message(message, 0.0)


def test_attitude_in_radians():
    message = _decoded(mavlink2.MAVLink_attitude_message(1000, 0.1, -0.2, 1.5, 0.0, 0.0, 0.3))
    attitude = Attitude.from_message(message, 1.0)
    angles = (attitude.roll_rad, attitude.pitch_rad, attitude.yaw_rad)
    assert angles == pytest.approx((0.1, -0.2, 1.5))
    assert attitude.yaw_rate_radps == pytest.approx(0.3)


def test_global_position_int_units_and_unknown_heading():
    message = _decoded(
        mavlink2.MAVLink_global_position_int_message(
            5000, -353632620, 1491652370, 584_120, 1_250, 25, -50, 10, 0xFFFF
        )
    )
    gps = GlobalPosition.from_message(message, 2.0)
    assert (gps.latitude_deg, gps.longitude_deg) == pytest.approx((-35.363262, 149.165237))
    assert (gps.altitude_amsl_m, gps.relative_altitude_m) == pytest.approx((584.12, 1.25))
    assert (gps.vn_mps, gps.ve_mps, gps.vd_mps) == pytest.approx((0.25, -0.5, 0.1))
    assert gps.heading_deg is None


def test_impossible_latitude_is_rejected():
    message = _decoded(
        mavlink2.MAVLink_global_position_int_message(0, 950_000_000, 0, 0, 0, 0, 0, 0, 0)
    )
    with pytest.raises(TelemetryRejectedError, match="latitude"):
        GlobalPosition.from_message(message, 0.0)


def test_heartbeat_mode_name_and_armed_flag_from_the_profile():
    message = _decoded(
        mavlink2.MAVLink_heartbeat_message(
            10, 3, pf.MAV_MODE_FLAG_SAFETY_ARMED | pf.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15, 4, 3
        )
    )
    heartbeat = VehicleHeartbeat.from_message(message, pf.ARDUPILOT_ROVER, 3.0)
    assert (heartbeat.system_id, heartbeat.mode_name, heartbeat.armed) == (7, "GUIDED", True)
    unknown = _decoded(mavlink2.MAVLink_heartbeat_message(10, 3, 0, 99, 4, 3))
    heartbeat = VehicleHeartbeat.from_message(unknown, pf.ARDUPILOT_ROVER, 3.0)
    assert (heartbeat.mode_name, heartbeat.armed) == (None, False)


def test_sys_status_battery_and_unhealthy_sensors():
    message = _decoded(
        mavlink2.MAVLink_sys_status_message(
            0b111, 0b111, 0b101, 250, 11_800, -1, 87, 150, 0, 0, 0, 0, 0
        )
    )
    status = SystemStatus.from_message(message, 0.0)
    assert status.unhealthy_sensors == 0b010
    assert (status.load_percent, status.battery_voltage_v) == pytest.approx((25.0, 11.8))
    assert status.battery_current_a is None
    assert status.battery_remaining_percent == 87
    assert status.drop_rate_comm_percent == pytest.approx(1.5)


def test_statustext_is_a_clean_log_line():
    message = _decoded(mavlink2.MAVLink_statustext_message(3, b"PreArm: Compass not healthy"))
    text = StatusText.from_message(message, 0.0)
    assert text.text == "PreArm: Compass not healthy"
    assert text.log_line() == "vehicle 7 ERROR: PreArm: Compass not healthy"


# --- GPS to the shared frame -----------------------------------------------------------------


def test_a_thousandth_of_a_degree_at_45_north_is_measured_as_ardupilot_does():
    origin = GeodeticOrigin(45.0, 7.0)
    # ArduPilot: LOCATION_SCALING_FACTOR = 0.011131884502145034 m per 1e-7 degree, longitude
    # scaled by cos(latitude): 0.001 degree is 111.3188 m north, 78.7137 m east at 45°.
    assert geodetic_to_local_ne(45.001, 7.0, origin) == pytest.approx((111.3188, 0.0), abs=1e-3)
    assert geodetic_to_local_ne(45.0, 7.001, origin) == pytest.approx((0.0, 78.7137), abs=1e-3)


def test_local_to_geodetic_inverts_it_and_longitude_wraps():
    origin = GeodeticOrigin(-35.363262, 179.9999)
    lat, lon = local_ne_to_geodetic(12.0, 30.0, origin)
    assert lon < 0  # crossed the antimeridian
    assert geodetic_to_local_ne(lat, lon, origin) == pytest.approx((12.0, 30.0), abs=1e-6)


# --- setpoint stream -------------------------------------------------------------------------


def test_speed_is_clamped_keeping_direction():
    assert clamp_speed(0.3, 0.4, 0.25) == pytest.approx((0.15, 0.2))
    assert clamp_speed(0.1, 0.0, 0.25) == (0.1, 0.0)


def test_stream_repeats_the_command_then_zero_when_it_goes_stale():
    hold = SetpointHold(max_speed_mps=0.5, stale_after_s=0.5)
    assert hold.value(0.0, link_up=True).reason == "no_command"
    hold.command(0.2, -0.1, now_s=10.0)
    value = hold.value(10.4, link_up=True)
    assert (value.vn_mps, value.ve_mps, value.reason) == (0.2, -0.1, "command")
    stale = hold.value(10.6, link_up=True)
    assert (stale.vn_mps, stale.ve_mps, stale.reason) == (0.0, 0.0, "stale")


def test_link_down_zeroes_and_forgets_the_command():
    hold = SetpointHold(max_speed_mps=0.5, stale_after_s=5.0)
    hold.command(0.2, 0.0, now_s=0.0)
    assert hold.value(0.1, link_up=False).reason == "link_down"
    assert hold.value(0.2, link_up=True).reason == "no_command"  # not resumed after the outage


def test_non_finite_command_is_refused():
    with pytest.raises(ValueError, match="finite"):
        SetpointHold(0.5, 0.5).command(math.inf, 0.0, 0.0)


def _sent_target(profile, vn, ve, yaw_rad):
    codec, sink = new_codec(255, 191)
    frames: list[bytes] = []
    sink.write_frame = frames.append
    send_velocity_target(
        codec,
        profile=profile,
        target_system=1,
        target_component=1,
        time_boot_ms=5,
        vn_mps=vn,
        ve_mps=ve,
        yaw_rad=yaw_rad,
    )
    return new_codec(1, 1)[0].parse_buffer(frames[0])[0]


def test_velocity_target_carries_the_profiles_mask_and_frame():
    moving = _sent_target(pf.ARDUPILOT_COPTER, 0.2, -0.1, yaw_rad=1.0)
    assert (moving.type_mask, moving.coordinate_frame) == (0x0DC7, 1)
    assert (moving.vx, moving.vy, moving.vz) == pytest.approx((0.2, -0.1, 0.0))
    assert (moving.target_system, moving.target_component) == (1, 1)


def test_rover_stop_keeps_the_current_heading_instead_of_turning_north():
    # Rover reads (0, 0) as heading atan2(0, 0) = north: a skid-steer rover would pivot.
    stop = _sent_target(pf.ARDUPILOT_ROVER, 0.001, 0.0, yaw_rad=2.0)
    assert stop.type_mask == 0x0DE7 & ~pf.IGNORE_YAW
    assert (stop.vx, stop.vy, stop.yaw) == pytest.approx((0.0, 0.0, 2.0))
    moving = _sent_target(pf.ARDUPILOT_ROVER, 0.2, 0.0, yaw_rad=2.0)
    assert moving.type_mask == 0x0DE7
    unknown_yaw = _sent_target(pf.ARDUPILOT_ROVER, 0.0, 0.0, yaw_rad=None)
    assert unknown_yaw.type_mask == 0x0DE7
    copter_stop = _sent_target(pf.ARDUPILOT_COPTER, 0.0, 0.0, yaw_rad=2.0)
    assert copter_stop.type_mask == 0x0DC7
