"""Gradient-descent baselines: the true gradient (oracle) and a cooperative estimate of it.

Both give each robot a gradient g_i and descend it with one of two laws
(controller.baseline.<name>.law, onboard.config.DescentLaw), z^d = 0 for source seeking:

    gradient:    u_i = −k_g g_i                         (k_g: .gain; the default)
    normalized:  u_i = −k1 (z_i − z^d) g_i / ‖g_i‖     (k1: controller.mission.k1)

``normalized`` is the paper's own law with the PCA direction n_i replaced by the descent
direction: its convergence theorem for the complete graph holds for any direction v with
⟨N, v⟩ ≤ −ε₃ < 0, "along the exact negative gradient" included (the remark after
Theorem 'lemma_z_completeLCT'), so with the true gradient it is the strategy with perfect
perception; ``gradient`` is plain gradient descent. Then the strategy's speed limit and
termination (sim_hil.baselines.base). Under ``normalized`` a swarm moving along one shared
estimate flattens onto a level line (the robots behind, at higher z, catch up), which starves
the cooperative fit of the spread across it; under ``gradient`` the robots of a complete
graph translate rigidly (docs/baselines.md has the measurements).

Oracle (an upper bound, not realisable): g_i = ∇z(r_i), the field's closed form
(``z_gradient`` of sim_hil.fields) or central differences, ∂z/∂x ≈ (z(r + h e_x) −
z(r − h e_x))/(2h), where a field has none; z_i is the true value. This is the
known-gradient setting of Ogren, Fiorelli and Leonard 2004.

Cooperative (shares field measurements, which the strategy does not): each robot fits a
plane to its own and its graph neighbours' z over their relative positions d_j = r_j − r_i
(d_i = 0; the sensed offsets, with the sensing's position noise), least squares

    min_{a, g} Σ_{j∈H_i} (z_j − a − g·d_j)²,   H_i = N_i ∪ {i},

solved centred: with d̄ and z̄ the means over the points with a usable z,

    C_i g = b_i,   C_i = Σ_j (d_j − d̄)(d_j − d̄)^T,   b_i = Σ_j (d_j − d̄)(z_j − z̄).

C_i is the covariance of eq:covariancematrix. g is solved in C_i's eigenbasis, leaving out a
direction with less variance than ``min_spread_m2`` per point (points on a line give the
gradient's component along the line, the minimum-norm solution); with fewer than
``min_points`` usable points a robot holds. z_j is robot j's measured z (its filter's
estimate with controller.filter), sent to its neighbours every step without loss or delay:
the communication the paper avoids. In the spirit of the least-squares gradient estimates of
Ogren et al. 2004 and Brinon-Arranz, Schenato and Seuret 2015 (who estimate it from
measurements exchanged on a circular formation); no formation control is added here.

References: P. Ogren, E. Fiorelli, N. E. Leonard, "Cooperative control of mobile sensor
networks: adaptive gradient climbing in a distributed environment", IEEE TAC 49(8), 2004.
L. Brinon-Arranz, L. Schenato, A. Seuret, "Distributed source seeking via a circular
formation of agents under communication constraints", IEEE TCNS 3(2), 2016 (2015 online).
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np

from onboard.config import ControllerConfig, CooperativeGradientConfig, OracleGradientConfig
from sim_hil.baselines.base import BaselineOutput, BoolArray, Finish, FloatArray, MeasuredField
from sim_hil.fields import ScalarField
from sim_hil.graphs import NeighbourTable


@runtime_checkable
class GradientField(Protocol):
    def z_gradient(self, positions_m: FloatArray) -> FloatArray:
        """(N, 2) ∇z at (N, 2) positions."""
        ...


def field_gradient(field: ScalarField, positions_m: FloatArray, step_m: float) -> FloatArray:
    """(N, 2) ∇z at (N, 2) positions: the field's closed form, else central differences."""
    positions_m = np.asarray(positions_m, dtype=np.float64)
    if isinstance(field, GradientField):
        return field.z_gradient(positions_m)
    gradient = np.empty_like(positions_m)
    for axis in range(2):
        shift = np.zeros(2)
        shift[axis] = step_m
        gradient[:, axis] = (field.z(positions_m + shift) - field.z(positions_m - shift)) / (
            2.0 * step_m
        )
    return gradient


