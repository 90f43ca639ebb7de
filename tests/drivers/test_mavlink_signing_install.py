"""swarm fc-check --install-signing-key against the SITL vehicle, which takes SETUP_SIGNING
the way ArduPilot does (refused while armed, active at once): the key goes in, a signed
command is ACKed, and from then on the vehicle drops what is not signed with it."""

from __future__ import annotations

import secrets

import pytest
from click.testing import CliRunner
from waiting import scaled

from drivers.mavlink.cli import fc_check_command
from drivers.mavlink.errors import CommandTimeoutError


def _config(tmp_path, vehicle, key_hex: str | None, heartbeat_wait_s: float = 3.0) -> str:
    signing = ""
    if key_hex is not None:
        key_file = tmp_path / "mavlink.key"
        key_file.write_text(key_hex + "\n")
        signing = f"  signing: {{key_file: {key_file}}}\n"
    path = tmp_path / "robot.yaml"
    path.write_text(
        "flight_controller:\n"
        "  kind: mavlink\n"
        f"  connection: udpout:127.0.0.1:{vehicle.port}\n"
        "  profile: ardupilot_rover\n"
        "  message_rates_hz: {SYS_STATUS: 1.0}\n"
        f"  timeouts: {{heartbeat_wait_s: {scaled(heartbeat_wait_s)}, "
        f"command_ack_s: {scaled(0.5)}}}\n" + signing
    )
    return str(path)


@pytest.mark.slow
def test_the_key_is_installed_and_a_signed_command_is_acked(
    sitl, tmp_path, make_config, open_driver
):
    vehicle = sitl("ardupilot_rover")
    key_hex = secrets.token_hex(32)
    result = CliRunner().invoke(
        fc_check_command, [_config(tmp_path, vehicle, key_hex), "--install-signing-key"]
    )
    assert result.exit_code == 0, result.output
    assert "signing key installed: a signed command was ACKed" in result.output
    assert vehicle.codec.signing_key == bytes.fromhex(key_hex)
    again = CliRunner().invoke(
        fc_check_command, [_config(tmp_path, vehicle, key_hex), "--install-signing-key"]
    )
    assert again.exit_code == 0, again.output
    assert "already signs with this key" in again.output
    # Without the key, the vehicle now drops our commands.
    driver = open_driver(
        make_config(
            vehicle, message_rates_hz={}, timeouts={"command_ack_s": 0.3, "command_attempts": 1}
        )
    )
    try:
        driver.set_message_interval("SYS_STATUS", 1.0)
    except CommandTimeoutError:
        pass
    else:
        raise AssertionError("an unsigned command was ACKed after the key was installed")
    assert driver.health().vehicle_signs


def test_an_armed_vehicle_is_refused_and_keeps_running_unsigned(sitl, tmp_path):
    vehicle = sitl("ardupilot_rover")
    vehicle.rules.armed = True
    result = CliRunner().invoke(
        fc_check_command,
        [_config(tmp_path, vehicle, secrets.token_hex(32)), "--install-signing-key"],
    )
    assert result.exit_code == 1
    assert "the vehicle is ARMED" in result.output
    assert vehicle.codec.signing_key is None
    assert vehicle.signing_setups == 0


@pytest.mark.slow
def test_a_vehicle_keyed_otherwise_is_reported_not_overwritten(sitl, tmp_path):
    old_key = "11" * 32
    vehicle = sitl("ardupilot_rover", signing_key_hex=old_key)
    # Each signed attempt waits out the heartbeat timeout: the vehicle's frames fail our key.
    config = _config(tmp_path, vehicle, secrets.token_hex(32), heartbeat_wait_s=1.5)
    result = CliRunner().invoke(fc_check_command, [config, "--install-signing-key"])
    assert result.exit_code == 1
    assert "the vehicle did not take the key" in result.output
    assert vehicle.codec.signing_key == bytes.fromhex(old_key)


def test_a_config_without_a_key_has_nothing_to_install(sitl, tmp_path):
    vehicle = sitl("ardupilot_rover")
    result = CliRunner().invoke(
        fc_check_command, [_config(tmp_path, vehicle, None), "--install-signing-key"]
    )
    assert result.exit_code == 1
    assert "autopilot.signing names no key" in result.output
