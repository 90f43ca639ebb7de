"""From a scenario to the processes of a SITL swarm: vehicle fleet, agent configs, ground station.

The scenario format is the lockstep simulator's; ``process:`` adds what only process mode
needs. Each robot's agent config is generated here with the very schema a real robot's uses
(onboard.agent_config), so the agents that run in SITL are configured like the ones that fly:
only the light sensor is ``kind: simulated`` and the autopilot connection points at a SITL
vehicle (or, for external vehicles, at whatever MAVLink endpoint the scenario names).

Each robot gets its own vehicle model, autopilot profile and altitude band (the scenario's
``robots:`` entry, else the scenario's: a mixed swarm runs as one of a kind does): in its
SITL vehicle config, and in its agent config as vehicle_kind, autopilot.profile and
safety.altitude_band_m, which its poses carry to the others.

The scenario's sensing graph becomes each agent's neighbour policy: complete → all visible,
k nearest → k_nearest, range → within_range, and the static graphs (line, ring, edge list)
→ an explicit list of neighbour ids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.agent_config import AgentConfig, parse_agent_config
from onboard.config import ArenaConfig
from sim_hil.fields import make_field
from sim_hil.graphs import StaticGraph, make_graph
from sim_hil.lockstep import initial_positions, initial_yaw_rad
from sim_hil.scenario import (
    CompleteGraph,
    NearestGraph,
    NetworkHost,
    RangeGraph,
    Scenario,
    default_arena,
)
from sim_hil.sitl.credentials import RunSecurity
from sim_hil.sitl_vehicle.config import SitlFleetConfig, SitlVehicleConfig, TelemetryRatesConfig


def robot_ids(count: int) -> list[str]:
    return [f"r{i + 1}" for i in range(count)]


def neighbour_policy(scenario: Scenario, index: int, ids: list[str]) -> dict[str, Any]:
    graph = scenario.graph
    if isinstance(graph, CompleteGraph):
        return {"kind": "all"}
    if isinstance(graph, NearestGraph):
        return {"kind": "k_nearest", "k": graph.k}
    if isinstance(graph, RangeGraph):
        return {"kind": "within_range", "range_m": graph.radius_m}
    static = make_graph(graph, len(ids))
    assert isinstance(static, StaticGraph)
    table = static.neighbours(np.zeros((len(ids), 2)))
    neighbours = [ids[j] for j, ok in zip(table.ids[index], table.valid[index], strict=True) if ok]
    return {"kind": "explicit", "robot_ids": neighbours} if neighbours else {"kind": "all"}


@dataclass(frozen=True)
class SwarmPlan:
    scenario: Scenario
    robot_ids: list[str]
    start_positions_m: np.ndarray
    fleet: SitlFleetConfig | None  # None when the vehicles are external
    agent_documents: list[dict[str, Any]]  # one per robot, connection filled in by the runner
    arena: ArenaConfig  # the room every agent judges poses by


def zenoh_sessions(scenario: Scenario, port: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the runner's session, everyone else's) for process.zenoh_mode, on 127.0.0.1:port.

    peer: the embedded default (the runner, first up, holds the rendezvous; see
    drivers.zenoh_link.config). router: the runner is the router, the others its clients,
    on the ground station's address when process.hosts places the processes on hosts.
    """
    if scenario.process.zenoh_mode == "router":
        protocol = "tls" if scenario.process.security == "mtls" else "tcp"
        endpoint = f"{protocol}/{router_address(scenario)}:{port}"
        return {"kind": "router", "listen": [endpoint]}, {"kind": "client", "connect": [endpoint]}
    embedded = {"kind": "embedded", "rendezvous_port": port}
    return embedded, embedded


def router_address(scenario: Scenario) -> str:
    """Where the runner's router listens: the ground station host's address, else loopback."""
    hosts = scenario.process.hosts
    return "127.0.0.1" if hosts is None else str(hosts.ground_station.address)


