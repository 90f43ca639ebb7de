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

from typing import NamedTuple

import numpy as np

from onboard.core import per_agent
from onboard.core.covariance import Covariance2D, FloatArray


class PrincipalAxes(NamedTuple):
    """Eigen-analysis of N symmetric 2×2 matrices, in closed form.

    principal: (N, 2) unit eigenvector q of the larger eigenvalue (sign arbitrary).
    lambda_q, lambda_n: (N,) the larger and smaller eigenvalues (variances along q and n).
    """

    principal: FloatArray
    lambda_q: FloatArray
    lambda_n: FloatArray


def principal_axes(cov: Covariance2D) -> PrincipalAxes:
    """Closed-form eigenvalues and principal eigenvector of each C_i.

    λ = (xx + yy)/2 ± |((xx − yy)/2, xy)| and q at half the angle of ((xx − yy)/2, xy)
    (per agent: per_agent.principal_axes_of).
    """
    f64 = np.float64
    return PrincipalAxes(
        *per_agent.principal_axes_each(
            np.asarray(cov.xx, dtype=f64),
            np.asarray(cov.xy, dtype=f64),
            np.asarray(cov.yy, dtype=f64),
        )
    )


def rotate_plus_90(v: FloatArray) -> FloatArray:
    """R v with R the +90° rotation of eq:PCAflow, so n̂ = R q̂. v: (..., 2)."""
    v = np.asarray(v, dtype=np.float64)
    return per_agent.rotate_plus_90_each(v.reshape(-1, 2)).reshape(v.shape)


def oja_flow(q_hat: FloatArray, axes: PrincipalAxes, tau: float) -> FloatArray:
    """q̂ after running eq:PCAflow for a time τ from q̂ (the warm start), exactly.

    q_hat: (N, 2) unit vectors, the previous step's estimate.
    axes: principal_axes(C_i) of this step's covariance.
    tau: the fast-time horizon dt/ε (paper: 0.01/0.01 = 1).
    Returns (N, 2) unit vectors. See the module docstring for the closed form (per agent:
    per_agent.oja_flow_of).
    """
    f64 = np.float64
    return per_agent.oja_flow_each(
        np.asarray(q_hat, dtype=f64),
        np.asarray(axes.principal, dtype=f64),
        np.asarray(axes.lambda_q, dtype=f64),
        np.asarray(axes.lambda_n, dtype=f64),
        float(tau),
    )


def unit_headings(heading: FloatArray, count: int) -> FloatArray:
    """(count, 2) unit vectors along ``heading`` ((2,) or (count, 2)); ValueError if zero."""
    heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), (count, 2))
    norm = np.hypot(heading[:, 0], heading[:, 1])
    if np.any(norm == 0.0) or not np.all(np.isfinite(norm)):
        raise ValueError("initial heading must be a finite, non-zero 2-D vector")
    return heading / norm[:, None]


def initial_principal_direction(
    axes: PrincipalAxes, heading: FloatArray, min_gap: float = 1e-12
) -> FloatArray:
    """q̂ at t = 0: the principal eigenvector of C_i with sign fixed by R q̂ · heading ≥ 0.

    heading: (N, 2) or (2,) the direction the swarm should initially travel (n̂ points along
        it as far as the shape allows). Need not be unit length; must not be zero.
    Where the shape gives no principal direction (no neighbours, or λ^q − λ^n ≤ min_gap ·
    trace) q̂ is chosen so that n̂ = R q̂ is the heading itself.
    """
    f64 = np.float64
    return per_agent.initial_direction_each(
        np.asarray(axes.principal, dtype=f64),
        np.asarray(axes.lambda_q, dtype=f64),
        np.asarray(axes.lambda_n, dtype=f64),
        unit_headings(heading, len(axes.lambda_q)),
        float(min_gap),
    )
