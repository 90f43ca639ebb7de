"""Every scenario file loads, runs and meets its own criteria; `swarm sim` keeps its contract."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from waiting import scaled

from onboard.config import ConfigError
from sim_hil.cli import sim_command
from sim_hil.lockstep import run_lockstep
from sim_hil.scenario import load_scenario

SCENARIOS = sorted(Path("configs/scenarios").glob("*.yaml"))
PAPER = {
    "Sim1 (left)",
    "Sim1 (right)",
    "Sim2 (left)",
    "Sim2 (right)",
    "Sim3 (left)",
    "Sim3 (right)",
    "SimLCT7agents (left)",
    "SimLCT7agents (right)",
    "SimLCTrandom (left)",
    "SimLCTrandom (right)",
}


def swarm(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "onboard.cli", *args],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )


def test_every_paper_figure_has_a_scenario() -> None:
    figures = {load_scenario(p).paper_figure for p in SCENARIOS}
    assert figures >= PAPER
    names = {p.stem for p in SCENARIOS}
    assert {"blimp_room", "ground_arena"} <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_scenario_meets_its_criteria(path: Path) -> None:
    metrics = run_lockstep(load_scenario(path)).metrics
    assert metrics.success, metrics
    # Inside its fence: the room it gives, or the open-plane default (scenario.default_arena).
    assert metrics.fence_violations == 0, metrics


def test_realistic_scenarios_respect_the_vehicle_speed_limit() -> None:
    for name, limit in (("blimp_room", 0.3), ("ground_arena", 0.2)):
        metrics = run_lockstep(load_scenario(f"configs/scenarios/{name}.yaml")).metrics
        assert metrics.max_speed <= limit + 1e-9


@pytest.mark.slow
def test_same_seed_gives_identical_trajectory_bytes(tmp_path: Path) -> None:
    path = "configs/scenarios/blimp_room.yaml"  # noise, dropouts and random draws
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        result = swarm("sim", path, "--out", str(out), "--set", "run.duration_s=20")
        assert result.returncode in (0, 1)
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    other = tmp_path / "c"
    swarm("sim", path, "--out", str(other), "--set", "run.duration_s=20", "--set", "seed=99")
    assert (other / "trajectory.csv").read_bytes() != (a / "trajectory.csv").read_bytes()


@pytest.mark.slow
def test_sim_command_writes_outputs_and_exit_codes(tmp_path: Path) -> None:
    ok = swarm(
        "sim",
        "configs/scenarios/sim1_left.yaml",
        "--out",
        str(tmp_path / "ok"),
        "--record-every",
        "10",
    )
    assert ok.returncode == 0, ok.stderr
    metrics = json.loads((tmp_path / "ok" / "metrics.json").read_text())
    for key in (
        "success",
        "time_to_goal_s",
        "final_center_distance",
        "min_center_distance",
        "level_curve_mae",
        "max_speed",
        "steps",
    ):
        assert key in metrics
    assert metrics["success"] is True
    header, *rows = (tmp_path / "ok" / "trajectory.csv").read_text().splitlines()
    assert header == "t,agent,x,y,z,qx,qy,nx,ny,ux,uy"
    assert len(rows) == 4 * (100 + 1)  # 1000 steps thinned by 10, plus the final state
    assert (tmp_path / "ok" / "plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Criteria that cannot hold in 0.5 s: exit 1, outputs still written.
    fail = swarm(
        "sim",
        "configs/scenarios/sim1_left.yaml",
        "--out",
        str(tmp_path / "fail"),
        "--set",
        "run.duration_s=0.5",
    )
    assert fail.returncode == 1
    assert json.loads((tmp_path / "fail" / "metrics.json").read_text())["success"] is False


@pytest.mark.slow
@pytest.mark.parametrize(
    ("override", "key"),
    [
        ("controller.mission.k1=-1", "controller.mission.k1: "),
        ("graph.kind=hexagon", "graph"),
        ("run.dt_s=fast", "run.dt_s"),
        ("swarm.initial_heading=[0, 0]", "swarm"),
        ("vehicle.max_speeed_mps=1", "vehicle.max_speeed_mps: unknown key"),
        ("controller.measurement.kind=inverse_intensity", "controller.measurement.kind"),
    ],
)
def test_bad_scenario_exits_2_naming_the_key(tmp_path: Path, override: str, key: str) -> None:
    result = swarm(
        "sim", "configs/scenarios/sim1_left.yaml", "--out", str(tmp_path), "--set", override
    )
    assert result.returncode == 2
    assert key in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.slow
def test_unreadable_and_non_mapping_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_scenario(bad)
    result = swarm("sim", str(bad), "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert "mapping" in result.stderr


@pytest.mark.slow
def test_the_terminal_and_metrics_json_count_the_same_steps(tmp_path: Path) -> None:
    # 0.5 s at dt 0.01: 50 steps taken, 51 states sampled (the initial one has no step).
    result = swarm(
        "sim",
        "configs/scenarios/sim1_left.yaml",
        "--out",
        str(tmp_path),
        "--set",
        "run.duration_s=0.5",
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert ", 50 steps -> " in result.stdout, result.stdout
    assert (metrics["steps"], metrics["samples"]) == (50, 51)


def test_an_interrupted_sim_says_so_and_exits_130(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Ctrl-C arrives while the simulator runs: Python raises KeyboardInterrupt there.
    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("sim_hil.lockstep.run_lockstep", interrupted)
    monkeypatch.setattr("onboard.warmup.warm_up", lambda **_kwargs: [])
    result = CliRunner().invoke(
        sim_command, ["configs/scenarios/sim1_left.yaml", "--out", str(tmp_path)]
    )
    assert result.exit_code == 130, result.output
    assert "sim1_left: interrupted" in result.stderr, result.stderr
    assert "FAILED" not in result.output
