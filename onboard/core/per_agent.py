"""The strategy's arithmetic for one agent, compiled: Algorithm alg:alg1, "for each agent".

The concept modules (covariance, body_frame, control, estimation, tick) define the API, the
data types and the equations; this module holds the numba-compiled code behind them, in
three layers:

- ``*_of`` functions: one agent's step of one concept, on scalars (small tuples for 2-D
  vectors) — the single copy of each equation;
- ``*_each`` loops: a ``*_of`` function over N agents, behind each public batched function;
- ``tick_each``: the whole step of onboard.core.tick for every agent, in one loop, which is
  what ActivePerception runs (one compiled call per tick instead of a dozen).

Why one module: numba's on-disk cache (``cache=True``) checks a compiled function against its
own source file only. A cached function that calls compiled functions of another file keeps
their old code after that file is edited (numba issue 6845, PR 8396). Keeping every compiled
function of the core here makes the cache exact: any edit recompiles everything that uses it.

Conventions: ``error_model="numpy"`` (a float division by zero gives inf or NaN as in numpy,
instead of raising; every division here is guarded anyway), no fastmath, serial loops, so the
results are deterministic. ruff's PLR0917 is silenced on a few compiled functions: numba cannot
bind keyword arguments in calls between compiled functions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, vectorize
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Vector = tuple[float, float]
Axes = tuple[float, float, float, float]  # (q_x, q_y, λ^q, λ^n)

# Reasons in TickOutput.flags (bit mask per agent); onboard.core.tick documents them.
HOLD_NO_NEIGHBOURS = 1
HOLD_NO_ESTIMATE = 2
HOLD_GOAL_REACHED = 4
SPEED_LIMITED = 8
SAMPLE_MISSING = 16
SAMPLE_REJECTED = 32

# Speed-limit profiles of limit_speed_of.
NO_LIMIT, CLAMP, TANH = 0, 1, 2

# Below this squared norm the Oja flow's solution lies on the unstable equilibrium q̂ ⟂ q,
# whose exact continuation is q̂ itself; the factorised form would divide 0 by 0 there.
_TINY = 1e-300


# --- perception: covariance and body frame -------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def covariance_of(offsets_m: FloatArray, valid: BoolArray, i: int) -> Axes:
    """(C_xx, C_xy, C_yy, M_i) of eq:covariancematrix for agent i (row i of the arrays)."""
    m, sum_x, sum_y = 1.0, 0.0, 0.0  # the agent's own point 0 is in H_i
    for k in range(valid.shape[1]):
        if valid[i, k]:
            m += 1.0
            sum_x += offsets_m[i, k, 0]
            sum_y += offsets_m[i, k, 1]
    cx, cy = sum_x / m, sum_y / m  # r_c,i relative to r_i
    # Centre on r_c,i before squaring (two passes, no cancellation); the agent's own point 0
    # contributes c c^T.
    xx, xy, yy = cx * cx, cx * cy, cy * cy
    for k in range(valid.shape[1]):
        if valid[i, k]:
            dx = offsets_m[i, k, 0] - cx
            dy = offsets_m[i, k, 1] - cy
            xx += dx * dx
            xy += dx * dy
            yy += dy * dy
    return xx, xy, yy, m


@njit(cache=True, error_model="numpy", inline="always")
def principal_axes_of(xx: float, xy: float, yy: float) -> Axes:
    """(q_x, q_y, λ^q, λ^n): λ = (xx + yy)/2 ± |((xx − yy)/2, xy)|, q at half its angle."""
    half_diff = 0.5 * (xx - yy)
    half_trace = 0.5 * (xx + yy)
    radius = math.hypot(half_diff, xy)
    angle = 0.5 * math.atan2(xy, half_diff)
    return math.cos(angle), math.sin(angle), half_trace + radius, half_trace - radius


@njit(cache=True, error_model="numpy", inline="always")
def oja_flow_of(q_hat: Vector, axes: Axes, tau: float) -> Vector:
    """q̂(τ) ∝ cos α0 q + e^{−Δτ} sin α0 n, the exact solution of eq:PCAflow."""
    qx, qy, lambda_q, lambda_n = axes
    hx, hy = q_hat
    cos_a = hx * qx + hy * qy
    sin_a = qx * hy - qy * hx  # component of q̂ along n = R q
    decayed = math.exp(-(lambda_q - lambda_n) * tau) * sin_a
    vx = cos_a * qx - decayed * qy
    vy = cos_a * qy + decayed * qx
    norm2 = vx * vx + vy * vy
    if norm2 < _TINY:
        return hx, hy
    inv = 1.0 / math.sqrt(norm2)
    return vx * inv, vy * inv


@njit(cache=True, error_model="numpy", inline="always")
def initial_direction_of(axes: Axes, unit_heading: Vector, min_gap: float) -> Vector:
    """q̂ at t = 0: ±q with R q̂ · heading ≥ 0, or R⁻¹ heading when the shape has no axis."""
    qx, qy, lambda_q, lambda_n = axes
    hx, hy = unit_heading
    trace = lambda_q + lambda_n
    if lambda_q - lambda_n <= min_gap * max(trace, 1e-300):
        return hy, -hx  # R⁻¹ h, so that R q̂ = h
    if -qy * hx + qx * hy < 0.0:  # (R q) · h
        return -qx, -qy
    return qx, qy


@njit(cache=True, error_model="numpy", inline="always")
def rotate_plus_90_of(v: Vector) -> Vector:
    """R v, R the +90° rotation of eq:PCAflow (n̂ = R q̂)."""
    return -v[1], v[0]


# --- control -------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def control_law_of(z: float, z_desired: float, q_hat: Vector, k1: float, k2: float) -> Vector:
    """u = k1 (z − z^d) n + k2 q (eq:controllaw), n = R q."""
    nx, ny = rotate_plus_90_of(q_hat)
    along_n = k1 * (z - z_desired)
    return along_n * nx + k2 * q_hat[0], along_n * ny + k2 * q_hat[1]


@njit(cache=True, error_model="numpy", inline="always")
def formation_of(
    offsets_m: FloatArray, valid: BoolArray, i: int, axis: Vector, spacing_m: float
) -> Vector:
    """v_i = Σ_j (|p_ij| − d) p_ij axis, p_ij = ⟨r_j − r_i, axis⟩ (eq:formation, mirrored)."""
    gain = 0.0
    for k in range(valid.shape[1]):
        if valid[i, k]:
            p = offsets_m[i, k, 0] * axis[0] + offsets_m[i, k, 1] * axis[1]
            gain += (abs(p) - spacing_m) * p
    return gain * axis[0], gain * axis[1]


@njit(cache=True, error_model="numpy", inline="always")
def limit_speed_of(u: Vector, max_speed_mps: float, profile: int) -> tuple[float, float, bool]:
    """(u_x, u_y, limited): |u| bounded by v_max, direction kept (see control.limit_speed)."""
    speed = math.hypot(u[0], u[1])
    if profile == CLAMP and speed > max_speed_mps:  # |u| ≤ v_max
        scale = max_speed_mps / speed
        return u[0] * scale, u[1] * scale, True
    if profile == TANH and speed > 0.0:  # |u| → v_max tanh(|u|/v_max), every moving agent
        scale = max_speed_mps * math.tanh(speed / max_speed_mps) / speed
        return u[0] * scale, u[1] * scale, True
    return u[0], u[1], False


# --- estimation ----------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def field_of_reading(
    reading: float, inverse_intensity: bool, saturation: float
) -> tuple[float, bool]:
    """(z, usable) from one raw reading; z = 0 when unusable (see field_from_reading)."""
    if not math.isfinite(reading):
        return 0.0, False
    if not inverse_intensity:
        return reading, True
    if 0.0 < reading < saturation:  # no saturation level: +inf
        return 1.0 / reading, True
    return 0.0, False


@vectorize(["float64(float64, float64, float64)"], cache=True)
def measurement_variance(z_predicted: float, noise_floor: float, relative_noise: float) -> float:
    """R = σ_0² + (ρ ẑ⁻)², ẑ⁻ ≥ 0 — a ufunc over agents, and callable per agent here."""
    rel = relative_noise * max(z_predicted, 0.0)
    return noise_floor * noise_floor + rel * rel


class FilterConstants(NamedTuple):
    """What a filter step needs of FilterParams, dt and Q; gate_sigma_sq = inf: no gate."""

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


# The filter's state, one row per agent: x (N, 2) = [z, ż], p (N, 3) = [P00, P01, P11],
# initialized (N,), since_sample_s (N,), rejections (N,) int64.
FilterState = tuple[FloatArray, FloatArray, BoolArray, FloatArray, NDArray[np.int64]]

# (z, ż, P00, valid, measured, rejected) of one agent's filter step.
FilterOutcome = tuple[float, float, float, bool, bool, bool]


@njit(cache=True, error_model="numpy", inline="always")
def filter_step_of(
    state: FilterState, i: int, z_measured: float, usable: bool, const: FilterConstants
) -> FilterOutcome:
    """One predict/update of agent i's Kalman filter (onboard.core.estimation); row i of the
    state changes in place."""
    x, p, initialized, since_sample_s, rejections = state
    # Predict: x = F x, P = F P F^T + Q.
    dt = const.dt
    x0 = x[i, 0] + dt * x[i, 1]
    x1 = x[i, 1]
    p00 = p[i, 0] + dt * (2.0 * p[i, 1] + dt * p[i, 2]) + const.q00
    p01 = p[i, 1] + dt * p[i, 2] + const.q01
    p11 = p[i, 2] + const.q11
    # Update with H = [1, 0]: S = P00 + R, K = P H^T / S.
    fuse = usable and initialized[i]
    outlier = False
    r = s = innovation = 0.0
    if fuse:
        r = measurement_variance(x0, const.noise_floor, const.relative_noise)
        s = p00 + r
        innovation = z_measured - x0
        if innovation * innovation > const.gate_sigma_sq * s:
            fuse, outlier = False, True
    if fuse:
        k0, k1 = p00 / s, p01 / s
        a, c = 1.0 - k0, -k1
        x0 += k0 * innovation
        x1 += k1 * innovation
        # Joseph form: P = (I − K H) P (I − K H)^T + K R K^T.
        p00, p01, p11 = (
            a * a * p00 + k0 * k0 * r,
            a * (c * p00 + p01) + k0 * k1 * r,
            c * c * p00 + 2.0 * c * p01 + p11 + k1 * k1 * r,
        )
    rejections[i] = rejections[i] + 1 if outlier else 0
    # First sample, or persistent disagreement: then it is the filter that is wrong.
    restart = (usable and not initialized[i]) or (outlier and rejections[i] >= const.max_rejections)
    if restart:
        x0, x1 = z_measured, 0.0
        p00 = measurement_variance(z_measured, const.noise_floor, const.relative_noise)
        p01, p11 = 0.0, const.initial_rate_var
        initialized[i] = True
        rejections[i] = 0
        outlier = False
    measured = fuse or restart
    since_sample_s[i] = 0.0 if measured else since_sample_s[i] + dt
    x[i, 0], x[i, 1] = x0, x1
    p[i, 0], p[i, 1], p[i, 2] = p00, p01, p11
    valid = initialized[i] and since_sample_s[i] <= const.max_prediction_s
    return x0, x1, p00, valid, measured, outlier


# --- the batched loops behind the public functions ----------------------------------------


@njit(cache=True, error_model="numpy")
def covariance_each(
    offsets_m: FloatArray, valid: BoolArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    agents = valid.shape[0]
    xx, xy, yy, count = np.empty(agents), np.empty(agents), np.empty(agents), np.empty(agents)
    for i in range(agents):
        xx[i], xy[i], yy[i], count[i] = covariance_of(offsets_m, valid, i)
    return xx, xy, yy, count


@njit(cache=True, error_model="numpy")
def principal_axes_each(
    xx: FloatArray, xy: FloatArray, yy: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    agents = xx.shape[0]
    principal, lambda_q, lambda_n = np.empty((agents, 2)), np.empty(agents), np.empty(agents)
    for i in range(agents):
        principal[i, 0], principal[i, 1], lambda_q[i], lambda_n[i] = principal_axes_of(
            xx[i], xy[i], yy[i]
        )
    return principal, lambda_q, lambda_n


@njit(cache=True, error_model="numpy")
def oja_flow_each(
    q_hat: FloatArray,
    principal: FloatArray,
    lambda_q: FloatArray,
    lambda_n: FloatArray,
    tau: float,
) -> FloatArray:
    out = np.empty_like(q_hat)
    for i in range(q_hat.shape[0]):
        axes = (principal[i, 0], principal[i, 1], lambda_q[i], lambda_n[i])
        out[i, 0], out[i, 1] = oja_flow_of((q_hat[i, 0], q_hat[i, 1]), axes, tau)
    return out


@njit(cache=True, error_model="numpy")
def initial_direction_each(
    principal: FloatArray,
    lambda_q: FloatArray,
    lambda_n: FloatArray,
    unit_heading: FloatArray,
    min_gap: float,
) -> FloatArray:
    out = np.empty_like(principal)
    for i in range(principal.shape[0]):
        axes = (principal[i, 0], principal[i, 1], lambda_q[i], lambda_n[i])
        heading = (unit_heading[i, 0], unit_heading[i, 1])
        out[i, 0], out[i, 1] = initial_direction_of(axes, heading, min_gap)
    return out


@njit(cache=True, error_model="numpy")
def rotate_plus_90_each(v: FloatArray) -> FloatArray:
    out = np.empty_like(v)
    for i in range(v.shape[0]):
        out[i, 0], out[i, 1] = rotate_plus_90_of((v[i, 0], v[i, 1]))
    return out


@njit(cache=True, error_model="numpy")
def control_law_each(
    z: FloatArray, z_desired: float, q_hat: FloatArray, k1: float, k2: float
) -> FloatArray:
    u = np.empty_like(q_hat)
    for i in range(q_hat.shape[0]):
        u[i, 0], u[i, 1] = control_law_of(z[i], z_desired, (q_hat[i, 0], q_hat[i, 1]), k1, k2)
    return u


@njit(cache=True, error_model="numpy")
def formation_each(
    offsets_m: FloatArray, valid: BoolArray, axis: FloatArray, spacing_m: float
) -> FloatArray:
    v = np.empty((valid.shape[0], 2))
    for i in range(valid.shape[0]):
        v[i, 0], v[i, 1] = formation_of(offsets_m, valid, i, (axis[i, 0], axis[i, 1]), spacing_m)
    return v


@njit(cache=True, error_model="numpy")
def limit_speed_each(
    u: FloatArray, max_speed_mps: float, profile: int
) -> tuple[FloatArray, BoolArray]:
    out = np.empty_like(u)
    limited = np.empty(u.shape[0], dtype=np.bool_)
    for i in range(u.shape[0]):
        out[i, 0], out[i, 1], limited[i] = limit_speed_of(
            (u[i, 0], u[i, 1]), max_speed_mps, profile
        )
    return out, limited


@njit(cache=True, error_model="numpy")
def field_each(
    reading: FloatArray, inverse_intensity: bool, saturation: float
) -> tuple[FloatArray, BoolArray]:
    z, usable = np.empty(reading.shape[0]), np.empty(reading.shape[0], dtype=np.bool_)
    for i in range(reading.shape[0]):
        z[i], usable[i] = field_of_reading(reading[i], inverse_intensity, saturation)
    return z, usable


@njit(cache=True, error_model="numpy")
def filter_each(
    state: FilterState, z_measured: FloatArray, usable: BoolArray, const: FilterConstants
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray, BoolArray]:
    agents = z_measured.shape[0]
    z, z_rate, variance = np.empty(agents), np.empty(agents), np.empty(agents)
    valid = np.empty(agents, dtype=np.bool_)
    measured = np.empty(agents, dtype=np.bool_)
    rejected = np.empty(agents, dtype=np.bool_)
    for i in range(agents):
        z[i], z_rate[i], variance[i], valid[i], measured[i], rejected[i] = filter_step_of(
            state, i, z_measured[i], usable[i], const
        )
    return z, z_rate, variance, valid, measured, rejected


# --- the whole step ------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def hold_reasons_of(neighbours: int, z: float, z_valid: bool, stop_below_z: float) -> int:
    """The HOLD_* bits of an agent: why its setpoint must be zero (none: 0)."""
    reasons = 0
    if neighbours == 0:
        reasons |= HOLD_NO_NEIGHBOURS  # no body frame at all
    if not z_valid:
        reasons |= HOLD_NO_ESTIMATE
    elif z < stop_below_z:
        reasons |= HOLD_GOAL_REACHED  # the paper's termination z_i < z̄
    return reasons


class TickConstants(NamedTuple):
    """CoreParams as the compiled step takes them (see onboard.core.tick.CoreParams).

    formation_axes: codes, 0 for v_q and 1 for v_n, in the order they are added.
    profile: NO_LIMIT, CLAMP or TANH. stop_below_z: −inf when the mission never stops.
    saturation: +inf when the sensor has none. filtered: whether the Kalman filter runs.
    """

    k1: float
    k2: float
    z_desired: float
    epsilon: float
    formation_gain: float
    formation_spacing_m: float
    formation_axes: NDArray[np.int64]
    max_speed_mps: float
    profile: int
    stop_below_z: float
    inverse_intensity: bool
    saturation: float
    filtered: bool
    min_gap: float


# Per agent: u (2), z measured, z estimate, q̂ (2), n̂ (2), λ^q, λ^n, neighbours, flags.
TickArrays = tuple[
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    NDArray[np.int64],
    NDArray[np.uint8],
]


@njit(cache=True, error_model="numpy")
def tick_each(  # noqa: PLR0917
    reading: FloatArray,
    offsets_m: FloatArray,
    valid: BoolArray,
    q_hat: FloatArray,
    first_step: bool,
    unit_heading: FloatArray,
    state: FilterState,
    filter_const: FilterConstants,
    const: TickConstants,
) -> TickArrays:
    """One control step of every agent (Algorithm alg:alg1; onboard.core.tick documents it).

    q_hat: the previous step's q̂ (ignored on the first step, which starts from the shape's
    principal axis and unit_heading instead); the filter state changes in place.
    """
    agents = valid.shape[0]
    setpoint, q_new, n_new = np.empty((agents, 2)), np.empty((agents, 2)), np.empty((agents, 2))
    z_measured, z_estimate = np.empty(agents), np.empty(agents)
    lambda_q, lambda_n = np.empty(agents), np.empty(agents)
    neighbours = np.empty(agents, dtype=np.int64)
    flags = np.empty(agents, dtype=np.uint8)
    tau = filter_const.dt / const.epsilon
    for i in range(agents):
        # 1. z from the reading, filtered.
        z_raw, usable = field_of_reading(reading[i], const.inverse_intensity, const.saturation)
        z, z_valid, rejected = z_raw, usable, False
        if const.filtered:
            z, _, _, z_valid, _, rejected = filter_step_of(state, i, z_raw, usable, filter_const)
        # 2. and 3. The covariance C_i and the body frame by the Oja flow, warm started.
        xx, xy, yy, _ = covariance_of(offsets_m, valid, i)
        axes = principal_axes_of(xx, xy, yy)
        if first_step:
            q = initial_direction_of(axes, (unit_heading[i, 0], unit_heading[i, 1]), const.min_gap)
        else:
            q = oja_flow_of((q_hat[i, 0], q_hat[i, 1]), axes, tau)
        n = rotate_plus_90_of(q)
        # 4. The control law (z ≥ 0 by Assumption fieldassumption: a noisy estimate below 0
        # must not reverse n), the formation terms, the speed limit.
        ux, uy = control_law_of(max(z, 0.0), const.z_desired, q, const.k1, const.k2)
        if const.formation_gain != 0.0:
            for code in const.formation_axes:
                vx, vy = formation_of(
                    offsets_m, valid, i, q if code == 0 else n, const.formation_spacing_m
                )
                ux += const.formation_gain * vx
                uy += const.formation_gain * vy
        ux, uy, limited = limit_speed_of((ux, uy), const.max_speed_mps, const.profile)
        # The documented safe behaviour: hold, and say why.
        count = 0
        for k in range(valid.shape[1]):
            count += valid[i, k]
        hold = hold_reasons_of(count, z, z_valid, const.stop_below_z)
        bits = hold | (0 if usable else SAMPLE_MISSING) | (SAMPLE_REJECTED if rejected else 0)
        if hold:
            ux = uy = 0.0
        elif limited:
            bits |= SPEED_LIMITED
        setpoint[i, 0], setpoint[i, 1] = ux, uy
        z_measured[i], z_estimate[i] = z_raw, z
        q_new[i, 0], q_new[i, 1] = q
        n_new[i, 0], n_new[i, 1] = n
        lambda_q[i], lambda_n[i] = axes[2], axes[3]
        neighbours[i], flags[i] = count, bits
    return setpoint, z_measured, z_estimate, q_new, n_new, lambda_q, lambda_n, neighbours, flags
