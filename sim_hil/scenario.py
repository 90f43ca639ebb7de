"""The scenario format: one YAML file describes a swarm mission for every way of running it.

``swarm sim`` (the lockstep simulator) and ``swarm sitl`` (real agent processes over MAVLink
and Zenoh) read the same file; ``process:`` holds what only process mode needs. The
``controller:`` section is onboard.config.ControllerConfig, the very schema a robot's
agent config uses. Every key, its unit and its default is documented in
configs/scenarios/README.md; the schema below is the authority.

    name: sim1_left
    description: 4 agents, complete graph, convex field (paper Fig. Sim1 left)
    seed: 0
    field: {kind: convex}
    swarm:
      positions_m: [[3.0, 2.0], [3.5, 2.2], [3.2, 2.8], [3.8, 2.6]]   # or random: {...}
      initial_heading: [-1.0, 0.0]     # fixes the sign of q̂ at t = 0: R q̂_0 · heading ≥ 0
    graph: {kind: complete}
    vehicle: {kind: integrator}
    controller: {mission: {kind: source_seeking, k1: 1.0}}
    sensing: {light_noise_relative: 0.0, dropout_probability: 0.0, position_noise_m: 0.0}
    run: {dt_s: 0.01, duration_s: 20.0}
    criteria: {kind: source_seeking, goal_radius_m: 0.2}

A mixed swarm (blimps over ground robots) gives each robot its own vehicle model, autopilot
profile and altitude band in ``robots:``, one entry per robot in the swarm's order; a key an
entry leaves out is the scenario's (``vehicle``, ``process.autopilot_profile``, the band of
the robot's vehicle kind):

    robots:
      - {vehicle: {kind: blimp}, autopilot_profile: ardupilot_copter}
      - {vehicle: {kind: unicycle}, autopilot_profile: ardupilot_rover, altitude_band_m: [0, 0.4]}
"""

from __future__ import annotations

import math
from dataclasses import replace
from ipaddress import IPv4Address
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, ModelWrapValidatorHandler, model_validator

from onboard.config import (
    DEFAULT_ALTITUDE_BANDS_M,
    AltitudeBand,
    ArenaConfig,
    ControllerConfig,
    LevelCurve,
    SafetyConfig,
    StrictModel,
    load_document,
    validate_document,
)
from onboard.safety import SafetyParams

Vector2 = tuple[float, float]


# ---------------------------------------------------------------- fields
class ConvexField(StrictModel):
    """z(r) = ‖r − source‖² (the paper's convex field, source at the origin by default)."""

    kind: Literal["convex"] = "convex"
    source_m: Vector2 = (0.0, 0.0)


class NonconvexField(StrictModel):
    """The paper's non-convex field (section Results), minimum at the origin."""

    kind: Literal["nonconvex"] = "nonconvex"


class LightField(StrictModel):
    """A point light at height h above the sensors' plane, plus ambient light.

    I(r) = power / (‖r − source‖² + h²) + ambient   [lux]; the agents use z = 1/I.
    """

    kind: Literal["light"] = "light"
    source_m: Vector2 = (0.0, 0.0)
    power: float = Field(100.0, gt=0, description="lux · m² at the lamp")
    height_m: float = Field(0.5, gt=0)
    ambient: float = Field(1.0, ge=0, description="lux")


class GaussianSource(StrictModel):
    position_m: Vector2
    peak: float = Field(gt=0, description="lux at the centre")
    sigma_m: float = Field(gt=0)


class GaussianSourcesField(StrictModel):
    """I(r) = ambient + Σ_k peak_k exp(−‖r − c_k‖² / (2 σ_k²)); the agents use z = 1/I."""

    kind: Literal["gaussian_sources"] = "gaussian_sources"
    sources: tuple[GaussianSource, ...] = Field(min_length=1)
    ambient: float = Field(1.0, gt=0, description="lux; > 0 keeps 1/I finite everywhere")


FieldConfig = Annotated[
    ConvexField | NonconvexField | LightField | GaussianSourcesField,
    Field(discriminator="kind"),
]


