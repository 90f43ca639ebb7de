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
      strategy: active_perception      # or a simulation-only baseline (docs/baselines.md):
                                       # oracle_gradient | cooperative_gradient | extremum_seeking
      baseline: {oracle_gradient: {...}, cooperative_gradient: {...}, extremum_seeking: {...}}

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
    k1: float = Field(CoreParams.k1, gt=0)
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

    epsilon: float = Field(CoreParams.epsilon, gt=0)


class FormationConfig(StrictModel):
    """kf and d of eq:controllawmodified/eq:formation; axes q (v_i,q) and optionally n."""

    gain: float = Field(CoreParams.formation_gain, ge=0)
    spacing_m: float = Field(CoreParams.formation_spacing_m, gt=0)
    axes: tuple[Literal["q", "n"], ...] = CoreParams.formation_axes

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

    max_speed_mps: float | None = Field(CoreParams.max_speed_mps, gt=0)
    profile: Literal["clamp", "tanh"] = CoreParams.speed_limit_profile


Strategy = Literal[
    "active_perception", "oracle_gradient", "cooperative_gradient", "extremum_seeking"
]
"""What steers the robots: the paper's strategy, or one of the baselines it is compared
against (sim_hil.baselines, docs/baselines.md), which only the lockstep simulator runs."""

# Why a robot cannot run each baseline: the first two read field data no robot has on its own.
OFFBOARD_STRATEGIES: dict[str, str] = {
    "oracle_gradient": "it descends the field's true gradient, which no robot can measure",
    "cooperative_gradient": "it fits the field's gradient to its neighbours' field "
    "measurements, which robots do not share (only relative positions)",
    "extremum_seeking": "it is a simulation-only baseline the onboard agent does not implement",
}


class DescentLaw(StrictModel):
    """How a gradient baseline turns a gradient g_i into a velocity (docs/baselines.md).

    normalized: u_i = −k1 (z_i − z^d) g_i/‖g_i‖, the strategy's own speed law (k1 of the
    mission) with n_i replaced by the descent direction; gradient: u_i = −gain g_i.
    """

    law: Literal["gradient", "normalized"] = "gradient"
    gain: float = Field(1.0, gt=0, description="the gradient law's gain [m²/(s·z)]")


class OracleGradientConfig(DescentLaw):
    """The true gradient at each robot; finite differences where a field has no formula."""

    finite_difference_m: float = Field(1e-5, gt=0, le=1.0)


class CooperativeGradientConfig(DescentLaw):
    """Least-squares plane z ≈ a + g·(r_j − r_i) over the robot and its graph neighbours."""

    min_points: int = Field(
        3, ge=3, description="the robot and its neighbours with a usable z; fewer: the robot holds"
    )
    min_spread_m2: float = Field(
        1e-6,
        gt=0,
        description="a direction of the points' "
        "covariance with less variance is left out of the fit",
    )


class ExtremumSeekingConfig(StrictModel):
    """Cochran and Krstic 2009: v = V_c, Ω = a ω cos ωt + c ξ sin ωt, ξ = s/(s+h)[J]."""

    forward_speed_mps: float = Field(0.2, gt=0, description="V_c")
    dither_amplitude: float = Field(1.0, gt=0, description="a [rad]")
    dither_frequency_rps: float = Field(5.0, gt=0, description="ω [rad/s]")
    gain: float = Field(50.0, gt=0, description="c [rad/(s·z)]")
    high_pass_rps: float = Field(5.0, gt=0, description="h, the washout filter's corner [rad/s]")


class BaselineConfig(StrictModel):
    """Each baseline's parameters; only the selected strategy's are used."""

    oracle_gradient: OracleGradientConfig = Field(default_factory=OracleGradientConfig)
    cooperative_gradient: CooperativeGradientConfig = Field(
        default_factory=CooperativeGradientConfig
    )
    extremum_seeking: ExtremumSeekingConfig = Field(default_factory=ExtremumSeekingConfig)


