"""What every baseline shares with the strategy it is compared against.

A baseline sees what the strategy sees (the same readings, drawn from the same noise
models, and the same relative positions) and is held to the same rules: readings become z
as onboard.core.estimation's ``field_from_reading`` makes them (z = 1/I for light,
unusable samples masked) and go through the same Kalman filter when ``controller.filter``
asks for one; the setpoint then gets the strategy's speed limit (onboard.core.control's
``limit_speed``, same bound and profile) and the strategy's termination (hold once
z_i < z̄, ``mission.stop_below_z``). The safety filter and the vehicle models downstream are
the simulator's, unchanged. Pure: numpy in, numpy out; time enters only as dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.config import ControllerConfig, KalmanFilterConfig
from onboard.core import FieldFilter, field_from_reading, limit_speed

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass
class BaselineOutput:
    """One step of a baseline for N robots, in the shapes of onboard.core.TickOutput.

    n_hat is each robot's direction of motion (the last one while it holds), q_hat its
    rotation by −90° (n = R q, as the strategy's frame), so recordings and plots read alike.
    """

    setpoint: FloatArray  # (N, 2) [m/s]
    q_hat: FloatArray  # (N, 2)
    n_hat: FloatArray  # (N, 2)


class MeasuredField:
    """Each robot's z from its raw readings: the core's conversion, then its filter if any."""

    def __init__(self, count: int, controller: ControllerConfig) -> None:
        params = controller.core_params()
        self.kind, self.saturation = params.measurement, params.saturation
        config = controller.filter
        self.filter = (
            FieldFilter(count, config.params()) if isinstance(config, KalmanFilterConfig) else None
        )

    def step(self, readings: FloatArray, dt: float) -> tuple[FloatArray, BoolArray]:
        """(N,) z and (N,) whether it may be used, from (N,) readings (NaN: missing)."""
        z, usable = field_from_reading(readings, self.kind, self.saturation)
        if self.filter is None:
            return z, usable
        estimate = self.filter.step(z, usable, dt)
        return estimate.z, estimate.valid


class Finish:
    """The strategy's speed limit and termination on a baseline's velocities, and the
    direction each robot last moved in (for BaselineOutput)."""

    def __init__(
        self, count: int, controller: ControllerConfig, initial_heading: FloatArray
    ) -> None:
        params = controller.core_params()
        self.max_speed_mps, self.profile = params.max_speed_mps, params.speed_limit_profile
        self.stop_below_z = params.stop_below_z
        heading = np.asarray(initial_heading, dtype=np.float64)
        self.n_hat = np.tile(heading / np.hypot(*heading), (count, 1))

    def __call__(self, u: FloatArray, z: FloatArray, usable: BoolArray) -> BaselineOutput:
        """u (N, 2) limited; robots with z_i < z̄ (a usable z) hold."""
        if self.stop_below_z is not None:
            u = np.where((usable & (z < self.stop_below_z))[:, None], 0.0, u)
        u, _ = limit_speed(u, self.max_speed_mps, self.profile)
        speed = np.hypot(u[:, 0], u[:, 1])
        moving = speed > 1e-12
        self.n_hat = np.where(
            moving[:, None], u / np.where(moving, speed, 1.0)[:, None], self.n_hat
        )
        q_hat = np.stack((self.n_hat[:, 1], -self.n_hat[:, 0]), axis=-1)
        return BaselineOutput(u, q_hat, self.n_hat.copy())