# ---------------------------------------------------------------- swarm placement
class RandomPlacement(StrictModel):
    """Agents drawn uniformly in a disc (seeded), at least min_separation_m apart."""

    count: int = Field(ge=1)
    center_m: Vector2 = (0.0, 0.0)
    radius_m: float = Field(gt=0)
    min_separation_m: float = Field(0.0, ge=0)


class SwarmConfig(StrictModel):
    positions_m: tuple[Vector2, ...] | None = None
    random: RandomPlacement | None = None
    initial_heading: Vector2 = Field(description="n̂ at t = 0 points along it (R q̂_0 · h ≥ 0)")
    initial_yaw_rad: float | None = Field(
        None, description="vehicle yaw at t = 0 (unicycles); default: along initial_heading"
    )
    initial_heading_random: bool = Field(
        False,
        description="draw initial_heading uniformly on the circle from the scenario's "
        "seed (Scenario._draw_start_heading), so runs over seeds cover headings as swarm.random "
        "covers positions; initial_heading may then be left out",
    )

    @model_validator(mode="after")
    def _one_placement(self) -> SwarmConfig:
        if (self.positions_m is None) == (self.random is None):
            raise ValueError("give exactly one of positions_m and random")
        if self.initial_heading_random and self.initial_yaw_rad is not None:
            raise ValueError(
                "initial_yaw_rad: give none with initial_heading_random (the yaw "
                "follows the drawn heading)"
            )
        if self.positions_m is not None and len(self.positions_m) < 1:
            raise ValueError("positions_m needs at least one agent")
        if math.hypot(*self.initial_heading) == 0.0:
            raise ValueError("initial_heading must not be the zero vector")
        return self

    @property
    def count(self) -> int:
        if self.positions_m is not None:
            return len(self.positions_m)
        assert self.random is not None
        return self.random.count


# ---------------------------------------------------------------- graphs
class CompleteGraph(StrictModel):
    kind: Literal["complete"] = "complete"


class LineGraph(StrictModel):
    """Agent i sees i − 1 and i + 1 (in the order agents are listed)."""

    kind: Literal["line"] = "line"


class RingGraph(StrictModel):
    kind: Literal["ring"] = "ring"


class EdgeListGraph(StrictModel):
    """A static undirected graph: each edge [i, j] lets i and j see each other."""

    kind: Literal["edges"] = "edges"
    edges: tuple[tuple[int, int], ...] = Field(min_length=1)


class NearestGraph(StrictModel):
    """Dynamic: each agent's neighbours are its k closest agents at each instant."""

    kind: Literal["knn"] = "knn"
    k: int = Field(ge=1)


class RangeGraph(StrictModel):
    """Dynamic: each agent sees every agent within radius_m."""

    kind: Literal["range"] = "range"
    radius_m: float = Field(gt=0)


GraphConfig = Annotated[
    CompleteGraph | LineGraph | RingGraph | EdgeListGraph | NearestGraph | RangeGraph,
    Field(discriminator="kind"),
]


# ---------------------------------------------------------------- vehicles
class IntegratorVehicle(StrictModel):
    kind: Literal["integrator"] = "integrator"


class BlimpVehicle(StrictModel):
    kind: Literal["blimp"] = "blimp"
    time_constant_s: float = Field(1.5, gt=0)
    max_speed_mps: float = Field(0.3, gt=0)
    max_accel_mps2: float = Field(0.2, gt=0)


class UnicycleVehicle(StrictModel):
    kind: Literal["unicycle"] = "unicycle"
    projection_distance_m: float = Field(0.05, gt=0)
    max_speed_mps: float = Field(0.2, gt=0)
    max_turn_rate_rps: float = Field(3.6, gt=0)


VehicleConfig = Annotated[
    IntegratorVehicle | BlimpVehicle | UnicycleVehicle, Field(discriminator="kind")
]

# The agent config's vehicle_kind each model stands for (onboard.agent_config): its default
# altitude band and what process mode tells the agent. The paper's point agents move in the
# plane, as ground robots do.
AGENT_VEHICLE_KINDS: dict[str, str] = {
    "integrator": "ground_robot",
    "blimp": "blimp",
    "unicycle": "ground_robot",
}
assert set(AGENT_VEHICLE_KINDS.values()) <= set(DEFAULT_ALTITUDE_BANDS_M)

