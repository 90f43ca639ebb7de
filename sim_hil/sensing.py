"""Imperfect sensing for simulation: noisy, clipped, dropped readings and noisy offsets.

All randomness comes from one numpy Generator seeded by the scenario, drawn in a fixed
order every step, so a seed gives the same run byte for byte.

- Readings: r · (1 + σ_rel ξ) with ξ ~ N(0, 1) (light sensors' noise grows with the signal),
  clipped to the sensor's saturation level if it has one, and replaced by NaN (a missing
  sample) with probability p_drop.
- Relative positions: r_j − r_i + η, η ~ N(0, σ_pos² I), independently per agent and
  neighbour (each agent's own estimate of each neighbour).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from sim_hil.graphs import NeighbourTable
from sim_hil.scenario import SensingConfig

FloatArray = NDArray[np.float64]


class SimulatedSensing:
    def __init__(self, config: SensingConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng

    def readings(self, true_reading: FloatArray) -> FloatArray:
        c = self.config
        out = np.asarray(true_reading, dtype=np.float64)
        if c.light_noise_relative > 0.0:
            out = out * (1.0 + c.light_noise_relative * self.rng.standard_normal(out.shape))
        if c.saturation is not None:
            out = np.minimum(out, c.saturation)
        if c.dropout_probability > 0.0:
            out = np.where(self.rng.random(out.shape) < c.dropout_probability, np.nan, out)
        return out

    def offsets(self, positions_m: FloatArray, table: NeighbourTable) -> FloatArray:
        offsets = positions_m[table.index] - positions_m[:, None, :]
        if self.config.position_noise_m > 0.0:
            offsets = offsets + self.config.position_noise_m * self.rng.standard_normal(
                offsets.shape
            )
        return offsets
