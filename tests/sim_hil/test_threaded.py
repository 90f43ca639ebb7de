"""The simulator's threaded loops (sim_hil.threaded) give the serial answer to the last bit,
for any number of blocks of agents: the core tick and the safety filter against onboard's
own loops, the k-nearest table and the sensed offsets against the serial ones, and a whole
run of a large swarm on one thread against the same run on every thread."""

from __future__ import annotations

import math
from functools import partial

import numba
import numpy as np
import pytest

from onboard.core import ActivePerception, CoreParams, FilterParams
from onboard.safety import MAX_CONSTRAINTS, SafetyFilter, SafetyParams
from sim_hil import threaded
from sim_hil.graphs import NearestNeighbours, near_others
from sim_hil.lockstep import LockstepSimulation, run_lockstep
from sim_hil.scenario import SensingConfig, parse_scenario
from sim_hil.sensing import SimulatedSensing

BLOCKS = (2, 3, 7)


@pytest.mark.parametrize("blocks", BLOCKS)
@pytest.mark.parametrize("filtered", [True, False])
def test_the_threaded_tick_is_onboard_s_tick(blocks: int, filtered: bool) -> None:
    count = 97
    params = CoreParams(
        k1=2.0,
        formation_gain=0.3,
        formation_axes=("q", "n"),
        max_speed_mps=0.5,
        measurement="inverse_intensity",
        filter=FilterParams() if filtered else None,
    )
    heading = np.array([1.0, -0.5])
    serial, threads = (
        ActivePerception(count, params, heading),
        ActivePerception(count, params, heading),
    )
    threads.tick_kernel = partial(threaded._tick_blocks, blocks=blocks)
    rng = np.random.default_rng(7)
    for _ in range(4):  # the first step starts the body frame, the later ones warm start
        reading = rng.uniform(0.5, 50.0, count)
        reading[rng.random(count) < 0.2] = np.nan  # dropped samples
        offsets = rng.normal(size=(count, 6, 2))
        valid = rng.random((count, 6)) < 0.8
        valid[0] = False  # an agent with no neighbour holds
        want = serial.step(reading, offsets, valid, 0.05)
        got = threads.step(reading, offsets, valid, 0.05)
        for name, value in vars(want).items():
            np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
    if serial.filter is not None:
        assert threads.filter is not None
        for mine, theirs in zip(serial.filter.state, threads.filter.state, strict=True):
            np.testing.assert_array_equal(mine, theirs)


@pytest.mark.parametrize("blocks", BLOCKS)
@pytest.mark.parametrize("action", ["hold", "return"])
def test_the_threaded_safety_filter_is_onboard_s_filter(blocks: int, action: str) -> None:
    count = 300
    params = SafetyParams(
        min_separation_m=0.3,
        fence=((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0)),
        fence_margin_m=0.2,
        max_speed_mps=0.8,
        breach_action=action,
        response_time_s=1.0,
        too_close_m=0.2,
        altitude_band_m=(0.0, 1.0),
    )
    rng = np.random.default_rng(11)
    positions = rng.uniform(-0.3, 3.3, (count, 2))  # some outside the fence
    setpoints = rng.normal(size=(count, 2))
    velocities = 0.3 * rng.normal(size=(count, 2))
    velocities[::17] = np.nan  # unknown velocity
    bands = np.where(rng.random((count, 1)) < 0.3, [2.0, 3.0], [0.5, 1.5])
    offsets, valid, ids = near_others(positions, 0.9, MAX_CONSTRAINTS)
    serial, threads = SafetyFilter(params), SafetyFilter(params)
    threads.velocity_kernel = partial(threaded._safe_blocks, blocks=blocks)
    arguments = {
        "velocities_mps": velocities,
        "others_velocities_mps": velocities[ids],
        "altitude_bands_m": bands,
        "others_altitude_bands_m": bands[ids],
    }
    want = serial.apply(setpoints, positions, offsets, valid, **arguments)
    got = threads.apply(setpoints, positions, offsets, valid, **arguments)
    assert want.flags.any()  # the filter acted somewhere: the test compares something
    for name, value in vars(want).items():
        np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)


@pytest.mark.parametrize("blocks", BLOCKS)
def test_the_k_nearest_table_and_offsets_do_not_depend_on_the_blocks(blocks: int) -> None:
    positions = np.random.default_rng(3).uniform(0.0, 0.2 * math.sqrt(500), (500, 2))
    lattice = np.array([(i, j) for i in range(20) for j in range(20)], dtype=np.float64)
    config = SensingConfig(position_noise_m=0.01)
    for points in (positions, lattice):  # the lattice: ties everywhere
        one, many = NearestNeighbours(len(points), 6), NearestNeighbours(len(points), 6)
        many.search = partial(threaded._k_nearest_blocks, blocks=blocks)
        for shift in (0.0, 0.01):  # the second search starts from the first's answer
            np.testing.assert_array_equal(
                many.neighbours(points + shift).ids, one.neighbours(points + shift).ids
            )
        serial = SimulatedSensing(config, np.random.default_rng(5))
        threads = SimulatedSensing(config, np.random.default_rng(5))
        threads.offset_kernel = threaded._sense_offsets
        table = one.neighbours(points)
        np.testing.assert_array_equal(threads.offsets(points, table), serial.offsets(points, table))
    bad = positions.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        many.neighbours(bad)


LARGE = {
    "name": "threads",
    "field": {"kind": "light", "source_m": [0.0, 0.0], "power": 100.0, "ambient": 1.0},
    "swarm": {
        "random": {"count": threaded.THREADED_MIN_AGENTS + 44, "center_m": [8, 8], "radius_m": 4},
        "initial_heading": [-1.0, -1.0],
    },
    "graph": {"kind": "knn", "k": 6},
    "vehicle": {"kind": "blimp", "max_speed_mps": 1.0},
    "controller": {
        "measurement": {"kind": "inverse_intensity"},
        "filter": {"kind": "kalman"},
        "formation": {"gain": 0.2},
    },
    "sensing": {"light_noise_relative": 0.05, "position_noise_m": 0.01},
    "safety": {"min_separation_m": 0.3},
    "run": {"dt_s": 0.05, "duration_s": 1.5},
    "criteria": {"kind": "source_seeking", "goal_radius_m": 0.5},
}


def test_a_large_run_on_one_thread_is_the_run_on_every_thread() -> None:
    scenario = parse_scenario(LARGE)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        assert not LockstepSimulation(scenario).threaded  # one thread: the serial loops
        alone = run_lockstep(scenario).trajectory.to_csv()
    finally:
        numba.set_num_threads(threads)
    assert LockstepSimulation(scenario).threaded is (threads > 1)
    assert run_lockstep(scenario).trajectory.to_csv() == alone


def test_a_small_swarm_keeps_the_serial_loops() -> None:
    small = LARGE | {"swarm": LARGE["swarm"] | {"random": LARGE["swarm"]["random"] | {"count": 40}}}
    sim = LockstepSimulation(parse_scenario(small))
    assert not sim.threaded
    assert not isinstance(sim.core.tick_kernel, partial)