AutopilotProfile = Literal["ardupilot_rover", "ardupilot_copter", "ardupilot_blimp", "px4"]


# ---------------------------------------------------------------- sensing, run, criteria
class SensingConfig(StrictModel):
    """Imperfect sensing. Light noise is relative (I · (1 + σ ξ)); positions get N(0, σ²)."""

    light_noise_relative: float = Field(0.0, ge=0)
    dropout_probability: float = Field(0.0, ge=0, lt=1)
    position_noise_m: float = Field(0.0, ge=0)
    saturation: float | None = Field(None, gt=0, description="sensor clips readings here")


class RunConfig(StrictModel):
    dt_s: float = Field(0.01, gt=0)
    duration_s: float = Field(gt=0)
    stop_at_goal: bool | None = Field(
        None,
        description="end the run once the criteria are met; false runs on to duration_s "
        "in every runner; unset: swarm sim runs on, swarm sitl stops (sim_hil.sitl.runner."
        "goal_ends_run)",
    )

    @property
    def steps(self) -> int:
        return max(1, round(self.duration_s / self.dt_s))


class SafetyCriteria(StrictModel):
    """What either mission may also require: robots apart and inside the arena (metrics.py)."""

    max_separation_violations: int | None = Field(
        None, ge=0, description="samples x pairs closer than safety.min_separation_m"
    )
    max_fence_violations: int | None = Field(
        None, ge=0, description="samples x robots outside the arena polygon"
    )


class SourceSeekingCriteria(SafetyCriteria):
    """Success: the swarm centre comes within goal_radius_m of the source (by max_time)."""

    kind: Literal["source_seeking"] = "source_seeking"
    goal_radius_m: float = Field(gt=0)
    max_time_to_goal_s: float | None = Field(None, gt=0)
    max_final_distance_m: float | None = Field(None, gt=0)


class LevelCurveCriteria(SafetyCriteria):
    """Success: mean |z_i − z^d| over the second half of the run stays under the threshold."""

    kind: Literal["level_curve"] = "level_curve"
    max_level_curve_mae: float = Field(gt=0)


CriteriaConfig = Annotated[SourceSeekingCriteria | LevelCurveCriteria, Field(discriminator="kind")]


NETNS_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"


class NetworkHost(StrictModel):
    """A machine of the swarm, rehearsed as a Linux network namespace on this one
    (``swarm netlab up``): where its processes run and the address the others reach it at."""

    netns: str = Field(pattern=NETNS_NAME, description="the network namespace (ip netns)")
    address: IPv4Address = Field(description="its address on the swarm's network")


