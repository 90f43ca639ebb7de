"""The ground station's configuration and command line, and size-based rotation."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from drivers.mcap_log.reader import read_log
from drivers.zenoh_link.config import ClientSession, EmbeddedSession, ZenohConfig
from drivers.zenoh_link.messages import TelemetryMessage
from groundstation.cli import gcs_command, load_zenoh_config
from groundstation.recording import GcsRecording
from groundstation.replay.recording import load_recordings
from onboard.config import ConfigError

CONFIGS = Path(__file__).parents[2] / "configs"


@pytest.mark.parametrize("path", sorted((CONFIGS / "zenoh").glob("*.yaml")), ids=lambda p: p.name)
def test_every_example_zenoh_config_loads(path: Path) -> None:
    config = load_zenoh_config(path, None)
    assert config.swarm_id


@pytest.mark.parametrize("path", sorted((CONFIGS / "agents").glob("*.yaml")), ids=lambda p: p.name)
def test_an_agent_config_gives_its_zenoh_section(path: Path) -> None:
    config = load_zenoh_config(path, None)
    assert config.swarm_id in {"lab", "arena"}


def test_defaults_and_swarm_id_override() -> None:
    config = load_zenoh_config(None, "field")
    assert config.swarm_id == "field"
    assert isinstance(config.session, EmbeddedSession)
    client = load_zenoh_config(CONFIGS / "zenoh" / "client.yaml", "other")
    assert isinstance(client.session, ClientSession)
    assert client.swarm_id == "other"


def test_bad_config_names_the_key(tmp_path: Path) -> None:
    path = tmp_path / "z.yaml"
    path.write_text("swarm_id: lab\nsession: {kind: peer, lisen: [tcp/127.0.0.1:7447]}\n")
    with pytest.raises(ConfigError) as raised:
        load_zenoh_config(path, None)
    # The key path as written: the union's kind (peer) is no key of the file.
    assert any(problem.startswith("session.lisen") for problem in raised.value.problems)
    result = CliRunner().invoke(gcs_command, ["--zenoh-config", str(path), "--no-tui"])
    assert result.exit_code == 2
    assert "lisen" in result.output


def test_bad_swarm_id_is_refused_before_anything_opens(tmp_path: Path) -> None:
    result = CliRunner().invoke(gcs_command, ["--swarm-id", "a/b", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "swarm_id" in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("origin", "said"), [("91,0", "not usable"), ("north", "LAT,LON"), ("1,2,3", "LAT,LON")]
)
def test_a_bad_origin_is_refused_before_anything_opens(
    tmp_path: Path, origin: str, said: str
) -> None:
    result = CliRunner().invoke(gcs_command, ["--origin", origin, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "--origin" in result.output
    assert said in result.output
    assert not (tmp_path / "o").exists()


def test_long_sessions_rotate_into_complete_files_that_replay_merges(tmp_path: Path) -> None:
    # Random z values, so zstd cannot squeeze the messages into one small file.
    random.seed(1)
    count = 3000
    with GcsRecording.open(tmp_path, max_file_bytes=64 * 1024, chunk_size_bytes=8192) as rec:
        for seq in range(count):
            message = TelemetryMessage(
                robot_id="b1",
                seq=seq,
                timestamp_s=seq / 50,
                wall_time_s=1.8e9 + seq / 50,
                z_measured=random.random(),
                neighbour_ids=("b2", "b3"),
                loop_rate_hz=50.0,
            )
            rec.record(message, message.encode(), 1_800_000_000 * 10**9 + seq * 20_000_000)
        paths = rec.paths
    assert len(paths) >= 3
    for path in paths:
        log = read_log(path)
        assert log.mode == "indexed"
        assert log.problem is None
    merged = load_recordings(paths)
    assert [r.message.seq for r in merged.records] == list(range(count))


def test_an_unwritable_recording_directory_is_a_clear_error(tmp_path: Path, loopback: Any) -> None:
    config = tmp_path / "z.yaml"
    config.write_text(loopback.yaml(loopback.listener(loopback.free_port())))
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(
        gcs_command,
        ["--zenoh-config", str(config), "--out", str(blocker / "rec"), "--no-tui", "--no-rerun"],
    )
    assert result.exit_code == 2
    assert f"cannot write {blocker / 'rec'}: Not a directory" in result.output


@pytest.mark.slow
def test_an_unreachable_router_is_a_clear_error_and_leaves_no_file(
    tmp_path: Path, loopback: Any
) -> None:
    config = tmp_path / "client.yaml"
    unreachable = ZenohConfig(
        swarm_id="t",
        session=ClientSession(connect=(f"tcp/127.0.0.1:{loopback.free_port()}",)),
    )
    config.write_text(loopback.yaml(unreachable))
    out = tmp_path / "rec"
    result = CliRunner().invoke(
        gcs_command, ["--zenoh-config", str(config), "--out", str(out), "--no-tui", "--no-rerun"]
    )
    assert result.exit_code == 2
    assert "swarm gcs:" in result.output
    assert not out.exists()
