"""The safety filter over many seeds of the dense-start scenarios, on and off, in lockstep.

    python benchmarks/safety_sweep.py [--scenario configs/scenarios/dense_room.yaml ...]
                                      [--seeds 500] [--first-seed 0] [--jobs 2]
                                      [--set KEY.PATH=VALUE ...]

For each scenario and each seed (the seed draws the random start and the sensor noise), the
lockstep simulator runs the mission twice, with ``safety.filter`` on and off, everything else
the same. Printed per scenario and mode:

- runs with a separation violation / a fence violation, and the totals (states x pairs closer
  than safety.min_separation_m; states x robots outside the arena polygon, metrics.py);
- the closest approach over every run (min of min_separation_m);
- success: the scenario's criteria, which bound both violations at 0, so a run that reaches
  the source by colliding fails; "reached" counts runs whose swarm centre reached the goal
  radius at all, safe or not;
- the filter's cost: wall time per run, in the same process, on and off.

The acceptance of issue 11: with the filter on, 0 separation and 0 fence violations over 500
seeds. Exit status 1 if the filter let any violation through.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFAULT_SCENARIOS = ("configs/scenarios/dense_room.yaml", "configs/scenarios/dense_arena.yaml")


@dataclass(frozen=True)
class RunResult:
    seed: int
    filter_on: bool
    success: bool
    reached: bool
    separation_violations: int
    fence_violations: int
    min_separation_m: float
    wall_s: float


def run_one(
    scenario_path: str, seed: int, filter_on: bool, extra: tuple[str, ...] = ()
) -> RunResult:
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import load_scenario

    overrides = [*extra, f"seed={seed}", f"safety.filter={str(filter_on).lower()}"]
    scenario = load_scenario(scenario_path, overrides)
    start = time.perf_counter()
    result = run_lockstep(scenario, record_every=50)
    wall = time.perf_counter() - start
    m = result.metrics
    return RunResult(
        seed,
        filter_on,
        m.success,
        m.time_to_goal_s is not None,
        m.separation_violations,
        m.fence_violations,
        m.min_separation_m if m.min_separation_m is not None else float("inf"),
        wall,
    )


def summarise(name: str, results: list[RunResult]) -> bool:
    """Print one scenario's table; True if the filter let no violation through."""
    print(f"\n{name}: {len(results) // 2} seeds")
    print(
        f"  {'filter':<7}{'success':>9}{'reached':>9}{'runs sep!':>11}{'runs fence!':>13}"
        f"{'sep total':>11}{'fence total':>13}{'closest m':>11}{'s/run':>8}"
    )
    clean = True
    for on in (True, False):
        rows = [r for r in results if r.filter_on is on]
        n = len(rows)
        sep_runs = sum(r.separation_violations > 0 for r in rows)
        fence_runs = sum(r.fence_violations > 0 for r in rows)
        print(
            f"  {'on' if on else 'off':<7}{sum(r.success for r in rows) / n:>8.1%}"
            f"{sum(r.reached for r in rows) / n:>9.1%}{sep_runs:>11}{fence_runs:>13}"
            f"{sum(r.separation_violations for r in rows):>11}"
            f"{sum(r.fence_violations for r in rows):>13}"
            f"{min(r.min_separation_m for r in rows):>11.3f}"
            f"{sum(r.wall_s for r in rows) / n:>8.2f}"
        )
        if on and (sep_runs or fence_runs):
            clean = False
            bad = [r.seed for r in rows if r.separation_violations or r.fence_violations]
            print(f"  filter on: violations in seeds {bad[:20]}")
    on_wall = sum(r.wall_s for r in results if r.filter_on)
    off_wall = sum(r.wall_s for r in results if not r.filter_on)
    print(f"  wall time on/off: {on_wall / off_wall:.2f}x")
    return clean


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", action="append", help="scenario YAML (repeatable)")
    parser.add_argument("--seeds", type=int, default=500)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY.PATH=VALUE",
        help="override a scenario key for every run, as swarm sim --set",
    )
    args = parser.parse_args()
    scenarios = args.scenario or [str(REPO / s) for s in DEFAULT_SCENARIOS]
    clean = True
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for path in scenarios:
            seeds = range(args.first_seed, args.first_seed + args.seeds)
            futures = [
                pool.submit(run_one, path, s, on, tuple(args.set))
                for s in seeds
                for on in (True, False)
            ]
            results = []
            for done, future in enumerate(futures, 1):
                results.append(future.result())
                if done % 50 == 0 or done == len(futures):
                    print(
                        f"  {Path(path).stem}: {done}/{len(futures)} runs",
                        file=sys.stderr,
                        flush=True,
                    )
            clean &= summarise(Path(path).stem, results)
    return 0 if clean else 1


if __name__ == "__main__":
    raise SystemExit(main())
