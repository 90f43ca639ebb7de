"""From a scenario to the processes of a SITL swarm: vehicle fleet, agent configs, ground station.

The scenario format is the lockstep simulator's; ``process:`` adds what only process mode
needs. Each robot's agent config is generated here with the very schema a real robot's uses
(onboard.agent_config), so the agents that run in SITL are configured like the ones that fly:
only the light sensor is ``kind: simulated`` and the autopilot connection points at a SITL
vehicle (or, for external vehicles, at whatever MAVLink endpoint the scenario names).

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
from sim_hil.graphs import StaticGraph, make_graph
from sim_hil.lockstep import initial_positions, initial_yaw_rad
from sim_hil.scenario import (
    CompleteGraph,
    NearestGraph,
    RangeGraph,
    Scenario,
)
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
    neighbours = [ids[j] for j, ok in zip(table.ids[index], table.valid[index], strict=True)
                  if ok]
    return {"kind": "explicit", "robot_ids": neighbours} if neighbours else {"kind": "all"}


@dataclass(frozen=True)
class SwarmPlan:
    scenario: Scenario
    robot_ids: list[str]
    start_positions_m: np.ndarray
    fleet: SitlFleetConfig | None  # None when the vehicles are external
    agent_documents: list[dict[str, Any]]  # one per robot, connection filled in by the runner


def plan_swarm(scenario: Scenario, *, swarm_id: str, rendezvous_port: int,
               blackbox_dir: str) -> SwarmPlan:
    """Everything the runner starts, except the ports only known once vehicles are up."""
    rng = np.random.default_rng(scenario.seed)
    positions = initial_positions(scenario, rng)  # same draw as the lockstep simulator
    ids = robot_ids(len(positions))
    proc = scenario.process
    control_hz = proc.control_rate_hz
    pose_rate_hz = max(proc.pose_rate_hz, control_hz)
    fleet = None
    if proc.external_vehicles is None:
        yaw = initial_yaw_rad(scenario)
        fleet = SitlFleetConfig(vehicles=tuple(
            SitlVehicleConfig(
                profile=proc.autopilot_profile, system_id=i + 1,
                start_position_m=(float(p[0]), float(p[1])), start_yaw_rad=yaw,
                model=scenario.vehicle,
                telemetry=TelemetryRatesConfig(local_position_ned_hz=pose_rate_hz),
            )
            for i, p in enumerate(positions)
        ))
    speed_limit = scenario.controller.speed_limit.max_speed_mps
    documents: list[dict[str, Any]] = []
    for i, robot_id in enumerate(ids):
        autopilot: dict[str, Any] = {
            "kind": "mavlink",
            "connection": "udpout:127.0.0.1:0",  # the runner puts the vehicle's port here
            "profile": proc.autopilot_profile,
            "system_id": 255,
            "arm": True,  # every autopilot drives only when armed; SITL has no pilot to do it
            "max_speed_mps": speed_limit if speed_limit is not None else 1e3,
            "setpoint_rate_hz": control_hz,
            "message_rates_hz": {"LOCAL_POSITION_NED": pose_rate_hz, "SYS_STATUS": 1.0,
                                 "ATTITUDE": 2.0, "GLOBAL_POSITION_INT": 1.0},
            "target_system": i + 1 if proc.external_vehicles is None else None,
        }
        if proc.external_vehicles is not None:
            autopilot["connection"] = proc.external_vehicles[i]
        documents.append({
            "robot_id": robot_id,
            "vehicle_kind": "ground_robot" if scenario.vehicle.kind == "unicycle" else "blimp",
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
            },
            "controller": scenario.controller.model_dump(mode="json"),
            "rates": {"control_hz": control_hz, "pose_hz": pose_rate_hz,
                      "telemetry_hz": min(10.0, control_hz)},
            "zenoh": {"swarm_id": swarm_id,
                      "session": {"kind": "embedded", "rendezvous_port": rendezvous_port}},
            "blackbox": {"directory": blackbox_dir},
        })
    return SwarmPlan(scenario, ids, positions, fleet, documents)


def agent_config_for(document: dict[str, Any], vehicle_port: int | None) -> AgentConfig:
    """The validated agent config, with the SITL vehicle's port when there is one."""
    doc = dict(document)
    if vehicle_port is not None:
        doc["autopilot"] = dict(doc["autopilot"], connection=f"udpout:127.0.0.1:{vehicle_port}")
    return parse_agent_config(doc, f"agent {doc['robot_id']}")


def expected_speed_limit(scenario: Scenario) -> float:
    limit = scenario.controller.speed_limit.max_speed_mps
    return math.inf if limit is None else limit