def robot_host(scenario: Scenario, index: int) -> NetworkHost | None:
    """The host robot ``index``'s agent and SITL vehicle run on; None: this machine."""
    hosts = scenario.process.hosts
    return None if hosts is None else hosts.robot_host_of(index, scenario.swarm.count)


def fleets_by_host(plan: SwarmPlan) -> list[tuple[NetworkHost | None, SitlFleetConfig]]:
    """The SITL vehicles split by the host they run on (each beside its agent, as a flight
    controller is wired to its companion computer), in robot order; one fleet without hosts."""
    if plan.fleet is None:
        return []
    groups: dict[str | None, tuple[NetworkHost | None, list[SitlVehicleConfig]]] = {}
    for i, vehicle in enumerate(plan.fleet.vehicles):
        host = robot_host(plan.scenario, i)
        key = None if host is None else host.netns
        groups.setdefault(key, (host, []))[1].append(vehicle)
    return [
        (host, plan.fleet.model_copy(update={"vehicles": tuple(vehicles)}))
        for host, vehicles in groups.values()
    ]


def agent_processes(scenario: Scenario) -> list[tuple[NetworkHost | None, list[int]]]:
    """The agent processes to start: each its host and the robots (indices, in order) whose
    agents it hosts, process.agents_per_process consecutive robots at most and never robots
    of two hosts (an agent runs beside its vehicle)."""
    per_process = scenario.process.agents_per_process
    processes: list[tuple[NetworkHost | None, list[int]]] = []
    for i in range(scenario.swarm.count):
        host = robot_host(scenario, i)
        if processes and processes[-1][0] == host and len(processes[-1][1]) < per_process:
            processes[-1][1].append(i)
        else:
            processes.append((host, [i]))
    return processes


def vehicle_port(scenario: Scenario, index: int) -> int:
    """Robot ``index``'s SITL vehicle port: fixed from process.base_port, else 0 (free)."""
    base = scenario.process.base_port
    return base + 1 + index if base else 0


