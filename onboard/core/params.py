"""The strategy's parameters as plain frozen dataclasses, importable without the compiled
core (numba) or filterpy: configs are validated, and ``swarm --help`` answers, without them.

onboard.core.tick and onboard.core.estimation re-export these names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

SpeedLimitProfile = Literal["clamp", "tanh"]
MeasurementKind = Literal["field", "inverse_intensity"]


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


@dataclass(frozen=True)
class CoreParams:
    """Parameters of the strategy, in the paper's symbols where it has them.

    k1, k2, z_desired: eq:controllaw (source seeking: z_desired = 0, k2 = 0).
    epsilon: time-scale separation of eq:fastoriginal; the flow runs τ = dt/ε per step.
    formation_gain (kf), formation_spacing_m (d), formation_axes: eq:controllawmodified;
        axes "q" gives v_i,q, "n" adds v_i,n.
    max_speed_mps, speed_limit_profile: see onboard.core.control.limit_speed.
    stop_below_z: source-seeking termination z_i < z̄ (None: never stop).
    measurement: "field" (reading is z) or "inverse_intensity" (reading is I, z = 1/I).
    saturation: readings at or above it are unusable (inverse_intensity only).
    filter: Kalman filter parameters, or None (the default) to use each reading as it is
        (the paper's noiseless setting; a missing sample then holds the agent for that step).

    These defaults are the only ones: onboard.config's ControllerConfig takes its defaults
    from here, so a robot's config, a scenario and the core agree on what "unset" means.
    """

    k1: float = 1.0
    k2: float = 0.0
    z_desired: float = 0.0
    epsilon: float = 0.01
    formation_gain: float = 0.0
    formation_spacing_m: float = 1.0
    formation_axes: tuple[Literal["q", "n"], ...] = ("q",)
    max_speed_mps: float | None = None
    speed_limit_profile: SpeedLimitProfile = "clamp"
    stop_below_z: float | None = None
    measurement: MeasurementKind = "field"
    saturation: float | None = None
    filter: FilterParams | None = None
