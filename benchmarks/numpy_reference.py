"""The lockstep simulator's step written as plain vectorised numpy: a yardstick and a check.

benchmarks/sim_speed.py times sim_hil.lockstep.LockstepSimulation, whose step is compiled by
numba. The question that leaves open is what the compilation buys over what a careful numpy
user would write. ``NumpyLockstep`` answers it: the same step, numpy-vectorised over agents and
neighbour slots (scipy's cKDTree for the k-nearest query, as a numpy user would), no numba
and no compiled project code anywhere in ``step``. It is also an independent second copy of
the arithmetic, so running both from one scenario and comparing (sim_speed.py does, 200
steps) catches a change to the compiled step that changes its results.

What one step does, in LockstepSimulation.step's order (the same random draws, in the same
order, from a Generator seeded the same way):

1. the sensing graph at the current positions: each agent's k nearest others, nearest first,
   ties to the lower id (sim_hil.graphs.NearestNeighbours), or every other agent by id
   (complete);
2. sensing (sim_hil.sensing): offsets r_j − r_i + σ_pos η first, then light readings
   I (1 + σ_rel ξ), clipped at saturation, NaN with probability p_drop, where
   I = P/(‖r − s‖² + h²) + I_a (sim_hil.fields.Light);
3. the core (onboard.core.per_agent.tick_each): z = 1/I, the Kalman filter of
   onboard.core.estimation, C_i of eq:covariancematrix, its principal axes, q̂ from the
   heading on the first step and by the exact Oja flow of eq:PCAflow after, n̂ = R q̂,
   eq:controllaw plus the formation terms of eq:controllawmodified (eq:formation, mirrored),
   the speed limit, and the holds with their reasons;
4. the safety filter (onboard.safety), fence only: the fence's barriers ĉ_e·u ≤ γ h_e are
   built and checked for every agent and edge at once; an agent whose nominal setpoint
   violates one gets the filter's exact 2-D solve, here a numpy enumeration of the same
   candidates in the same order (``solve_qp_2d``), not the compiled solver;
5. the blimp model (sim_hil.vehicles._blimp_step): dv/dt = (sat(u) − v)/T, integrated exactly,
   the velocity change limited to a_max dt, the position advanced by the step's mean velocity.

Not bit-identical to the compiled step: sums over neighbours run in another order and numpy's
transcendental functions may differ from libm's by an ulp, so the two drift apart by rounding
(about 1e-13 m after 200 steps). A difference well beyond that is a bug in one of them.

Covered: the scenario sim_speed.py runs and its near relatives: a light field, the k-nearest
or complete graph, the blimp vehicle, the source-seeking or level-curve core with any speed
limit profile, with or without the filter, and a safety filter with a fence and no separation
(the simulator's default for a scenario without min_separation_m). Anything else is refused
with a ValueError rather than simulated differently. Setup (scenario parsing, initial
positions, the fence) reuses the project's code; only the step is reimplemented.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from onboard.core import CoreParams
from onboard.safety import SafetyParams
from sim_hil.lockstep import DIVERGENCE_LIMIT_M, DivergenceError, initial_positions, initial_yaw_rad
from sim_hil.scenario import BlimpVehicle, CompleteGraph, LightField, NearestGraph, Scenario

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]

# The compiled code's constants, repeated so that the step uses none of it: the core's flag
# bits and thresholds (onboard.core.per_agent), the safety filter's (onboard.safety.compiled).
HOLD_NO_NEIGHBOURS, HOLD_NO_ESTIMATE, HOLD_GOAL_REACHED = 1, 2, 4
SPEED_LIMITED, SAMPLE_MISSING, SAMPLE_REJECTED = 8, 16, 32
FENCE_ACTIVE, FENCE_BREACH, INFEASIBLE = 2, 4, 16
MAX_CONSTRAINTS = 32
_TINY = 1e-300  # below this squared norm the Oja flow keeps q̂ (per_agent._TINY)
_MIN_GAP = 1e-12  # initial_principal_direction's default
_FEASIBLE_TOL = 1e-9
_COINCIDENT_M = 1e-6
# A k-nearest answer from the tree is taken as exact when the k-th squared distance is below
# the last candidate's by more than this relative margin (rounding in the tree is ~1e-16).
_TREE_MARGIN = 1e-12


# --- 1. sensing graph ------------------------------------------------------------------------


def k_nearest(positions_m: FloatArray, k: int) -> IntArray:
    """(N, k) each agent's k closest other agents, nearest first, ties to the lower id.

    The squared distances are recomputed as (x_j − x_i)² + (y_j − y_i)², as the compiled grid
    search computes them, and the candidates ordered by (distance, id). cKDTree gives k + 3
    candidates per agent (itself, k, and two to spare); a row whose k-th distance is not
    clearly below the last candidate's might have a tied agent the tree left out, so it is
    redone against every agent.
    """
    count = len(positions_m)
    if not np.isfinite(positions_m).all():
        raise ValueError("k-nearest graph: agent positions must be finite")
    x, y = positions_m[:, 0], positions_m[:, 1]
    own = np.arange(count)[:, None]
    width = min(count, k + 3)
    tree_m, cand = cKDTree(positions_m).query(positions_m, k=width)
    ids, d_sq = _by_distance_then_id(x, y, own, cand, k)
    if width < count:
        unsure = ~(d_sq[:, k - 1] < tree_m[:, -1] ** 2 * (1.0 - _TREE_MARGIN))
        if unsure.any():
            rows = np.flatnonzero(unsure)
            everyone = np.broadcast_to(np.arange(count), (len(rows), count))
            ids[rows], _ = _by_distance_then_id(x, y, own[rows], everyone, k)
    return ids


def _by_distance_then_id(
    x: FloatArray, y: FloatArray, own: IntArray, cand: IntArray, k: int
) -> tuple[IntArray, FloatArray]:
    """The first k of each row of candidates ``cand`` (agent ``own``'s), by (d², id)."""
    dx, dy = x[cand] - x[own], y[cand] - y[own]
    d_sq = dx * dx + dy * dy
    d_sq[cand == own] = np.inf  # an agent is not its own neighbour, even among coincident ones
    order = np.lexsort((cand, d_sq))[:, :k]
    return np.take_along_axis(cand, order, axis=1), np.take_along_axis(d_sq, order, axis=1)


def complete_table(count: int) -> tuple[IntArray, BoolArray]:
    """Every other agent by id, as sim_hil.graphs.table_from_lists pads it (width ≥ 1)."""
    if count == 1:
        return np.zeros((1, 1), dtype=np.intp), np.zeros((1, 1), dtype=bool)
    slot = np.arange(count - 1)[None, :]
    ids = slot + (slot >= np.arange(count)[:, None])  # skip the agent's own id
    return ids.astype(np.intp), np.ones((count, count - 1), dtype=bool)


# --- 2. field and sensing --------------------------------------------------------------------


def light_intensity(positions_m: FloatArray, field: LightField) -> FloatArray:
    """I = P/(‖r − s‖² + h²) + I_a at (N, 2) positions (sim_hil.fields.Light)."""
    dx = positions_m[:, 0] - field.source_m[0]
    dy = positions_m[:, 1] - field.source_m[1]
    return field.power / (dx * dx + dy * dy + field.height_m**2) + field.ambient


# --- 3. the core -----------------------------------------------------------------------------


class FilterConstants(NamedTuple):
    """What a filter step needs (per_agent.FilterConstants)."""

    dt: float
    q00: float
    q01: float
    q11: float
    noise_floor: float
    relative_noise: float
    initial_rate_var: float
    gate_sigma_sq: float
    max_rejections: int
    max_prediction_s: float


class KalmanFilters:
    """N constant-rate Kalman filters of z (onboard.core.estimation), one row per agent."""

    def __init__(self, count: int, params: CoreParams, dt: float) -> None:
        prm = params.filter
        assert prm is not None
        var = prm.process_accel_std**2
        # filterpy's Q_discrete_white_noise(dim=2, dt=1, var) is var [[1/4, 1/2], [1/2, 1]];
        # its entries are monomials dt⁴, dt³, dt² (FieldFilter.constants scales them so).
        self.const = FilterConstants(
            dt=dt,
            q00=0.25 * var * dt**4,
            q01=0.5 * var * dt**3,
            q11=1.0 * var * dt**2,
            noise_floor=prm.noise_floor,
            relative_noise=prm.relative_noise,
            initial_rate_var=prm.initial_rate_std**2,
            gate_sigma_sq=math.inf if prm.gate_sigma is None else prm.gate_sigma**2,
            max_rejections=prm.max_consecutive_rejections,
            max_prediction_s=prm.max_prediction_s,
        )
        self.x = np.zeros((count, 2))  # [z, ż]
        self.p = np.zeros((count, 3))  # [P00, P01, P11]
        self.initialized = np.zeros(count, dtype=bool)
        self.since_sample_s = np.zeros(count)
        self.rejections = np.zeros(count, dtype=np.int64)

    def _variance(self, z: FloatArray) -> FloatArray:
        """R = σ_0² + (ρ max(z, 0))²."""
        c = self.const
        rel = c.relative_noise * np.maximum(z, 0.0)
        return c.noise_floor * c.noise_floor + rel * rel

    def step(
        self, z_measured: FloatArray, usable: BoolArray
    ) -> tuple[FloatArray, BoolArray, BoolArray]:
        """Predict over dt, fuse the usable samples: (z estimate, valid, rejected)."""
        c, x, p = self.const, self.x, self.p
        dt = c.dt
        # Predict: x = F x, P = F P F^T + Q.
        x0 = x[:, 0] + dt * x[:, 1]
        x1 = x[:, 1].copy()
        p00 = p[:, 0] + dt * (2.0 * p[:, 1] + dt * p[:, 2]) + c.q00
        p01 = p[:, 1] + dt * p[:, 2] + c.q01
        p11 = p[:, 2] + c.q11
        # Update with H = [1, 0], the gate on the innovation, the Joseph form.
        fuse = usable & self.initialized
        r = self._variance(x0)
        s = p00 + r
        innovation = z_measured - x0
        outlier = fuse & (innovation * innovation > c.gate_sigma_sq * s)
        fuse &= ~outlier
        k0, k1 = p00 / s, p01 / s
        a, b = 1.0 - k0, -k1
        x0 = np.where(fuse, x0 + k0 * innovation, x0)
        x1 = np.where(fuse, x1 + k1 * innovation, x1)
        p00, p01, p11 = (
            np.where(fuse, a * a * p00 + k0 * k0 * r, p00),
            np.where(fuse, a * (b * p00 + p01) + k0 * k1 * r, p01),
            np.where(fuse, b * b * p00 + 2.0 * b * p01 + p11 + k1 * k1 * r, p11),
        )
        self.rejections = np.where(outlier, self.rejections + 1, 0)
        # First sample, or persistent disagreement: restart from the measurement.
        restart = (usable & ~self.initialized) | (outlier & (self.rejections >= c.max_rejections))
        x0 = np.where(restart, z_measured, x0)
        x1 = np.where(restart, 0.0, x1)
        p00 = np.where(restart, self._variance(z_measured), p00)
        p01 = np.where(restart, 0.0, p01)
        p11 = np.where(restart, c.initial_rate_var, p11)
        self.initialized |= restart
        self.rejections[restart] = 0
        outlier &= ~restart
        self.since_sample_s = np.where(fuse | restart, 0.0, self.since_sample_s + dt)
        self.x = np.stack((x0, x1), axis=1)
        self.p = np.stack((p00, p01, p11), axis=1)
        valid = self.initialized & (self.since_sample_s <= c.max_prediction_s)
        return x0, valid, outlier


class CoreStep(NamedTuple):
    setpoint: FloatArray  # (N, 2) after the speed limit and the holds
    q_hat: FloatArray  # (N, 2)
    n_hat: FloatArray  # (N, 2)
    flags: NDArray[np.uint8]  # (N,) onboard.core.tick's bits


def covariance(
    offsets_m: FloatArray, valid: BoolArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(C_xx, C_xy, C_yy) of eq:covariancematrix over H_i = N_i ∪ {i}, centred on r_c,i
    before squaring; the agent's own point, the origin, contributes c c^T."""
    m = 1.0 + valid.sum(axis=1)
    ox = np.where(valid, offsets_m[..., 0], 0.0)
    oy = np.where(valid, offsets_m[..., 1], 0.0)
    cx, cy = ox.sum(axis=1) / m, oy.sum(axis=1) / m
    dx = np.where(valid, offsets_m[..., 0] - cx[:, None], 0.0)
    dy = np.where(valid, offsets_m[..., 1] - cy[:, None], 0.0)
    return (
        cx * cx + (dx * dx).sum(axis=1),
        cx * cy + (dx * dy).sum(axis=1),
        cy * cy + (dy * dy).sum(axis=1),
    )


def principal_axes(
    xx: FloatArray, xy: FloatArray, yy: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(q (N, 2), λ^q, λ^n): λ = (xx + yy)/2 ± |((xx − yy)/2, xy)|, q at half its angle."""
    half_diff, half_trace = 0.5 * (xx - yy), 0.5 * (xx + yy)
    radius = np.hypot(half_diff, xy)
    angle = 0.5 * np.arctan2(xy, half_diff)
    return (
        np.stack((np.cos(angle), np.sin(angle)), axis=1),
        half_trace + radius,
        half_trace - radius,
    )


def initial_direction(
    q: FloatArray, lambda_q: FloatArray, lambda_n: FloatArray, heading: FloatArray
) -> FloatArray:
    """q̂ at t = 0: ±q with R q̂ · heading ≥ 0, or R⁻¹ heading where the shape has no axis."""
    hx, hy = heading[:, 0], heading[:, 1]
    qx, qy = q[:, 0], q[:, 1]
    no_axis = lambda_q - lambda_n <= _MIN_GAP * np.maximum(lambda_q + lambda_n, 1e-300)
    flip = np.where(-qy * hx + qx * hy < 0.0, -1.0, 1.0)
    return np.stack((np.where(no_axis, hy, flip * qx), np.where(no_axis, -hx, flip * qy)), axis=1)


def oja_flow(
    q_hat: FloatArray, q: FloatArray, lambda_q: FloatArray, lambda_n: FloatArray, tau: float
) -> FloatArray:
    """q̂(τ) ∝ cos α0 q + e^{−Δτ} sin α0 n, the exact solution of eq:PCAflow (warm start)."""
    hx, hy, qx, qy = q_hat[:, 0], q_hat[:, 1], q[:, 0], q[:, 1]
    cos_a = hx * qx + hy * qy
    sin_a = qx * hy - qy * hx  # q̂'s component along n = R q
    decayed = np.exp(-(lambda_q - lambda_n) * tau) * sin_a
    vx, vy = cos_a * qx - decayed * qy, cos_a * qy + decayed * qx
    norm2 = vx * vx + vy * vy
    keep = norm2 < _TINY  # on the unstable equilibrium q̂ ⟂ q the flow keeps q̂
    inv = 1.0 / np.sqrt(np.where(keep, 1.0, norm2))
    return np.stack((np.where(keep, hx, vx * inv), np.where(keep, hy, vy * inv)), axis=1)


def rotate_plus_90(v: FloatArray) -> FloatArray:
    """R v, R the +90° rotation of eq:PCAflow (n̂ = R q̂)."""
    return np.stack((-v[:, 1], v[:, 0]), axis=1)


def formation(
    offsets_m: FloatArray, valid: BoolArray, axis: FloatArray, spacing_m: float
) -> FloatArray:
    """v_i = Σ_j (|p_ij| − d) p_ij axis, p_ij = ⟨r_j − r_i, axis⟩ (eq:formation, mirrored)."""
    p = offsets_m[..., 0] * axis[:, None, 0] + offsets_m[..., 1] * axis[:, None, 1]
    gain = np.where(valid, (np.abs(p) - spacing_m) * p, 0.0).sum(axis=1)
    return gain[:, None] * axis


def limit_speed(u: FloatArray, params: CoreParams) -> tuple[FloatArray, BoolArray]:
    """|u| bounded by v_max, direction kept: clamp, or v_max tanh(|u|/v_max) (tanh)."""
    v_max = params.max_speed_mps
    if v_max is None:
        return u, np.zeros(len(u), dtype=bool)
    speed = np.hypot(u[:, 0], u[:, 1])
    if params.speed_limit_profile == "clamp":
        limited = speed > v_max
        scale = v_max / np.where(limited, speed, 1.0)
    else:  # every moving agent
        limited = speed > 0.0
        safe = np.where(limited, speed, 1.0)
        scale = v_max * np.tanh(safe / v_max) / safe
    return np.where(limited[:, None], u * scale[:, None], u), limited


class Core:
    """onboard.core.ActivePerception for N agents (Algorithm alg:alg1), numpy-vectorised."""

    def __init__(
        self, count: int, params: CoreParams, initial_heading: FloatArray, dt: float
    ) -> None:
        self.params, self.dt = params, dt
        heading = np.broadcast_to(np.asarray(initial_heading, dtype=np.float64), (count, 2))
        norm = np.hypot(heading[:, 0], heading[:, 1])
        if np.any(norm == 0.0) or not np.all(np.isfinite(norm)):
            raise ValueError("initial heading must be a finite, non-zero 2-D vector")
        self.unit_heading = heading / norm[:, None]
        self.q_hat: FloatArray | None = None  # set on the first step
        self.filters = KalmanFilters(count, params, dt) if params.filter is not None else None

    def z_of_reading(self, reading: FloatArray) -> tuple[FloatArray, BoolArray]:
        """(z, usable) from raw readings, z = 0 where unusable (field_of_reading)."""
        prm = self.params
        finite = np.isfinite(reading)
        if prm.measurement != "inverse_intensity":
            return np.where(finite, reading, 0.0), finite
        saturation = math.inf if prm.saturation is None else prm.saturation
        usable = finite & (reading > 0.0) & (reading < saturation)
        return np.where(usable, 1.0 / np.where(usable, reading, 1.0), 0.0), usable

    def step(self, reading: FloatArray, offsets_m: FloatArray, valid: BoolArray) -> CoreStep:
        prm = self.params
        # 1. z from the reading, filtered.
        z_raw, usable = self.z_of_reading(reading)
        z, z_valid, rejected = z_raw, usable, np.zeros(len(z_raw), dtype=bool)
        if self.filters is not None:
            z, z_valid, rejected = self.filters.step(z_raw, usable)
        # 2. and 3. C_i and the body frame, warm started after the first step.
        q_axis, lambda_q, lambda_n = principal_axes(*covariance(offsets_m, valid))
        if self.q_hat is None:
            q = initial_direction(q_axis, lambda_q, lambda_n, self.unit_heading)
        else:
            q = oja_flow(self.q_hat, q_axis, lambda_q, lambda_n, self.dt / prm.epsilon)
        n = rotate_plus_90(q)
        # 4. eq:controllaw with z ≥ 0 (Assumption fieldassumption), the formation terms of
        # eq:controllawmodified, the speed limit.
        along_n = prm.k1 * (np.maximum(z, 0.0) - prm.z_desired)
        u = along_n[:, None] * n + prm.k2 * q
        if prm.formation_gain != 0.0:
            for name in prm.formation_axes:
                axis = q if name == "q" else n
                u = u + prm.formation_gain * formation(
                    offsets_m, valid, axis, prm.formation_spacing_m
                )
        u, limited = limit_speed(u, prm)
        # The documented safe behaviour: hold, and say why.
        stop_below = -math.inf if prm.stop_below_z is None else prm.stop_below_z
        hold = (
            np.where(valid.sum(axis=1) == 0, HOLD_NO_NEIGHBOURS, 0)
            | np.where(~z_valid, HOLD_NO_ESTIMATE, 0)
            | np.where(z_valid & (z < stop_below), HOLD_GOAL_REACHED, 0)
        )
        flags = (
            hold
            | np.where(usable, 0, SAMPLE_MISSING)
            | np.where(rejected, SAMPLE_REJECTED, 0)
            | np.where((hold == 0) & limited, SPEED_LIMITED, 0)
        ).astype(np.uint8)
        u = np.where(hold[:, None] != 0, 0.0, u)
        self.q_hat = q
        return CoreStep(u, q, n, flags)


# --- 4. the safety filter, fence only --------------------------------------------------------


class Fence:
    """The fence barriers of onboard.safety for N agents (no separation constraint).

    For each edge e, c_e its point nearest to r, h_e = |c_e − r| − m − T max(0, ĉ_e·v), the
    constraint ĉ_e·u ≤ γ h_e is kept when γ h_e is below the agent's speed bound (else it
    cannot bind). An agent whose nominal setpoint meets every kept constraint keeps it
    exactly, as the compiled filter returns it; the others, rare, get ``solve_qp_2d``.
    """

    def __init__(self, params: SafetyParams) -> None:
        if params.min_separation_m is not None or params.fence is None:
            raise ValueError("numpy reference: a safety filter with a fence and no separation")
        fence = params.fence
        self.edges = np.array(
            [(*fence[k], *fence[(k + 1) % len(fence)]) for k in range(len(fence))], dtype=np.float64
        )
        if len(self.edges) > MAX_CONSTRAINTS:
            raise ValueError(f"numpy reference: a fence of at most {MAX_CONSTRAINTS} edges")
        self.params = params
        self.solves = 0  # agents that needed solve_qp_2d, over every call

    def apply(
        self, u0: FloatArray, positions_m: FloatArray, velocities_mps: FloatArray
    ) -> tuple[FloatArray, NDArray[np.uint8]]:
        """(safe setpoints (N, 2), safety flags (N,))."""
        prm = self.params
        px, py = positions_m[:, 0:1], positions_m[:, 1:2]  # (N, 1) against (E,) edges
        x0, y0, x1, y1 = self.edges.T
        # Even-odd rule along +east; a crossing edge is never vertical.
        crosses = (x0 > px) != (x1 > px)
        with np.errstate(divide="ignore", invalid="ignore"):
            y_cross = y0 + (px - x0) * (y1 - y0) / (x1 - x0)
        inside = (crosses & (py < y_cross)).sum(axis=1) % 2 == 1
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        t = ((px - x0) * dx + (py - y0) * dy) / np.where(length2 == 0.0, 1.0, length2)
        t = np.minimum(1.0, np.maximum(0.0, np.where(length2 == 0.0, 0.0, t)))
        cx, cy = x0 + t * dx, y0 + t * dy  # (N, E) nearest points
        dist = np.hypot(cx - px, cy - py)
        nearest = np.argmin(dist, axis=1)  # the first of equal ones, as the compiled loop
        rows = np.arange(len(u0))
        clearance = np.where(inside, 1.0, -1.0) * dist[rows, nearest]
        apart = dist >= _COINCIDENT_M
        safe_dist = np.where(apart, dist, 1.0)
        nx, ny = (cx - px) / safe_dist, (cy - py) / safe_dist
        drift = prm.response_time_s * velocities_mps
        known = np.isfinite(drift[:, 0]) & np.isfinite(drift[:, 1])
        drift = np.where(known[:, None], drift, 0.0)  # unknown: the fence as for an integrator
        closing = np.maximum(0.0, nx * drift[:, 0:1] + ny * drift[:, 1:2])
        b = prm.barrier_rate_hz * (dist - prm.fence_margin_m - closing)
        bound = np.hypot(u0[:, 0], u0[:, 1])
        if prm.max_speed_mps is not None:
            bound = np.maximum(bound, prm.max_speed_mps)
        kept = inside[:, None] & apart & (b < bound[:, None])
        violation = np.where(kept, nx * u0[:, 0:1] + ny * u0[:, 1:2] - b, -np.inf)
        out, flags = u0.copy(), np.zeros(len(u0), dtype=np.uint8)
        for i in np.flatnonzero(inside & (violation.max(axis=1) > _FEASIBLE_TOL)):
            a_i = np.stack((nx[i, kept[i]], ny[i, kept[i]]), axis=1)
            out[i], flags[i] = self._solve_one(u0[i], a_i, b[i, kept[i]], bound[i])
            self.solves += 1
        # Outside the fence: the breach action instead of the strategy's setpoint.
        outside = ~inside
        flags[outside] |= FENCE_BREACH
        out[outside] = 0.0
        if prm.breach_action == "return":
            back = outside & (-clearance >= _COINCIDENT_M)
            scale = prm.return_speed_mps / -clearance[back]
            near = np.stack((cx[rows, nearest], cy[rows, nearest]), axis=1)
            out[back] = (near[back] - positions_m[back]) * scale[:, None]
        return out, flags

    @staticmethod
    def _solve_one(
        u0: FloatArray, a: FloatArray, b: FloatArray, bound: float
    ) -> tuple[FloatArray, int]:
        """One agent's solve, then its flags and the final speed bound (_safe_velocity)."""
        u, feasible = solve_qp_2d(u0, a, b)
        flags = 0 if feasible else INFEASIBLE
        changed = u[0] != u0[0] or u[1] != u0[1]
        if changed and np.any(a[:, 0] * u[0] + a[:, 1] * u[1] >= b - 1e-9):
            flags |= FENCE_ACTIVE  # a tight constraint shaped the setpoint
        speed = math.hypot(u[0], u[1])
        if speed > bound:
            u = u * bound / speed
        return u, flags


def solve_qp_2d(u0: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, bool]:
    """(u, feasible): the point of {a_k·u ≤ b_k} nearest to u0 (rows of a unit).

    The minimiser of |u − u0|² over a 2-D polygon is u0, a projection onto one line or a
    vertex of two, so the candidates are enumerated in onboard.safety.compiled.solve_qp_2d's
    order (the origin, the projections onto violated lines, the vertices k < j) and the first
    feasible one of least cost kept; with none feasible, the first of least worst violation,
    then least cost.
    """

    def worst(points: FloatArray) -> FloatArray:
        return (
            points[:, None, 0] * a[None, :, 0] + points[:, None, 1] * a[None, :, 1] - b[None, :]
        ).max(axis=1)

    if len(b) == 0 or worst(u0[None, :])[0] <= _FEASIBLE_TOL:
        return u0, True
    excess = a[:, 0] * u0[0] + a[:, 1] * u0[1] - b
    over = excess > 0.0
    projections = u0[None, :] - excess[over, None] * a[over]
    k, j = np.triu_indices(len(b), 1)
    det = a[k, 0] * a[j, 1] - a[k, 1] * a[j, 0]
    meet = np.abs(det) >= 1e-12  # parallel lines meet nowhere (or everywhere)
    k, j, det = k[meet], j[meet], det[meet]
    vertices = np.stack(
        ((b[k] * a[j, 1] - a[k, 1] * b[j]) / det, (a[k, 0] * b[j] - b[k] * a[j, 0]) / det), axis=1
    )
    candidates = np.vstack((np.zeros((1, 2)), projections, vertices))
    cost = (candidates[:, 0] - u0[0]) ** 2 + (candidates[:, 1] - u0[1]) ** 2
    violation = worst(candidates)
    feasible = violation <= _FEASIBLE_TOL
    if feasible.any():
        return candidates[np.argmin(np.where(feasible, cost, np.inf))], True
    return candidates[np.lexsort((cost, violation))[0]], False


# --- 5. the blimp ----------------------------------------------------------------------------


def clamp_norm(x: FloatArray, y: FloatArray, limit: float) -> tuple[FloatArray, FloatArray]:
    """(x, y) shortened to length ``limit`` where longer, direction kept."""
    over = x * x + y * y > limit * limit
    scale = np.where(over, limit / np.maximum(np.hypot(x, y), limit), 1.0)
    return x * scale, y * scale


def blimp_step(
    p: FloatArray,
    v: FloatArray,
    yaw: FloatArray,
    u: FloatArray,
    *,
    vehicle: BlimpVehicle,
    dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(positions, velocities, yaw) after dt of dv/dt = (sat(u) − v)/T with |dv| ≤ a_max dt."""
    response = 1.0 - math.exp(-dt / vehicle.time_constant_s)
    tx, ty = clamp_norm(u[:, 0], u[:, 1], vehicle.max_speed_mps)
    dvx, dvy = clamp_norm(
        (tx - v[:, 0]) * response, (ty - v[:, 1]) * response, vehicle.max_accel_mps2 * dt
    )
    v_new = np.stack((v[:, 0] + dvx, v[:, 1] + dvy), axis=1)
    p_new = p + 0.5 * dt * (v + v_new)  # the step's mean velocity
    vx, vy = v_new[:, 0], v_new[:, 1]
    yaw_new = np.where(vx * vx + vy * vy > 1e-6, np.arctan2(vy, vx), yaw)  # |v| > 1e-3
    return p_new, v_new, yaw_new


# --- the simulation --------------------------------------------------------------------------


class NumpyLockstep:
    """LockstepSimulation for the scenarios the module docstring lists, advanced by ``step``."""

    def __init__(self, scenario: Scenario) -> None:
        if not isinstance(scenario.field, LightField):
            raise ValueError("numpy reference: a light field only")
        if not isinstance(scenario.vehicle, BlimpVehicle) or scenario.robots is not None:
            raise ValueError("numpy reference: one blimp model for every robot only")
        if not isinstance(scenario.graph, NearestGraph | CompleteGraph):
            raise ValueError("numpy reference: a k-nearest or complete graph only")
        params = scenario.safety_params()
        self.scenario, self.field, self.vehicle = scenario, scenario.field, scenario.vehicle
        # As LockstepSimulation.__init__: one Generator, the placement draws first.
        self.rng = np.random.default_rng(scenario.seed)
        self._p = initial_positions(scenario, self.rng)
        count = self.count = len(self._p)
        self._v = np.zeros((count, 2))
        self._yaw = np.full(count, initial_yaw_rad(scenario))
        self.dt = scenario.run.dt_s
        self.core = Core(
            count,
            scenario.controller.core_params(),
            np.array(scenario.swarm.initial_heading),
            self.dt,
        )
        self.fence = Fence(params) if params is not None else None
        graph = scenario.graph
        self._k = graph.k if isinstance(graph, NearestGraph) else 0
        if isinstance(graph, NearestGraph) and not 1 <= graph.k < count:
            raise ValueError(f"k = {graph.k} nearest needs 1 <= k < {count} agents")
        self._complete = complete_table(count) if isinstance(graph, CompleteGraph) else None
        self.step_index = 0

    @property
    def positions_m(self) -> FloatArray:
        return self._p

    @property
    def velocities_mps(self) -> FloatArray:
        return self._v

    def neighbours(self, positions_m: FloatArray) -> tuple[IntArray, BoolArray]:
        if self._k:
            return k_nearest(positions_m, self._k), np.ones((self.count, self._k), dtype=bool)
        assert self._complete is not None
        return self._complete

    def step(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One lockstep step; returns (positions before, q̂, n̂, setpoints) of this step."""
        sensing = self.scenario.sensing
        positions = self._p
        ids, valid = self.neighbours(positions)
        # Offsets drawn before readings, as LockstepSimulation.step senses them.
        offsets = positions[ids] - positions[:, None, :]
        if sensing.position_noise_m > 0.0:
            offsets += sensing.position_noise_m * self.rng.standard_normal(offsets.shape)
        reading = light_intensity(positions, self.field)
        if sensing.light_noise_relative > 0.0:
            reading = reading * (
                1.0 + sensing.light_noise_relative * self.rng.standard_normal(self.count)
            )
        if sensing.saturation is not None:
            reading = np.minimum(reading, sensing.saturation)
        if sensing.dropout_probability > 0.0:
            dropped = self.rng.random(self.count) < sensing.dropout_probability
            reading = np.where(dropped, np.nan, reading)
        out = self.core.step(reading, offsets, valid)
        setpoint = out.setpoint
        if self.fence is not None:
            setpoint, _ = self.fence.apply(setpoint, positions, self._v)
        self._p, self._v, self._yaw = blimp_step(
            positions, self._v, self._yaw, setpoint, vehicle=self.vehicle, dt=self.dt
        )
        self.step_index += 1
        escaped = ~(
            (np.abs(self._p[:, 0]) < DIVERGENCE_LIMIT_M)
            & (np.abs(self._p[:, 1]) < DIVERGENCE_LIMIT_M)
        )
        if escaped.any():
            raise DivergenceError(self.step_index, int(np.argmax(escaped)))
        return positions, out.q_hat, out.n_hat, setpoint
