"""Mixed swarms: blimps and ground robots in one run, each with its own model, profile and band.

A scenario's ``robots:`` gives each robot its vehicle, autopilot profile and altitude band;
the lockstep simulator moves each robot with its own model, the safety filter and the metrics
keep apart only robots whose bands overlap (a blimp passes over a ground robot), and process
mode gives each robot its own SITL vehicle and agent config.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from onboard.agent_config import parse_agent_config
from onboard.config import DEFAULT_ALTITUDE_BANDS_M, ConfigError, load_yaml_mapping
from onboard.safety import SEPARATION_ACTIVE
from sim_hil.lockstep import LockstepSimulation, make_vehicles, run_lockstep
from sim_hil.metrics import MetricsAccumulator
from sim_hil.scenario import load_scenario, parse_scenario
from sim_hil.sitl.plan import agent_config_for, plan_swarm
from sim_hil.vehicles import BlimpVehicles, IntegratorVehicles, MixedVehicles, UnicycleVehicles

MIXED_ROOM = "configs/scenarios/mixed_room.yaml"
BLIMP = {"kind": "blimp", "time_constant_s": 1.5, "max_speed_mps": 0.3, "max_accel_mps2": 0.2}
UNICYCLE = {"kind": "unicycle", "max_speed_mps": 0.2}


def two_robots(
    robots: list[dict[str, Any]] | None,
    *,
    positions=((-1.0, 0.0), (1.0, 0.0)),
    vehicle: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Two robots in a 6 m room, kept 0.4 m (+0.1 m) apart."""
    document: dict[str, Any] = {
        "name": "crossing",
        "field": {"kind": "convex"},
        "swarm": {"positions_m": [list(p) for p in positions], "initial_heading": [1.0, 0.0]},
        "vehicle": vehicle or {"kind": "integrator"},
        "arena": {"polygon": [[-3, -3], [3, -3], [3, 3], [-3, 3]]},
        "safety": {"min_separation_m": 0.4, "separation_buffer_m": 0.1},
        "run": {"dt_s": 0.05, "duration_s": 10.0},
        "criteria": {"kind": "source_seeking", "goal_radius_m": 0.2},
    }
    if robots is not None:
        document["robots"] = robots
    return document


# -- lockstep: each kind moves with its own model -------------------------------------------


def test_each_robot_steps_with_its_own_vehicle_model() -> None:
    scenario = parse_scenario(
        two_robots(
            [{"vehicle": BLIMP}, {}, {"vehicle": UNICYCLE}],
            positions=((0.0, 0.0), (1.0, 0.0), (2.0, 0.0)),
        )
    )
    start = np.array(scenario.swarm.positions_m)
    vehicles = make_vehicles(scenario, start)
    assert isinstance(vehicles, MixedVehicles)
    # Each robot alone, with the model its entry names (robot 1: the scenario's integrator).
    blimp = BlimpVehicles(start[[0]], 1.5, 0.3, 0.2)
    integrator = IntegratorVehicles(start[[1]])
    unicycle = UnicycleVehicles(start[[2]], 0.0, 0.05, 0.2, 3.6)
    u = np.array([[0.2, 0.1], [0.2, 0.1], [0.2, 0.1]])
    for _ in range(40):
        vehicles.step(u, 0.05)
        for model, i in ((blimp, 0), (integrator, 1), (unicycle, 2)):
            model.step(u[[i]], 0.05)
    for model, i in ((blimp, 0), (integrator, 1), (unicycle, 2)):
        assert vehicles.positions_m[i].tolist() == model.positions_m[0].tolist()
        assert vehicles.velocities_mps[i].tolist() == model.velocities_mps[0].tolist()
        assert vehicles.headings_rad[i] == model.headings_rad[0]
    # and the kinds are really different: the blimp lags, the integrator does not
    assert vehicles.velocities_mps[1].tolist() == [0.2, 0.1]
    assert np.hypot(*vehicles.velocities_mps[0]) < np.hypot(0.2, 0.1) - 1e-3


