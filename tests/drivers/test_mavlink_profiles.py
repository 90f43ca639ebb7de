"""The autopilot facts and the Blimp bridge maths the driver and the SITL vehicle share."""

from __future__ import annotations

import math
import random

import pytest

from drivers.mavlink import profiles as pf
from drivers.mavlink import rc_bridge as rb


def test_velocity_type_masks_are_the_documented_numbers():
    # ArduCopter/PX4 velocity-only 0x0DC7 = 3527; Rover also ignores vz: 0x0DE7 = 3559.
    assert pf.VELOCITY_3D_TYPE_MASK == 0x0DC7
    assert pf.VELOCITY_2D_TYPE_MASK == 0x0DE7
    assert pf.ARDUPILOT_ROVER.velocity_type_mask == 3559
    assert pf.ARDUPILOT_COPTER.velocity_type_mask == 3527
    assert pf.PX4.velocity_type_mask == 3527
    assert pf.ARDUPILOT_BLIMP.velocity_type_mask is None


def test_mode_numbers_match_the_firmware():
    assert pf.ARDUPILOT_ROVER.custom_mode("GUIDED") == 15
    assert pf.ARDUPILOT_ROVER.custom_mode("HOLD") == 4
    assert pf.ARDUPILOT_COPTER.custom_mode("GUIDED") == 4
    assert pf.ARDUPILOT_COPTER.custom_mode("BRAKE") == 17
    assert pf.ARDUPILOT_BLIMP.custom_mode("VELOCITY") == 2
    assert pf.ARDUPILOT_BLIMP.custom_mode("LOITER") == 3
    assert pf.PX4.custom_mode("OFFBOARD") == 0x00060000


@pytest.mark.parametrize("profile", list(pf.PROFILES.values()), ids=list(pf.PROFILES))
def test_every_profile_has_distinct_modes_including_velocity_and_hold(profile):
    assert len(set(profile.modes.values())) == len(profile.modes)
    assert profile.velocity_mode in profile.modes
    assert profile.hold_mode in profile.modes
    for name, number in profile.modes.items():
        assert profile.mode_name(number) == name
    assert profile.mode_name(0xDEAD) is None


@pytest.mark.parametrize("profile", list(pf.PROFILES.values()), ids=list(pf.PROFILES))
def test_set_mode_params_round_trip_through_the_vehicle_side(profile):
    for name, number in profile.modes.items():
        base_mode, param2, param3 = profile.set_mode_params(name)
        assert base_mode == pf.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert profile.custom_mode_from_set_mode_params(param2, param3) == number


def test_px4_custom_mode_puts_main_mode_in_bits_16_to_23_and_sub_mode_above():
    assert pf.px4_custom_mode(6) == 6 << 16
    assert pf.px4_custom_mode(4, 3) == (4 << 16) | (3 << 24) == 0x03040000
    assert pf.px4_split_custom_mode(0x03040000) == (4, 3)
    assert pf.PX4.set_mode_params("AUTO_LOITER") == (1.0, 4.0, 3.0)
    assert pf.ARDUPILOT_ROVER.set_mode_params("GUIDED") == (1.0, 15.0, 0.0)
    with pytest.raises(ValueError, match=r"0\.\.255"):
        pf.px4_custom_mode(256)


def test_setpoint_timeouts_name_the_parameter_and_default():
    copter, px4 = pf.ARDUPILOT_COPTER.setpoint_timeout, pf.PX4.setpoint_timeout
    assert (copter.parameter, copter.default_s) == ("GUID_TIMEOUT", 3.0)
    assert (px4.parameter, px4.default_s) == ("COM_OF_LOSS_T", 1.0)
    assert pf.ARDUPILOT_BLIMP.setpoint_timeout.parameter == "RC_OVERRIDE_TIME"
    assert pf.ARDUPILOT_ROVER.setpoint_timeout.default_s == 3.0
    assert pf.PX4.pre_stream == pf.PreStream(min_duration_s=1.0, min_rate_hz=2.0)
    assert pf.ARDUPILOT_BLIMP.velocity_command is pf.VelocityCommand.RC_CHANNELS_OVERRIDE


def test_unknown_profile_and_mode_name_the_known_ones():
    with pytest.raises(KeyError, match="ardupilot_rover"):
        pf.profile_by_name("inav")
    with pytest.raises(KeyError, match="VELOCITY"):
        pf.ARDUPILOT_BLIMP.custom_mode("GUIDED")


# --- RC stick maths (ArduPilot RC_Channel::pwm_to_angle_dz_trim) ------------------------------

STICK = rb.RcChannelCalibration(trim_pwm=1500, min_pwm=1100, max_pwm=1900, dead_zone_pwm=20)


