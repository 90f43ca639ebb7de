"""Fields, graphs and vehicle models against values worked out by hand."""

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from onboard.safety import near_offsets
from sim_hil.fields import make_field
from sim_hil.graphs import _within_range_each, make_graph, near_others
from sim_hil.scenario import (
    CompleteGraph,
    ConvexField,
    EdgeListGraph,
    GaussianSource,
    GaussianSourcesField,
    LightField,
    LineGraph,
    NearestGraph,
    NonconvexField,
    RangeGraph,
    RingGraph,
)
from sim_hil.vehicles import BlimpVehicles, IntegratorVehicles, UnicycleVehicles


def test_convex_field() -> None:
    f = make_field(ConvexField(source_m=(1.0, 2.0)))
    np.testing.assert_allclose(f.z(np.array([[1.0, 2.0], [4.0, 6.0]])), [0.0, 25.0])


def test_nonconvex_field_matches_the_papers_formula_and_has_its_minimum_at_the_origin() -> None:
    f = make_field(NonconvexField())
    r = np.array([0.7, -0.4])
    a, b = np.array([1.0, 0.0]), np.array([0.0, -2.0])
    s1 = 0.9 * np.diag([1 / math.sqrt(30), 1.0])
    s2 = 0.9 * np.diag([1.0, 1 / math.sqrt(15)])
    rot = (math.sqrt(2) / 2) * np.array([[1.0, -1.0], [1.0, 1.0]])
    expected = (
        2
        - math.exp(-(r - a) @ s1 @ (r - a))
        - math.exp(-(r - b) @ rot.T @ s2 @ rot @ (r - b))
        + np.linalg.norm(r)
    )
    assert f.z(r[None])[0] == pytest.approx(expected, rel=1e-12)
    best = minimize(
        lambda p: f.z(p[None])[0],
        np.array([0.5, -0.5]),
        method="Nelder-Mead",
        options={"xatol": 1e-8, "fatol": 1e-12},
    )
    assert np.linalg.norm(best.x) < 1e-4
    np.testing.assert_allclose(f.source_m, [0.0, 0.0])


def test_light_field_is_inverse_square_with_ambient_and_z_is_its_inverse() -> None:
    f = make_field(LightField(source_m=(0.0, 0.0), power=100.0, height_m=1.0, ambient=2.0))
    i = f.reading(np.array([[0.0, 0.0], [3.0, 0.0]]))
    np.testing.assert_allclose(i, [100.0 + 2.0, 100.0 / 10.0 + 2.0])
    np.testing.assert_allclose(f.z(np.array([[3.0, 0.0]])), [1.0 / 12.0])
    assert f.measurement == "inverse_intensity"


def test_gaussian_sources_brightest_point() -> None:
    f = make_field(
        GaussianSourcesField(
            sources=(
                GaussianSource(position_m=(0.0, 0.0), peak=10.0, sigma_m=1.0),
                GaussianSource(position_m=(5.0, 0.0), peak=3.0, sigma_m=1.0),
            ),
            ambient=1.0,
        )
    )
    assert f.reading(np.array([[0.0, 0.0]]))[0] == pytest.approx(11.0 + 3.0 * math.exp(-12.5))
    assert np.linalg.norm(f.source_m) < 1e-3


def neighbour_sets(graph_config: object, positions: np.ndarray) -> list[set[int]]:
    table = make_graph(graph_config, len(positions)).neighbours(positions)  # type: ignore[arg-type]
    return [
        {int(j) for j, ok in zip(row, valid, strict=True) if ok}
        for row, valid in zip(table.ids, table.valid, strict=True)
    ]


POINTS = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [3.5, 0.0], [10.0, 0.0]])


def test_static_graphs() -> None:
    assert neighbour_sets(CompleteGraph(), POINTS)[0] == {1, 2, 3, 4}
    assert neighbour_sets(LineGraph(), POINTS) == [{1}, {0, 2}, {1, 3}, {2, 4}, {3}]
    assert neighbour_sets(RingGraph(), POINTS)[0] == {1, 4}
    edges = neighbour_sets(EdgeListGraph(edges=((0, 2), (2, 4))), POINTS)
    assert edges == [{2}, set(), {0, 4}, set(), {2}]


