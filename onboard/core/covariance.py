"""The local position covariance an agent observes (perception layer).

Each agent i sees the shape H_i = N_i ∪ {i} made of itself and its neighbours. From the
relative positions alone it forms (eq:covariancematrix)

    C_i = Σ_{k∈H_i} (r_k − r_c,i)(r_k − r_c,i)^T,   r_c,i = (1/M_i) Σ_{k∈H_i} r_k,

which is invariant to translation, so the agent can work in a frame centred on itself: its
own position is the origin and the neighbours are the offsets r_j − r_i.

Everything here is batched: arrays carry a leading agent axis (N) and a neighbour axis (K),
padded where agents have fewer than K neighbours and masked by ``valid``. One agent is the
case N = 1; the simulator passes all agents at once. The 2×2 symmetric matrices are kept as
their three components, which is what the closed-form eigen-analysis in body_frame needs and
avoids per-agent small-matrix calls.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from onboard.core import per_agent
from onboard.core.per_agent import BoolArray, FloatArray


class Covariance2D(NamedTuple):
    """Symmetric 2×2 matrices [[xx, xy], [xy, yy]] for N agents, each component shape (N,).

    ``points`` is M_i = |H_i|, the number of points in the shape (the agent itself included).
    (Not ``count``: a NamedTuple field must not shadow tuple.count.)
    """

    xx: FloatArray
    xy: FloatArray
    yy: FloatArray
    points: FloatArray

    def matrix(self) -> FloatArray:
        """The covariances as an (N, 2, 2) array."""
        return np.stack((np.stack((self.xx, self.xy), -1), np.stack((self.xy, self.yy), -1)), -2)


def local_covariance(offsets_m: FloatArray, valid: BoolArray) -> Covariance2D:
    """C_i of eq:covariancematrix from neighbour offsets r_j − r_i.

    offsets_m: (N, K, 2) relative positions of each agent's neighbours, any frame shared by
        an agent's own offsets (body or world); entries where ``valid`` is False are ignored
        and may hold anything, NaN included.
    valid: (N, K) which neighbour slots are real.

    The sum runs over H_i, so the agent itself contributes the point 0. An agent with no
    valid neighbour gets C_i = 0 and count 1. (Per agent: per_agent.covariance_of.)
    """
    offsets = np.asarray(offsets_m, dtype=np.float64)
    return Covariance2D(*per_agent.covariance_each(offsets, np.asarray(valid, dtype=np.bool_)))
