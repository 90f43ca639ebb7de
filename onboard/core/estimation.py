"""Estimation of the field value z from raw sensor readings: validation, 1/I, a Kalman filter.

The paper assumes noiseless z. Real light sensors are noisy, saturate, read zero in the dark
and drop samples ("many missing measurements" in the blimp experiments), so the agent filters
z before the control law.

Measurement. For a light source the intensity I peaks at the source, the algorithm needs a
minimum there, so z = 1/I (as in the blimp experiments). A reading is *unusable*, and treated
as a missing sample, when it is NaN or infinite, when I ≤ 0 (dark or a sign error: 1/I would
be infinite or negative), or when it is at or above the sensor's saturation level (the true
intensity is unknown, only bounded below). For a directly measured field, z = reading.

Filter. Per agent a constant-rate Kalman filter on z:

    state x = [z, ż],   x_{k+1} = F x_k + w,   F = [[1, dt], [0, 1]],
    w ~ N(0, Q),        Q = filterpy's Q_discrete_white_noise(dim=2, dt, σ_a²)
                        (piecewise white noise in dż/dt, std σ_a [z/s²]),
    measurement y = H x + v,  H = [1, 0],  v ~ N(0, R),  R = σ_0² + (ρ ẑ⁻)².

The measurement noise is state dependent: a relative intensity noise ρ (δI = ρ I) becomes
δz ≈ −δI/I² = −ρ z, so the standard deviation of z scales with z itself; σ_0 is a floor.
Both come from the sensor's calibration. The update uses the Joseph form, as filterpy's
KalmanFilter does, so P stays symmetric positive definite.

Missing or unusable samples run the predict step only and are flagged. An innovation beyond
``gate_sigma`` standard deviations is rejected (a glitch), but after
``max_consecutive_rejections`` in a row the filter restarts from the measurement, since
then it is the filter that is wrong. Until the first usable sample, and after
``max_prediction_s`` without one, the estimate is *not valid*: the output z is still a
finite number (the last estimate, or 0 before any), never NaN, and the caller must not act
on it (onboard.core.tick holds the agent).

Why not one filterpy.KalmanFilter object per agent: the simulator runs a thousand agents per
step, and a KalmanFilter call costs about 17 µs. The same equations are written once here as
a compiled loop over agents (N = 1 onboard); Q is filterpy's, and the test suite checks every
step against filterpy.kalman.KalmanFilter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from filterpy.common import Q_discrete_white_noise
from numba import njit, vectorize
from numpy.typing import NDArray

from onboard.core.covariance import BoolArray, FloatArray

MeasurementKind = Literal["field", "inverse_intensity"]


def field_from_reading(
    reading: FloatArray, kind: MeasurementKind, saturation: float | None = None
) -> tuple[FloatArray, BoolArray]:
    """z from raw readings, and which readings were usable.

    kind "inverse_intensity": z = 1/I; unusable when I is not finite, I ≤ 0 or I ≥
    ``saturation``. kind "field": z = reading; unusable when not finite. Unusable entries of
    the returned z are 0 (never NaN) and must be ignored through the mask.
    """
    reading = np.asarray(reading, dtype=np.float64)
    z, usable = _field_of_each_reading(
        reading.reshape(-1),
        kind == "inverse_intensity",
        math.inf if saturation is None else float(saturation),
    )
    return z.reshape(reading.shape), usable.reshape(reading.shape)


@njit(cache=True, error_model="numpy")
def _field_of_each_reading(
    reading: FloatArray, inverse_intensity: bool, saturation: float
) -> tuple[FloatArray, BoolArray]:
    z, usable = np.zeros(reading.shape[0]), np.zeros(reading.shape[0], dtype=np.bool_)
    for i in range(reading.shape[0]):
        value = reading[i]
        if not math.isfinite(value):
            continue
        if inverse_intensity:
            if 0.0 < value < saturation:  # no saturation level: +inf
                z[i], usable[i] = 1.0 / value, True
        else:
            z[i], usable[i] = value, True
    return z, usable


@dataclass(frozen=True)
class FilterParams:
    """Noise model of the z filter; see the module docstring for each symbol.

    process_accel_std: σ_a, std of dż/dt [z/s²].
    relative_noise: ρ, relative std of one reading.
    noise_floor: σ_0, absolute std of one z reading [z].
    initial_rate_std: std of ż at the first sample [z/s].
    gate_sigma: innovation gate in standard deviations (None: accept everything).
    max_consecutive_rejections: restart from the measurement after this many gated samples.
    max_prediction_s: the estimate stops being valid after this long without a sample.
    """

    process_accel_std: float = 1.0
    relative_noise: float = 0.05
    noise_floor: float = 1e-3
    initial_rate_std: float = 1.0
    gate_sigma: float | None = 6.0
    max_consecutive_rejections: int = 5
    max_prediction_s: float = 1.0


@dataclass
class FilterStep:
    """What one filter step tells about each of the N agents."""

    z: FloatArray  # (N,) estimate of z, finite; meaningful only where valid
    z_rate: FloatArray  # (N,) estimate of dz/dt
    variance: FloatArray  # (N,) P[0, 0]
    valid: BoolArray  # (N,) the estimate may be acted on
    measured: BoolArray  # (N,) a usable sample was fused this step
    rejected: BoolArray  # (N,) a usable sample was gated out as an outlier


class FieldFilter:
    """Kalman filters of z for N agents (N = 1 onboard). Pure: time enters only as dt.

    State, one row per agent, updated in place by ``step``: ``x`` (N, 2) is [z, ż], ``p``
    (N, 3) the symmetric P as [P00, P01, P11].
    """

    def __init__(self, count: int, params: FilterParams) -> None:
        self.params = params
        self.x = np.zeros((count, 2))
        self.p = np.zeros((count, 3))  # P00, P01, P11
        self.initialized = np.zeros(count, dtype=bool)
        self.since_sample_s = np.zeros(count)
        self.rejections = np.zeros(count, dtype=np.int64)
        self._constants_dt: float | None = None
        self._constants: _FilterConstants | None = None

    # The state's components by name, as views of x and p.
    @property
    def x0(self) -> FloatArray:
        return self.x[:, 0]

    @property
    def x1(self) -> FloatArray:
        return self.x[:, 1]

    @property
    def p00(self) -> FloatArray:
        return self.p[:, 0]

    @property
    def p01(self) -> FloatArray:
        return self.p[:, 1]

    @property
    def p11(self) -> FloatArray:
        return self.p[:, 2]

    def _constants_for(self, dt: float) -> _FilterConstants:
        """The compiled step's constants; Q is filterpy's, recomputed only when dt changes."""
        if self._constants is None or dt != self._constants_dt:
            prm = self.params
            q = Q_discrete_white_noise(dim=2, dt=dt, var=prm.process_accel_std**2)
            self._constants = _FilterConstants(
                q00=float(q[0, 0]), q01=float(q[0, 1]), q11=float(q[1, 1]),
                noise_floor=float(prm.noise_floor), relative_noise=float(prm.relative_noise),
                initial_rate_var=float(prm.initial_rate_std) ** 2,
                gate_sigma_sq=math.inf if prm.gate_sigma is None else float(prm.gate_sigma) ** 2,
                max_rejections=int(prm.max_consecutive_rejections),
                max_prediction_s=float(prm.max_prediction_s),
            )
            self._constants_dt = dt
        return self._constants

    def measurement_variance(self, z_predicted: FloatArray) -> FloatArray:
        """R = σ_0² + (ρ ẑ⁻)², with ẑ⁻ ≥ 0 (z is non-negative, Assumption fieldassumption)."""
        prm = self.params
        return _measurement_variance(
            np.asarray(z_predicted, dtype=np.float64), prm.noise_floor, prm.relative_noise
        )

    def step(self, z_measured: FloatArray, usable: BoolArray, dt: float) -> FilterStep:
        """Predict over dt, then fuse the usable samples. Arrays are (N,)."""
        z, z_rate, variance, valid, measured, rejected = _filter_each_agent(
            self.x, self.p, self.initialized, self.since_sample_s, self.rejections,
            z_measured=np.asarray(z_measured, dtype=np.float64),
            usable=np.asarray(usable, dtype=np.bool_),
            dt=float(dt), const=self._constants_for(float(dt)),
        )
        return FilterStep(z, z_rate, variance, valid, measured, rejected)


@vectorize(["float64(float64, float64, float64)"], cache=True)
def _measurement_variance(z_predicted: float, noise_floor: float, relative_noise: float) -> float:
    """R of one reading (see FieldFilter.measurement_variance), a ufunc over agents."""
    rel = relative_noise * max(z_predicted, 0.0)
    return noise_floor * noise_floor + rel * rel


class _FilterConstants(NamedTuple):
    """What the compiled step needs of FilterParams and Q; gate_sigma_sq = inf: no gate."""

    q00: float
    q01: float
    q11: float
    noise_floor: float
    relative_noise: float
    initial_rate_var: float
    gate_sigma_sq: float
    max_rejections: int
    max_prediction_s: float


@njit(cache=True, error_model="numpy")
def _filter_each_agent(
    x: FloatArray, p: FloatArray, initialized: BoolArray, since_sample_s: FloatArray,
    rejections: NDArray[np.int64], *, z_measured: FloatArray, usable: BoolArray, dt: float,
    const: _FilterConstants,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray, BoolArray, BoolArray]:
    """One predict/update per agent; the state arrays (x to rejections) change in place.

    Returns the arrays of FilterStep.
    """
    agents = x.shape[0]
    z, z_rate, variance = np.empty(agents), np.empty(agents), np.empty(agents)
    valid = np.empty(agents, dtype=np.bool_)
    measured = np.empty(agents, dtype=np.bool_)
    rejected = np.empty(agents, dtype=np.bool_)
    for i in range(agents):
        # Predict: x = F x, P = F P F^T + Q.
        x0 = x[i, 0] + dt * x[i, 1]
        x1 = x[i, 1]
        p00 = p[i, 0] + dt * (2.0 * p[i, 1] + dt * p[i, 2]) + const.q00
        p01 = p[i, 1] + dt * p[i, 2] + const.q01
        p11 = p[i, 2] + const.q11
        # Update with H = [1, 0]: S = P00 + R, K = P H^T / S.
        fuse = usable[i] and initialized[i]
        outlier = False
        if fuse:
            r = _measurement_variance(x0, const.noise_floor, const.relative_noise)
            s = p00 + r
            innovation = z_measured[i] - x0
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
        # First sample, or persistent disagreement: it is the filter that is wrong.
        restart = (usable[i] and not initialized[i]) or (
            outlier and rejections[i] >= const.max_rejections
        )
        if restart:
            x0, x1 = z_measured[i], 0.0
            p00 = _measurement_variance(z_measured[i], const.noise_floor, const.relative_noise)
            p01, p11 = 0.0, const.initial_rate_var
            initialized[i] = True
            rejections[i] = 0
            outlier = False
        measured[i] = fuse or restart
        since_sample_s[i] = 0.0 if measured[i] else since_sample_s[i] + dt
        x[i, 0], x[i, 1] = x0, x1
        p[i, 0], p[i, 1], p[i, 2] = p00, p01, p11
        z[i], z_rate[i], variance[i] = x0, x1, p00
        valid[i] = initialized[i] and since_sample_s[i] <= const.max_prediction_s
        rejected[i] = outlier
    return z, z_rate, variance, valid, measured, rejected
