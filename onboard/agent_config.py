"""One robot's agent configuration: everything ``swarm agent`` needs, validated at load time.

    robot_id: b1
    vehicle_kind: blimp                      # blimp | ground_robot | multirotor
    initial_heading: [1.0, 0.0]              # n̂ at the first tick points along it (north, east)
    autopilot: {kind: mavlink, connection: /dev/ttyACM0, baud_rate: 921600,
                profile: ardupilot_blimp, ...}                 # drivers.mavlink.config
    light_sensor: {kind: bh1750, bus: 1, address: 0x23, ...}   # drivers.light.config
               or {kind: simulated, field: {...}, ...}         # SITL: sim_hil.simulated_sensor
    relative_positions: {kind: zenoh_poses, max_pose_age_s: 0.5, neighbours: {kind: all}}
                     or {kind: motion_capture, system: vicon, hostname: ..., ...}
    controller: {...}                        # onboard.config.ControllerConfig, as in scenarios
                                             # (strategy: active_perception only; the
                                             # baselines are refused, docs/baselines.md)
    arena: {polygon: [[-2, -2], [2, -2], [2, 2], [-2, 2]], margin_m: 1.0}   # the room
    safety: {min_separation_m: 0.4, fence_margin_m: 0.3}  # onboard.config.SafetyConfig
                                             # altitude_band_m: the vehicle kind's by default
    rates: {control_hz: 20, pose_hz: 20, telemetry_hz: 10}
    zenoh: {swarm_id: lab, session: {kind: embedded},           # drivers.zenoh_link.config
            security: {kind: mtls, ...}}       # required: mtls, or {kind: none} said out loud
    blackbox: {directory: logs/blackbox, max_file_mb: 256,
               tlog: {record: true, directory: null}}  # MAVLink traffic beside it, or not
    start: {trigger: immediate}              # or {trigger: armed} / {trigger: mode, mode: GUIDED}
                                             # or {trigger: flag}: swarm agent --go

A ``kind:`` key selects each implementation. A light sensor's kind is looked up in the
registry of light sensors (onboard/light_sensors.py: the ``swarm.light_sensors`` entry
points): the chips are validated by drivers.light's schema, ``simulated`` by sim_hil's,
loaded only when a config asks for it (a robot's never does).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from drivers.light.config import LIGHT_SENSOR_CONFIG
from drivers.mavlink.config import MavlinkConfig
from drivers.mocap_config import MotionCapture
from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.keys import validate_id
from drivers.zenoh_link.policy import AllVisible, NeighbourPolicy
from onboard.config import (
    DEFAULT_ALTITUDE_BANDS_M,
    OFFBOARD_STRATEGIES,
    ArenaConfig,
    ControllerConfig,
    SafetyConfig,
    StrictModel,
    load_document,
    validate_document,
)
from onboard.light_sensors import light_sensor_kind

Vector2 = tuple[float, float]


class PosePlausibility(StrictModel):
    """How far a neighbour can honestly move between two of its poses.

    A pose that moved more than ``max_speed_mps`` x (time since the held pose +
    ``latency_allowance_s``) + ``position_jitter_m`` is refused (drivers/zenoh_link/neighbours.py).
    The speed is the fastest robot of the swarm with room to spare, not this robot's own.
    """

    max_speed_mps: float = Field(3.0, gt=0, le=100)
    position_jitter_m: float = Field(0.5, ge=0, le=100)
    latency_allowance_s: float = Field(0.25, ge=0, le=10)


class LatencyCompensation(StrictModel):
    """Each neighbour's pose carried forward to now along its own velocity, for its age:
    local time since it arrived plus its network latency, from the swarm's synchronised wall
    clocks (drivers/zenoh_link/neighbours.py; docs/netlab.md, "Latency").

    ``max_s`` bounds the time it is carried (and so what a lying velocity can move it, with
    plausibility.max_speed_mps bounding the velocity); ``clock_tolerance_s`` is how far ahead
    of ours a sender's clock may read before its latency counts as unknown (then only the
    local age is carried). With compensation on, a pose older than max_pose_age_s when it
    arrives is refused (``stale_on_arrival``). ``enabled: false``: offsets as received
    (every version before).
    """

    enabled: bool = True
    max_s: float = Field(0.5, ge=0, le=5)
    clock_tolerance_s: float = Field(0.05, ge=0, le=5)


class ZenohPoses(StrictModel):
    """Neighbours from the poses other agents publish over Zenoh (shared frame)."""

    kind: Literal["zenoh_poses"] = "zenoh_poses"
    max_pose_age_s: float = Field(0.5, gt=0)
    neighbours: NeighbourPolicy = Field(default_factory=AllVisible)
    frame_id: str = "swarm"
    require_liveliness: bool = True
    plausibility: PosePlausibility = Field(default_factory=PosePlausibility)
    latency_compensation: LatencyCompensation = Field(default_factory=LatencyCompensation)


class Rates(StrictModel):
    control_hz: float = Field(20.0, gt=0, le=200)
    pose_hz: float = Field(20.0, gt=0, le=200)
    telemetry_hz: float = Field(10.0, gt=0, le=200)


class TlogConfig(StrictModel):
    """The MAVLink traffic with the autopilot, both directions, as .tlog files
    (drivers.mavlink.tlog, the format MAVProxy writes): ``mavlink-<robot_id>_NNNN.tlog``,
    rotated and bounded in loss like the black box beside them.

    ``record: false`` turns it off; ``directory`` puts the files elsewhere than the black
    box's directory (null: the black box's). ``tlog: false`` and ``tlog: /some/dir`` are
    short for ``{record: false}`` and ``{directory: /some/dir}``.
    """

    record: bool = True
    directory: Path | None = None

    @field_validator("directory")
    @classmethod
    def _not_empty(cls, value: Path | None) -> Path | None:
        if value is not None and str(value).strip() in ("", "."):
            raise ValueError("give a directory, or null for the black box's")
        return value


class BlackBoxConfig(StrictModel):
    directory: Path = Path("logs/blackbox")
    max_file_mb: float = Field(256.0, gt=0.1)
    max_chunk_age_s: float = Field(0.5, gt=0, le=5)
    tlog: TlogConfig = Field(default_factory=TlogConfig)

    @field_validator("tlog", mode="before")
    @classmethod
    def _tlog_shorthand(cls, value: Any) -> Any:
        if isinstance(value, bool):
            return {"record": value}
        if isinstance(value, str | Path):
            return {"directory": value}
        return value

    @property
    def tlog_directory(self) -> Path | None:
        """Where the .tlog files go; None when they are not recorded."""
        if not self.tlog.record:
            return None
        return self.tlog.directory if self.tlog.directory is not None else self.directory


class StartConfig(StrictModel):
    """When the agent takes control: at once, once the pilot arms, in a given mode, on
    the ground crew's command-line go (``flag``: ``swarm agent --go``; without --go the
    agent refuses to start, and --go is refused with any other trigger), or on the crew's
    go sent to a running agent (``signal``: SIGUSR1, e.g. ``systemctl kill -s USR1
    swarm-agent@<robot>`` on every robot at once, or ``swarm sitl`` once every agent is up).

    Until then it runs the whole loop, logs and publishes, but sends nothing to the vehicle:
    with ``signal``, a swarm whose agents start one after another still starts moving
    together, as the lockstep simulator's does.
    """

    trigger: Literal["immediate", "armed", "mode", "flag", "signal"] = "immediate"
    mode: str | None = None

    @model_validator(mode="after")
    def _mode_named(self) -> StartConfig:
        if (self.trigger == "mode") != (self.mode is not None):
            raise ValueError("mode: give it exactly when trigger is mode")
        return self


class AgentConfig(StrictModel):
    robot_id: str
    vehicle_kind: Literal["blimp", "ground_robot", "multirotor"] = "blimp"
    initial_heading: Vector2 = (1.0, 0.0)
    autopilot: MavlinkConfig
    light_sensor: Any  # a driver's config model, chosen by kind (see _light_sensor)
    relative_positions: ZenohPoses | MotionCapture = Field(
        default_factory=ZenohPoses, discriminator="kind"
    )
    controller: ControllerConfig = Field(default_factory=ControllerConfig)
    arena: ArenaConfig | None = Field(
        None,
        description="the room, in the shared frame: neighbour poses outside it (plus "
        "its margin) are refused; without one the agent warns at every start",
    )
    safety: SafetyConfig = Field(
        default_factory=SafetyConfig,
        description="the safety filter between the core and the "
        "autopilot: keeps min_separation_m (+ buffer) from every tracked robot and the robot "
        "fence_margin_m inside the arena (the fence); on by default, and the agent warns at "
        "every start about what it cannot keep (no arena, no min_separation_m)",
    )
    rates: Rates = Field(default_factory=Rates)
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    blackbox: BlackBoxConfig = Field(default_factory=BlackBoxConfig)
    start: StartConfig = Field(default_factory=StartConfig)

    @model_validator(mode="before")
    @classmethod
    def _altitude_band_of_kind(cls, document: Any) -> Any:
        """safety.altitude_band_m, when not given, is the vehicle kind's
        (DEFAULT_ALTITUDE_BANDS_M), written into the config: the safety filter keeps by it
        and the agent publishes it with its poses (onboard.agent)."""
        if not isinstance(document, dict):
            return document
        kind = document.get("vehicle_kind", cls.model_fields["vehicle_kind"].default)
        band = DEFAULT_ALTITUDE_BANDS_M.get(kind) if isinstance(kind, str) else None
        safety = document.get("safety", {})
        if band is None:
            return document  # an unknown kind: the field's own validation names it
        if isinstance(safety, dict) and safety.get("altitude_band_m") is None:
            return {**document, "safety": {**safety, "altitude_band_m": band}}
        if isinstance(safety, SafetyConfig) and safety.altitude_band_m is None:
            return {**document, "safety": safety.model_copy(update={"altitude_band_m": band})}
        return document

    @field_validator("robot_id")
    @classmethod
    def _id(cls, value: str) -> str:
        try:
            return validate_id(value)
        except Exception as exc:
            raise ValueError(str(exc)) from None

    @field_validator("controller")
    @classmethod
    def _strategy_runs_onboard(cls, controller: ControllerConfig) -> ControllerConfig:
        """A robot runs the paper's strategy only: the baselines compared against it need
        field data of other robots (or of the whole field), which it does not have."""
        why = OFFBOARD_STRATEGIES.get(controller.strategy)
        if why is not None:
            raise ValueError(
                f"strategy: {controller.strategy} cannot run on a robot: {why}; "
                "a robot runs active_perception (docs/baselines.md)"
            )
        return controller

    @field_validator("zenoh")
    @classmethod
    def _security_said(cls, zenoh: ZenohConfig) -> ZenohConfig:
        if zenoh.security is None:
            raise ValueError(
                "security: say how the swarm network is secured: {kind: mtls, ca_certificate, "
                "certificate, private_key, roster} (swarm deploy issues them; "
                "drivers/zenoh_link/security.py), or {kind: none} for an open network"
            )
        return zenoh

    @field_validator("initial_heading")
    @classmethod
    def _heading(cls, value: Vector2) -> Vector2:
        if value[0] == 0.0 and value[1] == 0.0:
            raise ValueError("must not be the zero vector")
        return value

    @field_validator("light_sensor", mode="before")
    @classmethod
    def _light_sensor(cls, value: Any) -> Any:
        if isinstance(value, StrictModel):
            return value
        kind = value.get("kind") if isinstance(value, dict) else None
        registered = light_sensor_kind(kind) if isinstance(kind, str) else None
        # A ValidationError raised here is nested by pydantic under light_sensor, each
        # problem keeping its key (light_sensor.address); a kind no package registers gets
        # the I2C kinds' own error (which kinds there are).
        if registered is None:
            return LIGHT_SENSOR_CONFIG.validate_python(value)
        return registered.validate(value)


def parse_agent_config(document: dict[str, Any], source: str = "agent config") -> AgentConfig:
    return validate_document(AgentConfig, document, source)


def load_agent_config(path: Path | str, overrides: list[str] | None = None) -> AgentConfig:
    """Load a robot's YAML config, apply ``key.path=value`` overrides, validate."""
    return load_document(AgentConfig, path, overrides)
