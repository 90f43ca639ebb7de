"""Simulator and core speed: steps per second, real-time factor, against plain numpy.

    python benchmarks/sim_speed.py [--seconds S] [--no-compile] [--no-check]

Prints, at dt = 0.01 s, lockstep steps per second and the real-time factor (simulated
seconds per wall second) for N = 10, 100, 1000 and 10000 agents on a dynamic 6-nearest graph
and N = 10, 100 on a complete graph, the cost per agent-step and how the step cost grows with
N, and the cost of one agent's core tick (N = 1, 10 neighbours, Kalman filter and formation
terms on), as an onboard agent runs it.

Beside each compiled figure, the same scenario stepped by benchmarks/numpy_reference.py (the
same step as plain vectorised numpy, no numba) and the ratio compiled/numpy: what the
compilation buys. The numpy reference gets the same --seconds budget; where one of its steps
takes longer than that, it is not timed. The check (on by default, up to --check-max-agents)
runs both from one scenario for --check-steps steps and prints the largest difference of
positions and setpoints: rounding (~1e-13) where both are right, more means one of them
changed; it also checks the reference's parts the scenario never reaches (the fence's solve,
k-nearest ties) against the project's code.

The core and the simulator step are compiled by numba on first use and cached on disk
(``__pycache__``), so the benchmark also reports what that costs a process: compiling from
scratch (a fresh cache directory, as on a new machine or after an edit) and loading the
cache (every later process). Both are measured in child processes, since a process compiles
only once. Figures are wall-clock on a shared machine: compare ratios from one run.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Protocol

import numba
import numpy as np
from numpy_reference import Fence, NumpyLockstep, k_nearest

from onboard.core import ActivePerception, CoreParams, FilterParams
from onboard.safety import SafetyFilter, SafetyParams
from sim_hil.graphs import NearestNeighbours
from sim_hil.lockstep import LockstepSimulation
from sim_hil.scenario import Scenario, parse_scenario
from sim_hil.threaded import THREADED_MIN_AGENTS

DT_S = 0.01
KNN: dict[str, object] = {"kind": "knn", "k": 6}
COMPLETE: dict[str, object] = {"kind": "complete"}
SCENARIOS: list[tuple[int, dict[str, object]]] = [
    (10, KNN),
    (100, KNN),
    (1000, KNN),
    (10000, KNN),
    (10, COMPLETE),
    (100, COMPLETE),
]
# The check's bound on rounding, after 200 steps about 1e-13 (positions near 20 m, 1 ulp 4e-15).
ROUNDING = 1e-9


def scenario(count: int, graph: dict[str, object]) -> dict[str, object]:
    start = {"random": {"count": count, "center_m": [20.0, 20.0], "radius_m": 0.3 * count**0.5}}
    return {
        "name": f"bench_{count}",
        "field": {"kind": "light", "source_m": [0.0, 0.0], "power": 100.0, "ambient": 1.0},
        "swarm": {**start, "initial_heading": [-1.0, -1.0]},
        "graph": graph,
        "vehicle": {"kind": "blimp", "max_speed_mps": 1.0},
        "controller": {
            "mission": {"kind": "source_seeking", "k1": 5.0},
            "measurement": {"kind": "inverse_intensity"},
            "filter": {"kind": "kalman"},
            "formation": {"gain": 0.2, "spacing_m": 0.5, "axes": ["q", "n"]},
            "speed_limit": {"max_speed_mps": 1.0, "profile": "tanh"},
        },
        "sensing": {
            "light_noise_relative": 0.05,
            "dropout_probability": 0.1,
            "position_noise_m": 0.01,
        },
        "run": {"dt_s": DT_S, "duration_s": 1000.0},
        "criteria": {"kind": "source_seeking", "goal_radius_m": 0.5},
    }


class Stepper(Protocol):
    """A simulation advanced one step at a time (compiled or numpy)."""

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]: ...


def steps_per_second(sim: Stepper, seconds: float) -> float | None:
    """Steps per wall second over about ``seconds``, after a warm-up; None when a step of the
    warm-up alone takes longer than that (too slow to time in the budget)."""
    for _ in range(20):
        start = time.perf_counter()
        sim.step()
        if time.perf_counter() - start > seconds:
            return None
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(10):
            sim.step()
        steps += 10
    return steps / (time.perf_counter() - start)


def same_step_difference(compiled: Stepper, reference: Stepper, steps: int) -> tuple[float, float]:
    """Largest |Δ| of positions [m] and setpoints [m/s] over ``steps`` steps of both, from
    the same scenario (so the same start and the same random draws)."""
    position = setpoint = 0.0
    for _ in range(steps):
        r_c, _, _, u_c = compiled.step()
        r_n, _, _, u_n = reference.step()
        position = max(position, float(np.abs(r_c - r_n).max()))
        setpoint = max(setpoint, float(np.abs(u_c - u_n).max()))
    return position, setpoint


def unreached_parts_difference() -> tuple[float, int, bool]:
    """The reference's parts the benchmark scenario never reaches, against the project's
    code: (largest |Δ| of fence setpoints [m/s] over agents in, near and outside two fences,
    how many of them took the per-agent solve, whether k-nearest tables on a lattice, where
    equal distances abound, and with coincident agents are the same)."""
    rng = np.random.default_rng(1)
    largest, solves = 0.0, 0
    fences = (
        ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)),
        ((0.0, 0.0), (8.0, -2.0), (12.0, 6.0), (5.0, 11.0), (-1.0, 6.0)),
        ((0.0, 0.0), (10.0, 0.0), (10.0, 0.4), (0.0, 0.4)),
    )  # too thin: infeasible
    for polygon in fences:
        for action in ("hold", "return"):
            params = SafetyParams(
                fence=polygon,
                fence_margin_m=0.3,
                barrier_rate_hz=3.0,
                max_speed_mps=1.0,
                breach_action=action,
                return_speed_mps=0.1,
                response_time_s=1.5,
            )
            count = 2000
            positions = rng.uniform(-1.0, 13.0, (count, 2))
            setpoints = rng.normal(size=(count, 2))
            velocities = 0.5 * rng.normal(size=(count, 2))
            velocities[::50] = np.nan  # unknown velocity: no drift term
            expected = (
                SafetyFilter(params)
                .apply(
                    setpoints,
                    positions,
                    np.zeros((count, 0, 2)),
                    np.zeros((count, 0), dtype=bool),
                    velocities_mps=velocities,
                )
                .setpoint
            )
            fence = Fence(params)
            got, _ = fence.apply(setpoints, positions, velocities)
            largest = max(largest, float(np.abs(got - expected).max()))
            solves += fence.solves
    lattice = np.array([(i, j) for i in range(20) for j in range(20)], dtype=np.float64)
    same = True
    for points in (lattice, np.repeat(lattice[:30], 5, axis=0)):
        for k in (1, 4, 6, 8):
            same &= bool(
                (
                    NearestNeighbours(len(points), k).neighbours(points).ids == k_nearest(points, k)
                ).all()
            )
    return largest, solves, same


def one_agent_core(neighbours: int) -> tuple[ActivePerception, tuple[np.ndarray, ...]]:
    params = CoreParams(
        k1=1.0,
        formation_gain=0.5,
        formation_axes=("q", "n"),
        max_speed_mps=0.3,
        measurement="inverse_intensity",
        filter=FilterParams(),
    )
    core = ActivePerception(1, params, np.array([1.0, 0.0]))
    rng = np.random.default_rng(0)
    offsets = rng.normal(size=(1, neighbours, 2))
    valid = np.ones((1, neighbours), dtype=bool)
    return core, (np.array([50.0]), offsets, valid)


def core_tick_us(neighbours: int, seconds: float) -> float:
    core, (reading, offsets, valid) = one_agent_core(neighbours)
    core.step(reading, offsets, valid, 0.05)
    ticks, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            core.step(reading, offsets, valid, 0.05)
        ticks += 100
    return (time.perf_counter() - start) / ticks * 1e6


def first_use_s() -> None:
    """Child process: print the wall time of a first core tick and a first lockstep step."""
    start = time.perf_counter()
    core, (reading, offsets, valid) = one_agent_core(10)
    core.step(reading, offsets, valid, 0.05)
    core.step(reading, offsets, valid, 0.05)
    tick_s = time.perf_counter() - start
    start = time.perf_counter()
    sim = LockstepSimulation(parse_scenario(scenario(10, KNN)))
    sim.step()
    sim.step()
    print(f"{tick_s:.3f} {time.perf_counter() - start:.3f}")


def compile_costs_s() -> tuple[tuple[float, float], tuple[float, float]]:
    """(tick, step) first-use seconds with a cold cache, then with the warm one."""
    command = [sys.executable, __file__, "--first-use"]
    with tempfile.TemporaryDirectory() as cache_dir:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
        runs = [
            subprocess.run(
                command,
                env=env,
                capture_output=True,
                text=True,
                check=True,
                timeout=600,
                cwd=Path(__file__).parent.parent,
            )
            for _ in range(2)
        ]
    cold, warm = (tuple(float(v) for v in r.stdout.split()) for r in runs)
    return (cold[0], cold[1]), (warm[0], warm[1])


def growth(rates: dict[tuple[int, str], float | None], graph: str, small: int, large: int) -> str:
    """a of step cost ~ N^a between two sizes (a = 1: linear in N, 2: quadratic)."""
    fast, slow = rates.get((small, graph)), rates.get((large, graph))
    if fast is None or slow is None:
        return "-"
    return f"{math.log(fast / slow) / math.log(large / small):.2f}"


def rate_columns(rate: float | None, count: int) -> str:
    """steps/s, real-time factor and µs per agent-step, or dashes for a rate not measured."""
    if rate is None:
        return f"{'-':>9} {'-':>11} {'-':>13}"
    return f"{rate:>9.0f} {rate * DT_S:>11.2f} {1e6 / (rate * count):>13.2f}"


def print_one_thread(parsed: Scenario, count: int, rate: float | None, seconds: float) -> None:
    """The same swarm on one thread (the serial loops), and what the threads add."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        alone = steps_per_second(LockstepSimulation(parsed), seconds)
    finally:
        numba.set_num_threads(threads)
    gain = "-" if alone is None or rate is None else f"{rate / alone:.2f}"
    print(f"{'1 thread':>18} | {rate_columns(alone, count)} | threads / 1 thread: {gain}")


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    parser.add_argument(
        "--no-compile", action="store_true", help="skip measuring the compile and cache-load cost"
    )
    parser.add_argument(
        "--no-check",
        action="store_true",
        help="skip comparing the compiled step with the numpy reference",
    )
    parser.add_argument("--check-steps", type=int, default=200, help="steps of the check")
    parser.add_argument(
        "--check-max-agents",
        type=int,
        default=1000,
        help="check the scenarios of at most this many agents",
    )
    parser.add_argument("--first-use", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.first_use:
        first_use_s()
        return
    if not args.no_compile:
        (cold_tick, cold_step), (warm_tick, warm_step) = compile_costs_s()
        print(
            f"first use, compiling (empty numba cache): core {cold_tick:.1f} s, "
            f"simulator step {cold_step:.1f} s more"
        )
        print(
            f"first use, numba cache warm:              core {warm_tick:.2f} s, "
            f"simulator step {warm_step:.2f} s more"
        )
    from onboard.warmup import warm_up

    warm_up(["threaded"], report=print)  # compiled before it is timed
    threads = numba.get_num_threads()
    print(
        f"swarms of {THREADED_MIN_AGENTS} or more run their per-agent loops on {threads} "
        f"numba threads ({numba.threading_layer()} layer); each is also timed on 1 thread"
    )
    columns = f"{'steps/s':>9} {'real-time x':>11} {'us/agent-step':>13}"
    check = "" if args.no_check else f"same step, {args.check_steps} steps"
    print(
        f"{'':18} | {'compiled (numba)':^35} | {'numpy reference':^35} | {'compiled':>8} | {check}"
    )
    print(
        f"{'agents':>7} {'graph':>10} | {columns} | {columns} | {'/ numpy':>8} | "
        + ("" if args.no_check else f"{'max|dr| m':>10} {'max|du| m/s':>11}")
    )
    rates: dict[tuple[int, str], float | None] = {}
    numpy_rates: dict[tuple[int, str], float | None] = {}
    for count, graph in SCENARIOS:
        name = "6-nearest" if graph is KNN else "complete"
        parsed = parse_scenario(scenario(count, graph))
        compiled, reference = LockstepSimulation(parsed), NumpyLockstep(parsed)
        difference = "" if args.no_check else f"{'-':>10} {'-':>11}"
        if not args.no_check and count <= args.check_max_agents:
            # First, from the start both share; the timing then goes on from there.
            position, setpoint = same_step_difference(compiled, reference, args.check_steps)
            difference = f"{position:>10.1e} {setpoint:>11.1e}"
            if max(position, setpoint) > ROUNDING:
                difference += "  beyond rounding: one of the two steps changed"
        rate = rates[count, name] = steps_per_second(compiled, args.seconds)
        numpy_rate = numpy_rates[count, name] = steps_per_second(reference, args.seconds)
        ratio = "-" if rate is None or numpy_rate is None else f"{rate / numpy_rate:.1f}"
        print(
            f"{count:>7} {name:>10} | {rate_columns(rate, count)} | "
            f"{rate_columns(numpy_rate, count)} | {ratio:>8} | {difference}"
        )
        if count >= THREADED_MIN_AGENTS and threads > 1:
            print_one_thread(parsed, count, rate, args.seconds)
    for label, table in (("compiled", rates), ("numpy", numpy_rates)):
        print(
            f"step cost ~ N^a, {label:>8}: 6-nearest a = "
            f"{growth(table, '6-nearest', 10, 100)} (N 10 -> 100), "
            f"{growth(table, '6-nearest', 100, 1000)} (100 -> 1000), "
            f"{growth(table, '6-nearest', 1000, 10000)} (1000 -> 10000); "
            f"complete a = {growth(table, 'complete', 10, 100)} (10 -> 100)"
        )
    if not args.no_check:
        fence, solves, same = unreached_parts_difference()
        print(
            f"numpy reference's parts the scenarios do not reach: fence filter max|du| "
            f"{fence:.1e} m/s ({solves} per-agent solves), k-nearest ties "
            f"{'the same' if same else 'DIFFERENT'}"
        )
    print(f"one agent's core tick, 10 neighbours: {core_tick_us(10, args.seconds):.1f} us")


if __name__ == "__main__":
    main()
