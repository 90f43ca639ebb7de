"""One control step of the distributed active perception strategy (Algorithm alg:alg1).

For every agent, from only what it senses (its own reading and its neighbours' offsets):

1. z from the reading (1/I for a light sensor), filtered (onboard.core.estimation);
2. covariance C_i of eq:covariancematrix (onboard.core.covariance);
3. body frame (q̂_i, n̂_i) by the Oja flow eq:PCAflow over τ = dt/ε, warm started
   (onboard.core.body_frame);
4. setpoint u_i of eq:controllaw plus the formation terms of eq:controllawmodified, then the
   speed limit (onboard.core.control).

``ActivePerception`` holds the per-agent state (q̂ and the filter) for N agents. The onboard
agent runs it with N = 1; the simulator with all agents at once. Nothing in it reads a clock
or does I/O: dt is an argument, so given the same inputs it returns the same outputs, which
is what lets a logged flight be re-executed exactly.

Safe behaviour, documented: an agent *holds* (u_i = 0) when it has no neighbour (it has no
body frame at all), when its z estimate is not valid (no sample yet, or none for too long),
or, in source seeking with ``stop_below_z`` set, once its z is below that threshold (the
paper's termination condition z_i < z̄). Every hold is flagged with its reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit

from onboard.core.body_frame import (
    initial_principal_direction,
    oja_flow,
    principal_axes,
    rotate_plus_90,
)
from onboard.core.control import SpeedLimitProfile, control_law, formation_term, limit_speed
from onboard.core.covariance import BoolArray, FloatArray, local_covariance
from onboard.core.estimation import FieldFilter, FilterParams, MeasurementKind, field_from_reading

# Reasons in TickOutput.flags (bit mask per agent).
HOLD_NO_NEIGHBOURS = 1
HOLD_NO_ESTIMATE = 2
HOLD_GOAL_REACHED = 4
SPEED_LIMITED = 8
SAMPLE_MISSING = 16
SAMPLE_REJECTED = 32

FLAG_NAMES = {
    HOLD_NO_NEIGHBOURS: "no_neighbours",
    HOLD_NO_ESTIMATE: "no_estimate",
    HOLD_GOAL_REACHED: "goal_reached",
    SPEED_LIMITED: "speed_limited",
    SAMPLE_MISSING: "sample_missing",
    SAMPLE_REJECTED: "sample_rejected",
}
HOLD_MASK = HOLD_NO_NEIGHBOURS | HOLD_NO_ESTIMATE | HOLD_GOAL_REACHED


def flag_names(flags: int) -> list[str]:
    """The names of the bits set in one agent's flags."""
    return [name for bit, name in FLAG_NAMES.items() if flags & bit]


@dataclass(frozen=True)
class CoreParams:
    """Parameters of the strategy, in the paper's symbols where it has them.

    k1, k2, z_desired: eq:controllaw (source seeking: z_desired = 0, k2 = 0).
    epsilon: time-scale separation of eq:fastoriginal; the flow runs τ = dt/ε per step.
    formation_gain (kf), formation_spacing_m (d), formation_axes: eq:controllawmodified;
        axes "q" gives v_i,q, "n" adds v_i,n.
    max_speed_mps, speed_limit_profile: see onboard.core.control.limit_speed.
    stop_below_z: source-seeking termination z_i < z̄ (None: never stop).
    measurement: "field" (reading is z) or "inverse_intensity" (reading is I, z = 1/I).
    saturation: readings at or above it are unusable (inverse_intensity only).
    filter: Kalman filter parameters, or None to use each reading as it is (the paper's
        noiseless setting; a missing sample then holds the agent for that step).
    """

    k1: float = 1.0
    k2: float = 0.0
    z_desired: float = 0.0
    epsilon: float = 0.01
    formation_gain: float = 0.0
    formation_spacing_m: float = 1.0
    formation_axes: tuple[Literal["q", "n"], ...] = ("q",)
    max_speed_mps: float | None = None
    speed_limit_profile: SpeedLimitProfile = "clamp"
    stop_below_z: float | None = None
    measurement: MeasurementKind = "field"
    saturation: float | None = None
    filter: FilterParams | None = field(default_factory=FilterParams)


@dataclass
class TickOutput:
    """Everything one step computed, per agent (leading axis N)."""

    setpoint: FloatArray  # (N, 2) u_i after limits and holds, same frame as the offsets
    z_measured: FloatArray  # (N,) z from this step's reading (0 where unusable)
    z_estimate: FloatArray  # (N,) the z the control law used (filtered)
    q_hat: FloatArray  # (N, 2)
    n_hat: FloatArray  # (N, 2)
    lambda_q: FloatArray  # (N,)
    lambda_n: FloatArray  # (N,)
    neighbour_count: np.ndarray  # (N,) int
    flags: np.ndarray  # (N,) uint8 bit mask, see FLAG_NAMES

    @property
    def holding(self) -> BoolArray:
        return (self.flags & HOLD_MASK) != 0


