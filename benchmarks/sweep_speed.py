"""Sweep throughput: runs per second on local workers, and what a run costs beyond its
simulation.

    python benchmarks/sweep_speed.py [--runs 200] [--workers 1,2] [--scenario PATH]

Runs a sweep of --runs seeds of configs/scenarios/blimp_room.yaml (90 s of 4 blimps at
dt = 0.05 s, 1800 steps) through sim_hil.sweep's runner, once per worker count, into a
fresh temporary folder each time, and prints for each:

- runs/s over the whole sweep (starting the workers and writing the report included) and
  in steady state (first to last finished run);
- the simulation's own time per run (each run's ``sim_s``, timed in its worker);
- the per-run overhead: the steady-state time per run times the workers (each worker's share
  of the wall clock), minus the simulation's own time: the scenario's validation, the task's
  and the row's transfer, the journal's write (the issue's budget is 0.2 s); a few
  milliseconds either way are the noise of a shared machine. Beside it, the part spent in the
  worker (validation and the metrics' reduction), timed exactly per run.

Before them, the same scenario run in this process by run_lockstep alone (no sweep), for
reference. Figures are wall-clock on a shared machine: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def simulation_alone(scenario_path: Path, runs: int) -> float:
    """Seconds per run of run_lockstep in this process (compiled code already loaded)."""
    from onboard.warmup import warm_up
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import load_scenario

    warm_up(report=lambda _line: None)
    times = []
    for seed in range(runs):
        scenario = load_scenario(scenario_path, [f"seed={seed}"])
        started = time.perf_counter()
        run_lockstep(scenario, record_every=scenario.run.steps + 1)
        times.append(time.perf_counter() - started)
    return statistics.mean(times)


def sweep_once(scenario_path: Path, runs: int, workers: int) -> dict[str, float]:
    from sim_hil.sweep.executors import LocalExecutor
    from sim_hil.sweep.run import RunOutcome
    from sim_hil.sweep.runner import plan_sweep, run_sweep

    with tempfile.TemporaryDirectory(prefix="sweep-speed-") as folder:
        spec = Path(folder) / "spec.yaml"
        spec.write_text(yaml.safe_dump({"scenario": str(scenario_path), "seeds": runs}))
        finished: list[float] = []
        sim_s: list[float] = []
        in_worker_s: list[float] = []

        def record(outcome: RunOutcome) -> None:
            finished.append(time.perf_counter())
            sim_s.append(outcome.sim_s)
            in_worker_s.append(outcome.worker_s - outcome.sim_s)

        started = time.perf_counter()
        summary = run_sweep(
            plan_sweep(spec), Path(folder) / "out", LocalExecutor(workers), on_outcome=record
        )
        total_s = time.perf_counter() - started
    assert summary.ran == runs, summary
    # From the workers-th finished run on: the first of each worker ends at about one time.
    steady_s = (finished[-1] - finished[workers - 1]) / (len(finished) - workers)
    simulation_s = statistics.mean(sim_s)
    return {
        "total_rate": runs / total_s,
        "steady_rate": 1.0 / steady_s,
        "sim_s": simulation_s,
        "overhead_s": steady_s * workers - simulation_s,
        "in_worker_s": statistics.mean(in_worker_s),
        "total_s": total_s,
        "succeeded": summary.succeeded,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument(
        "--scenario", type=Path, default=ROOT / "configs" / "scenarios" / "blimp_room.yaml"
    )
    args = parser.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    alone_s = simulation_alone(args.scenario, min(20, args.runs))
    print(f"{args.scenario.name}: {args.runs} runs per sweep")
    print(
        f"  run_lockstep alone, in this process: {alone_s * 1e3:.0f} ms per run "
        f"({1 / alone_s:.2f} runs/s)"
    )
    for workers in counts:
        r = sweep_once(args.scenario, args.runs, workers)
        print(
            f"  {workers} worker{'s' if workers > 1 else ''}: {r['total_rate']:.2f} runs/s "
            f"overall ({r['total_s']:.1f} s, workers' start and report included), "
            f"{r['steady_rate']:.2f} runs/s steady; simulation {r['sim_s'] * 1e3:.0f} ms "
            f"per run, overhead {r['overhead_s'] * 1e3:.1f} ms per run (in the worker: "
            f"{r['in_worker_s'] * 1e3:.1f} ms); "
            f"{r['succeeded']}/{args.runs} met the criteria"
        )


if __name__ == "__main__":
    main()