def test_robots_of_one_kind_share_one_model_as_before() -> None:
    scenario = parse_scenario(two_robots([{}, {"autopilot_profile": "ardupilot_rover"}]))
    assert isinstance(make_vehicles(scenario, np.zeros((2, 2))), IntegratorVehicles)


def test_mixed_vehicles_need_every_robot_once() -> None:
    with pytest.raises(ValueError, match="every robot"):
        MixedVehicles([(IntegratorVehicles(np.zeros((1, 2))), np.array([1]))])


# -- the safety filter and the metrics: bands ------------------------------------------------


def cross(document: dict[str, Any]) -> tuple[float, bool]:
    """Drive the two robots straight at each other through the safety filter, as the
    simulator does (not the core: the setpoint is the crossing's); (closest, filter acted)."""
    sim = LockstepSimulation(parse_scenario(document))
    u = np.array([[0.2, 0.0], [-0.2, 0.0]])
    closest, acted = np.inf, False
    for _ in range(300):
        positions = sim.vehicles.positions_m
        out = sim.safe_setpoints(u, positions)
        acted |= bool((out.flags & SEPARATION_ACTIVE).any())
        sim.vehicles.step(out.setpoint, sim.dt)
        closest = min(closest, float(np.hypot(*(positions[1] - positions[0]))))
    return closest, acted


def test_a_blimp_crosses_over_a_ground_robot_without_the_filter_acting() -> None:
    closest, acted = cross(two_robots([{"vehicle": BLIMP}, {"vehicle": UNICYCLE}]))
    assert not acted
    assert closest < 0.05  # right over it


def test_two_ground_robots_crossing_are_kept_apart() -> None:
    closest, acted = cross(two_robots([{"vehicle": UNICYCLE}, {"vehicle": UNICYCLE}]))
    assert acted
    assert closest >= 0.4


def test_an_explicit_band_decides_over_the_kind() -> None:
    """A blimp told to fly low (its band overlaps the ground robots') is kept apart."""
    low_blimp = {"vehicle": BLIMP, "altitude_band_m": [0.3, 1.0]}
    closest, acted = cross(two_robots([low_blimp, {"vehicle": UNICYCLE}]))
    assert acted
    assert closest >= 0.4


def test_the_metrics_count_only_pairs_whose_bands_overlap() -> None:
    bands = np.array([[0.8, 2.5], [0.0, 0.5], [0.0, 0.5]])
    metrics = MetricsAccumulator(
        parse_scenario(two_robots(None)).criteria,
        np.zeros(2),
        0.0,
        min_separation_m=0.4,
        altitude_bands_m=bands,
    )
    # robot 0 (a blimp) right over robot 1; robots 1 and 2 (ground) 0.3 m apart
    metrics.add(0.0, np.array([[0.0, 0.0], [0.0, 0.01], [0.3, 0.01]]), np.zeros(3), np.zeros(3))
    assert metrics.separation_violations == 1
    assert metrics.min_separation_m == pytest.approx(0.3)


def test_the_mixed_room_succeeds_with_no_violation_and_its_bands_in_use() -> None:
    scenario = load_scenario(MIXED_ROOM)
    kinds = [scenario.vehicle_of(i).kind for i in range(scenario.swarm.count)]
    assert sorted(kinds) == ["blimp", "blimp", "unicycle", "unicycle"]
    result = run_lockstep(scenario)
    metrics = result.metrics
    assert metrics.success, metrics
    assert metrics.separation_violations == 0
    assert metrics.fence_violations == 0
    assert metrics.min_separation_m is not None
    assert metrics.min_separation_m >= 0.4
    # A blimp and a ground robot came closer than the separation: allowed, one over the other.
    positions = result.trajectory.positions_m
    blimps = [i for i, k in enumerate(kinds) if k == "blimp"]
    ground = [i for i, k in enumerate(kinds) if k == "unicycle"]
    across = min(
        float(np.hypot(*(positions[:, b] - positions[:, g]).T).min())
        for b in blimps
        for g in ground
    )
    assert across < 0.4


# -- the scenario format ---------------------------------------------------------------------


@pytest.mark.parametrize("entries", [1, 3])
def test_a_robots_list_of_the_wrong_length_is_a_clear_error(entries: int) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_scenario(two_robots([{}] * entries))
    (problem,) = caught.value.problems
    assert problem.startswith(f"robots: {entries} entries for 2 robots"), problem


