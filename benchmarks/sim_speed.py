"""Simulator and core speed: steps per second, real-time factor, one agent's tick.

    python benchmarks/sim_speed.py [--seconds S] [--no-compile]

Prints, at dt = 0.01 s, lockstep steps per second and the real-time factor (simulated
seconds per wall second) for N = 10, 100, 1000 agents on a dynamic 6-nearest graph and
N = 10, 100 on a complete graph, the cost per agent-step and how the step cost grows with N,
and the cost of one agent's core tick (N = 1, 10 neighbours, Kalman filter and formation
terms on), as an onboard agent runs it.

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

import numpy as np

from onboard.core import ActivePerception, CoreParams, FilterParams
from sim_hil.lockstep import LockstepSimulation
from sim_hil.scenario import parse_scenario

DT_S = 0.01
KNN = {"kind": "knn", "k": 6}
COMPLETE = {"kind": "complete"}


def scenario(count: int, graph: dict[str, object]) -> dict[str, object]:
    return {
        "name": f"bench_{count}",
        "field": {"kind": "light", "source_m": [0.0, 0.0], "power": 100.0, "ambient": 1.0},
        "swarm": {
            "random": {"count": count, "center_m": [20.0, 20.0], "radius_m": 0.3 * count**0.5},
            "initial_heading": [-1.0, -1.0],
        },
        "graph": graph,
        "vehicle": {"kind": "blimp", "max_speed_mps": 1.0},
        "controller": {
            "mission": {"kind": "source_seeking", "k1": 5.0},
            "measurement": {"kind": "inverse_intensity"},
            "filter": {"kind": "kalman"},
            "formation": {"gain": 0.2, "spacing_m": 0.5, "axes": ["q", "n"]},
            "speed_limit": {"max_speed_mps": 1.0, "profile": "tanh"},
        },
        "sensing": {"light_noise_relative": 0.05, "dropout_probability": 0.1,
                    "position_noise_m": 0.01},
        "run": {"dt_s": DT_S, "duration_s": 1000.0},
        "criteria": {"kind": "source_seeking", "goal_radius_m": 0.5},
    }


def steps_per_second(count: int, graph: dict[str, object], seconds: float) -> float:
    sim = LockstepSimulation(parse_scenario(scenario(count, graph)))
    for _ in range(20):  # warm up
        sim.step()
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(10):
            sim.step()
        steps += 10
    return steps / (time.perf_counter() - start)


def one_agent_core(neighbours: int) -> tuple[ActivePerception, tuple[np.ndarray, ...]]:
    params = CoreParams(k1=1.0, formation_gain=0.5, formation_axes=("q", "n"),
                        max_speed_mps=0.3, measurement="inverse_intensity",
                        filter=FilterParams())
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
            subprocess.run(command, env=env, capture_output=True, text=True, check=True,
                           timeout=600, cwd=Path(__file__).parent.parent)
            for _ in range(2)
        ]
    cold, warm = (tuple(float(v) for v in r.stdout.split()) for r in runs)
    return (cold[0], cold[1]), (warm[0], warm[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="per measurement")
    parser.add_argument("--no-compile", action="store_true",
                        help="skip measuring the compile and cache-load cost")
    parser.add_argument("--first-use", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.first_use:
        first_use_s()
        return
    if not args.no_compile:
        (cold_tick, cold_step), (warm_tick, warm_step) = compile_costs_s()
        print(f"first use, compiling (empty numba cache): core {cold_tick:.1f} s, "
              f"simulator step {cold_step:.1f} s more")
        print(f"first use, numba cache warm:              core {warm_tick:.2f} s, "
              f"simulator step {warm_step:.2f} s more")
    print(f"{'agents':>7} {'graph':>10} {'steps/s':>10} {'real-time x':>12} {'us/agent-step':>14}")
    rates: dict[tuple[int, str], float] = {}
    for count, graph in [(10, KNN), (100, KNN), (1000, KNN), (10, COMPLETE), (100, COMPLETE)]:
        rate = steps_per_second(count, graph, args.seconds)
        name = "6-nearest" if graph is KNN else "complete"
        rates[count, name] = rate
        print(f"{count:>7} {name:>10} {rate:>10.0f} {rate * DT_S:>12.1f} "
              f"{1e6 / (rate * count):>14.2f}")
    # Step cost ~ N^a between two sizes: a = 1 is linear in N, a = 2 quadratic.
    knn_a = math.log(rates[100, "6-nearest"] / rates[1000, "6-nearest"]) / math.log(10.0)
    small_a = math.log(rates[10, "6-nearest"] / rates[100, "6-nearest"]) / math.log(10.0)
    complete_a = math.log(rates[10, "complete"] / rates[100, "complete"]) / math.log(10.0)
    print(f"step cost ~ N^a: 6-nearest a = {small_a:.2f} (N 10 -> 100), "
          f"{knn_a:.2f} (100 -> 1000); complete a = {complete_a:.2f} (10 -> 100)")
    print(f"one agent's core tick, 10 neighbours: {core_tick_us(10, args.seconds):.1f} us")


if __name__ == "__main__":
    main()
