"""Randomised starts for sweeps: swarm.initial_heading_random draws the heading from the
run's seed (swarm.random already draws the positions), the same in every mode, and leaves
every existing scenario exactly as it was."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from onboard.config import ConfigError, load_yaml_mapping
from sim_hil.lockstep import LockstepSimulation, run_lockstep
from sim_hil.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "configs" / "scenarios" / "sim1_left.yaml"
SCENARIOS = sorted((ROOT / "configs" / "scenarios").glob("*.yaml"))
RANDOM_START = [
    "swarm.positions_m=null",
    "swarm.random={count: 4, center_m: [1.8, 1.9], radius_m: 0.6, min_separation_m: 0.2}",
    "swarm.initial_heading_random=true",
    "run.duration_s=0.5",
]


def start(seed: int) -> tuple[list[list[float]], tuple[float, float]]:
    scenario = load_scenario(SIM1, [*RANDOM_START, f"seed={seed}"])
    sim = LockstepSimulation(scenario)
    return sim.vehicles.positions_m.tolist(), scenario.swarm.initial_heading


def test_random_starts_follow_the_seed_and_repeat_with_it() -> None:
    starts = [start(seed) for seed in range(4)]
    assert len({str(s) for s in starts}) == 4
    assert start(2) == starts[2]
    for _, heading in starts:
        assert math.hypot(*heading) == pytest.approx(1.0)


def test_the_drawn_heading_is_what_every_mode_reads_and_survives_a_dump() -> None:
    scenario = load_scenario(SIM1, ["swarm.initial_heading_random=true", "seed=5"])
    assert scenario.swarm.initial_heading != (-1.0, -1.0)
    again = Scenario.model_validate(scenario.model_dump(mode="json"))
    assert again.swarm.initial_heading == scenario.swarm.initial_heading
    document = load_yaml_mapping(SIM1)
    del document["swarm"]["initial_heading"]  # optional when drawn
    document["swarm"]["initial_heading_random"] = True
    document["seed"] = 5
    assert Scenario.model_validate(document).swarm.initial_heading == (
        scenario.swarm.initial_heading
    )


def test_the_heading_draw_leaves_the_seeds_noise_alone() -> None:
    noisy = ["sensing.position_noise_m=0.01", "run.duration_s=0.2", "seed=3"]
    plain = LockstepSimulation(load_scenario(SIM1, noisy))
    turned = LockstepSimulation(load_scenario(SIM1, [*noisy, "swarm.initial_heading_random=true"]))
    assert plain.rng.random() == turned.rng.random()


@pytest.mark.parametrize(
    ("overrides", "named"),
    [
        (["swarm.initial_heading_random=true", "swarm.initial_yaw_rad=0.5"], "initial_yaw_rad"),
        (["swarm.initial_heading_random=true", "seed=-1"], "seed"),
    ],
)
def test_contradictory_starts_are_refused(overrides: list[str], named: str) -> None:
    with pytest.raises(ConfigError) as caught:
        load_scenario(SIM1, overrides)
    assert any(named in p for p in caught.value.problems), caught.value.problems


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_existing_scenarios_keep_their_start(path: Path) -> None:
    scenario = load_scenario(path)
    assert not scenario.swarm.initial_heading_random
    assert (
        list(scenario.swarm.initial_heading) == load_yaml_mapping(path)["swarm"]["initial_heading"]
    )


def test_a_random_start_runs() -> None:
    metrics = run_lockstep(load_scenario(SIM1, [*RANDOM_START, "seed=1"])).metrics
    assert metrics.steps > 1
