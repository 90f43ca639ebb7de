"""The safety filter (onboard/safety): its QP is exact, its barriers hold, its breaches act."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.config import SafetyConfig
from onboard.safety import (
    FENCE_ACTIVE,
    FENCE_BREACH,
    INFEASIBLE,
    SEPARATION_ACTIVE,
    TOO_CLOSE,
    SafetyFilter,
    SafetyParams,
    near_offsets,
    safety_flag_names,
)
from onboard.safety.compiled import solve_qp_2d

ROOM = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))
NONE = np.zeros((1, 0, 2)), np.zeros((1, 0), dtype=bool)


def one(
    f: SafetyFilter,
    u: tuple[float, float],
    at: tuple[float, float],
    others: list[tuple[float, float]] | None = None,
):
    others = others or []
    offsets = np.array([others], dtype=np.float64).reshape(1, len(others), 2)
    return f.apply(np.array([u]), np.array([at]), offsets, np.ones((1, len(others)), bool))


def test_far_from_walls_and_robots_the_setpoint_passes_bit_for_bit():
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, fence=ROOM, fence_margin_m=0.3))
    u = np.array([[0.123456789, -0.2987654321], [0.3, 0.0]])
    out = f.apply(
        u,
        np.array([[0.0, 0.0], [0.5, 1.0]]),
        np.array([[[1.5, 0.0]], [[-1.5, 0.0]]]),
        np.ones((2, 1), bool),
    )
    assert np.array_equal(out.setpoint, u)
    assert out.flags.tolist() == [0, 0]
    assert out.nearest_neighbour_m.tolist() == [1.5, 1.5]
    assert out.fence_clearance_m.tolist() == pytest.approx([2.0, 1.0])


def test_approach_to_a_neighbour_is_limited_to_half_the_barrier_rate_times_the_gap():
    gamma, d = 2.0, 0.5
    f = SafetyFilter(SafetyParams(min_separation_m=d, barrier_rate_hz=gamma))
    out = one(f, (0.4, 0.1), (0.0, 0.0), [(0.6, 0.0)])  # neighbour 0.6 m north
    u = out.setpoint[0]
    assert u[0] == pytest.approx(0.5 * gamma * (0.6 - d))  # closing speed at its bound
    assert u[1] == pytest.approx(0.1)  # the sideways part is kept: it deflects, not stops
    assert int(out.flags[0]) == SEPARATION_ACTIVE


def test_a_neighbour_already_too_close_is_moved_away_from():
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0, max_speed_mps=0.3))
    out = one(f, (0.0, 0.0), (0.0, 0.0), [(0.0, 0.3)])
    assert out.setpoint[0, 1] == pytest.approx(-0.5 * 2.0 * (0.5 - 0.3))
    assert set(safety_flag_names(int(out.flags[0]))) == {"separation_active", "too_close"}


def test_near_the_fence_the_robot_slows_and_slides_along_it():
    f = SafetyFilter(SafetyParams(fence=ROOM, fence_margin_m=0.3, barrier_rate_hz=1.0))
    out = one(f, (0.5, 0.2), (1.5, 0.0))  # 0.5 m from the north wall, heading into it
    assert out.setpoint[0, 0] == pytest.approx(1.0 * (0.5 - 0.3))
    assert out.setpoint[0, 1] == pytest.approx(0.2)
    assert int(out.flags[0]) == FENCE_ACTIVE
    # Moving away from the wall is never touched.
    assert one(f, (-0.5, 0.2), (1.5, 0.0)).setpoint[0].tolist() == [-0.5, 0.2]


@pytest.mark.parametrize(("action", "expected"), [("hold", (0.0, 0.0)), ("return", (-0.1, 0.0))])
def test_outside_the_fence_the_breach_action_replaces_the_setpoint(action, expected):
    f = SafetyFilter(SafetyParams(fence=ROOM, breach_action=action, return_speed_mps=0.1))
    out = one(f, (0.3, 0.3), (2.5, 0.0))
    assert out.setpoint[0].tolist() == pytest.approx(expected)
    assert int(out.flags[0]) & FENCE_BREACH
    assert out.fence_clearance_m[0] == pytest.approx(-0.5)


def test_boxed_in_it_reports_infeasible_and_takes_the_least_violating_velocity():
    f = SafetyFilter(SafetyParams(min_separation_m=1.0, barrier_rate_hz=2.0, max_speed_mps=0.5))
    out = one(f, (0.2, 0.0), (0.0, 0.0), [(0.3, 0.0), (-0.3, 0.0)])  # squeezed north-south
    flags = int(out.flags[0])
    assert flags & INFEASIBLE
    assert flags & TOO_CLOSE
    assert abs(out.setpoint[0, 0]) < 1e-12  # pushed equally from both sides: stays between
    assert math.hypot(*out.setpoint[0]) <= 0.5 + 1e-12


def test_the_two_d_qp_is_the_exact_projection():
    # Against a brute force on a fine grid: no feasible grid point is nearer than the answer.
    rng = np.random.default_rng(7)
    grid = np.stack(np.meshgrid(np.linspace(-2, 2, 401), np.linspace(-2, 2, 401)), -1)
    grid = grid.reshape(-1, 2)
    for _ in range(40):
        m = int(rng.integers(1, 7))
        angles = rng.uniform(0, 2 * math.pi, m)
        a = np.stack([np.cos(angles), np.sin(angles)], 1)
        b = rng.uniform(0.0, 0.8, m)  # 0 feasible: a non-empty polygon
        u0 = rng.uniform(-1.5, 1.5, 2)
        x, y, feasible = solve_qp_2d(float(u0[0]), float(u0[1]), a, b, m)
        assert feasible
        assert (a @ np.array([x, y]) <= b + 1e-9).all()
        inside = grid[(grid @ a.T <= b).all(axis=1)]
        brute = np.min(np.hypot(*(inside - u0).T))
        assert math.hypot(x - u0[0], y - u0[1]) <= brute + 1e-12


def test_two_robots_head_on_in_closed_loop_never_come_closer_than_the_separation():
    d, dt = 0.5, 0.02
    f = SafetyFilter(SafetyParams(min_separation_m=d, barrier_rate_hz=3.0, max_speed_mps=0.5))
    p = np.array([[0.0, 0.0], [2.0, 0.05]])
    closest = math.inf
    for _ in range(500):
        offsets, valid, _ = near_offsets(p, 5.0)
        out = f.apply(np.array([[0.5, 0.0], [-0.5, 0.0]]), p, offsets, valid)
        p = p + dt * out.setpoint
        closest = min(closest, float(np.hypot(*(p[1] - p[0]))))
    assert closest >= d - 1e-6
    assert closest < d + 0.05  # it does let them come up to it


def test_near_offsets_are_the_nearest_others_within_range():
    rng = np.random.default_rng(3)
    p = rng.uniform(-3, 3, (40, 2))
    offsets, valid, _ = near_offsets(p, 2.0, capacity=5)
    for i in range(len(p)):
        d = np.hypot(*(p - p[i]).T)
        d[i] = np.inf
        expected = np.sort(d[d <= 2.0])[:5]
        got = np.hypot(*offsets[i][valid[i]].T)
        assert got == pytest.approx(expected)


def test_bad_parameters_are_refused_with_their_names():
    with pytest.raises(ValueError, match="min_separation_m"):
        SafetyParams(min_separation_m=-1.0)
    with pytest.raises(ValueError, match="barrier_rate_hz"):
        SafetyParams(barrier_rate_hz=0.0)
    with pytest.raises(ValueError, match="fence"):
        SafetyParams(fence=((0.0, 0.0), (1.0, 1.0)))


def test_non_finite_neighbours_are_ignored_not_propagated():
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, fence=ROOM))
    out = one(f, (0.2, 0.0), (0.0, 0.0), [(math.nan, 0.0), (math.inf, 1.0)])
    assert out.setpoint[0].tolist() == [0.2, 0.0]
    assert np.isfinite(out.setpoint).all()


def test_the_config_says_what_the_filter_keeps():
    from onboard.arena import Arena

    room = Arena(ROOM)
    params = SafetyConfig(min_separation_m=0.4, separation_buffer_m=0.1).params(room, 0.3)
    assert params is not None
    assert params.min_separation_m == pytest.approx(0.5)
    assert params.fence == ROOM
    assert params.max_speed_mps == 0.3
    assert SafetyConfig(filter=False, min_separation_m=0.4).params(room, 0.3) is None
    assert SafetyConfig().params(None, 0.3) is None  # nothing to keep


def test_robots_moving_together_are_left_alone_reciprocally():
    # j is 0.55 m ahead; both fly north at 0.3 m/s. Knowing j's velocity (from its pose),
    # i keeps going; not knowing it, i must assume j stands still and brake.
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0))
    ahead = np.array([[[0.55, 0.0]]])
    valid = np.ones((1, 1), bool)
    u = np.array([[0.3, 0.0]])
    together = f.apply(
        u,
        np.zeros((1, 2)),
        ahead,
        valid,
        velocities_mps=u,
        others_velocities_mps=np.array([[[0.3, 0.0]]]),
    )
    assert together.setpoint[0].tolist() == [0.3, 0.0]
    unknown = f.apply(u, np.zeros((1, 2)), ahead, valid, velocities_mps=u)
    assert unknown.setpoint[0, 0] == pytest.approx(0.5 * 2.0 * 0.05)


def test_a_lagging_vehicle_brakes_earlier_by_what_it_still_coasts():
    d, gamma, lag = 0.5, 2.0, 1.5
    f = SafetyFilter(SafetyParams(min_separation_m=d, barrier_rate_hz=gamma, response_time_s=lag))
    # Closing at 0.1 m/s on a neighbour that stands still, 0.8 m away: the barrier is
    # 0.8 − 0.5 − 1.5 × 0.1 = 0.15 m, so i may close at 0.1/2 + γ/2 × 0.15 (reciprocal).
    out = f.apply(
        np.array([[0.3, 0.0]]),
        np.zeros((1, 2)),
        np.array([[[0.8, 0.0]]]),
        np.ones((1, 1), bool),
        velocities_mps=np.array([[0.1, 0.0]]),
        others_velocities_mps=np.zeros((1, 1, 2)),
    )
    assert out.setpoint[0, 0] == pytest.approx(0.05 + 0.5 * gamma * (0.8 - d - lag * 0.1))


# -- altitude bands: a blimp passes over a ground robot ----------------------------------

BLIMP, GROUND = (0.8, 2.5), (0.0, 0.5)


def banded(
    f: SafetyFilter,
    u: tuple[float, float],
    others: list[tuple[float, float]],
    bands: list[tuple[float, float] | None],
    own: tuple[float, float] | None = None,
):
    offsets = np.array([others], dtype=np.float64).reshape(1, len(others), 2)
    other_bands = np.array([[b or (math.nan, math.nan) for b in bands]]).reshape(1, len(others), 2)
    return f.apply(
        np.array([u]),
        np.array([[0.0, 0.0]]),
        offsets,
        np.ones((1, len(others)), bool),
        others_altitude_bands_m=other_bands,
        altitude_bands_m=None if own is None else np.array([own]),
    )


def test_a_robot_in_a_band_apart_is_no_obstacle_however_near():
    f = SafetyFilter(
        SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0, altitude_band_m=GROUND)
    )
    out = banded(f, (0.3, 0.0), [(0.1, 0.0)], [BLIMP])  # a blimp 0.1 m ahead, above
    assert out.setpoint[0].tolist() == [0.3, 0.0]  # bit for bit
    assert int(out.flags[0]) == 0  # neither separation_active nor too_close
    assert out.nearest_neighbour_m[0] == math.inf  # it is not a neighbour to keep from


def test_robots_whose_bands_overlap_or_touch_are_kept_apart():
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0))
    for theirs in (GROUND, (0.5, 1.0)):  # the same band; touching at 0.5 m
        out = banded(f, (0.3, 0.0), [(0.6, 0.0)], [theirs], own=GROUND)
        assert out.setpoint[0, 0] == pytest.approx(0.5 * 2.0 * (0.6 - 0.5))
        assert int(out.flags[0]) == SEPARATION_ACTIVE


def test_a_neighbour_of_unknown_band_is_kept_apart():
    """A pose from a sender that says no band (an older release, motion capture)."""
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0, altitude_band_m=BLIMP))
    out = banded(f, (0.3, 0.0), [(0.6, 0.0)], [None])
    assert int(out.flags[0]) == SEPARATION_ACTIVE
    # and so is everyone, from a robot that does not know its own band
    unknown = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0))
    assert int(banded(unknown, (0.3, 0.0), [(0.6, 0.0)], [GROUND]).flags[0]) == (SEPARATION_ACTIVE)


def test_only_the_neighbours_in_an_overlapping_band_shape_the_setpoint():
    """A ground robot between a blimp overhead (ignored) and a ground robot ahead (kept)."""
    f = SafetyFilter(
        SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0, altitude_band_m=GROUND)
    )
    both = banded(f, (0.3, 0.0), [(0.2, 0.0), (0.6, 0.0)], [BLIMP, GROUND])
    ground_only = banded(f, (0.3, 0.0), [(0.6, 0.0)], [GROUND])
    assert both.setpoint.tolist() == ground_only.setpoint.tolist()
    assert both.nearest_neighbour_m[0] == pytest.approx(0.6)


def test_the_bands_of_n_agents_are_each_their_own():
    f = SafetyFilter(SafetyParams(min_separation_m=0.5, barrier_rate_hz=2.0))
    # Two robots 0.3 m apart closing: as ground robots both are pushed apart, as a blimp and
    # a ground robot neither is.
    u = np.array([[0.2, 0.0], [-0.2, 0.0]])
    positions = np.array([[0.0, 0.0], [0.3, 0.0]])
    offsets = np.array([[[0.3, 0.0]], [[-0.3, 0.0]]])
    for bands, acted in (([GROUND, GROUND], True), ([GROUND, BLIMP], False)):
        own = np.array(bands)
        out = f.apply(
            u,
            positions,
            offsets,
            np.ones((2, 1), bool),
            altitude_bands_m=own,
            others_altitude_bands_m=own[::-1].reshape(2, 1, 2),
        )
        assert out.acted.tolist() == [acted, acted]


@pytest.mark.parametrize("band", [(1.0, 0.5), (0.0, math.nan), (0.0,)])
def test_a_bad_altitude_band_is_a_clear_error(band):
    with pytest.raises(ValueError, match="altitude_band_m"):
        SafetyParams(min_separation_m=0.5, altitude_band_m=band)


def test_the_config_band_reaches_the_filter_and_is_validated():
    params = SafetyConfig(min_separation_m=0.4, altitude_band_m=(0.8, 2.5)).params(None, 0.3)
    assert params is not None
    assert params.altitude_band_m == (0.8, 2.5)
    with pytest.raises(ValueError, match="above"):
        SafetyConfig(altitude_band_m=(2.5, 0.8))
