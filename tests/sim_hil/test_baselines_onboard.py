"""A robot refuses the baselines: they need field data it does not have (sim_hil.baselines)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from waiting import scaled

from onboard.agent_cli import EXIT_BAD_CONFIG
from onboard.agent_config import parse_agent_config
from onboard.config import ConfigError


def robot(strategy: str) -> dict[str, object]:
    return {
        "robot_id": "r1",
        "autopilot": {
            "kind": "mavlink",
            "connection": "udpout:127.0.0.1:14550",
            "profile": "ardupilot_rover",
        },
        "light_sensor": {"kind": "simulated", "field": {"kind": "convex"}},
        "zenoh": {"security": {"kind": "none"}},
        "controller": {"strategy": strategy},
    }


@pytest.mark.parametrize(
    ("strategy", "why"),
    [
        ("oracle_gradient", "true gradient, which no robot can measure"),
        ("cooperative_gradient", "neighbours' field measurements, which robots do not share"),
        ("extremum_seeking", "simulation-only baseline the onboard agent does not implement"),
    ],
)
def test_the_agent_config_refuses_a_baseline_naming_it_and_why(strategy: str, why: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_agent_config(robot(strategy))
    (problem,) = info.value.problems
    assert problem.startswith(f"controller: strategy: {strategy} cannot run on a robot"), problem
    assert why in problem


def test_the_agent_config_accepts_the_strategy() -> None:
    assert parse_agent_config(robot("active_perception")).controller.strategy == (
        "active_perception"
    )


def test_swarm_agent_exits_with_the_bad_config_code(tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(robot("cooperative_gradient")))
    result = subprocess.run(
        [sys.executable, "-m", "onboard.cli", "agent", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )
    assert result.returncode == EXIT_BAD_CONFIG, result.stderr
    assert "strategy: cooperative_gradient cannot run on a robot" in result.stderr
    assert "AGENT-READY" not in result.stdout


def test_swarm_sitl_refuses_a_baseline_before_any_process_starts(tmp_path: Path) -> None:
    """SITL runs the robots' own agents: a baseline is refused once, up front, with exit 2,
    and nothing is started or written."""
    scenario = Path(__file__).resolve().parents[2] / "configs/scenarios/baseline_convex.yaml"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "onboard.cli",
            "sitl",
            str(scenario),
            "--headless",
            "--out",
            str(tmp_path / "run"),
            "--set",
            "controller.strategy=cooperative_gradient",
        ],
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=False,
    )
    assert result.returncode == 2
    assert "controller.strategy: cooperative_gradient" in result.stderr
    assert "swarm sim" in result.stderr
    assert not (tmp_path / "run").exists()


def test_only_simulated_robots_share_an_agent_process() -> None:
    """process.agents_per_process is SITL's: a real robot's config (a light sensor chip) is
    refused when several agents are asked of one process, as is one robot id twice."""
    configs = Path(__file__).parents[2] / "configs" / "agents"
    blimp, rover = str(configs / "blimp.yaml"), str(configs / "ground_robot.yaml")
    result = subprocess.run(
        [sys.executable, "-m", "onboard.cli", "agent", "--config", blimp, "--config", rover,
         "--config", blimp],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )  # fmt: skip
    assert result.returncode == EXIT_BAD_CONFIG, result.stderr
    assert "blimp1: light_sensor.kind is bh1750; only simulated robots share" in result.stderr
    assert "rover1: light_sensor.kind is tsl2591" in result.stderr
    assert "robot id blimp1 given twice" in result.stderr
    assert "start triggers differ" in result.stderr
    assert "AGENT-READY" not in result.stdout
