"""The safety filter's cost per control tick, as the onboard agent calls it.

    python benchmarks/safety_filter.py [--neighbours 10] [--ticks 20000]

Issue 11 point 2: at most 100 us per tick with 10 neighbours on a companion computer. One
agent (N = 1, as onboard) in a 4 m x 4 m room fence, with K neighbours drawn around it, in
three situations:

- free: nobody near, the setpoint passes (the common case: the cheapest path);
- active: neighbours 0.5-0.9 m away, the robot 0.4 m from a wall heading into it (a few
  constraints bind: projections and vertices are searched);
- boxed in: neighbours nearer than the separation all round (infeasible: the worst case,
  every candidate checked).

Printed per case: the full call (SafetyFilter.apply: Python wrapper + compiled solve) and
the compiled solve alone (safe_velocity_of), median and 99th percentile over --ticks calls,
and, for reference, one core tick (ActivePerception.step, N = 1) in the same run, so the
filter's cost reads as a fraction of what the agent already spends.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from onboard.core import ActivePerception, CoreParams, FilterParams
from onboard.safety import SafetyFilter, SafetyParams, safety_flag_names
from onboard.safety.compiled import safe_velocity_of

ROOM = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))


def ring(count: int, low: float, high: float, rng: np.random.Generator) -> np.ndarray:
    angles = rng.uniform(0, 2 * math.pi, count)
    radii = rng.uniform(low, high, count)
    return np.stack([radii * np.cos(angles), radii * np.sin(angles)], 1).reshape(1, count, 2)


def timed(call, ticks: int) -> tuple[float, float]:
    for _ in range(200):
        call()
    samples = np.empty(ticks)
    for k in range(ticks):
        start = time.perf_counter_ns()
        call()
        samples[k] = time.perf_counter_ns() - start
    return float(np.median(samples)) / 1e3, float(np.percentile(samples, 99)) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--neighbours", type=int, default=10)
    parser.add_argument("--ticks", type=int, default=20000)
    args = parser.parse_args()
    k = args.neighbours
    rng = np.random.default_rng(1)
    params = SafetyParams(
        min_separation_m=0.5,
        fence=ROOM,
        fence_margin_m=0.3,
        barrier_rate_hz=3.0,
        max_speed_mps=0.3,
        response_time_s=1.5,
    )
    f = SafetyFilter(params)
    valid = np.ones((1, k), dtype=bool)
    others_v = np.zeros((1, k, 2))  # the neighbours' velocities, from their poses
    own_band = np.array([[0.8, 2.5]])  # a blimp's altitude band; the others' the same
    others_band = np.broadcast_to(own_band[:, None, :], (1, k, 2)).copy()
    cases = {
        "free": (np.array([[0.2, 0.1]]), np.array([[0.0, 0.0]]), ring(k, 3.0, 4.0, rng)),
        "active": (np.array([[0.3, 0.05]]), np.array([[1.3, 0.0]]), ring(k, 0.5, 0.9, rng)),
        "boxed in": (np.array([[0.3, 0.0]]), np.array([[0.0, 0.0]]), ring(k, 0.3, 0.45, rng)),
    }
    edges = f.edges
    print(f"safety filter, 1 agent, {k} neighbours, 4-edge fence, {args.ticks} calls each")
    print(f"  {'case':<10}{'apply p50':>11}{'p99':>8}{'solve p50':>11}{'p99':>8}  flags")
    for name, (u, p, offsets) in cases.items():
        own_v = 0.8 * u  # moving, as its last setpoint said
        apply_p50, apply_p99 = timed(
            lambda u=u, p=p, o=offsets, v=own_v: f.apply(
                u, p, o, valid, velocities_mps=v, others_velocities_mps=others_v
            ),
            args.ticks,
        )
        solve_p50, solve_p99 = timed(
            lambda u=u, p=p, o=offsets, v=own_v: safe_velocity_of(
                u[0, 0],
                u[0, 1],
                p[0, 0],
                p[0, 1],
                v[0, 0],
                v[0, 1],
                o,
                others_v,
                valid,
                0,
                edges,
                0.5,
                0.3,
                3.0,
                0.3,
                0,
                0.1,
                1.5,
                0.4,
                own_band,
                others_band,
            ),
            args.ticks,
        )
        flags = f.apply(
            u, p, offsets, valid, velocities_mps=own_v, others_velocities_mps=others_v
        ).flags[0]
        print(
            f"  {name:<10}{apply_p50:>9.1f}us{apply_p99:>6.1f}us{solve_p50:>9.1f}us"
            f"{solve_p99:>6.1f}us  {','.join(safety_flag_names(int(flags))) or '-'}"
        )
    core = ActivePerception(
        1, CoreParams(k1=1.0, max_speed_mps=0.3, filter=FilterParams()), np.array([1.0, 0.0])
    )
    offsets = ring(k, 0.5, 2.0, rng)
    core_p50, core_p99 = timed(lambda: core.step(np.array([1.0]), offsets, valid, 0.05), args.ticks)
    print(f"  core tick (reference): p50 {core_p50:.1f}us, p99 {core_p99:.1f}us")


if __name__ == "__main__":
    main()
