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

import numpy as np
from filterpy.common import Q_discrete_white_noise

from onboard.core import per_agent
from onboard.core.covariance import BoolArray, FloatArray
from onboard.core.params import FilterParams, MeasurementKind


def field_from_reading(
    reading: FloatArray, kind: MeasurementKind, saturation: float | None = None
) -> tuple[FloatArray, BoolArray]:
    """z from raw readings, and which readings were usable.

    kind "inverse_intensity": z = 1/I; unusable when I is not finite, I ≤ 0 or I ≥
    ``saturation``. kind "field": z = reading; unusable when not finite. Unusable entries of
    the returned z are 0 (never NaN) and must be ignored through the mask.
    """
    reading = np.asarray(reading, dtype=np.float64)
    z, usable = per_agent.field_each(
        reading.reshape(-1),
        kind == "inverse_intensity",
        math.inf if saturation is None else float(saturation),
    )
    return z.reshape(reading.shape), usable.reshape(reading.shape)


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
        self._constants: per_agent.FilterConstants | None = None
        # filterpy's Q at dt = 1 s. Every entry of the piecewise-white-noise Q is a monomial
        # in dt (Q00 ∝ dt⁴, Q01 ∝ dt³, Q11 ∝ dt²), so Q(dt) is these scaled: onboard, dt is
        # measured and differs every tick, and a filterpy call (scipy block_diag) would then
        # be most of the core's time.
        self._q_unit = Q_discrete_white_noise(dim=2, dt=1.0, var=params.process_accel_std**2)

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

    def constants(self, dt: float) -> per_agent.FilterConstants:
        """What the compiled step takes, rebuilt only when dt changes; Q is filterpy's."""
        if self._constants is None or dt != self._constants.dt:
            prm, q = self.params, self._q_unit
            dt = float(dt)
            if not (0.0 < dt < 1e60):  # beyond, Q's dt**4 overflows a float
                raise ValueError(
                    f"filter step dt = {dt!r} s: must be > 0 and finite (and far below 1e60)"
                )
            self._constants = per_agent.FilterConstants(
                dt=dt,
                q00=float(q[0, 0]) * dt**4,
                q01=float(q[0, 1]) * dt**3,
                q11=float(q[1, 1]) * dt**2,
                noise_floor=float(prm.noise_floor),
                relative_noise=float(prm.relative_noise),
                initial_rate_var=float(prm.initial_rate_std) ** 2,
                gate_sigma_sq=math.inf if prm.gate_sigma is None else float(prm.gate_sigma) ** 2,
                max_rejections=int(prm.max_consecutive_rejections),
                max_prediction_s=float(prm.max_prediction_s),
            )
        return self._constants

    @property
    def state(self) -> per_agent.FilterState:
        """The state arrays, as the compiled step takes them (updated in place)."""
        return self.x, self.p, self.initialized, self.since_sample_s, self.rejections

    def measurement_variance(self, z_predicted: FloatArray) -> FloatArray:
        """R = σ_0² + (ρ ẑ⁻)², with ẑ⁻ ≥ 0 (z is non-negative, Assumption fieldassumption)."""
        prm = self.params
        return per_agent.measurement_variance(
            np.asarray(z_predicted, dtype=np.float64), prm.noise_floor, prm.relative_noise
        )

    def step(self, z_measured: FloatArray, usable: BoolArray, dt: float) -> FilterStep:
        """Predict over dt, then fuse the usable samples. Arrays are (N,).

        Per agent: per_agent.filter_step_of.
        """
        return FilterStep(
            *per_agent.filter_each(
                self.state,
                np.asarray(z_measured, dtype=np.float64),
                np.asarray(usable, dtype=np.bool_),
                self.constants(float(dt)),
            )
        )
