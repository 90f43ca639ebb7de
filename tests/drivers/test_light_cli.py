"""``swarm calibrate`` end to end on a fake BH1750: prompts, phases, the written config."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from fake_i2c import FakeClock, FakeI2CBus
from fake_i2c_bh1750 import FakeBh1750

from drivers.light import cli
from onboard.cli import main

ROBOT_YAML = """\
robot_id: blimp3
light_sensor:
  kind: bh1750
  address: 0x23
controller:
  mission: {kind: source_seeking, k1: 1.0}
  measurement: {kind: inverse_intensity}
  filter: {kind: none}
"""


@pytest.fixture
def fake_robot(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, Any]:
    """A robot config file and a fake BH1750 whose light follows the operator's steps."""
    clock = FakeClock()
    chip = FakeBh1750(clock, lux=150.0, seed=2)
    phases = {"dark": 0.0, "lit": 300.0}

    def open_on_fake_bus(config: Any, _clock: Any, **_: Any) -> Any:
        return cli_open(config, clock, bus=FakeI2CBus({0x23: chip}))

    def operator(message: str, skip: bool) -> None:
        lit = message.startswith("Lit")
        chip.lux = phases["lit" if lit else "dark"]
        chip.relative_noise = 0.02 if lit else 0.0

    cli_open = cli.open_light_sensor
    monkeypatch.setattr(cli, "open_light_sensor", open_on_fake_bus)
    monkeypatch.setattr(cli, "wait_for_operator", operator)
    monkeypatch.setattr(cli, "clock", clock)
    monkeypatch.setattr(cli, "sleep", clock.advance)
    path = tmp_path / "blimp3.yaml"
    path.write_text(ROBOT_YAML)
    return {"path": path, "chip": chip}


def test_calibrate_writes_the_fitted_noise_and_keeps_a_backup(fake_robot: dict[str, Any]) -> None:
    path: Path = fake_robot["path"]
    result = CliRunner().invoke(cli.calibrate_command, ["--config", str(path), "--samples", "300"])
    assert result.exit_code == 0, result.output
    written = yaml.safe_load(path.read_text())
    assert written["robot_id"] == "blimp3"
    assert written["light_sensor"] == {"kind": "bh1750", "address": 0x23, "dark_lux": 0.0}
    filter_section = written["controller"]["filter"]
    assert filter_section["kind"] == "kalman"
    # The fake's light had 2 % relative noise; 300 samples estimate it within about 10 %.
    assert filter_section["relative_noise"] == pytest.approx(0.02, rel=0.15)
    assert filter_section["noise_floor"] > 0.0
    assert written["controller"]["mission"] == {"kind": "source_seeking", "k1": 1.0}
    assert path.with_name("blimp3.yaml.bak").read_text() == ROBOT_YAML
    assert "relative_noise" in result.output


def test_dry_run_leaves_the_file_alone(fake_robot: dict[str, Any]) -> None:
    path: Path = fake_robot["path"]
    result = CliRunner().invoke(
        cli.calibrate_command, ["--config", str(path), "--samples", "20", "--dry-run"]
    )
    assert result.exit_code == 0, result.output
    assert path.read_text() == ROBOT_YAML
    assert not path.with_name("blimp3.yaml.bak").exists()


def test_a_covered_lit_phase_fails_without_writing(
    fake_robot: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    path: Path = fake_robot["path"]
    monkeypatch.setattr(cli, "wait_for_operator", lambda message, skip: None)
    fake_robot["chip"].lux = 0.0  # the operator never uncovers the sensor
    result = CliRunner().invoke(cli.calibrate_command, ["--config", str(path), "--samples", "20"])
    assert result.exit_code != 0
    assert "lit phase" in result.output
    assert path.read_text() == ROBOT_YAML


def test_a_bad_light_sensor_section_names_the_key(fake_robot: dict[str, Any]) -> None:
    path: Path = fake_robot["path"]
    path.write_text(ROBOT_YAML.replace("address: 0x23", "adress: 0x23"))
    result = CliRunner().invoke(cli.calibrate_command, ["--config", str(path)])
    assert result.exit_code != 0
    assert "light_sensor.adress" in result.output


def test_a_missing_chip_is_reported_with_the_fix(
    fake_robot: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    fake_robot["chip"].fail_always()
    result = CliRunner().invoke(cli.calibrate_command, ["--config", str(fake_robot["path"])])
    assert result.exit_code != 0
    assert "i2cdetect" in result.output


def test_swarm_dispatcher_has_the_calibrate_command() -> None:
    result = CliRunner().invoke(main, ["calibrate", "--help"])
    assert result.exit_code == 0
    assert "--samples" in result.output
