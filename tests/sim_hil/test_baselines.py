"""The baselines (sim_hil.baselines): their equations on hand-worked values, their config,
and whole swarms of each reaching the source in the lockstep simulator."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from onboard.config import ConfigError, ControllerConfig, ExtremumSeekingConfig
from sim_hil.baselines import make_baseline
from sim_hil.baselines.extremum_seeking import TuningLaw
from sim_hil.baselines.gradient import descent_velocity, field_gradient, plane_fit_gradient
from sim_hil.fields import make_field
from sim_hil.graphs import NeighbourTable
from sim_hil.lockstep import LockstepSimulation, run_lockstep
from sim_hil.scenario import (
    ConvexField,
    GaussianSource,
    GaussianSourcesField,
    LightField,
    NonconvexField,
    load_scenario,
    parse_scenario,
)

EASY = "configs/scenarios/baseline_convex.yaml"
BASELINES = ("oracle_gradient", "cooperative_gradient", "extremum_seeking")


def table(ids: list[list[int]], valid: list[list[bool]]) -> NeighbourTable:
    return NeighbourTable(np.array(ids, dtype=np.intp), np.array(valid))


# ---------------------------------------------------------------- the equations
def test_plane_fit_recovers_the_gradient_of_a_plane() -> None:
    # z = 3 + 2x − y at (0, 0), (1, 0), (0, 1), (1, 1); every robot sees every other.
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    z = 3.0 + 2.0 * positions[:, 0] - positions[:, 1]
    ids = [[j for j in range(4) if j != i] for i in range(4)]
    offsets = positions[np.array(ids)] - positions[:, None, :]
    gradient, has = plane_fit_gradient(
        z,
        np.ones(4, dtype=bool),
        offsets,
        table(ids, [[True] * 3] * 4),
        min_points=3,
        min_spread_m2=1e-6,
    )
    assert has.all()
    np.testing.assert_allclose(gradient, [[2.0, -1.0]] * 4, atol=1e-12)


def test_plane_fit_on_a_line_gives_the_component_along_it() -> None:
    # Points on the x axis, z = 2x + 5y: only ∂z/∂x = 2 is observable (minimum norm).
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    z = 2.0 * positions[:, 0] + 5.0 * positions[:, 1]
    ids = [[1, 2], [0, 2], [0, 1]]
    offsets = positions[np.array(ids)] - positions[:, None, :]
    gradient, has = plane_fit_gradient(
        z,
        np.ones(3, dtype=bool),
        offsets,
        table(ids, [[True, True]] * 3),
        min_points=3,
        min_spread_m2=1e-6,
    )
    assert has.all()
    np.testing.assert_allclose(gradient, [[2.0, 0.0]] * 3, atol=1e-12)


def test_plane_fit_holds_a_robot_with_too_few_usable_points() -> None:
    # Robot 0 sees 1 and 2, but 2's z is missing: two points are fewer than min_points 3.
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    ids = [[1, 2], [0, 2], [0, 1]]
    offsets = positions[np.array(ids)] - positions[:, None, :]
    gradient, has = plane_fit_gradient(
        np.array([0.0, 1.0, 0.0]),
        np.array([True, True, False]),
        offsets,
        table(ids, [[True, True]] * 3),
        min_points=3,
        min_spread_m2=1e-6,
    )
    assert not has.any()
    assert (gradient == 0.0).all()


def test_descent_laws() -> None:
    g = np.array([[3.0, 4.0], [0.0, 0.0]])
    z = np.array([2.0, 1.0])
    np.testing.assert_allclose(
        descent_velocity(g, z, law="gradient", k1=9.0, gain=0.5), [[-1.5, -2.0], [0.0, 0.0]]
    )
    # −k1 z g/‖g‖ = −1 · 2 · (0.6, 0.8); no gradient, no motion.
    np.testing.assert_allclose(
        descent_velocity(g, z, law="normalized", k1=1.0, gain=9.0), [[-1.2, -1.6], [0.0, 0.0]]
    )


@pytest.mark.parametrize(
    "config",
    [
        ConvexField(source_m=(0.5, -1.0)),
        NonconvexField(),
        LightField(source_m=(1.0, 0.9), power=200.0, height_m=1.0, ambient=20.0),
        GaussianSourcesField(
            sources=(
                GaussianSource(position_m=(1.0, 0.0), peak=50.0, sigma_m=0.8),
                GaussianSource(position_m=(-1.0, 1.0), peak=20.0, sigma_m=0.5),
            )
        ),
    ],
    ids=lambda c: c.kind,
)
def test_each_fields_gradient_matches_central_differences(config: Any) -> None:
    field = make_field(config)
    points = np.random.default_rng(3).uniform(-2.5, 2.5, size=(50, 2))

    class Plain:  # the same field without a closed form: the finite-difference fallback
        def z(self, positions_m: np.ndarray) -> np.ndarray:
            return field.z(positions_m)

    expected = field_gradient(Plain(), points, 1e-6)  # type: ignore[arg-type]
    np.testing.assert_allclose(field.z_gradient(points), expected, rtol=1e-6, atol=1e-7)  # type: ignore[attr-defined]


def test_tuning_law_first_steps_by_hand() -> None:
    config = ExtremumSeekingConfig(
        forward_speed_mps=0.5,
        dither_amplitude=0.4,
        dither_frequency_rps=2.0,
        gain=3.0,
        high_pass_rps=1.0,
    )
    law = TuningLaw(1, config, np.array([0.0]))
    dt = 0.1
    # Step 0, t = 0: u along θ0; the washout starts at the sample, ξ = 0, Ω = aω cos 0.
    u = law.step(np.array([-1.0]), np.array([True]), dt)
    np.testing.assert_allclose(u, [[0.5, 0.0]])
    assert law.heading_rad[0] == pytest.approx(0.4 * 2.0 * dt)
    # Step 1, t = dt: η ← η + (1 − e^{−h dt})(J − η); Ω = aω cos ωt + c ξ sin ωt.
    theta = law.heading_rad[0]
    u = law.step(np.array([-0.5]), np.array([True]), dt)
    np.testing.assert_allclose(u, [[0.5 * math.cos(theta), 0.5 * math.sin(theta)]])
    eta = -1.0 + (1.0 - math.exp(-dt)) * 0.5
    omega = 0.8 * math.cos(0.2) + 3.0 * (-0.5 - eta) * math.sin(0.2)
    assert law.heading_rad[0] == pytest.approx(theta + omega * dt)
    # A missing sample: ξ = 0, the washout holds.
    before = law.low_pass.copy()
    law.step(np.array([np.nan]), np.array([False]), dt)
    assert law.low_pass[0] == before[0]


# ---------------------------------------------------------------- the config
def test_active_perception_is_the_default_and_runs_the_core() -> None:
    assert ControllerConfig().strategy == "active_perception"
    sim = LockstepSimulation(load_scenario("configs/scenarios/sim1_left.yaml"))
    assert sim.baseline is None


def test_explicit_active_perception_gives_the_same_bytes() -> None:
    scenario = load_scenario("configs/scenarios/sim1_left.yaml", ["run.duration_s=1.0"])
    explicit = load_scenario(
        "configs/scenarios/sim1_left.yaml",
        ["run.duration_s=1.0", "controller.strategy=active_perception"],
    )
    assert run_lockstep(scenario).trajectory.to_csv() == run_lockstep(explicit).trajectory.to_csv()


@pytest.mark.parametrize(
    ("override", "problem"),
    [
        ("controller.strategy=gradient", "controller.strategy: Input should be"),
        (
            "controller.baseline.extremum_seeking.gain=-1",
            "controller.baseline.extremum_seeking.gain",
        ),
        (
            "controller.baseline.cooperative_gradient.min_points=2",
            "controller.baseline.cooperative_gradient.min_points",
        ),
        (
            "controller.baseline.oracle_gradient.law=newton",
            "controller.baseline.oracle_gradient.law",
        ),
        (
            "controller.baseline.extremum_seeking.dither=1",
            "controller.baseline.extremum_seeking.dither: unknown key",
        ),
    ],
)
def test_a_bad_baseline_config_names_the_key(override: str, problem: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_scenario(EASY, [override])
    assert any(p.startswith(problem) for p in info.value.problems), info.value.problems


def test_a_baseline_seeks_the_source_only() -> None:
    with pytest.raises(ConfigError, match="strategy: oracle_gradient seeks the source only"):
        load_scenario("configs/scenarios/lct7_left.yaml", ["controller.strategy=oracle_gradient"])


def test_extremum_seeking_dither_must_be_sampled() -> None:
    with pytest.raises(ConfigError, match=r"dither_frequency_rps: 100\.0 rad/s is 1\.00 rad per"):
        load_scenario(
            EASY,
            [
                "controller.strategy=extremum_seeking",
                "controller.baseline.extremum_seeking.dither_frequency_rps=100",
            ],
        )


# ---------------------------------------------------------------- whole swarms
@pytest.mark.parametrize("strategy", BASELINES)
@pytest.mark.parametrize("seed", [0, 1])
def test_each_baseline_reaches_the_source_on_the_easy_scenario(strategy: str, seed: int) -> None:
    scenario = load_scenario(
        EASY, [f"controller.strategy={strategy}", f"seed={seed}", "run.stop_at_goal=true"]
    )
    metrics = run_lockstep(scenario, record_every=100).metrics
    assert metrics.success, metrics
    assert metrics.time_to_goal_s is not None
    assert metrics.time_to_goal_s <= scenario.criteria.max_time_to_goal_s  # type: ignore[union-attr,operator]


@pytest.mark.parametrize("yaw_rad", [0.0, 1.57])
def test_extremum_seeking_turns_to_the_source_from_a_start_headed_away(yaw_rad: float) -> None:
    # The swarm starts at about (2, 1.5) m; yaw 0 drives along +x and yaw π/2 along +y, both
    # away from the source at the origin: reaching it takes the tuning law's turn.
    scenario = load_scenario(
        EASY,
        [
            "controller.strategy=extremum_seeking",
            f"swarm.initial_yaw_rad={yaw_rad}",
            "run.stop_at_goal=true",
        ],
    )
    metrics = run_lockstep(scenario, record_every=100).metrics
    assert metrics.success, metrics


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_oracle_is_at_least_as_fast_as_the_strategy_without_noise(seed: int) -> None:
    def time_to_goal(strategy: str) -> float:
        scenario = load_scenario(
            EASY, [f"controller.strategy={strategy}", f"seed={seed}", "run.stop_at_goal=true"]
        )
        t = run_lockstep(scenario, record_every=100).metrics.time_to_goal_s
        assert t is not None
        return t

    assert time_to_goal("oracle_gradient") <= time_to_goal("active_perception")


@pytest.mark.parametrize("strategy", BASELINES)
def test_baselines_keep_the_strategys_speed_limit_and_safety_on_unicycles(strategy: str) -> None:
    # ground_arena: differential-drive robots, 0.2 m/s limit, position noise, a fenced arena.
    scenario = load_scenario(
        "configs/scenarios/ground_arena.yaml",
        [f"controller.strategy={strategy}", "run.duration_s=20"],
    )
    metrics = run_lockstep(scenario, record_every=100).metrics
    assert metrics.max_speed <= 0.2 * (1 + 1e-6)  # the arc's chord, as the strategy's
    assert metrics.separation_violations == 0
    assert metrics.fence_violations == 0


def test_cooperative_gradient_shares_what_the_strategy_never_does() -> None:
    # The baseline reads its neighbours' z: changing robot 1's reading alone turns robot 0.
    scenario = parse_scenario(
        {
            "name": "three",
            "field": {"kind": "convex"},
            "swarm": {
                "positions_m": [[1.0, 0.0], [2.0, 0.0], [1.0, 1.0]],
                "initial_heading": [-1.0, 0.0],
            },
            "controller": {"strategy": "cooperative_gradient"},
            "run": {"duration_s": 1.0},
            "criteria": {"kind": "source_seeking", "goal_radius_m": 0.1},
        }
    )
    field = make_field(scenario.field)
    baseline = make_baseline(scenario, field, 3, 0.0)
    assert baseline is not None
    positions = np.array(scenario.swarm.positions_m)
    ids = [[1, 2], [0, 2], [0, 1]]
    offsets = positions[np.array(ids)] - positions[:, None, :]
    neighbours = table(ids, [[True, True]] * 3)
    readings = field.reading(positions)
    first = baseline.step(positions, readings, offsets, neighbours, 0.01).setpoint[0]
    readings[1] += 3.0
    second = baseline.step(positions, readings, offsets, neighbours, 0.01).setpoint[0]
    assert not np.allclose(first, second)