def plan_swarm(
    scenario: Scenario,
    *,
    swarm_id: str,
    zenoh_port: int,
    blackbox_dir: str,
    security: RunSecurity | None = None,
) -> SwarmPlan:
    """Everything the runner starts, except the ports only known once vehicles are up.

    ``security``: every agent's ``zenoh.security`` (credentials.py); None plans an open
    network (for plans whose Zenoh part is not used).
    """
    rng = np.random.default_rng(scenario.seed)
    positions = initial_positions(scenario, rng)  # same draw as the lockstep simulator
    ids = robot_ids(len(positions))
    security = security or RunSecurity.open_network(ids)
    proc = scenario.process
    control_hz = proc.control_rate_hz
    # The own pose (LOCAL_POSITION_NED) must be fresh every control tick: the light sensor
    # and the offsets are computed from it. The pose *published* to the neighbours goes out
    # at most once per tick, at process.pose_rate_hz: that is the swarm's N² traffic, the
    # rate that sets how many robots share a machine (or a radio channel).
    own_pose_hz = max(proc.pose_rate_hz, control_hz)
    published_pose_hz = min(proc.pose_rate_hz, control_hz)
    fleet = None
    if proc.external_vehicles is None:
        yaw = initial_yaw_rad(scenario)
        keys = security.mavlink_keys
        fleet = SitlFleetConfig(
            vehicles=tuple(
                SitlVehicleConfig(
                    profile=scenario.autopilot_profile_of(i),
                    system_id=i + 1,
                    port=vehicle_port(scenario, i),
                    signing_key_hex=keys[ids[i]].read_text().strip() if ids[i] in keys else None,
                    start_position_m=(float(p[0]), float(p[1])),
                    start_yaw_rad=yaw,
                    model=scenario.vehicle_of(i),
                    telemetry=TelemetryRatesConfig(local_position_ned_hz=own_pose_hz),
                )
                for i, p in enumerate(positions)
            )
        )
    speed_limit = scenario.controller.speed_limit.max_speed_mps
    arena = scenario.arena or default_arena(positions, make_field(scenario.field).source_m)
    documents: list[dict[str, Any]] = []
    for i, robot_id in enumerate(ids):
        autopilot: dict[str, Any] = {
            "kind": "mavlink",
            "connection": "udpout:127.0.0.1:0",  # the runner puts the vehicle's port here
            "profile": scenario.autopilot_profile_of(i),
            "system_id": 255,
            "arm": True,  # every autopilot drives only when armed; SITL has no pilot to do it
            "max_speed_mps": speed_limit if speed_limit is not None else 1e3,
            "setpoint_rate_hz": control_hz,
            "message_rates_hz": {
                "LOCAL_POSITION_NED": own_pose_hz,
                "SYS_STATUS": 1.0,
                "ATTITUDE": 2.0,
                "GLOBAL_POSITION_INT": 1.0,
            },
            "target_system": i + 1 if proc.external_vehicles is None else None,
        }
        if proc.external_vehicles is not None:
            autopilot["connection"] = proc.external_vehicles[i]
        elif robot_id in security.mavlink_keys:
            autopilot["signing"] = {"key_file": str(security.mavlink_keys[robot_id])}
        documents.append(
            {
                "robot_id": robot_id,
                "vehicle_kind": scenario.agent_vehicle_kind(i),
                "initial_heading": list(scenario.swarm.initial_heading),
                "autopilot": autopilot,
                "light_sensor": {
                    "kind": "simulated",
                    "field": scenario.field.model_dump(mode="json"),
                    "sensing": scenario.sensing.model_dump(mode="json"),
                    "seed": scenario.seed * 1000 + i,
                },
                "relative_positions": {
                    "kind": "zenoh_poses",
                    "max_pose_age_s": proc.pose_timeout_s,
                    "neighbours": neighbour_policy(scenario, i, ids),
                    "plausibility": {"max_speed_mps": plausible_speed_mps(scenario)},
                },
                "arena": arena.model_dump(mode="json"),
                "safety": scenario.safety.model_dump(mode="json")
                | {
                    "response_time_s": scenario.safety_response_time_s(i),
                    "altitude_band_m": list(scenario.altitude_band_m(i)),
                },
                "controller": scenario.controller.model_dump(mode="json"),
                "rates": {
                    "control_hz": control_hz,
                    "pose_hz": published_pose_hz,
                    "telemetry_hz": min(10.0, control_hz),
                },
                "zenoh": {
                    "swarm_id": swarm_id,
                    "session": zenoh_sessions(scenario, zenoh_port)[1],
                    "security": security.robots[robot_id],
                },
                "blackbox": {"directory": blackbox_dir},
                # Agents start one after another; they all wait for the runner's go (SIGUSR1),
                # sent once every robot is up, so the swarm starts together as in lockstep mode.
                "start": {"trigger": "signal"},
            }
        )
    return SwarmPlan(scenario, ids, positions, fleet, documents, arena)


def agent_config_for(document: dict[str, Any], vehicle_port: int | None) -> AgentConfig:
    """The validated agent config, with the SITL vehicle's port when there is one."""
    doc = dict(document)
    if vehicle_port is not None:
        doc["autopilot"] = dict(doc["autopilot"], connection=f"udpout:127.0.0.1:{vehicle_port}")
    return parse_agent_config(doc, f"agent {doc['robot_id']}")


def plausible_speed_mps(scenario: Scenario) -> float:
    """The fastest a neighbour's pose may honestly move: three times the swarm's speed limit
    (a vehicle's transient overshoot, pose noise), or the schema's ceiling without one (the
    paper's integrators have no top speed)."""
    limit = scenario.controller.speed_limit.max_speed_mps
    return (
        PLAUSIBLE_SPEED_CEILING_MPS
        if limit is None
        else min(PLAUSIBLE_SPEED_CEILING_MPS, max(1.0, 3.0 * limit))
    )


PLAUSIBLE_SPEED_CEILING_MPS = 100.0


def expected_speed_limit(scenario: Scenario) -> float:
    limit = scenario.controller.speed_limit.max_speed_mps
    return math.inf if limit is None else limit