class ControllerConfig(StrictModel):
    """Everything that parameterises the strategy itself, robot or simulation alike."""

    mission: Mission = Field(default_factory=SourceSeeking)
    perception: PerceptionConfig = Field(default_factory=PerceptionConfig)
    formation: FormationConfig = Field(default_factory=FormationConfig)
    measurement: Measurement = Field(default_factory=FieldMeasurement)
    filter: FilterConfig = Field(default_factory=NoFilter)
    speed_limit: SpeedLimitConfig = Field(default_factory=SpeedLimitConfig)
    strategy: Strategy = Field(
        "active_perception",
        description="the paper's strategy, or a simulation-only "
        "baseline (docs/baselines.md), source seeking only",
    )
    baseline: BaselineConfig = Field(default_factory=BaselineConfig)

    @model_validator(mode="after")
    def _baseline_seeks_the_source(self) -> ControllerConfig:
        if self.strategy != "active_perception" and isinstance(self.mission, LevelCurve):
            raise ValueError(
                f"strategy: {self.strategy} seeks the source only; level curve "
                "tracking needs active_perception"
            )
        return self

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
        True,
        description="run the safety filter between the core's setpoint and the autopilot "
        "(off only to measure what it prevents)",
    )
    min_separation_m: float | None = Field(
        None,
        gt=0,
        le=100,
        description="centre-to-centre distance closer than which two robots "
        "violate separation; None: the filter keeps no separation and nothing is counted "
        "(min_separation_m is still reported)",
    )
    separation_buffer_m: float = Field(0.1, ge=0, le=100)
    fence_margin_m: float = Field(
        0.3,
        ge=0,
        le=100,
        description="how far inside the arena polygon the filter keeps the "
        "robot's centre (its radius plus room to brake)",
    )
    barrier_rate_hz: float = Field(
        3.0,
        gt=0,
        le=50,
        description="γ: the approach speed allowed per metre of remaining "
        "gap; lower is gentler (and needed for slow velocity loops, γ below 1/time constant)",
    )
    breach_action: BreachAction = Field(
        "hold",
        description="outside the fence polygon: hold (zero velocity) or return "
        "(towards the nearest fence point at return_speed_mps)",
    )
    return_speed_mps: float = Field(0.1, ge=0, le=10)
    response_time_s: float | None = Field(
        None,
        ge=0,
        le=30,
        description="the vehicle's velocity time constant: each barrier "
        "is shortened by what the robot still coasts towards it (this times its closing "
        "speed); None: the vehicle's own (a scenario's blimp time_constant_s), else 0",
    )
    altitude_band_m: AltitudeBand | None = Field(
        None,
        description="[low, high] heights [m] this robot's body occupies: two robots "
        "whose bands do not overlap pass over one another and keep no separation; None: the "
        "vehicle kind's (DEFAULT_ALTITUDE_BANDS_M; an agent config fills it in at load)",
    )

    def params(
        self, fence: Arena | None, max_speed_mps: float | None, response_time_s: float = 0.0
    ) -> SafetyParams | None:
        """The filter's parameters, or None when it is off or has nothing to keep."""
        if not self.filter or (self.min_separation_m is None and fence is None):
            return None
        keep = (
            None
            if self.min_separation_m is None
            else self.min_separation_m + self.separation_buffer_m
        )
        return SafetyParams(
            min_separation_m=keep,
            fence=None if fence is None else fence.vertices,
            fence_margin_m=self.fence_margin_m,
            barrier_rate_hz=self.barrier_rate_hz,
            max_speed_mps=max_speed_mps,
            breach_action=self.breach_action,
            return_speed_mps=self.return_speed_mps,
            response_time_s=(
                response_time_s if self.response_time_s is None else self.response_time_s
            ),
            too_close_m=self.min_separation_m,
            altitude_band_m=self.altitude_band_m,
        )


class ConfigError(Exception):
    """A configuration file could not be used. ``source`` names the file, ``problems`` the keys."""

    def __init__(self, source: str, problems: list[str]) -> None:
        self.source = source
        self.problems = problems
        super().__init__(f"{source}: " + "; ".join(problems))


def format_validation_error(
    error: ValidationError, document: object = None, root: str = ""
) -> list[str]:
    """One line per problem, each naming the key path the user wrote and what is wrong.

    Key paths are the file's own: ``controller.mission.k2``, never pydantic's location
    ``controller.mission.source_seeking.k2``, whose third segment is the tagged union's
    member (the ``kind:`` value), not a key. Telling the two apart needs the ``document``
    that was validated; without it a location is used as it is. ``root`` is the key path of
    the section that was validated (``autopilot``) when it was cut out of a larger file.
    pydantic's "Value error, " prefix is dropped: our validators' messages say what is wrong
    themselves, and a top-level validator's names the keys it is about ("robots: 3 entries
    for 2 robots"), so it stands alone; any other problem with the whole document (not a
    mapping) reads "the whole document: ..." (under a root, "<root>: ...").
    """
    lines = []
    for item in error.errors():
        keys = [root] if root else []
        loc = item["loc"]
        if item["type"] == "missing" and loc:  # the last segment is the key that is missing
            keys += [*_key_path(loc[:-1], document), str(loc[-1])]
        else:
            keys += _key_path(loc, document)
        message = item["msg"]
        context = item.get("ctx") or {}
        if item["type"] == "extra_forbidden":
            message = "unknown key (check the spelling; see the documented format)"
        elif item["type"] == "missing":
            message = "required key is missing"
        elif item["type"] in ("union_tag_not_found", "union_tag_invalid"):
            keys.append(str(context.get("discriminator", "kind")).strip("'\""))
            if item["type"] == "union_tag_not_found":
                message = "required key is missing"
        elif item["type"] == "value_error" and "error" in context:
            message = str(context["error"])
        else:
            message = message.removeprefix("Value error, ")
        if keys:
            lines.append(f"{'.'.join(keys)}: {message}")
        elif item["type"] == "value_error":
            lines.append(message)  # a model validator's: it names its keys itself
        else:
            lines.append(f"the whole document: {message}")
    return lines


def _key_path(loc: tuple[int | str, ...], document: object) -> list[str]:
    """pydantic's error location as the document's key path: walking the document along it,
    a segment that is not a key of the mapping reached but one of its values (the ``kind:``
    that picked a tagged union's member) is the union's member, not a key, and is dropped."""
    keys: list[str] = []
    node = document
    for segment in loc:
        if (
            isinstance(node, dict)
            and isinstance(segment, str)
            and segment not in node
            and segment in [v for v in node.values() if isinstance(v, str)]
        ):
            continue
        keys.append(str(segment))
        if isinstance(node, dict):
            node = node.get(segment)
        elif (
            isinstance(node, (list, tuple))
            and isinstance(segment, int)
            and (-len(node) <= segment < len(node))
        ):
            node = node[segment]
        else:
            node = None
    return keys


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
        raise ConfigError(source, format_validation_error(exc, document)) from exc


def load_document(
    model: type[ModelT], path: Path | str, overrides: list[str] | None = None
) -> ModelT:
    """Load a YAML file, apply ``key.path=value`` overrides, validate against ``model``."""
    document = load_yaml_mapping(path)
    if overrides:
        document = apply_overrides(document, overrides)
    return validate_document(model, document, str(path))
