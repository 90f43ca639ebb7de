"""Deploy provisions a MAVLink 2 signing key per robot, on by default: made once next to the
inventory's pki dir (0600 from the first byte), named in every robot's config as
autopilot.signing.key_file, shipped in the release's etc/pki/ with the Zenoh credentials;
an inventory opts out out loud (autopilot_signing: {kind: none})."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from deploy_fakes import wheelhouse_for

from drivers.mavlink.wire import signing_key_from_file
from onboard.agent_config import load_agent_config
from onboard.deploy.cli import deploy_command
from onboard.deploy.inventory import load_inventory, parse_inventory
from onboard.deploy.push import execute, plan_push

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "configs" / "inventory" / "example.yaml"
KEY_IN_RELEASE = "/opt/swarm/current/etc/pki/mavlink.key"


def _render(example: Path, out: Path) -> Any:
    return CliRunner().invoke(
        deploy_command, ["render", "--inventory", str(example), "--out", str(out)]
    )


def test_render_makes_one_key_per_robot_once_and_names_it_in_every_config(tmp_path, example):
    out = tmp_path / "configs"
    result = _render(example, out)
    assert result.exit_code == 0, result.output
    key_dir = example.parent / "pki" / "mavlink"
    assert key_dir.stat().st_mode & 0o777 == 0o700
    keys = {}
    for robot in ("blimp1", "blimp2", "blimp3", "blimp4"):
        path = key_dir / f"{robot}.key"
        assert path.stat().st_mode & 0o777 == 0o600
        keys[robot] = signing_key_from_file(str(path))
        config = load_agent_config(out / f"{robot}.yaml")
        assert config.autopilot.signing is not None
        assert str(config.autopilot.signing.key_file) == KEY_IN_RELEASE
    assert len(set(keys.values())) == 4  # a key of its own per robot
    assert "made the MAVLink signing key of blimp1" in result.output
    again = _render(example, out)
    assert "made the MAVLink signing key" not in again.output
    assert signing_key_from_file(str(key_dir / "blimp1.key")) == keys["blimp1"]  # kept


def test_an_inventory_opts_out_out_loud_and_a_robot_may_bring_its_own_key(tmp_path):
    document = yaml.safe_load(EXAMPLE.read_text())
    document["autopilot_signing"] = {"kind": "none"}
    inventory = parse_inventory(document, "x", tmp_path)
    assert inventory.agent_config(inventory.robots[0]).autopilot.signing is None
    assert inventory.signing_keys() is None
    document = yaml.safe_load(EXAMPLE.read_text())
    document["robots"][0]["autopilot"]["signing"] = {"passphrase": "lab bench"}
    inventory = parse_inventory(document, "x", tmp_path)
    own = inventory.agent_config(inventory.robots[0]).autopilot.signing
    assert own is not None
    assert own.passphrase is not None
    assert own.key_file is None


def test_a_damaged_key_is_refused_rather_than_replaced(tmp_path, example):
    key_dir = example.parent / "pki" / "mavlink"
    key_dir.mkdir(parents=True)
    (key_dir / "blimp2.key").write_text("not a key\n")
    result = _render(example, tmp_path / "configs")
    assert result.exit_code != 0
    assert (key_dir / "blimp2.key").read_text() == "not a key\n"


@pytest.mark.skipif(shutil.which("rsync") is None, reason="rsync is not installed")
def test_push_ships_the_key_0600_beside_the_zenoh_credentials(tmp_path, example):
    document = yaml.safe_load(example.read_text())
    document["robots"] = [
        {
            "robot_id": "r1",
            "host": f"local:{tmp_path / 'r1'}",
            "autopilot": {"connection": "udpout:127.0.0.1:1"},
            "light_sensor": {"kind": "bh1750"},
        }
    ]
    document["defaults"]["zenoh"] = {"session": {"kind": "embedded"}}
    document["defaults"]["blackbox"] = {"directory": str(tmp_path / "blackbox")}
    example.write_text(yaml.safe_dump(document))
    inventory = load_inventory(example)
    wheel = tmp_path / "active_perception_swarm-0.1.0-py3-none-any.whl"
    wheel.write_bytes(b"w")
    plans = plan_push(
        inventory,
        wheel,
        tmp_path / "staging",
        source="x",
        wheelhouse=wheelhouse_for(wheel, tmp_path / "wheels"),
    )
    (plan,) = plans
    pki_step = next(s for s in plan.steps if s.what.startswith("copy its credentials"))
    assert "--chmod=D700,F600" in pki_step.argv
    # Run only the copying steps: the install needs a venv this test does not build.
    copies = [s for s in plan.steps if s.argv[0] == "rsync" or "mkdir" in s.shell()]
    report = execute([type(plan)(plan.robot_id, tuple(copies))], lambda _line: None)
    assert report.failures == {}
    shipped = tmp_path / "r1" / "opt" / "swarm" / "releases" / "0.1.0" / "etc" / "pki"
    key = shipped / "mavlink.key"
    assert os.stat(key).st_mode & 0o777 == 0o600
    assert key.read_bytes() == (example.parent / "pki" / "mavlink" / "r1.key").read_bytes()
    assert (shipped / "robot.r1.g1.key").is_file()
