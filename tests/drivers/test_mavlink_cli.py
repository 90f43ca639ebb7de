"""swarm fc-check against a SITL vehicle: reports the link, checks the Blimp bridge, exits 1 on
problems."""

from __future__ import annotations

import re

import pytest
from click.testing import CliRunner

from drivers.mavlink.cli import fc_check_command


def _config_file(tmp_path, vehicle, profile: str, extra: str = "") -> str:
    path = tmp_path / "robot.yaml"
    path.write_text(
        "flight_controller:\n"
        "  kind: mavlink\n"
        f"  connection: udpout:127.0.0.1:{vehicle.port}\n"
        f"  profile: {profile}\n"
        + ("" if "timeouts:" in extra else "  timeouts: {heartbeat_wait_s: 3.0}\n")
        + extra
    )
    return str(path)


@pytest.mark.slow
def test_fc_check_reports_a_healthy_blimp_and_its_bridge(sitl, tmp_path):
    vehicle = sitl("ardupilot_blimp")
    result = CliRunner().invoke(
        fc_check_command, [_config_file(tmp_path, vehicle, "ardupilot_blimp")]
    )
    assert result.exit_code == 0, result.output
    assert "mode MANUAL" in result.output
    rate_hz = float(re.search(r"LOCAL_POSITION_NED (\d+\.\d)", result.output).group(1))
    # The vehicle's 10 Hz over the meter's 2 s window; the band allows a stalled vehicle
    # loop (a few catch-up messages, or some skipped), not a halved or doubled rate.
    assert 6.0 <= rate_hz <= 13.0
    assert "blimp bridge: right ch1, front ch2, up ch3, yaw ch4" in result.output
    assert "LOIT_MAX_VELX 0.50" in result.output
    assert result.output.rstrip().endswith("OK")
    assert vehicle.mode_name == "MANUAL"  # read-only: nothing commanded


@pytest.mark.slow
def test_fc_check_take_control_holds_then_hands_back(sitl, tmp_path):
    vehicle = sitl("px4")
    config = _config_file(tmp_path, vehicle, "px4", "  arm: true\n")
    result = CliRunner().invoke(fc_check_command, [config, "--take-control", "0.5"])
    assert result.exit_code == 0, result.output
    assert "in control (OFFBOARD)" in result.output
    assert vehicle.mode_name == "AUTO_LOITER"


@pytest.mark.slow
def test_fc_check_fails_when_the_blimp_would_ignore_our_override(sitl, tmp_path):
    vehicle = sitl("ardupilot_blimp", gcs_system_id=200)
    result = CliRunner().invoke(
        fc_check_command, [_config_file(tmp_path, vehicle, "ardupilot_blimp")]
    )
    assert result.exit_code == 1
    assert "PROBLEM: MAV_GCS_SYSID is 200 on the vehicle" in result.output


@pytest.mark.slow
def test_fc_check_without_the_key_fails_against_a_vehicle_that_requires_signing(sitl, tmp_path):
    vehicle = sitl("ardupilot_rover", signing_key_hex="ab" * 32)
    config = _config_file(
        tmp_path,
        vehicle,
        "ardupilot_rover",
        "  message_rates_hz: {LOCAL_POSITION_NED: 10.0}\n"
        "  timeouts: {heartbeat_wait_s: 3.0, command_ack_s: 0.3}\n",
    )
    result = CliRunner().invoke(fc_check_command, [config])
    assert result.exit_code == 1, result.output
    assert not result.output.rstrip().endswith("OK")
    assert (
        "PROBLEM: no COMMAND_ACK for SET_MESSAGE_INTERVAL LOCAL_POSITION_NED: the vehicle "
        "signs its frames: it requires MAVLink 2 signing" in result.output
    )
    assert vehicle.rejected_signature_count > 0
