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
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from onboard.core import per_agent
from onboard.core.body_frame import unit_headings
from onboard.core.control import profile_code
from onboard.core.covariance import BoolArray, FloatArray
from onboard.core.estimation import FieldFilter
from onboard.core.params import CoreParams, FilterParams

# Reasons in TickOutput.flags (bit mask per agent); the values live with the compiled step.
HOLD_NO_NEIGHBOURS = per_agent.HOLD_NO_NEIGHBOURS
HOLD_NO_ESTIMATE = per_agent.HOLD_NO_ESTIMATE
HOLD_GOAL_REACHED = per_agent.HOLD_GOAL_REACHED
SPEED_LIMITED = per_agent.SPEED_LIMITED
SAMPLE_MISSING = per_agent.SAMPLE_MISSING
SAMPLE_REJECTED = per_agent.SAMPLE_REJECTED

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

    def estimate(self, agent: int) -> float | None:
        """Agent's z estimate to report, None while it has none (HOLD_NO_ESTIMATE: before
        the filter's first sample, or a missing sample unfiltered): z_estimate then holds a
        0.0 that the control law never used and a reader must not take for a value."""
        z = float(self.z_estimate[agent])
        if self.flags[agent] & HOLD_NO_ESTIMATE or not math.isfinite(z):
            return None
        return z


class ActivePerception:
    """The per-agent state of the strategy for N agents, advanced by ``step``.

    The step runs every agent through per_agent.tick_each, one compiled loop built from the
    same per-agent functions as local_covariance, oja_flow, control_law, formation_term,
    limit_speed and FieldFilter.step, in the order of the module docstring.

    ``tick_kernel`` is that loop. The lockstep simulator gives a swarm of hundreds a threaded
    one (sim_hil.threaded): tick_each over blocks of agents on numba's threads, each agent's
    arithmetic the same, so the step's answer is the same to the last bit.
    """

    def __init__(self, count: int, params: CoreParams, initial_heading: FloatArray) -> None:
        if count < 1:
            raise ValueError("ActivePerception needs at least one agent")
        self.count = count
        self.params = params
        self.initial_heading = np.broadcast_to(
            np.asarray(initial_heading, dtype=np.float64), (count, 2)
        ).copy()
        self.q_hat: FloatArray | None = None  # set on the first step
        self.tick_kernel: Callable[..., per_agent.TickArrays] = per_agent.tick_each
        self.filter = FieldFilter(count, params.filter) if params.filter is not None else None
        # Without a filter the compiled step still takes filter arguments; it ignores them.
        self._filter = self.filter or FieldFilter(count, FilterParams())
        axes = {"q": 0, "n": 1}
        self._constants = per_agent.TickConstants(
            k1=float(params.k1),
            k2=float(params.k2),
            z_desired=float(params.z_desired),
            epsilon=float(params.epsilon),
            formation_gain=float(params.formation_gain),
            formation_spacing_m=float(params.formation_spacing_m),
            formation_axes=np.array([axes[a] for a in params.formation_axes], dtype=np.int64),
            max_speed_mps=math.nan if params.max_speed_mps is None else float(params.max_speed_mps),
            profile=profile_code(params.max_speed_mps, params.speed_limit_profile),
            stop_below_z=-math.inf if params.stop_below_z is None else float(params.stop_below_z),
            inverse_intensity=params.measurement == "inverse_intensity",
            saturation=math.inf if params.saturation is None else float(params.saturation),
            filtered=self.filter is not None,
            min_gap=1e-12,  # initial_principal_direction's default
        )

    def step(
        self, reading: FloatArray, offsets_m: FloatArray, valid: BoolArray, dt: float
    ) -> TickOutput:
        """Advance every agent by one control period dt [s].

        reading: (N,) raw sensor value (I or z, see CoreParams.measurement); NaN = missing.
        offsets_m: (N, K, 2) neighbour offsets r_j − r_i; valid: (N, K) real slots.
        """
        first_step = self.q_hat is None
        heading = unit_headings(self.initial_heading, self.count) if first_step else _NO_HEADING
        arrays = self.tick_kernel(
            np.asarray(reading, dtype=np.float64).reshape(-1),
            np.asarray(offsets_m, dtype=np.float64),
            np.asarray(valid, dtype=np.bool_),
            _NO_HEADING if self.q_hat is None else self.q_hat,
            first_step,
            heading,
            self._filter.state,
            self._filter.constants(float(dt)),
            self._constants,
        )
        output = TickOutput(*arrays)
        self.q_hat = output.q_hat
        return output


# Stand-in for an array argument that the compiled step does not read on this call.
_NO_HEADING = np.zeros((0, 2))
