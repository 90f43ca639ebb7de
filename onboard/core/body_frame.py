"""The PCA body frame (q̂, n̂) learnt by the Oja flow (perception layer, eq:PCAflow).

For the covariance C_i observed at time t, agent i runs

    dq̂/dτ = (I − q̂ q̂^T) C_i q̂,      n̂ = R q̂,  R = rotation by +90°,

for τ = dt/ε on a fast time scale, starting from the previous step's q̂ (the warm start).
The warm start is what keeps the sign of q̂, and so the direction of travel n̂, continuous
from step to step; a fresh eigen-decomposition would flip it at random.

Exact solution. The Oja flow is the normalised linear flow: q̂(τ) = e^{Cτ} q̂(0)/‖e^{Cτ} q̂(0)‖.
With q, n the principal and minor eigenvectors, Δ = λ^q − λ^n and q̂(0) = cos α0 q + sin α0 n,

    q̂(τ) ∝ cos α0 q + e^{−Δτ} sin α0 n      (so tan α(τ) = tan α(0) e^{−Δτ}),

which is exact, O(1) per agent and has no step size. It converges to whichever of ±q is
closer to q̂(0). The result does not depend on the sign chosen for the eigenvector q.

Degenerate shapes (Assumption "shape assumption" violated): when λ^q = λ^n (agents on a
circle, coincident agents, or an agent with no neighbours, where C_i = 0) then Δ = 0 and
e^{−Δτ} = 1, so q̂ is kept exactly: the frame stays what it was. Near-degenerate shapes turn
q̂ slowly, as the flow itself does. An agent with *no neighbours* keeps its q̂ here too, but
it has no frame to act on; the control layer holds it (see onboard.core.tick).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from onboard.core.covariance import Covariance2D, FloatArray

# Below this squared norm the flow's solution lies on the unstable equilibrium q̂ ⟂ q, whose
# exact continuation is q̂ itself; the factorised form would divide 0 by 0 there.
_TINY = 1e-300


class PrincipalAxes(NamedTuple):
    """Eigen-analysis of N symmetric 2×2 matrices, in closed form.

    principal: (N, 2) unit eigenvector q of the larger eigenvalue (sign arbitrary).
    lambda_q, lambda_n: (N,) the larger and smaller eigenvalues (variances along q and n).
    """

    principal: FloatArray
    lambda_q: FloatArray
    lambda_n: FloatArray


def principal_axes(cov: Covariance2D) -> PrincipalAxes:
    """Closed-form eigenvalues and principal eigenvector of each C_i."""
    f64 = np.float64
    return PrincipalAxes(
        *_axes_of_each_agent(
            np.asarray(cov.xx, dtype=f64), np.asarray(cov.xy, dtype=f64),
            np.asarray(cov.yy, dtype=f64),
        )
    )


@njit(cache=True, error_model="numpy")
def _axes_of_each_agent(
    xx: FloatArray, xy: FloatArray, yy: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(principal, λ^q, λ^n) per agent: λ = (xx + yy)/2 ± |((xx − yy)/2, xy)|, and q at
    half the angle of ((xx − yy)/2, xy)."""
    agents = xx.shape[0]
    principal, lambda_q, lambda_n = np.empty((agents, 2)), np.empty(agents), np.empty(agents)
    for i in range(agents):
        half_diff = 0.5 * (xx[i] - yy[i])
        half_trace = 0.5 * (xx[i] + yy[i])
        radius = math.hypot(half_diff, xy[i])
        angle = 0.5 * math.atan2(xy[i], half_diff)
        principal[i, 0] = math.cos(angle)
        principal[i, 1] = math.sin(angle)
        lambda_q[i] = half_trace + radius
        lambda_n[i] = half_trace - radius
    return principal, lambda_q, lambda_n


def rotate_plus_90(v: FloatArray) -> FloatArray:
    """R v with R the +90° rotation of eq:PCAflow, so n̂ = R q̂. v: (..., 2)."""
    v = np.asarray(v, dtype=np.float64)
    return _rotate_each_vector(v.reshape(-1, 2)).reshape(v.shape)


