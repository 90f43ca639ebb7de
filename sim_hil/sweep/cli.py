"""``swarm sweep``: run a parameter sweep of lockstep simulations (docs/sweeps.md).

    swarm sweep SPEC.yaml --out DIR [--workers N] [--scheduler tcp://HOST:PORT]
                [--set key.path=value ...]

Writes DIR/results.csv (one row per run, appended as runs finish), DIR/sweep.json (the
spec's hashes, for resuming), DIR/report.md and its PNG figures. Run again with the same
spec and --out to resume a killed sweep. Exit code 0 when every run completed (whatever its
criteria said), 1 when some run could not run or the sweep was interrupted, 2 for a bad
spec, --out or --scheduler (nothing has run then).

Only click is imported here: the sweep's modules (numba, matplotlib, Dask) load when the
command runs, so ``swarm --help`` and ``swarm sweep --help`` stay fast.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, NoReturn

import click

from onboard.extras import require_extras

EXIT_SUCCESS, EXIT_RUNS_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _fail(message: str, problems: list[str] | None = None, code: int = EXIT_BAD_INPUT) -> NoReturn:
    click.echo(f"error: {message}", err=True)
    for problem in problems or []:
        click.echo(f"  {problem}", err=True)
    sys.exit(code)


@click.command("sweep")
@click.argument("spec_path", metavar="SPEC.yaml", type=click.Path(path_type=Path))
@click.option(
    "--out",
    "out",
    required=True,
    type=click.Path(path_type=Path, file_okay=False),
    help="Directory for results.csv, report.md and the figures (resumes a sweep already there).",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=None,
    help="Local worker processes [default: every core].",
)
@click.option(
    "--scheduler",
    metavar="tcp://HOST:PORT",
    default=None,
    help="Run on the Dask cluster of this scheduler instead of locally.",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a key of the base scenario for every run (as swarm sim --set); "
    "part of what a resume checks.",
)
def sweep_command(
    spec_path: Path,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    overrides: tuple[str, ...],
) -> None:
    """Run a parameter sweep of lockstep simulations; resumable."""
    require_extras("sweep", "matplotlib", "scipy")  # the report's figures, the fields
    from onboard.config import ConfigError
    from onboard.output import OutputDirError, writable_directory
    from sim_hil.sweep.executors import DaskExecutor, ExecutorError, LocalExecutor
    from sim_hil.sweep.journal import JournalError
    from sim_hil.sweep.runner import plan_sweep, run_sweep

    if workers is not None and scheduler is not None:
        _fail("--workers is for local workers; a Dask cluster has its own (--scheduler)")
    try:
        plan = plan_sweep(spec_path, list(overrides))
    except ConfigError as exc:
        _fail(f"bad sweep {exc.source}:", exc.problems)
    try:
        writable_directory(out)
    except OutputDirError as exc:
        _fail(str(exc))
    executor: LocalExecutor | DaskExecutor
    if scheduler is not None:
        try:
            executor = DaskExecutor(scheduler)
        except ValueError as exc:
            _fail(str(exc))
    else:
        executor = LocalExecutor(workers)
        from onboard.warmup import warm_up

        # Compile once here, not once per worker, when the cache is cold (onboard.warmup).
        warm_up(report=lambda line: click.echo(line, err=True))

    progress = _Progress()
    try:
        summary = run_sweep(
            plan, out, executor, on_start=progress.start, on_outcome=progress.advance
        )
    except JournalError as exc:
        _fail(str(exc))
    except ExecutorError as exc:
        _fail(str(exc), code=EXIT_RUNS_FAILED)
    except KeyboardInterrupt:
        _fail(
            f"interrupted: the finished runs are in {out}; run again to resume",
            code=EXIT_RUNS_FAILED,
        )
    finally:
        progress.stop()
    where = f"Dask at {scheduler}" if scheduler else f"{executor.workers} local workers"
    click.echo(
        f"{plan.title}: {summary.planned} runs ({summary.ran} now, {summary.resumed} resumed) "
        f"on {where}: {summary.succeeded} met the criteria, {summary.errors} could not run; "
        f"{summary.seconds:.1f} s -> {summary.report}"
    )
    sys.exit(EXIT_RUNS_FAILED if summary.errors else EXIT_SUCCESS)


class _Progress:
    """A rich progress bar on stderr when it is a terminal; nothing otherwise."""

    def __init__(self) -> None:
        self._bar: Any = None
        self._task: Any = None
        self._succeeded = 0

    def start(self, done: int, total: int) -> None:
        from rich.console import Console

        console = Console(stderr=True)
        if not console.is_terminal:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._bar = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[succeeded]} ok"),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
        )
        self._bar.start()
        self._task = self._bar.add_task("sweep", total=total, completed=done, succeeded=0)

    def advance(self, outcome: Any) -> None:
        if self._bar is None:
            return
        if outcome.metrics is not None and outcome.metrics.get("success"):
            self._succeeded += 1
        self._bar.update(self._task, advance=1, succeeded=self._succeeded)

    def stop(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
