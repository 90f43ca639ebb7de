"""The pure core of the distributed active perception strategy (no I/O, no clocks).

Perception (covariance, body_frame), control (control), estimation (estimation) and the
per-step composition (tick). Imports only numpy, filterpy and numba; checked by
import-linter.

Every function is batched over agents (N = 1 onboard, all agents in the simulator). The
arithmetic behind them is written once, per agent, in onboard.core.per_agent and compiled by
numba: each public function is a loop "for each agent" over those per-agent functions, and
ActivePerception.step runs all of them for every agent in one compiled loop. With numpy the
same equations were a few dozen array operations per step, each costing about a microsecond
whatever N, which made one agent's tick cost ~100 µs and dominated the simulator at N ≤ 1000.
The compiled loops follow IEEE arithmetic (no fastmath) and run serially, so results are
deterministic; they are compiled on first use and cached on disk (``cache=True``). Why all
compiled code sits in one module: see per_agent's docstring.

The names below are loaded on first use (PEP 562), not when the package is imported: a
config that only needs CoreParams (onboard.core.params), or ``swarm --help``, must not pay
for numba and filterpy (seconds on a companion computer).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_WHERE = {
    "PrincipalAxes": "body_frame",
    "initial_principal_direction": "body_frame",
    "oja_flow": "body_frame",
    "principal_axes": "body_frame",
    "rotate_plus_90": "body_frame",
    "control_law": "control",
    "formation_term": "control",
    "limit_speed": "control",
    "Covariance2D": "covariance",
    "local_covariance": "covariance",
    "FieldFilter": "estimation",
    "FilterStep": "estimation",
    "field_from_reading": "estimation",
    "FilterParams": "params",
    "CoreParams": "params",
    "FLAG_NAMES": "tick",
    "HOLD_GOAL_REACHED": "tick",
    "HOLD_MASK": "tick",
    "HOLD_NO_ESTIMATE": "tick",
    "HOLD_NO_NEIGHBOURS": "tick",
    "SAMPLE_MISSING": "tick",
    "SAMPLE_REJECTED": "tick",
    "SPEED_LIMITED": "tick",
    "ActivePerception": "tick",
    "TickOutput": "tick",
    "flag_names": "tick",
}

__all__ = [
    "FLAG_NAMES",
    "HOLD_GOAL_REACHED",
    "HOLD_MASK",
    "HOLD_NO_ESTIMATE",
    "HOLD_NO_NEIGHBOURS",
    "SAMPLE_MISSING",
    "SAMPLE_REJECTED",
    "SPEED_LIMITED",
    "ActivePerception",
    "CoreParams",
    "Covariance2D",
    "FieldFilter",
    "FilterParams",
    "FilterStep",
    "PrincipalAxes",
    "TickOutput",
    "control_law",
    "field_from_reading",
    "flag_names",
    "formation_term",
    "initial_principal_direction",
    "limit_speed",
    "local_covariance",
    "oja_flow",
    "principal_axes",
    "rotate_plus_90",
]


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'onboard.core' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"onboard.core.{module}"), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from onboard.core.body_frame import (
        PrincipalAxes,
        initial_principal_direction,
        oja_flow,
        principal_axes,
        rotate_plus_90,
    )
    from onboard.core.control import control_law, formation_term, limit_speed
    from onboard.core.covariance import Covariance2D, local_covariance
    from onboard.core.estimation import FieldFilter, FilterStep, field_from_reading
    from onboard.core.params import CoreParams, FilterParams
    from onboard.core.tick import (
        FLAG_NAMES,
        HOLD_GOAL_REACHED,
        HOLD_MASK,
        HOLD_NO_ESTIMATE,
        HOLD_NO_NEIGHBOURS,
        SAMPLE_MISSING,
        SAMPLE_REJECTED,
        SPEED_LIMITED,
        ActivePerception,
        TickOutput,
        flag_names,
    )
