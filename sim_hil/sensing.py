"""Imperfect sensing for simulation: noisy, clipped, dropped readings and noisy offsets.

All randomness comes from one numpy Generator seeded by the scenario, drawn in a fixed
order every step, so a seed gives the same run byte for byte.

- Readings: r · (1 + σ_rel ξ) with ξ ~ N(0, 1) (light sensors' noise grows with the signal),
  clipped to the sensor's saturation level if it has one, and replaced by NaN (a missing
  sample) with probability p_drop.
- Relative positions: r_j − r_i + η, η ~ N(0, σ_pos² I), independently per agent and
  neighbour (each agent's own estimate of each neighbour).

The random numbers are drawn with the Generator's array calls; applying them is one compiled
loop (numba) per step, since the same few numpy operations cost about a microsecond each.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim_hil.graphs import NeighbourTable
from sim_hil.scenario import SensingConfig

FloatArray = NDArray[np.float64]


class SimulatedSensing:
    def __init__(self, config: SensingConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        # The offsets' draws, refilled in place while the table keeps its shape: the same
        # numbers as a fresh array, without allocating N·K·2 doubles every step.
        self._offset_noise = np.empty((0, 0, 2))
        # (positions, ids, noise, sigma) -> offsets: one thread, or threaded (sim_hil.threaded).
        self.offset_kernel: Callable[
            [FloatArray, NDArray[np.intp], FloatArray, float], FloatArray
        ] = _sense_each_offset

    def readings(self, true_reading: FloatArray) -> FloatArray:
        c = self.config
        true_reading = np.asarray(true_reading, dtype=np.float64)
        shape = true_reading.shape
        # Drawn in this order, only when enabled, so a seed keeps meaning the same run.
        noise = self.rng.standard_normal(shape) if c.light_noise_relative > 0.0 else _NO_DRAWS
        uniform = self.rng.random(shape) if c.dropout_probability > 0.0 else _NO_DRAWS
        return _sense_each_reading(
            true_reading.reshape(-1),
            noise.reshape(-1),
            uniform.reshape(-1),
            relative_noise=float(c.light_noise_relative),
            saturation=math.inf if c.saturation is None else float(c.saturation),
            dropout_probability=float(c.dropout_probability),
        ).reshape(shape)

    def offsets(self, positions_m: FloatArray, table: NeighbourTable) -> FloatArray:
        sigma = self.config.position_noise_m
        count, slots = table.ids.shape
        noise = _NO_OFFSETS
        if sigma > 0.0:
            if self._offset_noise.shape != (count, slots, 2):
                self._offset_noise = np.empty((count, slots, 2))
            noise = self.rng.standard_normal(out=self._offset_noise)
        return self.offset_kernel(
            np.asarray(positions_m, dtype=np.float64), table.ids, noise, float(sigma)
        )


# Stand-ins for draws that are switched off (the compiled loops then never read them).
_NO_DRAWS = np.zeros(0)
_NO_OFFSETS = np.zeros((0, 0, 2))


@njit(cache=True, error_model="numpy")
def _sense_each_reading(
    true_reading: FloatArray,
    noise: FloatArray,
    uniform: FloatArray,
    *,
    relative_noise: float,
    saturation: float,
    dropout_probability: float,
) -> FloatArray:
    """r (1 + σ_rel ξ), clipped at saturation (inf: none), NaN with probability p_drop."""
    out = true_reading.copy()
    for i in range(out.shape[0]):
        if noise.shape[0]:
            out[i] = out[i] * (1.0 + relative_noise * noise[i])
        out[i] = min(out[i], saturation)
        if uniform.shape[0] and uniform[i] < dropout_probability:
            out[i] = math.nan
    return out


@njit(cache=True, error_model="numpy")
def _sense_each_offset(
    positions_m: FloatArray, index: NDArray[np.intp], noise: FloatArray, sigma_m: float
) -> FloatArray:
    """r_j − r_i (+ σ η) for every slot of the neighbour table."""
    offsets = np.empty((index.shape[0], index.shape[1], 2))
    for i in range(index.shape[0]):
        sense_offsets_of(positions_m, index, noise, sigma_m, offsets, i)
    return offsets


@njit(cache=True, error_model="numpy", inline="always")
def sense_offsets_of(  # noqa: PLR0917
    positions_m: FloatArray,
    index: NDArray[np.intp],
    noise: FloatArray,
    sigma_m: float,
    offsets: FloatArray,
    i: int,
) -> None:
    """Agent i's row of offsets: its own, whichever thread computes it (sim_hil.threaded)."""
    for s in range(index.shape[1]):
        j = index[i, s]
        for axis in range(2):
            offsets[i, s, axis] = positions_m[j, axis] - positions_m[i, axis]
            if noise.shape[0]:
                offsets[i, s, axis] += sigma_m * noise[i, s, axis]
