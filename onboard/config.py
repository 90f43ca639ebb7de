"""The controller's configuration: one typed schema shared by scenarios and robot configs.

A scenario (sim_hil.scenario) and a robot's agent config both carry a ``controller:`` section
of this schema, so the lockstep simulator, ``swarm sitl`` and the robot all run the strategy
with the same parameters and the same defaults, defined here once. Validation happens at
load time; errors name the key (see ``format_validation_error``).

    controller:
      mission: {kind: source_seeking, k1: 1.0, stop_below_z: null}
            or {kind: level_curve, z_desired: 2.0, k1: 2.0, k2: 0.5}
      perception: {epsilon: 0.01}
      formation: {gain: 0.0, spacing_m: 1.0, axes: [q]}
      measurement: {kind: field}  or  {kind: inverse_intensity, saturation: 60000}
      filter: {kind: none}  or  {kind: kalman, relative_noise: 0.05, ...}
      speed_limit: {max_speed_mps: 0.3, profile: clamp}

and the ``safety:`` section (the safety filter between the core and the autopilot, and what
counts as too close), shared the same way:

    safety: {filter: true, min_separation_m: 0.5, separation_buffer_m: 0.1,
             fence_margin_m: 0.3, barrier_rate_hz: 3.0, breach_action: hold,
             altitude_band_m: [0.8, 2.5]}
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from onboard.arena import Arena
from onboard.core import CoreParams, FilterParams
from onboard.safety import BreachAction, SafetyParams


class StrictModel(BaseModel):
    """Unknown keys are errors: a typo in a config must not be silently ignored."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class SourceSeeking(StrictModel):
    """z^d = 0, k2 = 0 (eq:controllaw); optional termination z_i < z̄."""

    kind: Literal["source_seeking"] = "source_seeking"
    k1: float = Field(1.0, gt=0)
    stop_below_z: float | None = Field(None, gt=0)


class LevelCurve(StrictModel):
    """Track the level curve z = z^d, moving along it at k2 (eq:controllaw)."""

    kind: Literal["level_curve"] = "level_curve"
    z_desired: float = Field(gt=0)
    k1: float = Field(2.0, gt=0)
    k2: float = Field(0.5, ge=0)


Mission = Annotated[SourceSeeking | LevelCurve, Field(discriminator="kind")]


class PerceptionConfig(StrictModel):
    """ε of eq:fastoriginal: the Oja flow runs τ = dt/ε per control step."""

    epsilon: float = Field(0.01, gt=0)


class FormationConfig(StrictModel):
    """kf and d of eq:controllawmodified/eq:formation; axes q (v_i,q) and optionally n."""

    gain: float = Field(0.0, ge=0)
    spacing_m: float = Field(1.0, gt=0)
    axes: tuple[Literal["q", "n"], ...] = ("q",)

    @model_validator(mode="after")
    def _distinct_axes(self) -> FormationConfig:
        if len(set(self.axes)) != len(self.axes) or not self.axes:
            raise ValueError("axes must name q, n or both, each once")
        return self


class FieldMeasurement(StrictModel):
    """The sensor reads z directly (virtual fields, as on the Robotarium)."""

    kind: Literal["field"] = "field"


class InverseIntensity(StrictModel):
    """The sensor reads light intensity I; the agent uses z = 1/I (the blimp experiments)."""

    kind: Literal["inverse_intensity"] = "inverse_intensity"
    saturation: float | None = Field(None, gt=0)


Measurement = Annotated[FieldMeasurement | InverseIntensity, Field(discriminator="kind")]


class NoFilter(StrictModel):
    """Use each reading as it is (the paper's noiseless setting)."""

    kind: Literal["none"] = "none"


class KalmanFilterConfig(StrictModel):
    """The z filter of onboard.core.estimation; defaults are FilterParams'."""

    kind: Literal["kalman"] = "kalman"
    process_accel_std: float = Field(FilterParams.process_accel_std, gt=0)
    relative_noise: float = Field(FilterParams.relative_noise, ge=0)
    noise_floor: float = Field(FilterParams.noise_floor, gt=0)
    initial_rate_std: float = Field(FilterParams.initial_rate_std, gt=0)
    gate_sigma: float | None = Field(FilterParams.gate_sigma, gt=0)
    max_consecutive_rejections: int = Field(FilterParams.max_consecutive_rejections, ge=1)
    max_prediction_s: float = Field(FilterParams.max_prediction_s, gt=0)

    def params(self) -> FilterParams:
        return FilterParams(**self.model_dump(exclude={"kind"}))


FilterConfig = Annotated[NoFilter | KalmanFilterConfig, Field(discriminator="kind")]


