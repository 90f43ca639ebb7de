"""The control layer: the distributed control law, the formation terms and the speed limit.

Control law (eq:controllaw), for each agent i with body frame (q_i, n_i = R q_i):

    u_i = k1 (z_i − z^d) n_i + k2 q_i

Source seeking is z^d = 0, k2 = 0; level curve tracking is z^d > 0, k2 > 0.

Formation terms (eq:controllawmodified, eq:formation), to keep incomplete graphs together:

    u_i += kf v_i,q   with   v_i,q = Σ_{j∈N_i} (⟨r_j − r_i, q_i⟩ − d_ij) ⟨r_j − r_i, q_i⟩ q_i

and v_i,n the same with n_i in place of q_i. Written as it stands, with one positive d_ij, the
term is a spring only for neighbours on the +q side: for a neighbour at p = ⟨r_j − r_i, q_i⟩ < 0,
(p − d) p > 0 pushes agent i along +q, away from it, at any distance, so a swarm with
neighbours on both sides is driven apart (it diverges in the Sim3 set-up). We therefore use the
term mirrored for the −q side,

    v_i,q = Σ_{j∈N_i} (|p_ij| − d) p_ij q_i,

which equals eq:formation for every neighbour with p_ij > 0 and is the same spring (rest
length d, attractive beyond it, repulsive inside) for those with p_ij < 0.

Speed limit. The law's speed grows with z, real vehicles cannot. ``limit_speed`` shrinks
|u| and keeps its direction. Two profiles: ``clamp`` (|u| ≤ v_max, the usual choice) and
``tanh`` (|u| → v_max tanh(|u|/v_max)). The difference matters: the swarm only turns towards
the source because agents on the high-z side move faster along n than the others; when every
agent is clamped at v_max those speed differences vanish and the shape stops rotating. The
smooth profile is strictly increasing, so it keeps the ordering of speeds at any distance.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numba import njit

from onboard.core.covariance import BoolArray, FloatArray

SpeedLimitProfile = Literal["clamp", "tanh"]


def control_law(
    z: FloatArray, z_desired: float, q_hat: FloatArray, k1: float, k2: float
) -> FloatArray:
    """u_i = k1 (z_i − z^d) n_i + k2 q_i (eq:controllaw). z: (N,), q_hat: (N, 2) → (N, 2)."""
    return _control_law_of_each_agent(
        np.asarray(z, dtype=np.float64), float(z_desired), np.asarray(q_hat, dtype=np.float64),
        float(k1), float(k2),
    )


@njit(cache=True, error_model="numpy")
def _control_law_of_each_agent(
    z: FloatArray, z_desired: float, q_hat: FloatArray, k1: float, k2: float
) -> FloatArray:
    u = np.empty_like(q_hat)
    for i in range(q_hat.shape[0]):
        qx, qy = q_hat[i, 0], q_hat[i, 1]
        nx, ny = -qy, qx  # n = R q (body_frame.rotate_plus_90)
        along_n = k1 * (z[i] - z_desired)
        u[i, 0] = along_n * nx + k2 * qx
        u[i, 1] = along_n * ny + k2 * qy
    return u


def formation_term(
    offsets_m: FloatArray, valid: BoolArray, axis: FloatArray, spacing_m: float
) -> FloatArray:
    """v_i along ``axis`` (eq:formation), mirrored for the −axis side as described above.

    offsets_m: (N, K, 2) neighbour offsets r_j − r_i, valid: (N, K), axis: (N, 2) unit
    vectors (q_i for v_i,q or n_i for v_i,n). Returns (N, 2).
    """
    return _formation_of_each_agent(
        np.asarray(offsets_m, dtype=np.float64), np.asarray(valid, dtype=np.bool_),
        np.asarray(axis, dtype=np.float64), float(spacing_m),
    )


@njit(cache=True, error_model="numpy")
def _formation_of_each_agent(
    offsets_m: FloatArray, valid: BoolArray, axis: FloatArray, spacing_m: float
) -> FloatArray:
    agents, slots = valid.shape
    v = np.empty((agents, 2))
    for i in range(agents):
        ax, ay = axis[i, 0], axis[i, 1]
        gain = 0.0
        for k in range(slots):
            if valid[i, k]:
                p = offsets_m[i, k, 0] * ax + offsets_m[i, k, 1] * ay  # ⟨r_j − r_i, axis⟩
                gain += (abs(p) - spacing_m) * p
        v[i, 0], v[i, 1] = gain * ax, gain * ay
    return v


# Profile codes for the compiled loop; None (no limit) never reaches it.
_PROFILE_CODES: dict[str, int] = {"clamp": 0, "tanh": 1}


def limit_speed(
    u: FloatArray, max_speed_mps: float | None, profile: SpeedLimitProfile = "clamp"
) -> tuple[FloatArray, np.ndarray]:
    """Bound |u_i| by ``max_speed_mps`` keeping each direction; None leaves u unchanged.

    Returns the limited (N, 2) velocities and an (N,) mask of agents whose speed was reduced.
    """
    u = np.asarray(u, dtype=np.float64)
    if max_speed_mps is None:
        return u, np.zeros(u.shape[0], dtype=bool)
    return _limit_speed_of_each_agent(u, float(max_speed_mps), _PROFILE_CODES[profile])


@njit(cache=True, error_model="numpy")
def _limit_speed_of_each_agent(
    u: FloatArray, max_speed_mps: float, profile_code: int
) -> tuple[FloatArray, BoolArray]:
    out = np.empty_like(u)
    limited = np.zeros(u.shape[0], dtype=np.bool_)
    for i in range(u.shape[0]):
        speed = math.hypot(u[i, 0], u[i, 1])
        scale = 1.0
        if profile_code == 0:  # clamp: |u| ≤ v_max
            if speed > max_speed_mps:
                scale = max_speed_mps / speed
                limited[i] = True
        elif speed > 0.0:  # tanh: |u| → v_max tanh(|u|/v_max), every moving agent
            scale = max_speed_mps * math.tanh(speed / max_speed_mps) / speed
            limited[i] = True
        out[i, 0], out[i, 1] = u[i, 0] * scale, u[i, 1] * scale
    return out, limited