def plane_fit_gradient(
    z: FloatArray,
    usable: BoolArray,
    offsets_m: FloatArray,
    table: NeighbourTable,
    *,
    min_points: int,
    min_spread_m2: float,
) -> tuple[FloatArray, BoolArray]:
    """Each robot's least-squares gradient over H_i (module docstring) and whether it has one.

    z, usable: (N,) every robot's z and whether it may be used; offsets_m: (N, K, 2) sensed
    r_j − r_i for the table's slots. Returns (N, 2) g_i (0 where none) and (N,) a mask.
    """
    count = len(z)
    # Points: column 0 the robot itself at d = 0, then its neighbour slots.
    d = np.concatenate((np.zeros((count, 1, 2)), np.asarray(offsets_m, dtype=np.float64)), axis=1)
    ids = np.concatenate((np.arange(count)[:, None], table.ids), axis=1)
    weight = np.concatenate((usable[:, None], table.valid & usable[table.ids]), axis=1)
    w = weight.astype(np.float64)
    points = w.sum(axis=1)
    enough = points >= min_points
    m = np.maximum(points, 1.0)
    values = np.where(weight, z[ids], 0.0)
    d_mean = np.einsum("nk,nki->ni", w, d) / m[:, None]
    z_mean = (w * values).sum(axis=1) / m
    dc = (d - d_mean[:, None, :]) * w[..., None]
    covariance = np.einsum("nki,nkj->nij", dc, dc)
    b = np.einsum("nki,nk->ni", dc, values - z_mean[:, None])
    spreads, axes = np.linalg.eigh(covariance)
    kept = spreads > min_spread_m2 * m[:, None]
    along = np.einsum("nij,ni->nj", axes, b)  # b in the eigenbasis (columns of axes)
    coefficients = np.where(kept, along / np.where(kept, spreads, 1.0), 0.0)
    gradient = np.einsum("nij,nj->ni", axes, coefficients)
    has = enough & kept.any(axis=1)
    return np.where(has[:, None], gradient, 0.0), has


def descent_velocity(
    gradient: FloatArray,
    z: FloatArray,
    *,
    law: Literal["normalized", "gradient"],
    k1: float,
    gain: float,
    z_desired: float = 0.0,
) -> FloatArray:
    """(N, 2) u_i of the module docstring's laws; 0 where g_i = 0."""
    if law == "gradient":
        return -gain * gradient
    norm = np.hypot(gradient[:, 0], gradient[:, 1])
    direction = np.divide(
        gradient, norm[:, None], out=np.zeros_like(gradient), where=norm[:, None] > 0.0
    )
    return -k1 * (z - z_desired)[:, None] * direction


class OracleGradient:
    """controller.strategy: oracle_gradient, for N robots."""

    def __init__(
        self,
        count: int,
        controller: ControllerConfig,
        field: ScalarField,
        initial_heading: FloatArray,
    ) -> None:
        self.config: OracleGradientConfig = controller.baseline.oracle_gradient
        self.k1, self.field = controller.mission.k1, field
        self.finish = Finish(count, controller, initial_heading)

    def step(
        self,
        positions_m: FloatArray,
        readings: FloatArray,
        offsets_m: FloatArray,
        table: NeighbourTable,
        dt: float,
    ) -> BaselineOutput:
        """The true z and ∇z at the robots' positions; readings and offsets are not used."""
        c = self.config
        z = self.field.z(positions_m)
        gradient = field_gradient(self.field, positions_m, c.finite_difference_m)
        u = descent_velocity(gradient, z, law=c.law, k1=self.k1, gain=c.gain)
        return self.finish(u, z, np.ones(len(z), dtype=bool))


class CooperativeGradient:
    """controller.strategy: cooperative_gradient, for N robots."""

    def __init__(
        self, count: int, controller: ControllerConfig, initial_heading: FloatArray
    ) -> None:
        self.config: CooperativeGradientConfig = controller.baseline.cooperative_gradient
        self.k1 = controller.mission.k1
        self.measured = MeasuredField(count, controller)
        self.finish = Finish(count, controller, initial_heading)

    def step(
        self,
        positions_m: FloatArray,
        readings: FloatArray,
        offsets_m: FloatArray,
        table: NeighbourTable,
        dt: float,
    ) -> BaselineOutput:
        """Every robot's measured z, shared with its neighbours; positions are not used."""
        c = self.config
        z, usable = self.measured.step(readings, dt)
        gradient, has = plane_fit_gradient(
            z, usable, offsets_m, table, min_points=c.min_points, min_spread_m2=c.min_spread_m2
        )
        u = descent_velocity(gradient, z, law=c.law, k1=self.k1, gain=c.gain)
        u = np.where((has & usable)[:, None], u, 0.0)
        return self.finish(u, z, usable)
