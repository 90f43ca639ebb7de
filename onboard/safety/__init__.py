"""The safety filter between the core's setpoint and the autopilot (pure: no I/O, no clocks).

Keeps robots apart and inside the fence with control barrier functions, from the robot's own
position and its neighbours' offsets only; see onboard.safety.filter and docs/safety.md.

SafetyParams (onboard.safety.params) loads without numba; the filter's names are loaded on
first use (PEP 562), as onboard.core's are, so a config or ``--help`` does not compile code.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from onboard.safety.params import BREACH_ACTIONS, BreachAction, SafetyParams

_FILTER_NAMES = (
    "FENCE_ACTIVE",
    "FENCE_BREACH",
    "INFEASIBLE",
    "MAX_CONSTRAINTS",
    "SAFETY_FLAG_NAMES",
    "SEPARATION_ACTIVE",
    "TOO_CLOSE",
    "SafetyFilter",
    "SafetyOutput",
    "near_offsets",
    "safety_flag_names",
)

__all__ = [
    "BREACH_ACTIONS",
    "FENCE_ACTIVE",
    "FENCE_BREACH",
    "INFEASIBLE",
    "MAX_CONSTRAINTS",
    "SAFETY_FLAG_NAMES",
    "SEPARATION_ACTIVE",
    "TOO_CLOSE",
    "BreachAction",
    "SafetyFilter",
    "SafetyOutput",
    "SafetyParams",
    "near_offsets",
    "safety_flag_names",
]

if TYPE_CHECKING:
    from onboard.safety.filter import (
        FENCE_ACTIVE,
        FENCE_BREACH,
        INFEASIBLE,
        MAX_CONSTRAINTS,
        SAFETY_FLAG_NAMES,
        SEPARATION_ACTIVE,
        TOO_CLOSE,
        SafetyFilter,
        SafetyOutput,
        near_offsets,
        safety_flag_names,
    )


def __getattr__(name: str) -> Any:
    if name not in _FILTER_NAMES:
        raise AttributeError(f"module 'onboard.safety' has no attribute {name!r}")
    value = getattr(importlib.import_module("onboard.safety.filter"), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return __all__
