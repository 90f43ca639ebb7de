"""``swarm sim``: run a scenario in the lockstep simulator.

    swarm sim SCENARIO.yaml --out DIR [--set key.path=value ...] [--record-every K]

Writes DIR/metrics.json, DIR/trajectory.csv and DIR/plot.png. Exit code 0 when the
scenario's criteria hold, 1 when they fail, 2 for a bad scenario (one message naming each
bad key), 130 when interrupted (Ctrl-C: nothing is written, no verdict is given).
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import click

from onboard.config import ConfigError
from onboard.extras import require_extras
from onboard.output import OutputDirError, writable_directory
from sim_hil.scenario import LevelCurveCriteria, Scenario, load_scenario

EXIT_SUCCESS, EXIT_CRITERIA_FAILED, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED = 130
"""Interrupted by SIGINT (Ctrl-C): the shell's 128 + signal number, so a script tells an
interrupted run from one whose criteria failed. ``swarm sitl`` stopped by another signal
exits with 128 + that signal's number (interrupted_exit_code)."""


def interrupted_exit_code(signum: int) -> int:
    """The exit code of a run a signal stopped: 128 + its number (SIGINT 130, SIGTERM 143)."""
    return 128 + signum


class SignalStop(threading.Event):
    """The stop a signal handler sets, remembering which signal it was (the exit code's)."""

    signum: int | None = None

    def set_by(self, signum: int) -> None:
        self.signum = signum
        self.set()


def load_or_exit(path: Path, overrides: list[str]) -> Scenario:
    """Load a scenario or print why not and exit with code 2."""
    try:
        return load_scenario(path, overrides)
    except ConfigError as exc:
        click.echo(f"error: bad scenario {exc.source}:", err=True)
        for problem in exc.problems:
            click.echo(f"  {problem}", err=True)
        sys.exit(EXIT_BAD_INPUT)


def write_outputs(result: object, out: Path) -> None:
    import numpy as np

    from sim_hil.lockstep import SimulationResult
    from sim_hil.metrics import closest_approach
    from sim_hil.plot import save_figure, trajectory_figure

    assert isinstance(result, SimulationResult)
    out.mkdir(parents=True, exist_ok=True)
    metrics = result.metrics.to_json()
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (out / "trajectory.csv").write_text(result.trajectory.to_csv())
    scenario = result.scenario
    level = isinstance(scenario.criteria, LevelCurveCriteria)
    bands = np.array(scenario.altitude_bands_m())
    save_figure(
        out / "plot.png",
        trajectory_figure(
            result.trajectory.positions_m,
            n_hat=result.trajectory.n_hat,
            source_m=result.field.source_m,
            field_z=result.field.z,
            edges=result.final_edges,
            title=f"{scenario.name}: {scenario.description}",
            z_desired=scenario.controller.z_desired if level else None,
            fence=scenario.arena.arena() if scenario.arena is not None else None,
            closest_approach=closest_approach(result.trajectory.positions_m, bands),
            robot_ids=[f"agent {i}" for i in range(result.trajectory.positions_m.shape[1])],
            times_s=result.trajectory.times_s,
            z=result.trajectory.z,
            min_separation_m=scenario.safety.min_separation_m,
            altitude_bands_m=bands,
        ),
    )


@click.command("sim")
@click.argument("scenario_path", metavar="SCENARIO.yaml", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path, file_okay=False),
    help="Directory for metrics.json, trajectory.csv and plot.png.",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a scenario key; the value is parsed as YAML. Repeatable.",
)
@click.option(
    "--record-every",
    default=1,
    show_default=True,
    type=click.IntRange(min=1),
    help="Record every K-th step in trajectory.csv (thins long runs).",
)
def sim_command(
    scenario_path: Path, out: Path, overrides: tuple[str, ...], record_every: int
) -> None:
    """Run SCENARIO.yaml in the deterministic lockstep simulator."""
    require_extras("sim", "matplotlib", "scipy")  # the plot, the field's maximum
    from sim_hil.lockstep import run_lockstep

    scenario = load_or_exit(scenario_path, list(overrides))
    try:
        writable_directory(out)
    except OutputDirError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_BAD_INPUT)
    from onboard.warmup import warm_up

    try:
        warm_up(report=lambda line: click.echo(line, err=True))
        from sim_hil.threaded import THREADED_MIN_AGENTS

        if scenario.swarm.count >= THREADED_MIN_AGENTS:  # its loops run on every core
            warm_up(["threaded"], report=lambda line: click.echo(line, err=True))
        try:
            result = run_lockstep(scenario, record_every=record_every)
        except ValueError as exc:  # e.g. an impossible random placement
            click.echo(f"error: bad scenario {scenario_path}: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)
    except KeyboardInterrupt:  # Ctrl-C: no verdict on a run that did not finish
        click.echo(f"{scenario.name}: interrupted: no verdict, nothing written to {out}", err=True)
        sys.exit(EXIT_INTERRUPTED)
    write_outputs(result, out)
    m = result.metrics
    verdict = "success" if m.success else "criteria FAILED"
    ttg = "n/a" if m.time_to_goal_s is None else f"{m.time_to_goal_s:.2f} s"
    mae = "" if m.level_curve_mae is None else f", level-curve MAE {m.level_curve_mae:.4f}"
    click.echo(
        f"{scenario.name}: {verdict}: time to goal {ttg}, final centre distance "
        f"{m.final_center_distance:.3f} m{mae}, {m.steps} steps -> {out}"
    )
    sys.exit(EXIT_SUCCESS if m.success else EXIT_CRITERIA_FAILED)