class ActivePerception:
    """The per-agent state of the strategy for N agents, advanced by ``step``."""

    def __init__(self, count: int, params: CoreParams, initial_heading: FloatArray) -> None:
        if count < 1:
            raise ValueError("ActivePerception needs at least one agent")
        self.count = count
        self.params = params
        self.initial_heading = np.broadcast_to(
            np.asarray(initial_heading, dtype=np.float64), (count, 2)
        ).copy()
        self.q_hat: FloatArray | None = None  # set on the first step
        self.filter = FieldFilter(count, params.filter) if params.filter is not None else None

    def step(
        self, reading: FloatArray, offsets_m: FloatArray, valid: BoolArray, dt: float
    ) -> TickOutput:
        """Advance every agent by one control period dt [s].

        reading: (N,) raw sensor value (I or z, see CoreParams.measurement); NaN = missing.
        offsets_m: (N, K, 2) neighbour offsets r_j − r_i; valid: (N, K) real slots.
        """
        prm = self.params
        offsets_m = np.asarray(offsets_m, dtype=np.float64)
        valid = np.asarray(valid, dtype=np.bool_)
        z_measured, usable = field_from_reading(reading, prm.measurement, prm.saturation)
        if self.filter is not None:
            est = self.filter.step(z_measured, usable, dt)
            z, z_valid, rejected = est.z, est.valid, est.rejected
        else:
            z, z_valid, rejected = z_measured, usable, np.zeros_like(usable)

        axes = principal_axes(local_covariance(offsets_m, valid))
        if self.q_hat is None:
            self.q_hat = initial_principal_direction(axes, self.initial_heading)
        else:
            self.q_hat = oja_flow(self.q_hat, axes, dt / prm.epsilon)
        q_hat = self.q_hat
        n_hat = rotate_plus_90(q_hat)

        # z ≥ 0 by Assumption fieldassumption; a noisy estimate below 0 must not reverse n.
        u = control_law(np.maximum(z, 0.0), prm.z_desired, q_hat, prm.k1, prm.k2)
        if prm.formation_gain != 0.0:
            for axis_name in prm.formation_axes:
                axis = q_hat if axis_name == "q" else n_hat
                u += prm.formation_gain * formation_term(
                    offsets_m, valid, axis, prm.formation_spacing_m
                )
        u, limited = limit_speed(u, prm.max_speed_mps, prm.speed_limit_profile)

        neighbours, flags = _hold_and_flag_each_agent(
            u, valid, usable=usable, z=z, z_valid=z_valid, rejected=rejected, limited=limited,
            stop_below_z=-math.inf if prm.stop_below_z is None else float(prm.stop_below_z),
        )
        return TickOutput(
            setpoint=u,
            z_measured=z_measured,
            z_estimate=z,
            q_hat=q_hat,
            n_hat=n_hat,
            lambda_q=axes.lambda_q,
            lambda_n=axes.lambda_n,
            neighbour_count=neighbours,
            flags=flags,
        )


@njit(cache=True, error_model="numpy")
def _hold_and_flag_each_agent(
    setpoint: FloatArray, valid: BoolArray, *, usable: BoolArray, z: FloatArray,
    z_valid: BoolArray, rejected: BoolArray, limited: BoolArray, stop_below_z: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The documented safe behaviour: zero the setpoint of every holding agent, in place.

    stop_below_z: the goal threshold z̄, −inf when the mission never stops. Returns each
    agent's neighbour count and flags.
    """
    agents, slots = valid.shape
    neighbours = np.empty(agents, dtype=np.int64)
    flags = np.empty(agents, dtype=np.uint8)
    for i in range(agents):
        count = 0
        for k in range(slots):
            count += valid[i, k]
        hold = 0
        if count == 0:
            hold |= HOLD_NO_NEIGHBOURS  # no body frame at all
        if not z_valid[i]:
            hold |= HOLD_NO_ESTIMATE
        elif z[i] < stop_below_z:
            hold |= HOLD_GOAL_REACHED  # the paper's termination z_i < z̄
        bits = hold
        if not usable[i]:
            bits |= SAMPLE_MISSING
        if rejected[i]:
            bits |= SAMPLE_REJECTED
        if hold:
            setpoint[i, 0] = setpoint[i, 1] = 0.0
        elif limited[i]:
            bits |= SPEED_LIMITED
        neighbours[i], flags[i] = count, bits
    return neighbours, flags