def test_a_bad_robot_entry_names_its_key() -> None:
    for entry, key in (
        ({"altitude_band_m": [2.0, 1.0]}, "robots.1.altitude_band_m"),
        ({"autopilot_profile": "ardupilot_sub"}, "robots.1.autopilot_profile"),
        ({"vehicle": {"kind": "boat"}}, "robots.1.vehicle"),
        ({"wheels": 4}, "robots.1.wheels"),
    ):
        with pytest.raises(ConfigError) as caught:
            parse_scenario(two_robots([{}, entry]))
        assert any(p.startswith(key) for p in caught.value.problems), caught.value.problems


def test_bands_default_to_the_scenario_then_the_kind() -> None:
    scenario = parse_scenario(two_robots([{"vehicle": BLIMP}, {}]))
    assert scenario.altitude_bands_m() == [
        DEFAULT_ALTITUDE_BANDS_M["blimp"],
        DEFAULT_ALTITUDE_BANDS_M["ground_robot"],
    ]
    document = two_robots([{"vehicle": BLIMP}, {"altitude_band_m": [0.0, 0.3]}])
    document["safety"]["altitude_band_m"] = [1.0, 2.0]
    assert parse_scenario(document).altitude_bands_m() == [(1.0, 2.0), (0.0, 0.3)]


# -- process mode: each robot its own vehicle and agent config -------------------------------


def test_process_mode_gives_each_robot_its_vehicle_profile_and_band() -> None:
    scenario = load_scenario(MIXED_ROOM)
    plan = plan_swarm(scenario, swarm_id="lab", zenoh_port=7447, blackbox_dir="/tmp/bb")
    assert plan.fleet is not None
    profiles = [v.profile for v in plan.fleet.vehicles]
    models = [v.model.kind for v in plan.fleet.vehicles]
    assert profiles == ["ardupilot_copter", "ardupilot_rover"] * 2
    assert models == ["blimp", "unicycle"] * 2
    configs = [agent_config_for(d, 14550 + i) for i, d in enumerate(plan.agent_documents)]
    assert [c.vehicle_kind for c in configs] == ["blimp", "ground_robot"] * 2
    assert [c.autopilot.profile for c in configs] == profiles
    assert [c.safety.altitude_band_m for c in configs] == [(0.8, 2.5), (0.0, 0.5)] * 2
    # Each brakes by its own vehicle's lag: the blimps' 1.5 s, the ground robots' none.
    assert [c.safety.response_time_s for c in configs] == [1.5, 0.0] * 2


def test_a_swarm_of_one_kind_plans_as_before() -> None:
    document = load_yaml_mapping("configs/scenarios/blimp_room.yaml")
    plain = plan_swarm(
        parse_scenario(document), swarm_id="lab", zenoh_port=7447, blackbox_dir="/tmp/bb"
    )
    listed = copy.deepcopy(document) | {"robots": [{}] * 4}
    same = plan_swarm(
        parse_scenario(listed), swarm_id="lab", zenoh_port=7447, blackbox_dir="/tmp/bb"
    )
    assert plain.fleet == same.fleet
    assert plain.agent_documents == same.agent_documents
    assert {d["autopilot"]["profile"] for d in plain.agent_documents} == {"ardupilot_copter"}


def test_an_agent_config_without_a_band_gets_its_vehicle_kinds() -> None:
    scenario = load_scenario(MIXED_ROOM)
    document = plan_swarm(
        scenario, swarm_id="lab", zenoh_port=7447, blackbox_dir="/tmp/bb"
    ).agent_documents[1]
    del document["safety"]["altitude_band_m"]
    document["autopilot"] = document["autopilot"] | {"connection": "udpout:127.0.0.1:14550"}
    for kind, band in DEFAULT_ALTITUDE_BANDS_M.items():
        config = parse_agent_config(document | {"vehicle_kind": kind})
        assert config.safety.altitude_band_m == band
        assert config.safety.params(None, 0.2).altitude_band_m == band  # type: ignore[union-attr]
