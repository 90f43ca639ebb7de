"""Compile the numba code before it is needed, and say so: a cold cache is never silent.

The core, the safety filter and the simulator are numba-compiled on first use and cached on
disk (``cache=True``): in the source tree's ``__pycache__`` or, where that is read-only (an
installed release), numba's per-user cache (``$NUMBA_CACHE_DIR``, else ``~/.cache``). A cold
cache costs seconds per unit on a laptop and far more on a companion computer or a loaded
machine, and every process that finds it cold compiles on its own: four agents started at once
compiled the same code four times over on two cores. So whoever starts processes warms up
first, in one process, saying what it does:

- ``swarm warmup`` compiles everything (run it once after an install or an upgrade);
- ``swarm sitl`` and ``swarm sim`` warm up before they start anything;
- an agent warms up its own code (core, safety filter) before its first tick, and logs it.

Each unit of compiled code is an entry point of the ``swarm.compiled`` group (pyproject.toml)
naming a CompiledCode: its title, the modules whose cache tells warm from cold, and a small
call that compiles (or loads) all of it. Packages register their own, so onboard code never
imports the simulator.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Literal

CacheState = Literal["warm", "cold", "unknown"]


@dataclass(frozen=True)
class CompiledCode:
    """One unit of numba code: what it is, where its functions live, how to compile it.

    on_demand: compiled only when named (``swarm warmup`` names every unit; ``swarm sim``
    names the threaded simulator for a large swarm), never by a plain warm-up: code that
    only some runs use must not lengthen every first run."""

    title: str
    modules: tuple[str, ...]
    exercise: Callable[[], None]
    on_demand: bool = False


@dataclass(frozen=True)
class WarmupResult:
    name: str
    title: str
    state_before: CacheState
    seconds: float


def cache_state(modules: Iterable[str]) -> CacheState:
    """Whether every cached numba function of these modules has a valid on-disk entry.

    Reads numba's cache index the way numba itself does on load (an index whose source stamp
    no longer matches the file counts as missing). It uses numba internals; if they change,
    the answer is "unknown" and the caller says it may be compiling.
    """
    try:
        found = False
        for name in modules:
            module = importlib.import_module(name)
            for value in vars(module).values():
                cache = getattr(value, "_cache", None)
                cache_file = getattr(cache, "_cache_file", None)
                if cache_file is None or getattr(value, "__module__", None) != name:
                    continue
                if getattr(value, "targetoptions", {}).get("inline") == "always":
                    continue  # compiled into its callers only: it has no entry of its own
                found = True
                if not cache_file._load_index():  # numba's own check
                    return "cold"
        return "warm" if found else "unknown"
    except Exception:  # numba internals moved: say we cannot tell
        return "unknown"


def registered(names: Iterable[str] | None = None) -> dict[str, CompiledCode]:
    """The installed units of compiled code, by entry-point name (all, or those named)."""
    wanted = None if names is None else set(names)
    units: dict[str, CompiledCode] = {}
    for ep in sorted(entry_points(group="swarm.compiled"), key=lambda e: e.name):
        if wanted is not None and ep.name not in wanted:
            continue
        try:
            unit = ep.load()
        except ImportError:  # a package not installed here (a robot without the simulator)
            continue
        if isinstance(unit, CompiledCode):
            units[ep.name] = unit
    return units


def warm_up(
    names: Iterable[str] | None = None,
    report: Callable[[str], None] = print,
    *,
    quiet_when_warm: bool = True,
) -> list[WarmupResult]:
    """Compile (or load from the cache) each unit, telling ``report`` before a cold one."""
    results = []
    for name, unit in registered(names).items():
        if names is None and unit.on_demand:
            continue
        state = cache_state(unit.modules)
        if state != "warm":
            what = "compiling" if state == "cold" else "loading or compiling"
            report(f"{what} {unit.title} (numba; first run only, cached for the next)...")
        start = time.perf_counter()
        unit.exercise()
        seconds = time.perf_counter() - start
        if state != "warm" or not quiet_when_warm:
            report(f"{unit.title}: {'compiled' if state == 'cold' else 'ready'} in {seconds:.1f} s")
        results.append(WarmupResult(name, unit.title, state, seconds))
    return results


# --- the onboard units ---------------------------------------------------------------------


def _exercise_core() -> None:
    import numpy as np

    from onboard.core import (
        ActivePerception,
        CoreParams,
        FieldFilter,
        FilterParams,
        field_from_reading,
        initial_principal_direction,
        local_covariance,
        oja_flow,
        principal_axes,
        rotate_plus_90,
    )
    from onboard.core.control import control_law, formation_term, limit_speed

    offsets = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    valid = np.ones((1, 2), dtype=bool)
    for params in (
        CoreParams(k1=1.0),
        CoreParams(
            k1=1.0, filter=FilterParams(), measurement="inverse_intensity", max_speed_mps=0.3
        ),
    ):
        core = ActivePerception(1, params, np.array([1.0, 0.0]))
        core.step(np.array([2.0]), offsets, valid, 0.05)
        core.step(np.array([2.0]), offsets, valid, 0.05)
    q = np.array([[1.0, 0.0]])
    control_law(np.array([1.0]), 0.0, q, 1.0, 0.0)
    formation_term(offsets, valid, q, 1.0)
    limit_speed(q, 0.3, "tanh")
    # The batched API the tests, tools and benchmarks call, each its own compiled loop.
    axes = principal_axes(local_covariance(offsets, valid))
    q_hat = oja_flow(initial_principal_direction(axes, np.array([[1.0, 0.0]])), axes, 5.0)
    rotate_plus_90(q_hat)
    z, usable = field_from_reading(np.array([2.0]), "inverse_intensity", 6e4)
    FieldFilter(1, FilterParams()).step(z, usable, 0.05)


def _exercise_safety() -> None:
    import numpy as np

    from onboard.safety import SafetyFilter, SafetyParams, near_offsets

    room = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))
    safety = SafetyFilter(
        SafetyParams(min_separation_m=0.5, fence=room, fence_margin_m=0.3, max_speed_mps=0.3)
    )
    positions = np.array([[0.0, 0.0], [0.6, 0.0]])
    offsets, valid, ids = near_offsets(positions, 2.0)
    velocities = np.zeros((2, 2))
    safety.apply(
        np.array([[0.3, 0.0], [-0.3, 0.0]]),
        positions,
        offsets,
        valid,
        velocities_mps=velocities,
        others_velocities_mps=velocities[ids],
    )
    # One robot's solve on its own, as benchmarks/safety_filter.py times it.
    from onboard.safety.compiled import safe_velocity_of

    bands = np.full((2, 2), np.nan)
    safe_velocity_of(
        0.3,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        offsets,
        velocities[ids],
        valid,
        0,
        safety.edges,
        0.5,
        0.3,
        3.0,
        0.3,
        0,
        0.1,
        1.5,
        0.4,
        bands,
        np.full(offsets.shape, np.nan),
    )


CORE = CompiledCode("the strategy's core", ("onboard.core.per_agent",), _exercise_core)
SAFETY = CompiledCode("the safety filter", ("onboard.safety.compiled",), _exercise_safety)
ONBOARD_UNITS = ("core", "safety")
"""What an agent needs compiled before its first tick."""
