"""MavlinkConfig validation: errors name the key, profile rules are enforced at load time."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from pydantic import ValidationError

from drivers.mavlink.config import MavlinkConfig, load_mavlink_config
from drivers.mavlink.errors import SigningKeyError
from onboard.config import ConfigError

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "mavlink"
KEY_HEX = "00112233445566778899aabbccddeeff" * 2


def _config(**overrides: object) -> MavlinkConfig:
    document: dict[str, object] = {
        "connection": "udpin:127.0.0.1:14550",
        "profile": "ardupilot_rover",
    }
    document.update(overrides)
    return MavlinkConfig.model_validate(document)


def _problems(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as caught:
        load_mavlink_config(path)
    return caught.value.problems


@pytest.mark.parametrize("path", sorted(CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_example_config_loads(path):
    config = load_mavlink_config(path)
    assert config.kind == "mavlink"


def test_defaults_are_the_onboard_computer_with_arming_off():
    config = _config()
    assert config.component_id == 191
    assert config.arm is False
    assert config.heartbeat_rate_hz == 1.0
    assert config.timeouts.loss_heartbeats == 3
    assert config.effective_hold_mode == "HOLD"


def test_unknown_key_is_named_with_its_path(tmp_path):
    path = tmp_path / "fc.yaml"
    path.write_text("connection: udpin:127.0.0.1:14550\nprofile: px4\ntimeouts: {heartbeat_s: 3}\n")
    problems = _problems(path)
    assert any(p.startswith("timeouts.heartbeat_s: unknown key") for p in problems)


def test_bad_connection_string_is_named(tmp_path):
    path = tmp_path / "fc.yaml"
    path.write_text("connection: udpin:localhost\nprofile: px4\n")
    assert any(p.startswith("connection:") and "host:port" in p for p in _problems(path))


def test_overrides_apply_before_validation(tmp_path):
    path = tmp_path / "fc.yaml"
    path.write_text(
        "flight_controller: {connection: 'tcp:127.0.0.1:5760', profile: ardupilot_copter}\n"
    )
    config = load_mavlink_config(path, ["max_speed_mps=0.2", "arm=true"])
    assert (config.max_speed_mps, config.arm) == (0.2, True)


def test_px4_needs_a_stream_above_2_hz_and_a_pre_stream_over_1_s():
    with pytest.raises(ValidationError, match="exceed 2 Hz"):
        _config(profile="px4", setpoint_rate_hz=2.0)
    with pytest.raises(ValidationError, match="pre_stream_s must exceed 1 s"):
        _config(profile="px4", pre_stream_s=1.0)
    assert _config(profile="px4", setpoint_rate_hz=2.5, pre_stream_s=1.1).profile == "px4"


def test_blimp_must_speak_as_its_gcs_system_id():
    with pytest.raises(ValidationError, match="RC_CHANNELS_OVERRIDE only from its GCS"):
        _config(profile="ardupilot_blimp", system_id=1)
    config = _config(profile="ardupilot_blimp", system_id=42, blimp={"gcs_system_id": 42})
    assert config.blimp.gcs_system_id == 42


def test_hold_mode_must_exist_in_the_profile():
    with pytest.raises(ValidationError, match="hold_mode 'BRAKE' is not a ardupilot_rover mode"):
        _config(hold_mode="BRAKE")
    assert _config(profile="ardupilot_copter", hold_mode="LOITER").effective_hold_mode == "LOITER"


def test_gps_pose_needs_an_origin():
    with pytest.raises(ValidationError, match="needs origin"):
        _config(pose={"source": "global_position_int"})


def test_message_rates_must_name_real_messages():
    with pytest.raises(ValidationError, match="unknown MAVLink message 'LOCAL_POS'"):
        _config(message_rates_hz={"LOCAL_POS": 10})


def test_signing_takes_exactly_one_key_source():
    with pytest.raises(ValidationError, match="exactly one"):
        _config(signing={"key_hex": KEY_HEX, "passphrase": "x"})
    with pytest.raises(ValidationError, match="exactly one"):
        _config(signing={})
    with pytest.raises(ValidationError, match="need 32"):
        _config(signing={"key_hex": "abcd"})


def test_signing_key_sources_give_the_same_32_bytes(tmp_path):
    key = bytes.fromhex(KEY_HEX)
    raw_file, hex_file = tmp_path / "raw.key", tmp_path / "hex.key"
    raw_file.write_bytes(key)
    hex_file.write_text(KEY_HEX + "\n")
    assert _config(signing={"key_hex": KEY_HEX}).signing.load_key() == key
    assert _config(signing={"key_file": str(raw_file)}).signing.load_key() == key
    assert _config(signing={"key_file": str(hex_file)}).signing.load_key() == key
    passphrase = _config(signing={"passphrase": "blimp"}).signing.load_key()
    assert passphrase == hashlib.sha256(b"blimp").digest()


def test_key_file_problems_name_the_file(tmp_path):
    short = tmp_path / "short.key"
    short.write_bytes(b"\x01\x02\x03")
    with pytest.raises(SigningKeyError, match=r"short\.key"):
        _config(signing={"key_file": str(short)}).signing.load_key()
    with pytest.raises(SigningKeyError, match="cannot read"):
        _config(signing={"key_file": str(tmp_path / "missing.key")}).signing.load_key()


def test_signing_key_is_not_printed():
    config = _config(signing={"key_hex": KEY_HEX})
    assert KEY_HEX not in repr(config)


def test_a_robots_agent_config_is_read_by_its_autopilot_section(tmp_path):
    path = tmp_path / "blimp1.yaml"
    path.write_text(
        "robot_id: blimp1\n"
        "autopilot:\n"
        "  kind: mavlink\n"
        "  connection: /dev/ttyAMA0\n"
        "  profile: ardupilot_rover\n"
        "  signing: {key_file: /opt/swarm/current/etc/pki/mavlink.key}\n"
        "zenoh: {swarm_id: lab}\n"
    )
    config = load_mavlink_config(path, ["baud_rate=921600"])
    assert config.connection == "/dev/ttyAMA0"
    assert config.baud_rate == 921600
    assert config.signing is not None
    assert str(config.signing.key_file) == "/opt/swarm/current/etc/pki/mavlink.key"


AGENT_CONFIGS = CONFIGS.parent / "agents"


@pytest.mark.parametrize("path", sorted(AGENT_CONFIGS.glob("*.yaml")), ids=lambda p: p.name)
def test_fc_check_reads_every_example_robot_config_with_its_key_paths(path):
    # `swarm fc-check configs/agents/blimp.yaml --set autopilot.arm=true`: the robot config's
    # own key paths work, as with `swarm start --set`; the section-relative ones still do.
    config = load_mavlink_config(path, ["autopilot.max_speed_mps=0.1", "arm=true"])
    assert (config.max_speed_mps, config.arm) == (0.1, True)


def test_problems_in_a_robot_config_name_the_robot_configs_key(tmp_path):
    path = tmp_path / "blimp1.yaml"
    path.write_text(
        "robot_id: blimp1\nautopilot: {kind: mavlink, connection: /dev/ttyAMA0,"
        " profile: px4, setpoint_hz: 3}\n"
    )
    assert any(p.startswith("autopilot.setpoint_hz: unknown key") for p in _problems(path))
