"""One run of a sweep, as a worker executes it: the scenario with its overrides, run in the
lockstep simulator in this process, reduced to its row of results.csv.

The same function runs in a local worker process and on a Dask worker. A worker loads the
numba-compiled code once (``prepare_worker``: the local pool's initializer, and on a Dask
worker the first run or ``Client.run``), so a run costs the simulation plus the scenario's
validation, a few milliseconds.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from sim_hil.sweep.spec import SweepRun

_prepared = False


def prepare_worker() -> None:
    """Import the simulator and load (or compile) its numba code, once per process."""
    global _prepared  # noqa: PLW0603 - once per worker process, by design
    if _prepared:
        return
    from onboard.warmup import warm_up

    # The sweep's own process warmed the cache before it started local workers, so this
    # only loads; a Dask worker on another machine may compile, and says so in its log.
    warm_up(report=lambda _line: None)
    import numba

    # The sweep runs a worker per core: a run's own threads (sim_hil.threaded) would only
    # fight the other workers for the same cores.
    numba.set_num_threads(1)
    _prepared = True


@dataclass(frozen=True)
class RunTask:
    """What a worker needs for one run; small and picklable (a Dask worker may be remote)."""

    run: SweepRun
    document: dict[str, Any]  # the base scenario document, with the CLI's overrides
    fixed: dict[str, Any] = field(default_factory=dict)  # the spec's set:
    source: str = "scenario"  # named in error messages


@dataclass(frozen=True)
class RunOutcome:
    """A finished run: its metrics (metrics.json's fields) or why it could not run."""

    run: SweepRun
    metrics: dict[str, Any] | None
    error: str | None
    sim_s: float  # wall time of the lockstep simulation alone
    worker_s: float  # wall time in the worker, the simulation included


def execute(task: RunTask) -> RunOutcome:
    """Run one task: validate its scenario, simulate it, return its metrics.

    A run that raises (an impossible random placement, a defect that only some parameter
    values reach) is reported with its error, not raised: one bad run must not end a sweep
    of thousands. Its row says why; a resumed sweep does not run it again (delete the row
    to retry it).
    """
    started = time.perf_counter()
    prepare_worker()
    from onboard.config import apply_overrides, validate_document
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import Scenario

    sim_s = 0.0
    try:
        document = apply_overrides(task.document, task.run.overrides(task.fixed))
        scenario = validate_document(Scenario, document, task.source)
        sim_started = time.perf_counter()
        # Only the metrics are kept: record no trajectory rows beyond the final state.
        result = run_lockstep(scenario, record_every=scenario.run.steps + 1)
        sim_s = time.perf_counter() - sim_started
    except Exception as exc:  # any run's failure is its row, not the sweep's end
        return RunOutcome(
            task.run, None, f"{type(exc).__name__}: {exc}", sim_s, time.perf_counter() - started
        )
    return RunOutcome(
        task.run, result.metrics.to_json(), None, sim_s, time.perf_counter() - started
    )
