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

import numpy as np

from onboard.core import per_agent
from onboard.core.covariance import BoolArray, FloatArray
from onboard.core.params import SpeedLimitProfile

_PROFILE_CODES: dict[str, int] = {"clamp": per_agent.CLAMP, "tanh": per_agent.TANH}


def control_law(
    z: FloatArray, z_desired: float, q_hat: FloatArray, k1: float, k2: float
) -> FloatArray:
    """u_i = k1 (z_i − z^d) n_i + k2 q_i (eq:controllaw). z: (N,), q_hat: (N, 2) → (N, 2)."""
    return per_agent.control_law_each(
        np.asarray(z, dtype=np.float64),
        float(z_desired),
        np.asarray(q_hat, dtype=np.float64),
        float(k1),
        float(k2),
    )


def formation_term(
    offsets_m: FloatArray, valid: BoolArray, axis: FloatArray, spacing_m: float
) -> FloatArray:
    """v_i along ``axis`` (eq:formation), mirrored for the −axis side as described above.

    offsets_m: (N, K, 2) neighbour offsets r_j − r_i, valid: (N, K), axis: (N, 2) unit
    vectors (q_i for v_i,q or n_i for v_i,n). Returns (N, 2).
    """
    return per_agent.formation_each(
        np.asarray(offsets_m, dtype=np.float64),
        np.asarray(valid, dtype=np.bool_),
        np.asarray(axis, dtype=np.float64),
        float(spacing_m),
    )


def profile_code(max_speed_mps: float | None, profile: SpeedLimitProfile) -> int:
    """The compiled code's name for a speed limit (per_agent.NO_LIMIT, CLAMP or TANH)."""
    return per_agent.NO_LIMIT if max_speed_mps is None else _PROFILE_CODES[profile]


def limit_speed(
    u: FloatArray, max_speed_mps: float | None, profile: SpeedLimitProfile = "clamp"
) -> tuple[FloatArray, np.ndarray]:
    """Bound |u_i| by ``max_speed_mps`` keeping each direction; None leaves u unchanged.

    Returns the limited (N, 2) velocities and an (N,) mask of agents whose speed was reduced.
    """
    u = np.asarray(u, dtype=np.float64)
    if max_speed_mps is None:
        return u, np.zeros(u.shape[0], dtype=bool)
    return per_agent.limit_speed_each(u, float(max_speed_mps), profile_code(max_speed_mps, profile))