@pytest.mark.parametrize(
    ("pwm", "stick"),
    [
        (1500, 0.0),
        (1520, 0.0),
        (1480, 0.0),
        (1710, 0.5),
        (1290, -0.5),
        (1900, 1.0),
        (1100, -1.0),
        (2000, 1.0),
        (1000, -1.0),
    ],
)
def test_stick_from_pwm_is_linear_from_the_dead_zone_edge(pwm, stick):
    assert rb.stick_from_pwm(pwm, STICK) == pytest.approx(stick)


@pytest.mark.parametrize(
    ("stick", "pwm"),
    [(0.0, 1500), (0.5, 1710), (-0.5, 1290), (1.0, 1900), (3.0, 1900), (-1.0, 1100), (1e-17, 1500)],
)
def test_pwm_from_stick_inverts_it(stick, pwm):
    assert rb.pwm_from_stick(stick, STICK) == pwm


def test_reversed_channel_flips_the_sign_both_ways():
    reversed_stick = rb.RcChannelCalibration(reversed=True)
    assert rb.stick_from_pwm(1710, reversed_stick) == pytest.approx(-0.5)
    assert rb.pwm_from_stick(-0.5, reversed_stick) == 1710


def test_calibration_and_bridge_reject_impossible_settings():
    with pytest.raises(ValueError, match="min < trim"):
        rb.RcChannelCalibration(trim_pwm=1500, dead_zone_pwm=450)
    with pytest.raises(ValueError, match="distinct"):
        rb.BlimpRcBridge(right_channel=2)
    with pytest.raises(ValueError, match="finite"):
        rb.pwm_from_stick(math.nan, STICK)


def test_blimp_body_frame_sticks_follow_the_yaw():
    bridge = rb.BlimpRcBridge()  # LOIT_MAX_VELX/Y 0.5 m/s, SIMPLE = 0
    north = rb.blimp_velocity_to_pwm(0.25, 0.0, 0.0, bridge)
    assert (north.front_pwm, north.right_pwm) == (1710, 1500)
    assert (north.up_pwm, north.yaw_pwm) == (1500, 1500)  # hold altitude and heading
    # Facing east (yaw 90°): going east is forward, going north is to the left.
    east = rb.blimp_velocity_to_pwm(0.0, 0.25, math.pi / 2, bridge)
    assert (east.front_pwm, east.right_pwm) == (1710, 1500)
    left = rb.blimp_velocity_to_pwm(0.25, 0.0, math.pi / 2, bridge)
    assert (left.front_pwm, left.right_pwm) == (1500, 1290)


def test_blimp_simple_mode_sticks_are_north_and_east():
    bridge = rb.BlimpRcBridge(simple_mode=True)
    sticks = rb.blimp_velocity_to_pwm(0.25, -0.25, math.pi / 2, bridge)
    assert (sticks.front_pwm, sticks.right_pwm) == (1710, 1290)


def test_blimp_velocity_beyond_its_limits_keeps_direction():
    bridge = rb.BlimpRcBridge()
    sticks = rb.blimp_velocity_to_pwm(1.0, 0.5, 0.0, bridge)  # sticks (2, 1) -> (1, 0.5)
    assert (sticks.front_pwm, sticks.right_pwm) == (1900, 1710)


@pytest.mark.parametrize("simple_mode", [False, True])
def test_blimp_pwm_to_velocity_inverts_velocity_to_pwm_to_the_microsecond(simple_mode):
    bridge = rb.BlimpRcBridge(max_vel_x_mps=0.4, max_vel_y_mps=0.6, simple_mode=simple_mode)
    rng = random.Random(3)
    resolution_mps = 0.6 / 380  # one microsecond of stick travel
    for _ in range(200):
        yaw = rng.uniform(-math.pi, math.pi)
        vn, ve = rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25)
        sticks = rb.blimp_velocity_to_pwm(vn, ve, yaw, bridge)
        back = rb.blimp_pwm_to_velocity(sticks.right_pwm, sticks.front_pwm, yaw, bridge)
        assert back == pytest.approx((vn, ve), abs=resolution_mps)


def test_rc_override_touches_only_the_stick_channels_and_releases_them():
    bridge = rb.BlimpRcBridge(right_channel=4, front_channel=3, up_channel=2, yaw_channel=1)
    sticks = rb.BlimpSticks(right_pwm=1600, front_pwm=1700, up_pwm=1500, yaw_pwm=1400)
    channels = rb.rc_override_channels(sticks, bridge)
    assert len(channels) == 18
    assert channels[:4] == [1400, 1500, 1700, 1600]
    assert channels[4:8] == [0xFFFF] * 4  # chan5-8: UINT16_MAX = leave alone
    assert channels[8:] == [0] * 10  # chan9-18: 0 = leave alone
    released = rb.rc_override_channels(None, bridge)
    assert released[:4] == [0, 0, 0, 0]  # 0 on chan1-8 hands the channel back to the radio
    assert released[4:8] == [0xFFFF] * 4