@pytest.mark.slow
def test_dynamic_graphs_follow_positions_and_knn_is_directed() -> None:
    knn = neighbour_sets(NearestGraph(k=1), POINTS)
    assert knn == [{1}, {0}, {3}, {2}, {3}]  # 4 chooses 3; 3 does not choose 4
    assert neighbour_sets(RangeGraph(radius_m=1.2), POINTS) == [{1}, {0}, {3}, {2}, set()]


@pytest.mark.parametrize("layout", ["uniform", "lattice", "line", "one point", "spread"])
def test_grid_range_searches_are_exactly_every_pair_tested(layout: str) -> None:
    """The range graph and the safety filter's neighbour search use a grid; their answers
    must be those of testing every pair: the same sets (in id order) for the graph, the
    same nearest-first lists, ties to the lower id, for the filter."""
    rng = np.random.default_rng(len(layout))
    for _ in range(20):
        n = int(rng.integers(1, 120))
        p = rng.uniform(-5.0, 5.0, (n, 2))
        if layout == "lattice":  # many equal distances
            p = np.round(p)
        elif layout == "line":
            p[:, 1] = 0.0
        elif layout == "one point":
            p[:] = 1.5
        elif layout == "spread":
            p *= 1e4
        radius = float(rng.choice([0.3, 1.0, 4.0, 1e9]))
        d = p[None, :, :] - p[:, None, :]
        within = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] <= radius * radius) & ~np.eye(
            n, dtype=bool
        )
        assert neighbour_sets(RangeGraph(radius_m=radius), p) == [
            set(np.flatnonzero(row).tolist()) for row in within
        ]
        ids, valid = _within_range_each(np.ascontiguousarray(p), radius)
        for i in range(n):
            assert ids[i][valid[i]].tolist() == np.flatnonzero(within[i]).tolist()
        capacity = int(rng.integers(1, 12))
        brute, grid = near_offsets(p, radius, capacity), near_others(p, radius, capacity)
        for expected, got in zip(brute, grid, strict=True):
            np.testing.assert_array_equal(got, expected)


def test_integrator_moves_exactly() -> None:
    v = IntegratorVehicles(np.zeros((1, 2)))
    v.step(np.array([[1.0, -2.0]]), 0.5)
    np.testing.assert_allclose(v.positions_m, [[0.5, -1.0]])


def test_blimp_first_order_response_and_limits() -> None:
    v = BlimpVehicles(np.zeros((1, 2)), time_constant_s=2.0, max_speed_mps=0.3, max_accel_mps2=10.0)
    for _ in range(200):  # 2 s = one time constant, acceleration limit out of the way
        v.step(np.array([[0.2, 0.0]]), 0.01)
    assert v.velocities_mps[0, 0] == pytest.approx(0.2 * (1 - math.exp(-1.0)), rel=1e-9)
    for _ in range(3000):
        v.step(np.array([[5.0, 0.0]]), 0.01)  # asks for 5 m/s: the blimp tops out at 0.3
    assert v.velocities_mps[0, 0] == pytest.approx(0.3, rel=1e-6)
    slow = BlimpVehicles(
        np.zeros((1, 2)), time_constant_s=0.1, max_speed_mps=1.0, max_accel_mps2=0.2
    )
    slow.step(np.array([[1.0, 0.0]]), 0.1)
    assert slow.velocities_mps[0, 0] == pytest.approx(0.02)  # 0.2 m/s² for 0.1 s


def test_unicycle_point_tracks_single_integrator_until_saturation() -> None:
    v = UnicycleVehicles(
        np.array([[0.0, 0.0]]),
        headings_rad=0.0,
        projection_distance_m=0.1,
        max_speed_mps=1.0,
        max_turn_rate_rps=100.0,
    )
    u = np.array([[0.1, 0.05]])
    start = v.positions_m.copy()
    for _ in range(100):
        v.step(u, 0.001)
    np.testing.assert_allclose(v.positions_m - start, u * 0.1, atol=2e-5)
    limited = UnicycleVehicles(np.array([[0.0, 0.0]]), headings_rad=0.0, max_speed_mps=0.2)
    limited.step(np.array([[3.0, 0.0]]), 1.0)
    assert limited.positions_m[0, 0] == pytest.approx(0.2)  # v saturated at 0.2 m/s
