"""A sweep from spec to report: expand, check every run against the scenario, skip the runs
a previous attempt finished, execute the rest, journal each as it finishes, report."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sim_hil.sweep.executors import Executor
from sim_hil.sweep.journal import Journal, pending
from sim_hil.sweep.report import write_report
from sim_hil.sweep.run import RunOutcome, RunTask
from sim_hil.sweep.spec import (
    SweepRun,
    SweepSpec,
    base_document,
    check_against_scenario,
    expand_runs,
    load_spec,
    spec_digest,
)


@dataclass(frozen=True)
class PlannedSweep:
    """A checked spec: its runs and the base scenario document each run starts from."""

    spec: SweepSpec
    title: str
    document: dict[str, Any]
    runs: list[SweepRun]
    digest: dict[str, str]


@dataclass(frozen=True)
class SweepSummary:
    planned: int
    resumed: int  # finished by an earlier attempt, skipped
    ran: int  # finished by this attempt
    succeeded: int  # runs (all attempts) whose criteria held
    errors: int  # runs (all attempts) that could not run
    seconds: float
    report: Path


def plan_sweep(spec_path: Path, overrides: list[str] | None = None) -> PlannedSweep:
    """Load the spec and check every run against the scenario; ConfigError says what is
    wrong, naming the key path, before anything has run."""
    spec = load_spec(spec_path)
    document = base_document(spec, overrides)
    runs = expand_runs(spec)
    check_against_scenario(spec, document, runs)
    return PlannedSweep(
        spec, spec.name or spec_path.stem, document, runs, spec_digest(spec, document)
    )


def run_sweep(
    plan: PlannedSweep,
    out: Path,
    executor: Executor,
    *,
    on_start: Callable[[int, int], None] | None = None,
    on_outcome: Callable[[RunOutcome], None] | None = None,
) -> SweepSummary:
    """Run what is left of the sweep into ``out``; ``on_start(done, total)`` once before the
    first run, ``on_outcome`` after each run is journalled. JournalError if ``out`` holds
    another sweep; ExecutorError if the executor fails (finished rows are kept)."""
    started = time.perf_counter()
    journal = Journal(out, plan.spec, plan.digest, plan.runs)
    with journal:
        done = journal.open()
        todo = pending(plan.runs, done)
        if on_start is not None:
            on_start(len(plan.runs) - len(todo), len(plan.runs))
        tasks = (
            RunTask(run, plan.document, plan.spec.fixed, str(plan.spec.scenario)) for run in todo
        )
        ran = 0
        if todo:
            with executor:
                for outcome in executor.outcomes(tasks):
                    journal.append(outcome)
                    ran += 1
                    if on_outcome is not None:
                        on_outcome(outcome)
        rows = journal.finish()
    report = write_report(plan.spec, rows, out, title=plan.title, planned_runs=len(plan.runs))
    return SweepSummary(
        planned=len(plan.runs),
        resumed=len(done),
        ran=ran,
        succeeded=sum(row["success"] == "True" for row in rows),
        errors=sum(bool(row["error"]) for row in rows),
        seconds=time.perf_counter() - started,
        report=report,
    )
