"""`swarm sitl` without processes: when the runner's loop ends a run, from a live swarm faked
in memory (the monitor's positions set by hand, a supervisor whose children never fail), and
what the command says and exits with for a run that ended so."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from click.testing import CliRunner

from sim_hil.fields import make_field
from sim_hil.metrics import MissionMetrics
from sim_hil.scenario import load_scenario
from sim_hil.sitl import runner
from sim_hil.sitl.cli import sitl_command
from sim_hil.sitl.runner import LiveSwarm, SitlResult

SCENARIO = "configs/scenarios/sim1_left.yaml"


class NoFailures:
    def first_failure(self) -> None:
        return None


def follow(overrides: list[str], *, stop_at_goal: bool = True, duration_s: float = 0.5) -> str:
    """Run the runner's loop on a swarm sitting at the source from the start: its goal is met
    at once, so the loop ends at the goal or runs on to ``duration_s``."""
    scenario = load_scenario(SCENARIO, overrides)
    ids = [f"r{i + 1}" for i in range(scenario.swarm.count)]
    live = LiveSwarm(ids)
    live.positions[:] = 0.0  # the convex field's source
    live.alive = set(ids)
    return runner._follow(
        scenario=scenario,
        live=live,
        field_model=make_field(scenario.field),
        duration_s=duration_s,
        stop_at_goal=stop_at_goal,
        supervisor=NoFailures(),
        stop_event=threading.Event(),  # type: ignore[arg-type]
        on_progress=None,
        result=SitlResult(None, "", None),  # type: ignore[arg-type]
    )


@pytest.fixture(autouse=True)
def no_grace(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runner, "GOAL_GRACE_S", 0.0)


def test_a_run_stops_at_its_goal_by_default() -> None:
    assert follow([]) == "criteria"
    assert follow(["run.stop_at_goal=true"]) == "criteria"


def test_run_stop_at_goal_false_keeps_the_mission_running_to_its_duration() -> None:
    assert follow(["run.stop_at_goal=false"]) == "duration"


def test_no_stop_at_goal_keeps_the_mission_running_to_its_duration() -> None:
    assert follow([], stop_at_goal=False) == "duration"
    assert follow(["run.stop_at_goal=true"], stop_at_goal=False) == "duration"


@pytest.fixture
def own_signal_handlers() -> Iterator[None]:
    """sitl_command installs SIGINT and SIGTERM handlers: pytest's come back after."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


@pytest.mark.usefixtures("own_signal_handlers")
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_sitl_run_says_so_and_exits_128_plus_the_signal(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: int, code: int
) -> None:
    # The run as run_sitl ends it on Ctrl-C: the signal handler's stop, then the metrics
    # of the part that ran, whose criteria (4 s into a 25 s approach) did not hold.
    failed = MissionMetrics(
        success=False,
        time_to_goal_s=None,
        final_center_distance=3.0,
        min_center_distance=2.0,
        level_curve_mae=None,
        max_speed=0.2,
        steps=40,
        duration_s=4.0,
    )

    def run_sitl(scenario: object, out: Path, **_kwargs: object) -> SitlResult:
        handler = signal.getsignal(sig)
        assert callable(handler)
        handler(sig, None)
        return SitlResult(failed.with_recording([]), "interrupted", out)

    monkeypatch.setattr(runner, "run_sitl", run_sitl)
    monkeypatch.setattr("onboard.warmup.warm_up", lambda **_kwargs: [])
    result = CliRunner().invoke(sitl_command, [SCENARIO, "--out", str(tmp_path), "--headless"])
    assert result.exit_code == code, result.output
    assert "sim1_left: INTERRUPTED" in result.stderr, result.stderr
    assert "criteria FAILED" not in result.stderr


def test_without_a_scenario_an_installed_wheel_says_where_the_default_lives(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # An installed wheel has no configs/: `swarm sitl` there once said "bad scenario
    # .../site-packages/configs/scenarios/blimp_room.yaml: cannot read".
    from sim_hil.sitl import cli

    monkeypatch.setattr(
        cli, "default_scenario_path", lambda: tmp_path / "configs" / "scenarios" / "x.yaml"
    )
    result = CliRunner().invoke(sitl_command, ["--out", str(tmp_path / "run")])
    assert result.exit_code == 2
    assert "no SCENARIO given" in result.output
    assert "checkout of the repository" in result.output
    assert not (tmp_path / "run").exists()