@njit(cache=True, error_model="numpy")
def _rotate_each_vector(v: FloatArray) -> FloatArray:
    out = np.empty_like(v)
    for i in range(v.shape[0]):
        out[i, 0] = -v[i, 1]
        out[i, 1] = v[i, 0]
    return out


def oja_flow(q_hat: FloatArray, axes: PrincipalAxes, tau: float) -> FloatArray:
    """q̂ after running eq:PCAflow for a time τ from q̂ (the warm start), exactly.

    q_hat: (N, 2) unit vectors, the previous step's estimate.
    axes: principal_axes(C_i) of this step's covariance.
    tau: the fast-time horizon dt/ε (paper: 0.01/0.01 = 1).
    Returns (N, 2) unit vectors. See the module docstring for the closed form.
    """
    f64 = np.float64
    return _oja_flow_of_each_agent(
        np.asarray(q_hat, dtype=f64), np.asarray(axes.principal, dtype=f64),
        np.asarray(axes.lambda_q, dtype=f64), np.asarray(axes.lambda_n, dtype=f64), float(tau),
    )


@njit(cache=True, error_model="numpy")
def _oja_flow_of_each_agent(
    q_hat: FloatArray, principal: FloatArray, lambda_q: FloatArray, lambda_n: FloatArray,
    tau: float,
) -> FloatArray:
    """q̂(τ) ∝ cos α0 q + e^{−Δτ} sin α0 n per agent, the loop behind ``oja_flow``."""
    out = np.empty_like(q_hat)
    for i in range(q_hat.shape[0]):
        qx, qy = principal[i, 0], principal[i, 1]
        hx, hy = q_hat[i, 0], q_hat[i, 1]
        cos_a = hx * qx + hy * qy
        sin_a = qx * hy - qy * hx  # component of q̂ along n = R q
        decayed = math.exp(-(lambda_q[i] - lambda_n[i]) * tau) * sin_a
        vx = cos_a * qx - decayed * qy
        vy = cos_a * qy + decayed * qx
        norm2 = vx * vx + vy * vy
        if norm2 < _TINY:
            out[i, 0], out[i, 1] = hx, hy
        else:
            inv = 1.0 / math.sqrt(norm2)
            out[i, 0], out[i, 1] = vx * inv, vy * inv
    return out


def initial_principal_direction(
    axes: PrincipalAxes, heading: FloatArray, min_gap: float = 1e-12
) -> FloatArray:
    """q̂ at t = 0: the principal eigenvector of C_i with sign fixed by R q̂ · heading ≥ 0.

    heading: (N, 2) or (2,) the direction the swarm should initially travel (n̂ points along
        it as far as the shape allows). Need not be unit length; must not be zero.
    Where the shape gives no principal direction (no neighbours, or λ^q − λ^n ≤ min_gap ·
    trace) q̂ is chosen so that n̂ = R q̂ is the heading itself.
    """
    heading = np.broadcast_to(
        np.asarray(heading, dtype=np.float64), (axes.lambda_q.shape[0], 2)
    )
    norm = np.hypot(heading[:, 0], heading[:, 1])
    if np.any(norm == 0.0) or not np.all(np.isfinite(norm)):
        raise ValueError("initial heading must be a finite, non-zero 2-D vector")
    unit_heading = heading / norm[:, None]
    q = axes.principal.copy()
    flip = (rotate_plus_90(q) * unit_heading).sum(axis=-1) < 0.0
    q[flip] *= -1.0
    trace = axes.lambda_q + axes.lambda_n
    degenerate = (axes.lambda_q - axes.lambda_n) <= min_gap * np.maximum(trace, 1e-300)
    # R^{-1} h = (h_y, −h_x), so that R q̂ = h.
    from_heading = np.stack((unit_heading[:, 1], -unit_heading[:, 0]), axis=-1)
    return np.where(degenerate[:, None], from_heading, q)
