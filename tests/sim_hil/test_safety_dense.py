"""The safety filter on the dense-start scenarios in lockstep: a few seeds here, 500 in
benchmarks/safety_sweep.py. With the filter no pair comes closer than the separation and no
robot leaves the room; without it, they do (the scenarios are hard enough to need it)."""

from __future__ import annotations

import pytest

from sim_hil.lockstep import run_lockstep
from sim_hil.scenario import load_scenario

SEEDS = (1, 2)


@pytest.mark.parametrize("name", ["dense_room", "dense_arena"])
def test_dense_starts_keep_apart_and_inside_only_with_the_filter(name: str) -> None:
    path = f"configs/scenarios/{name}.yaml"
    for seed in SEEDS:
        on = run_lockstep(load_scenario(path, [f"seed={seed}"]), record_every=50).metrics
        assert on.separation_violations == 0, (seed, on)
        assert on.fence_violations == 0, (seed, on)
        assert on.min_separation_m is not None
        off = run_lockstep(
            load_scenario(path, [f"seed={seed}", "safety.filter=false"]), record_every=50
        ).metrics
        assert off.separation_violations > 0, (seed, off)