class SpeedLimitConfig(StrictModel):
    """|u| bound keeping direction; see onboard.core.control.limit_speed for the profiles."""

    max_speed_mps: float | None = Field(None, gt=0)
    profile: Literal["clamp", "tanh"] = "clamp"


class ControllerConfig(StrictModel):
    """Everything that parameterises the strategy itself, robot or simulation alike."""

    mission: Mission = Field(default_factory=SourceSeeking)
    perception: PerceptionConfig = Field(default_factory=PerceptionConfig)
    formation: FormationConfig = Field(default_factory=FormationConfig)
    measurement: Measurement = Field(default_factory=FieldMeasurement)
    filter: FilterConfig = Field(default_factory=NoFilter)
    speed_limit: SpeedLimitConfig = Field(default_factory=SpeedLimitConfig)

    @property
    def z_desired(self) -> float:
        return self.mission.z_desired if isinstance(self.mission, LevelCurve) else 0.0

    def core_params(self) -> CoreParams:
        """The pure core's parameters for this configuration."""
        mission = self.mission
        level = isinstance(mission, LevelCurve)
        return CoreParams(
            k1=mission.k1,
            k2=mission.k2 if isinstance(mission, LevelCurve) else 0.0,
            z_desired=self.z_desired,
            epsilon=self.perception.epsilon,
            formation_gain=self.formation.gain,
            formation_spacing_m=self.formation.spacing_m,
            formation_axes=self.formation.axes,
            max_speed_mps=self.speed_limit.max_speed_mps,
            speed_limit_profile=self.speed_limit.profile,
            stop_below_z=None if level else mission.stop_below_z,  # type: ignore[union-attr]
            measurement=self.measurement.kind,
            saturation=getattr(self.measurement, "saturation", None),
            filter=self.filter.params() if isinstance(self.filter, KalmanFilterConfig) else None,
        )


class ArenaConfig(StrictModel):
    """The room or field, a polygon in the shared frame: ``polygon: [[north, east], ...]``.

    Neighbour poses farther than ``margin_m`` outside it are refused as implausible
    (onboard/arena.py); the margin covers position noise and a robot that drifts past a wall.
    """

    polygon: tuple[tuple[float, float], ...] = Field(min_length=3, max_length=256)
    margin_m: float = Field(1.0, ge=0, le=1000)

    @model_validator(mode="after")
    def _polygon(self) -> ArenaConfig:
        self.arena()  # raises ValueError naming what is wrong (too few, non-finite, no area)
        return self

    def arena(self) -> Arena:
        return Arena(tuple((float(n), float(e)) for n, e in self.polygon), self.margin_m)


def _altitude_band(band: tuple[float, float]) -> tuple[float, float]:
    low, high = band
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError("an altitude band must be two finite heights [low, high] in metres")
    if low > high:
        raise ValueError(f"an altitude band is [low, high]: {low} is above {high}")
    if not (ALTITUDE_BAND_LIMITS_M[0] <= low and high <= ALTITUDE_BAND_LIMITS_M[1]):
        raise ValueError(f"an altitude band must lie within {list(ALTITUDE_BAND_LIMITS_M)} m")
    return (float(low), float(high))


# The heights a band may span [m]: below and above these a height is a unit mistake.
ALTITUDE_BAND_LIMITS_M = (-1000.0, 10000.0)
AltitudeBand = Annotated[tuple[float, float], AfterValidator(_altitude_band)]
"""[low, high] heights above the floor [m] the robot's body (envelope, hull) can occupy."""

# Each vehicle kind's altitude band [m] when a config gives none: a ground robot's body
# stands up to 0.5 m high (a TurtleBot 3 is 0.19 m, a Jackal 0.25 m; room for a mast); a
# blimp holds its altitude above 0.8 m (its 0.35 m envelope clear of a ground robot's 0.5 m
# with 0.3 m for altitude-hold error) and under a 2.5 m ceiling; a multirotor the same, up to
# 3 m. Robots whose bands overlap are kept apart; the others pass over one another.
DEFAULT_ALTITUDE_BANDS_M: dict[str, tuple[float, float]] = {
    "ground_robot": (0.0, 0.5),
    "blimp": (0.8, 2.5),
    "multirotor": (0.8, 3.0),
}