class HostsConfig(StrictModel):
    """Where the processes of a run live, as on real machines joined by a network: the
    ground station (the runner, its Zenoh router and the ground station process) on one
    host, the robots (each agent beside its own SITL vehicle) spread over the others in
    order, r1.. on the first, the next share on the second, and so on."""

    ground_station: NetworkHost
    robot_hosts: tuple[NetworkHost, ...] = Field(min_length=1)

    def robot_host_of(self, index: int, count: int) -> NetworkHost:
        """The host of robot ``index`` of ``count``: contiguous, nearly equal shares."""
        return self.robot_hosts[index * len(self.robot_hosts) // count]


class ProcessConfig(StrictModel):
    """What only ``swarm sitl`` (process mode) needs; ignored by the lockstep simulator."""

    control_rate_hz: float = Field(20.0, gt=0)
    pose_rate_hz: float = Field(
        20.0,
        gt=0,
        description="rate each robot publishes its pose to the others (at most once per "
        "control tick); the own pose is read from the autopilot every tick regardless",
    )
    autopilot_profile: AutopilotProfile = Field(
        "ardupilot_copter", description="every robot's, unless its robots: entry gives its own"
    )
    zenoh_mode: Literal["peer", "router"] = Field(
        "peer",
        description="peer: the embedded default, every process a peer on loopback, no router; "
        "router: the runner hosts a Zenoh router and every agent and the ground station is its "
        "client (a deployment with a router, rehearsed)",
    )
    base_port: int = Field(
        0,
        ge=0,
        le=65535,
        description="0: free ports; else Zenoh on base_port and vehicle i (0-based) on "
        "base_port + 1 + i, all on 127.0.0.1 (fixed ports, e.g. for a firewall or a second "
        "tool that attaches to the vehicles)",
    )
    pose_timeout_s: float = Field(1.0, gt=0)
    security: Literal["mtls", "none"] = Field(
        "mtls",
        description="mtls: a CA made for the run (<out>/pki), one certificate per process, "
        "mutual TLS and per-robot access control, as a deployed swarm; none: an open network "
        "that any local process can join and steer (swarm sitl --insecure)",
    )
    ready_timeout_s: float | None = Field(
        None,
        gt=0,
        description="how long each start phase (vehicles, ground station, each agent, the "
        "whole swarm on Zenoh) may take before the start counts as failed; default 60 s plus "
        "5 s per robot, since every agent is a fresh interpreter importing and loading "
        "compiled code, all at once, on what may be a small or busy machine",
    )
    external_vehicles: tuple[str, ...] | None = Field(
        None,
        description="MAVLink connection strings of vehicles started elsewhere (ArduPilot/PX4 "
        "SITL, a hardware-in-the-loop rig), one per robot in order; then no SITL vehicle is "
        "started and only the light sensors are simulated, from the positions they report",
    )
    agents_per_process: int = Field(
        1,
        ge=1,
        description="robots' agents hosted in one agent process (consecutive robots, never "
        "across hosts); each keeps its own Agent, MAVLink driver, Zenoh session and "
        "credentials, the code a robot runs, and shares only the interpreter: 1 (a process per "
        "robot, as deployed) up to a few tens for a swarm of a hundred on one machine",
    )
    hosts: HostsConfig | None = Field(
        None,
        description="None: every process on this machine's loopback; else the ground station "
        "and the robots on separate hosts (network namespaces, swarm netlab), joined by the "
        "ground station's Zenoh router (needs zenoh_mode: router)",
    )

    @model_validator(mode="after")
    def _hosts_routed(self) -> ProcessConfig:
        if self.hosts is not None and self.zenoh_mode != "router":
            raise ValueError(
                "hosts: robots on other hosts reach each other through the ground station's "
                "Zenoh router: set process.zenoh_mode: router"
            )
        if self.hosts is not None and self.external_vehicles is not None:
            raise ValueError(
                "hosts: the SITL vehicles run beside their agents on each host; external "
                "vehicles cannot be placed (give one or the other)"
            )
        return self


class RobotConfig(StrictModel):
    """One robot of a mixed swarm: what it leaves out is the scenario's."""

    vehicle: VehicleConfig | None = Field(None, description="default: the scenario's vehicle")
    autopilot_profile: AutopilotProfile | None = Field(
        None, description="process mode; default: process.autopilot_profile"
    )
    altitude_band_m: AltitudeBand | None = Field(
        None,
        description="[low, high] heights [m] its body occupies; default: "
        "safety.altitude_band_m, else its vehicle kind's (onboard.config)",
    )


# ---------------------------------------------------------------- the scenario
class Scenario(StrictModel):
    name: str = Field(min_length=1)
    description: str = ""
    paper_figure: str | None = None
    seed: int = 0
    field: FieldConfig
    swarm: SwarmConfig
    graph: GraphConfig = Field(default_factory=CompleteGraph)
    vehicle: VehicleConfig = Field(default_factory=IntegratorVehicle)
    robots: tuple[RobotConfig, ...] | None = Field(
        None,
        description="one entry per robot, in the swarm's order: its own vehicle, "
        "autopilot profile and altitude band (a mixed swarm); None: the scenario's for all",
    )
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    sensing: SensingConfig = Field(default_factory=SensingConfig)
    run: RunConfig
    criteria: CriteriaConfig
    arena: ArenaConfig | None = Field(
        None,
        description="the room or field (polygon in the swarm frame); process mode refuses "
        "neighbour poses outside it plus its margin. Default: a box 20 times the size of the "
        "start and the source around them (default_arena), for the paper's open plane",
    )
    safety: SafetyConfig = Field(
        default_factory=SafetyConfig,
        description="the safety filter every robot runs between "
        "its core and its autopilot (in every mode), against this scenario's fence (arena, or "
        "the default one) and min_separation_m",
    )
    process: ProcessConfig = Field(default_factory=ProcessConfig)

    def safety_params(self, robot: int = 0) -> SafetyParams | None:
        """The safety filter robot ``robot`` runs (None: off, or nothing to keep). The robots
        of a mixed swarm differ only in their response time and altitude band."""
        params = self.safety.params(
            self.fence().arena(),
            self.controller.speed_limit.max_speed_mps,
            self.vehicle_response_time_s(robot),
        )
        if params is None:
            return None
        return replace(params, altitude_band_m=self.altitude_band_m(robot))

    def safety_response_time_s(self, robot: int) -> float:
        """The response time robot ``robot``'s filter brakes by: safety.response_time_s, else
        its vehicle's."""
        given = self.safety.response_time_s
        return self.vehicle_response_time_s(robot) if given is None else given

    def vehicle_of(self, robot: int) -> VehicleConfig:
        """Robot ``robot``'s vehicle model (its robots: entry's, else the scenario's)."""
        own = None if self.robots is None else self.robots[robot].vehicle
        return self.vehicle if own is None else own

    def autopilot_profile_of(self, robot: int) -> AutopilotProfile:
        own = None if self.robots is None else self.robots[robot].autopilot_profile
        return self.process.autopilot_profile if own is None else own

    def agent_vehicle_kind(self, robot: int) -> str:
        """The agent config's vehicle_kind for robot ``robot``."""
        return AGENT_VEHICLE_KINDS[self.vehicle_of(robot).kind]

    def altitude_band_m(self, robot: int) -> tuple[float, float]:
        """[low, high] of robot ``robot``: its entry's, safety.altitude_band_m, or its kind's."""
        own = None if self.robots is None else self.robots[robot].altitude_band_m
        if own is not None:
            return own
        if self.safety.altitude_band_m is not None:
            return self.safety.altitude_band_m
        return DEFAULT_ALTITUDE_BANDS_M[self.agent_vehicle_kind(robot)]

    def altitude_bands_m(self) -> list[tuple[float, float]]:
        """Every robot's altitude band, in the swarm's order."""
        return [self.altitude_band_m(i) for i in range(self.swarm.count)]

    def vehicle_response_time_s(self, robot: int = 0) -> float:
        """Robot ``robot``'s velocity time constant (0 for models that follow at once)."""
        vehicle = self.vehicle_of(robot)
        return vehicle.time_constant_s if isinstance(vehicle, BlimpVehicle) else 0.0

    def fence(self) -> ArenaConfig:
        """The arena the metrics count fence violations against (the given or the default)."""
        if self.arena is not None:
            return self.arena
        import numpy as np

        from sim_hil.fields import make_field
        from sim_hil.lockstep import initial_positions  # the same start draw as every mode

        start = initial_positions(self, np.random.default_rng(self.seed))
        return default_arena(start, make_field(self.field).source_m)

    @model_validator(mode="wrap")
    @classmethod
    def _draw_start_heading(
        cls, data: Any, handler: ModelWrapValidatorHandler[Scenario]
    ) -> Scenario:
        """swarm.initial_heading_random: the drawn heading is written into initial_heading,
        so every mode (lockstep, SITL plans, the agents' configs) starts from the same one.
        The draw depends on the seed alone, from its own stream (the sensing noise a seed
        gives is unchanged), so validating a dumped scenario again gives the same heading."""
        swarm = data.get("swarm") if isinstance(data, dict) else None
        if (
            isinstance(swarm, dict)
            and swarm.get("initial_heading_random") is True
            and "initial_heading" not in swarm
        ):
            data = {**data, "swarm": {**swarm, "initial_heading": (1.0, 0.0)}}  # drawn below
        scenario = handler(data)
        if not scenario.swarm.initial_heading_random:
            return scenario
        if scenario.seed < 0:
            raise ValueError(
                f"seed: {scenario.seed}: must be >= 0 to draw swarm.initial_heading_random"
            )
        import numpy as np

        angle_rad = (
            2.0 * math.pi * np.random.default_rng([scenario.seed, START_HEADING_STREAM]).random()
        )
        heading = (math.cos(angle_rad), math.sin(angle_rad))
        return scenario.model_copy(
            update={"swarm": scenario.swarm.model_copy(update={"initial_heading": heading})}
        )

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        light = self.field.kind in ("light", "gaussian_sources")
        measured = self.controller.measurement.kind
        if light and measured != "inverse_intensity":
            raise ValueError(
                f"controller.measurement.kind: a {self.field.kind} field is read as light "
                "intensity, so it must be inverse_intensity (z = 1/I)"
            )
        if not light and measured != "field":
            raise ValueError(
                f"controller.measurement.kind: a {self.field.kind} field is read directly, "
                "so it must be field"
            )
        count = self.swarm.count
        if isinstance(self.graph, EdgeListGraph):
            for i, j in self.graph.edges:
                if not (0 <= i < count and 0 <= j < count) or i == j:
                    raise ValueError(
                        f"graph.edges: edge [{i}, {j}] must join two different agents "
                        f"0..{count - 1}"
                    )
        if isinstance(self.graph, NearestGraph) and self.graph.k >= count:
            raise ValueError(f"graph.k: {self.graph.k} nearest needs more than {count} agents")
        if self.robots is not None and len(self.robots) != count:
            raise ValueError(
                f"robots: {len(self.robots)} entries for {count} robots (swarm); give one "
                "entry per robot, in the swarm's order ({} for one that is as the scenario says)"
            )
        external = self.process.external_vehicles
        if external is not None and len(external) != count:
            raise ValueError(
                f"process.external_vehicles: {len(external)} endpoints for {count} robots"
            )
        if self.process.base_port and self.process.base_port + count > 65535:
            raise ValueError(
                f"process.base_port: {self.process.base_port} + {count} vehicles passes 65535"
            )
        level = isinstance(self.controller.mission, LevelCurve)
        if level != (self.criteria.kind == "level_curve"):
            raise ValueError("criteria.kind: must match controller.mission.kind")
        dither = self.controller.baseline.extremum_seeking.dither_frequency_rps
        if self.controller.strategy == "extremum_seeking" and dither * self.run.dt_s > 0.8:
            raise ValueError(  # fewer than about 8 steps per dither period alias the dither
                "controller.baseline.extremum_seeking.dither_frequency_rps: "
                f"{dither} rad/s is {dither * self.run.dt_s:.2f} rad per step of "
                f"run.dt_s {self.run.dt_s} s; keep it at most 0.8 (8 steps a period)"
            )
        return self


START_HEADING_STREAM = 0x48454144  # "HEAD": the heading's stream of a seed, not the noise's
DEFAULT_ARENA_GROWTH = 20.0
DEFAULT_ARENA_MIN_GROWTH_M = 20.0


def default_arena(start_m: Any, source_m: Any) -> ArenaConfig:
    """A box around the start positions and the source, grown on every side by 20 times
    their extent (at least 20 m): the paper's scenarios fly in an open plane, and their
    swarms roam up to 16 times that extent (sim3_left, non-convex field) but never 1 km."""
    import numpy as np

    points = np.vstack(
        [
            np.asarray(start_m, dtype=float).reshape(-1, 2),
            np.asarray(source_m, dtype=float).reshape(1, 2),
        ]
    )
    low, high = points.min(axis=0), points.max(axis=0)
    grow = max(DEFAULT_ARENA_MIN_GROWTH_M, DEFAULT_ARENA_GROWTH * float((high - low).max()))
    (n0, e0), (n1, e1) = low - grow, high + grow
    return ArenaConfig(polygon=((n0, e0), (n1, e0), (n1, e1), (n0, e1)), margin_m=1.0)


def parse_scenario(document: dict[str, Any], source: str = "scenario") -> Scenario:
    """Validate a loaded document; ConfigError lists every problem with its key."""
    return validate_document(Scenario, document, source)


def load_scenario(path: Path | str, overrides: list[str] | None = None) -> Scenario:
    """Load, apply ``key.path=value`` overrides, validate."""
    return load_document(Scenario, path, overrides)
