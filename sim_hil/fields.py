"""Scalar fields the simulated agents measure.

Each field gives, at N positions, what a sensor reads there (``reading``: z itself for the
paper's virtual fields, light intensity I for light fields) and the z the strategy works on
(``z``: the reading, or 1/I). ``source_m`` is where z is smallest, the goal of source
seeking; metrics measure the swarm centre's distance to it. ``z_gradient`` is ∇z, in
closed form, for the oracle baseline (sim_hil.baselines.gradient).

- ConvexField: z = ‖r − s‖² (section Results).
- NonconvexField: z = 2 − exp(−(r−a)^T S1 (r−a)) − exp(−(r−b)^T A^T S2 A (r−b)) + ‖r‖, with
  a = [1, 0], b = [0, −2], S1 = 0.9 diag(1/√30, 1), S2 = 0.9 diag(1, 1/√15),
  A = (√2/2)[[1, −1], [1, 1]] (section Results). Its minimum is the origin: the cone ‖r‖
  has unit slope there and the Gaussian terms' gradients are smaller.
- LightField: an inverse-square lamp at height h plus ambient, I = P/(‖r − s‖² + h²) + I_a.
- GaussianSourcesField: I = I_a + Σ_k p_k exp(−‖r − c_k‖²/(2σ_k²)).
"""

from __future__ import annotations

import math
from typing import Literal, Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray
from scipy.optimize import minimize

from sim_hil.scenario import (
    ConvexField,
    FieldConfig,
    GaussianSourcesField,
    LightField,
    NonconvexField,
)

FloatArray = NDArray[np.float64]


class ScalarField(Protocol):
    measurement: Literal["field", "inverse_intensity"]

    @property
    def source_m(self) -> FloatArray: ...

    def reading(self, positions_m: FloatArray) -> FloatArray:
        """(N,) what an ideal sensor reads at (N, 2) positions."""
        ...

    def z(self, positions_m: FloatArray) -> FloatArray:
        """(N,) the field value the strategy uses (the reading, or 1/I)."""
        ...


class _DirectField:
    measurement: Literal["field", "inverse_intensity"] = "field"

    def reading(self, positions_m: FloatArray) -> FloatArray:
        return self.z(positions_m)

    def z(self, positions_m: FloatArray) -> FloatArray:
        raise NotImplementedError


class _LightFieldBase:
    measurement: Literal["field", "inverse_intensity"] = "inverse_intensity"

    def reading(self, positions_m: FloatArray) -> FloatArray:
        raise NotImplementedError

    def z(self, positions_m: FloatArray) -> FloatArray:
        return 1.0 / self.reading(positions_m)


class Convex(_DirectField):
    def __init__(self, config: ConvexField) -> None:
        self._source = np.array(config.source_m, dtype=np.float64)

    @property
    def source_m(self) -> FloatArray:
        return self._source

    def z(self, positions_m: FloatArray) -> FloatArray:
        d = np.asarray(positions_m) - self._source
        return np.einsum("...i,...i->...", d, d)

    def z_gradient(self, positions_m: FloatArray) -> FloatArray:
        """∇z = 2 (r − s)."""
        return 2.0 * (np.asarray(positions_m, dtype=np.float64) - self._source)


_A_ROT = (math.sqrt(2.0) / 2.0) * np.array([[1.0, -1.0], [1.0, 1.0]])
_S1 = 0.9 * np.diag([1.0 / math.sqrt(30.0), 1.0])
_S2 = 0.9 * np.diag([1.0, 1.0 / math.sqrt(15.0)])
_M2 = _A_ROT.T @ _S2 @ _A_ROT
_CENTRE_A = np.array([1.0, 0.0])
_CENTRE_B = np.array([0.0, -2.0])


class Nonconvex(_DirectField):
    def __init__(self, config: NonconvexField | None = None) -> None:
        self._source = np.zeros(2)

    @property
    def source_m(self) -> FloatArray:
        return self._source

    def z(self, positions_m: FloatArray) -> FloatArray:
        r = np.asarray(positions_m, dtype=np.float64)
        da = r - _CENTRE_A
        db = r - _CENTRE_B
        qa = np.einsum("...i,ij,...j->...", da, _S1, da)
        qb = np.einsum("...i,ij,...j->...", db, _M2, db)
        return 2.0 - np.exp(-qa) - np.exp(-qb) + np.hypot(r[..., 0], r[..., 1])

    def z_gradient(self, positions_m: FloatArray) -> FloatArray:
        """∇z = 2 e^{−q_a} S1 (r − a) + 2 e^{−q_b} A^T S2 A (r − b) + r/‖r‖ (0 at r = 0,
        a subgradient of the cone there)."""
        r = np.asarray(positions_m, dtype=np.float64)
        da, db = r - _CENTRE_A, r - _CENTRE_B
        qa = np.einsum("...i,ij,...j->...", da, _S1, da)
        qb = np.einsum("...i,ij,...j->...", db, _M2, db)
        norm = np.hypot(r[..., 0], r[..., 1])[..., None]
        cone = np.divide(r, norm, out=np.zeros_like(r), where=norm > 0.0)
        return (
            2.0 * np.exp(-qa)[..., None] * (da @ _S1)
            + 2.0 * np.exp(-qb)[..., None] * (db @ _M2)
            + cone
        )


