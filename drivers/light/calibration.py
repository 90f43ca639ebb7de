"""Calibration of the light sensor fitted: its dark level and noise, for the z filter.

The filter of onboard.core.estimation weighs each reading by R = σ_0² + (ρ ẑ)², with
z = 1/I. Those two numbers belong to the sensor actually fitted (chip, optics, amplifier,
the lamp's flicker), so ``swarm calibrate`` measures them on the ground: n samples with the
sensor covered (the dark phase), then m samples under steady light where the robots fly
(the lit phase), and writes the result to the robot's config.

Statistics (raw lux, before any dark offset; q is one count of the range in use):

    dark_lux = mean(d)                                   the offset subtracted from readings
    σ_d²     = max(var(d), q_d² / 12)                    dark (read) noise [lux²]; a chip that
                                                         reads 0 every time still rounds
    I        = mean(l) − dark_lux                        the lit intensity [lux]
    σ_l²     = max(var(l), q_l² / 12)
    ρ        = sqrt(max(σ_l² − σ_d², q_l² / 12)) / I     relative noise: lit noise less the dark
                                                         noise it contains

with var the unbiased sample variance (ddof = 1). For an intensity noise
σ_I² = σ_d² + (ρ I)², the noise of z = 1/I is, to first order,

    σ_z² = σ_I² / I⁴ = (σ_d z²)² + (ρ z)²,

which is the filter's model with σ_0 = σ_d z_ref² = σ_d / I_ref², exact at the intensity
I_ref. Brighter than I_ref the constant floor overstates the noise (the filter is cautious);
dimmer it understates it. So I_ref should be the dimmest light the robots will read while
flying (``--reference-lux``, e.g. the arena's far corner); by default it is the lit phase's
intensity, and the calibration should then be done at the dim end of the arena.

The estimates are as good as the phases are steady: drift (a cloud, a warming lamp) inflates
ρ, light leaking under the cover raises dark_lux. ``apply_calibration`` writes the result
into a robot config document: ``light_sensor.dark_lux`` and ``controller.filter`` (kind
kalman, relative_noise, noise_floor), keeping every other key as it was.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from drivers.light.sampling import LightSample

MIN_SAMPLES = 10
# The lit phase must stand this many dark standard deviations above the dark level, or the
# sensor was probably still covered.
MIN_CONTRAST_SIGMA = 10.0


class CalibrationError(Exception):
    """The readings cannot give a calibration; ``phase`` is "dark" or "lit" (or "config")."""

    def __init__(self, phase: str, message: str) -> None:
        self.phase = phase
        super().__init__(f"{phase} phase: {message}")


@dataclass(frozen=True)
class SensorCalibration:
    """The fitted values (module docstring) and what they were fitted from."""

    dark_lux: float
    noise_floor: float  # σ_0 [z = 1/lux]
    relative_noise: float  # ρ
    dark_noise_lux: float  # σ_d
    lit_lux: float  # I, above the dark level
    lit_noise_lux: float  # σ_l
    reference_lux: float  # I_ref
    dark_samples: int
    lit_samples: int


def _checked(readings: Sequence[float], phase: str) -> np.ndarray:
    values = np.asarray(readings, dtype=np.float64)
    if values.size < MIN_SAMPLES:
        raise CalibrationError(phase, f"{values.size} samples, at least {MIN_SAMPLES} needed")
    if not np.all(np.isfinite(values)):
        raise CalibrationError(phase, "a reading is not a number (saturated or failed)")
    return values


def fit_sensor_noise(
    dark_readings_lux: Sequence[float],
    lit_readings_lux: Sequence[float],
    *,
    dark_resolution_lux: float,
    lit_resolution_lux: float,
    reference_lux: float | None = None,
) -> SensorCalibration:
    """dark_lux, noise_floor and relative_noise from the two phases' raw readings.

    resolution: lux of one count in the range each phase was read in (quantisation floor).
    reference_lux: I_ref of the module docstring; None for the lit intensity.
    """
    if dark_resolution_lux <= 0.0 or lit_resolution_lux <= 0.0:
        raise ValueError("resolutions must be positive")
    if reference_lux is not None and reference_lux <= 0.0:
        raise ValueError("reference_lux must be positive")
    dark = _checked(dark_readings_lux, "dark")
    lit = _checked(lit_readings_lux, "lit")
    dark_lux = float(dark.mean())
    dark_var = max(float(dark.var(ddof=1)), dark_resolution_lux**2 / 12.0)
    lit_quantisation_var = lit_resolution_lux**2 / 12.0
    lit_var = max(float(lit.var(ddof=1)), lit_quantisation_var)
    intensity = float(lit.mean()) - dark_lux
    if intensity <= MIN_CONTRAST_SIGMA * math.sqrt(dark_var):
        raise CalibrationError(
            "lit",
            f"the light ({intensity:.4g} lx above dark) is not clearly above the dark noise "
            f"({math.sqrt(dark_var):.3g} lx): was the sensor uncovered, is the lamp on?",
        )
    relative = math.sqrt(max(lit_var - dark_var, lit_quantisation_var)) / intensity
    i_ref = intensity if reference_lux is None else reference_lux
    return SensorCalibration(
        dark_lux=dark_lux,
        noise_floor=math.sqrt(dark_var) / i_ref**2,
        relative_noise=relative,
        dark_noise_lux=math.sqrt(dark_var),
        lit_lux=intensity,
        lit_noise_lux=math.sqrt(lit_var),
        reference_lux=i_ref,
        dark_samples=int(dark.size),
        lit_samples=int(lit.size),
    )


def _significant(value: float, digits: int = 4) -> float:
    """Round for a config file a person reads; 4 digits are far finer than the estimate."""
    return float(f"{value:.{digits}g}")


def apply_calibration(
    document: Mapping[str, Any], calibration: SensorCalibration
) -> dict[str, Any]:
    """A copy of a robot config document with the calibration written in.

    Sets ``light_sensor.dark_lux`` and ``controller.filter`` = {kind: kalman,
    relative_noise, noise_floor}, keeping the filter's other keys if it already was a
    Kalman filter, and every other key of the document unchanged.
    """
    result = copy.deepcopy(dict(document))
    light_sensor = result.get("light_sensor")
    if not isinstance(light_sensor, dict):
        raise CalibrationError("config", "the robot config has no light_sensor: mapping")
    light_sensor["dark_lux"] = _significant(calibration.dark_lux)
    controller = result.setdefault("controller", {})
    if not isinstance(controller, dict):
        raise CalibrationError("config", "controller: must be a mapping")
    previous = controller.get("filter")
    kalman = (
        dict(previous) if isinstance(previous, dict) and previous.get("kind") == "kalman" else {}
    )
    kalman["kind"] = "kalman"
    kalman["relative_noise"] = _significant(calibration.relative_noise)
    kalman["noise_floor"] = _significant(calibration.noise_floor)
    controller["filter"] = kalman
    return result


class SampleSource(Protocol):
    def sample(self) -> LightSample: ...


def collect_samples(
    sensor: SampleSource,
    count: int,
    *,
    phase: str,
    clock: Callable[[], float],
    sleep: Callable[[float], None],
    timeout_s: float,
    poll_s: float = 0.01,
) -> list[LightSample]:
    """``count`` fresh samples taken in one range (auto-ranging settles first).

    Each sample is taken once (by its timestamp). Samples from before the phase began, and
    the first one after (its integration may have started while the operator was still
    moving the cover), are dropped. A change of range restarts the count, so the statistics
    never mix two ranges. A saturated sample is an error: the light is too bright for the
    sensor, or (dark phase) the cover leaks.
    """
    samples: list[LightSample] = []
    started_s = clock()
    last_timestamp = started_s
    straddling = True
    deadline = started_s + timeout_s
    while len(samples) < count:
        if clock() > deadline:
            raise CalibrationError(
                phase, f"only {len(samples)} of {count} samples in {timeout_s:.0f} s"
            )
        sample = sensor.sample()
        if sample.status == "error" or sample.timestamp_s <= last_timestamp:
            sleep(poll_s)
            continue
        last_timestamp = sample.timestamp_s
        if straddling:
            straddling = False
            continue
        if sample.status == "saturated":
            raise CalibrationError(phase, f"the sensor saturated in range {sample.range_label}")
        if samples and sample.range_label != samples[-1].range_label:
            samples = []
        samples.append(sample)
    return samples
