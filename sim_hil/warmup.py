"""The simulator's compiled code as a unit of ``swarm warmup`` (see onboard.warmup).

A few steps of four tiny lockstep scenarios touch every vehicle model, field, dynamic graph
and the sensing noise, so every compiled function of the simulator is compiled (or loaded
from the cache) before a run needs it, including those the SITL vehicles and the simulated
light sensors use.
"""

from __future__ import annotations

from typing import Any

from onboard.warmup import CompiledCode

_COMMON: dict[str, Any] = {
    "name": "warmup",
    "swarm": {
        "positions_m": [[0.0, 0.0], [0.6, 0.1], [0.1, 0.7], [0.7, 0.8]],
        "initial_heading": [1.0, 0.0],
    },
    "sensing": {"light_noise_relative": 0.05, "dropout_probability": 0.2, "position_noise_m": 0.02},
    "run": {"dt_s": 0.05, "duration_s": 0.2},
    "criteria": {"kind": "source_seeking", "goal_radius_m": 0.1},
}
_VARIANTS: tuple[dict[str, Any], ...] = (
    {
        "field": {"kind": "light", "source_m": [2.0, 2.0]},
        "graph": {"kind": "complete"},
        "vehicle": {"kind": "blimp"},
        "controller": {"measurement": {"kind": "inverse_intensity"}, "filter": {"kind": "kalman"}},
        "safety": {"min_separation_m": 0.3},
    },  # the separation's neighbour search
    {
        "field": {"kind": "convex", "source_m": [2.0, 2.0]},
        "graph": {"kind": "knn", "k": 2},
        "vehicle": {"kind": "unicycle"},
    },
    {"field": {"kind": "nonconvex"}, "graph": {"kind": "range", "radius_m": 2.0}},
    {
        "field": {
            "kind": "gaussian_sources",
            "sources": [{"position_m": [2.0, 2.0], "peak": 10.0, "sigma_m": 1.0}],
        },
        "graph": {"kind": "line"},
        "controller": {"measurement": {"kind": "inverse_intensity"}},
    },
)


def _exercise_simulator() -> None:
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import Scenario

    for variant in _VARIANTS:
        run_lockstep(Scenario.model_validate(_COMMON | variant))


SIMULATOR = CompiledCode(
    "the simulator",
    ("sim_hil.lockstep", "sim_hil.vehicles", "sim_hil.fields", "sim_hil.graphs", "sim_hil.sensing"),
    _exercise_simulator,
)


def _exercise_threaded() -> None:
    from sim_hil import threaded
    from sim_hil.lockstep import LockstepSimulation
    from sim_hil.scenario import Scenario

    count = threaded.THREADED_MIN_AGENTS
    side = int(count**0.5) + 1
    grid = [[0.5 * (i % side), 0.5 * (i // side)] for i in range(count)]
    for variant in (
        {"graph": {"kind": "knn", "k": 6}, "controller": {"filter": {"kind": "kalman"}}},
        {"graph": {"kind": "knn", "k": 3}, "safety": {"min_separation_m": 0.3}},
    ):
        document = _COMMON | variant | {"swarm": {"positions_m": grid, "initial_heading": [1, 0]}}
        sim = LockstepSimulation(Scenario.model_validate(document | {"field": {"kind": "convex"}}))
        # Two blocks whatever this machine's threads: the kernels compile the same.
        threaded.use_threads(sim, blocks=2)
        for _ in range(2):
            sim.step()


THREADED = CompiledCode(
    "the simulator's threaded loops (swarms of hundreds)",
    ("sim_hil.threaded",),
    _exercise_threaded,
    on_demand=True,
)
