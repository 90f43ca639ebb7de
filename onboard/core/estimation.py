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
step, and a KalmanFilter call costs about 17 µs. The same equations are written once here on
arrays of agents (N = 1 onboard); Q is filterpy's, and the test suite checks every step
against filterpy.kalman.KalmanFilter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from filterpy.common import Q_discrete_white_noise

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
    usable = np.isfinite(reading)
    if kind == "inverse_intensity":
        usable &= reading > 0.0
        if saturation is not None:
            usable &= reading < saturation
        with np.errstate(divide="ignore", invalid="ignore"):
            z = np.where(usable, 1.0 / np.where(usable, reading, 1.0), 0.0)
    else:
        z = np.where(usable, reading, 0.0)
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
    """Kalman filters of z for N agents (N = 1 onboard). Pure: time enters only as dt."""

    def __init__(self, count: int, params: FilterParams) -> None:
        self.params = params
        self.x = np.zeros((count, 2))
        self.p = np.zeros((count, 3))  # P00, P01, P11
        self.initialized = np.zeros(count, dtype=bool)
        self.since_sample_s = np.zeros(count)
        self.rejections = np.zeros(count, dtype=np.int64)
        self._q_dt: float | None = None
        self._q = np.zeros(3)

    def _process_noise(self, dt: float) -> FloatArray:
        if dt != self._q_dt:
            q = Q_discrete_white_noise(dim=2, dt=dt, var=self.params.process_accel_std**2)
            self._q = np.array([q[0, 0], q[0, 1], q[1, 1]])
            self._q_dt = dt
        return self._q

    def measurement_variance(self, z_predicted: FloatArray) -> FloatArray:
        """R = σ_0² + (ρ ẑ⁻)², with ẑ⁻ ≥ 0 (z is non-negative, Assumption fieldassumption)."""
        rel = self.params.relative_noise * np.maximum(z_predicted, 0.0)
        return self.params.noise_floor**2 + rel * rel

    def step(self, z_measured: FloatArray, usable: BoolArray, dt: float) -> FilterStep:
        """Predict over dt, then fuse the usable samples. Arrays are (N,)."""
        prm = self.params
        x0, x1 = self.x[:, 0], self.x[:, 1]
        p00, p01, p11 = self.p[:, 0], self.p[:, 1], self.p[:, 2]
        q = self._process_noise(dt)
        # Predict: x = F x, P = F P F^T + Q.
        x0 = x0 + dt * x1
        p00 = p00 + dt * (2.0 * p01 + dt * p11) + q[0]
        p01 = p01 + dt * p11 + q[1]
        p11 = p11 + q[2]
        # Update with H = [1, 0].
        r = self.measurement_variance(x0)
        s = p00 + r
        innovation = z_measured - x0
        fuse = usable & self.initialized
        if prm.gate_sigma is not None:
            outlier = fuse & (innovation * innovation > prm.gate_sigma**2 * s)
            fuse &= ~outlier
        else:
            outlier = np.zeros_like(fuse)
        k0, k1 = p00 / s, p01 / s
        a, c = 1.0 - k0, -k1
        x0 = np.where(fuse, x0 + k0 * innovation, x0)
        x1 = np.where(fuse, x1 + k1 * innovation, x1)
        # Joseph form: P = (I − K H) P (I − K H)^T + K R K^T.
        n00 = a * a * p00 + k0 * k0 * r
        n01 = a * (c * p00 + p01) + k0 * k1 * r
        n11 = c * c * p00 + 2.0 * c * p01 + p11 + k1 * k1 * r
        p00 = np.where(fuse, n00, p00)
        p01 = np.where(fuse, n01, p01)
        p11 = np.where(fuse, n11, p11)

        self.rejections = np.where(outlier, self.rejections + 1, 0)
        restart = (usable & ~self.initialized) | (
            outlier & (self.rejections >= prm.max_consecutive_rejections)
        )
        if restart.any():
            r0 = self.measurement_variance(z_measured)
            x0 = np.where(restart, z_measured, x0)
            x1 = np.where(restart, 0.0, x1)
            p00 = np.where(restart, r0, p00)
            p01 = np.where(restart, 0.0, p01)
            p11 = np.where(restart, prm.initial_rate_std**2, p11)
            self.initialized = self.initialized | restart
            self.rejections = np.where(restart, 0, self.rejections)
            outlier = outlier & ~restart
        measured = fuse | restart
        self.since_sample_s = np.where(measured, 0.0, self.since_sample_s + dt)
        self.x = np.stack((x0, x1), axis=-1)
        self.p = np.stack((p00, p01, p11), axis=-1)
        valid = self.initialized & (self.since_sample_s <= prm.max_prediction_s)
        return FilterStep(x0, x1, p00, valid, measured, outlier)
