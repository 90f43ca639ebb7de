"""The whole core step: only relative geometry, no field data across agents, safe holds."""

import numpy as np

from onboard.core import (
    HOLD_NO_ESTIMATE,
    HOLD_NO_NEIGHBOURS,
    ActivePerception,
    CoreParams,
)

PARAMS = CoreParams(
    k1=1.3,
    k2=0.4,
    z_desired=0.5,
    formation_gain=0.7,
    formation_spacing_m=0.4,
    formation_axes=("q", "n"),
    filter=None,
)


def swarm_offsets(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = len(positions)
    index = np.array([[j for j in range(n) if j != i] for i in range(n)])
    return positions[index] - positions[:, None, :], np.ones(index.shape, dtype=bool)


def run(positions: np.ndarray, readings: np.ndarray, heading: np.ndarray, steps: int = 3):
    core = ActivePerception(len(positions), PARAMS, heading)
    offsets, valid = swarm_offsets(positions)
    out = None
    for _ in range(steps):
        out = core.step(readings, offsets, valid, 0.01)
    assert out is not None
    return out


def rotation(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


RNG = np.random.default_rng(7)
POSITIONS = RNG.normal(size=(6, 2))
READINGS = RNG.uniform(0.5, 3.0, size=6)
HEADING = np.array([0.3, 1.0])


def test_translation_leaves_every_setpoint_unchanged() -> None:
    base = run(POSITIONS, READINGS, HEADING)
    moved = run(POSITIONS + np.array([123.4, -56.7]), READINGS, HEADING)
    np.testing.assert_allclose(moved.setpoint, base.setpoint, atol=1e-9)


def test_rotation_rotates_every_setpoint() -> None:
    rot = rotation(0.9)
    base = run(POSITIONS, READINGS, HEADING)
    turned = run(POSITIONS @ rot.T, READINGS, HEADING @ rot.T)
    np.testing.assert_allclose(turned.setpoint, base.setpoint @ rot.T, atol=1e-9)


def test_other_agents_field_values_do_not_change_agent_i() -> None:
    base = run(POSITIONS, READINGS, HEADING)
    for i in range(len(POSITIONS)):
        changed = READINGS.copy()
        others = np.arange(len(READINGS)) != i
        changed[others] = RNG.uniform(0.1, 100.0, size=others.sum())
        out = run(POSITIONS, changed, HEADING)
        np.testing.assert_array_equal(out.setpoint[i], base.setpoint[i])


def test_agent_without_neighbours_holds_and_says_why() -> None:
    core = ActivePerception(1, PARAMS, HEADING)
    out = core.step(np.array([2.0]), np.zeros((1, 0, 2)), np.zeros((1, 0), dtype=bool), 0.01)
    np.testing.assert_array_equal(out.setpoint, [[0.0, 0.0]])
    assert out.flags[0] & HOLD_NO_NEIGHBOURS


def test_missing_sample_holds_without_nan() -> None:
    core = ActivePerception(2, PARAMS, HEADING)
    offsets, valid = swarm_offsets(POSITIONS[:2])
    out = core.step(np.array([np.nan, 1.0]), offsets, valid, 0.01)
    assert out.flags[0] & HOLD_NO_ESTIMATE
    assert not out.flags[1] & HOLD_NO_ESTIMATE
    np.testing.assert_array_equal(out.setpoint[0], [0.0, 0.0])
    assert np.all(np.isfinite(out.setpoint))
    assert np.all(np.isfinite(out.z_estimate))


def test_one_agent_equals_its_row_of_the_batch() -> None:
    batch = run(POSITIONS, READINGS, HEADING)
    offsets, valid = swarm_offsets(POSITIONS)
    single = ActivePerception(1, PARAMS, HEADING)
    for _ in range(3):
        out = single.step(READINGS[2:3], offsets[2:3], valid[2:3], 0.01)
    np.testing.assert_array_equal(out.setpoint[0], batch.setpoint[2])