class Light(_LightFieldBase):
    def __init__(self, config: LightField) -> None:
        self._source = np.array(config.source_m, dtype=np.float64)
        self.power = config.power
        self.height_sq = config.height_m**2
        self.ambient = config.ambient

    @property
    def source_m(self) -> FloatArray:
        return self._source

    def reading(self, positions_m: FloatArray) -> FloatArray:
        positions_m = np.asarray(positions_m, dtype=np.float64)
        flat = positions_m.reshape(-1, 2)
        return _inverse_square_each(
            flat,
            self._source,
            power=self.power,
            height_sq=self.height_sq,
            ambient=self.ambient,
        ).reshape(positions_m.shape[:-1])

    def z_gradient(self, positions_m: FloatArray) -> FloatArray:
        """∇z = −∇I/I², ∇I = −2P (r − s)/(‖r − s‖² + h²)²."""
        d = np.asarray(positions_m, dtype=np.float64) - self._source
        spread = np.einsum("...i,...i->...", d, d) + self.height_sq
        intensity = self.power / spread + self.ambient
        return (2.0 * self.power / (spread**2 * intensity**2))[..., None] * d


@njit(cache=True)
def _inverse_square_each(
    positions_m: FloatArray,
    source_m: FloatArray,
    *,
    power: float,
    height_sq: float,
    ambient: float,
) -> FloatArray:
    """I = P/(‖r − s‖² + h²) + I_a at each (N, 2) position: the simulator reads the lamp
    every step, and as numpy this was five array operations of about a microsecond each."""
    out = np.empty(positions_m.shape[0])
    for i in range(positions_m.shape[0]):
        dx, dy = positions_m[i, 0] - source_m[0], positions_m[i, 1] - source_m[1]
        out[i] = power / (dx * dx + dy * dy + height_sq) + ambient
    return out


class GaussianSources(_LightFieldBase):
    def __init__(self, config: GaussianSourcesField) -> None:
        self.centres = np.array([s.position_m for s in config.sources], dtype=np.float64)
        self.peaks = np.array([s.peak for s in config.sources])
        self.inv_two_var = 1.0 / (2.0 * np.array([s.sigma_m for s in config.sources]) ** 2)
        self.ambient = config.ambient
        # The brightest point is near, not always at, the strongest centre when sources overlap.
        start = self.centres[int(np.argmax(self.peaks))]
        best = minimize(
            lambda r: -float(self.reading(r[None, :])[0]),
            start,
            method="Nelder-Mead",
            options={"xatol": 1e-9, "fatol": 1e-12},
        )
        self._source = np.asarray(best.x, dtype=np.float64)

    @property
    def source_m(self) -> FloatArray:
        return self._source

    def reading(self, positions_m: FloatArray) -> FloatArray:
        r = np.asarray(positions_m, dtype=np.float64)
        d = r[..., None, :] - self.centres
        sq = np.einsum("...ki,...ki->...k", d, d)
        return self.ambient + (self.peaks * np.exp(-sq * self.inv_two_var)).sum(axis=-1)

    def z_gradient(self, positions_m: FloatArray) -> FloatArray:
        """∇z = −∇I/I², ∇I = −Σ_k p_k exp(−‖r − c_k‖²/(2σ_k²)) (r − c_k)/σ_k²."""
        r = np.asarray(positions_m, dtype=np.float64)
        d = r[..., None, :] - self.centres
        sq = np.einsum("...ki,...ki->...k", d, d)
        weight = self.peaks * np.exp(-sq * self.inv_two_var)
        intensity = self.ambient + weight.sum(axis=-1)
        grad_i = -2.0 * np.einsum("...k,...ki->...i", weight * self.inv_two_var, d)
        return -grad_i / (intensity**2)[..., None]


def make_field(config: FieldConfig) -> ScalarField:
    """The field a scenario's ``field:`` section describes."""
    if isinstance(config, ConvexField):
        return Convex(config)
    if isinstance(config, NonconvexField):
        return Nonconvex(config)
    if isinstance(config, LightField):
        return Light(config)
    return GaussianSources(config)
