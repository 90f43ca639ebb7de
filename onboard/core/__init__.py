"""The pure core of the distributed active perception strategy (no I/O, no clocks).

Perception (covariance, body_frame), control (control), estimation (estimation) and the
per-step composition (tick). Imports only numpy, filterpy and numba; checked by
import-linter.

Every function is batched over agents (N = 1 onboard, all agents in the simulator), and the
arithmetic behind each is a loop "for each agent" compiled by numba. With numpy the same
equations were a few dozen array operations per step, each costing about a microsecond
whatever N, which made one agent's tick cost ~100 µs and dominated the simulator at N ≤ 1000.
The compiled loops follow IEEE arithmetic (no fastmath) and run serially, so results are
deterministic; they are compiled on first use and cached on disk (``cache=True``).

One rule keeps that cache correct: a compiled function calls only compiled functions of its
own module. numba checks a cached function against its own source file only, so a compiled
call into another file would keep running that file's old code after an edit.
"""

from onboard.core.body_frame import (
    PrincipalAxes,
    initial_principal_direction,
    oja_flow,
    principal_axes,
    rotate_plus_90,
)
from onboard.core.control import control_law, formation_term, limit_speed
from onboard.core.covariance import Covariance2D, local_covariance
from onboard.core.estimation import FieldFilter, FilterParams, FilterStep, field_from_reading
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
    CoreParams,
    TickOutput,
    flag_names,
)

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