class SafetyConfig(StrictModel):
    """The safety filter (onboard/safety, docs/safety.md) and the separation that counts.

    min_separation_m is the hard limit, centre to centre (two envelope radii, say): closer is
    a separation violation in metrics.json and a close-approach alarm. The filter keeps
    min_separation_m + separation_buffer_m (the buffer absorbs pose noise, pose latency and the
    vehicle's velocity lag) and fence_margin_m inside the arena polygon (the fence).
    """

    filter: bool = Field(
        True, description="run the safety filter between the core's setpoint and the autopilot "
        "(off only to measure what it prevents)")
    min_separation_m: float | None = Field(
        None, gt=0, le=100, description="centre-to-centre distance closer than which two robots "
        "violate separation; None: the filter keeps no separation and nothing is counted "
        "(min_separation_m is still reported)")
    separation_buffer_m: float = Field(0.1, ge=0, le=100)
    fence_margin_m: float = Field(
        0.3, ge=0, le=100, description="how far inside the arena polygon the filter keeps the "
        "robot's centre (its radius plus room to brake)")
    barrier_rate_hz: float = Field(
        3.0, gt=0, le=50, description="γ: the approach speed allowed per metre of remaining "
        "gap; lower is gentler (and needed for slow velocity loops, γ below 1/time constant)")
    breach_action: BreachAction = Field(
        "hold", description="outside the fence polygon: hold (zero velocity) or return "
        "(towards the nearest fence point at return_speed_mps)")
    return_speed_mps: float = Field(0.1, ge=0, le=10)
    response_time_s: float | None = Field(
        None, ge=0, le=30, description="the vehicle's velocity time constant: each barrier "
        "is shortened by what the robot still coasts towards it (this times its closing "
        "speed); None: the vehicle's own (a scenario's blimp time_constant_s), else 0")
    altitude_band_m: AltitudeBand | None = Field(
        None, description="[low, high] heights [m] this robot's body occupies: two robots "
        "whose bands do not overlap pass over one another and keep no separation; None: the "
        "vehicle kind's (DEFAULT_ALTITUDE_BANDS_M; an agent config fills it in at load)")

    def params(self, fence: Arena | None, max_speed_mps: float | None,
               response_time_s: float = 0.0) -> SafetyParams | None:
        """The filter's parameters, or None when it is off or has nothing to keep."""
        if not self.filter or (self.min_separation_m is None and fence is None):
            return None
        keep = (None if self.min_separation_m is None
                else self.min_separation_m + self.separation_buffer_m)
        return SafetyParams(
            min_separation_m=keep, fence=None if fence is None else fence.vertices,
            fence_margin_m=self.fence_margin_m, barrier_rate_hz=self.barrier_rate_hz,
            max_speed_mps=max_speed_mps, breach_action=self.breach_action,
            return_speed_mps=self.return_speed_mps,
            response_time_s=(response_time_s if self.response_time_s is None
                             else self.response_time_s),
            too_close_m=self.min_separation_m, altitude_band_m=self.altitude_band_m,
        )


class ConfigError(Exception):
    """A configuration file could not be used. ``source`` names the file, ``problems`` the keys."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


def format_validation_error(error: ValidationError) -> list[str]:
    """One line per problem, each naming the dotted key path and what is wrong."""
    lines = []
    for item in error.errors():
        path = ".".join(str(p) for p in item["loc"]) or "(top level)"
        message = item["msg"]
        if item["type"] == "extra_forbidden":
            message = "unknown key (check the spelling; see the documented format)"
        elif item["type"] == "missing":
            message = "required key is missing"
        lines.append(f"{path}: {message}")
    return lines


def load_yaml_mapping(path: Path | str) -> dict[str, Any]:
    """Read a YAML file that must hold a mapping; errors are ConfigError naming the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(str(path), [f"cannot read: {exc.strerror or exc}"]) from exc
    try:
        loaded = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(str(path), [f"not valid YAML: {exc}"]) from exc
    if not isinstance(loaded, dict):
        raise ConfigError(str(path), ["the file must hold a mapping of keys to values"])
    return loaded


def apply_overrides(document: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a loaded document."""
    result = dict(document)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError("--set", [f"{item!r}: expected key.path=value"])
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError as exc:
            raise ConfigError("--set", [f"{key}: value is not valid YAML: {exc}"]) from exc
        parts = key.strip().split(".")
        node = result
        for part in parts[:-1]:
            child = node.get(part)
            child = dict(child) if isinstance(child, dict) else {}
            node[part] = child
            node = child
        node[parts[-1]] = value
    return result


ModelT = TypeVar("ModelT", bound=BaseModel)


def validate_document(model: type[ModelT], document: dict[str, Any], source: str) -> ModelT:
    """Validate a loaded document against a schema; ConfigError lists every bad key."""
    try:
        return model.model_validate(document)
    except ValidationError as exc:
        raise ConfigError(source, format_validation_error(exc)) from exc


def load_document(
    model: type[ModelT], path: Path | str, overrides: list[str] | None = None
) -> ModelT:
    """Load a YAML file, apply ``key.path=value`` overrides, validate against ``model``."""
    document = load_yaml_mapping(path)
    if overrides:
        document = apply_overrides(document, overrides)
    return validate_document(model, document, str(path))
