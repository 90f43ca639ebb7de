"""Separation and fence in the metrics, by hand-worked cases, and in both modes' outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from onboard.arena import Arena
from sim_hil.metrics import MetricsAccumulator, closest_approach
from sim_hil.scenario import LevelCurveCriteria, SourceSeekingCriteria

ROOM = Arena.box((-2.0, 2.0), (-2.0, 2.0))
SOURCE = np.array([5.0, 5.0])


def accumulator(**criteria: int) -> MetricsAccumulator:
    return MetricsAccumulator(
        SourceSeekingCriteria(goal_radius_m=100.0, **criteria),
        SOURCE,
        0.0,
        fence=ROOM,
        min_separation_m=0.5,
    )


def feed(
    metrics: MetricsAccumulator, states: list[list[tuple[float, float]]], dt_s: float = 0.1
) -> None:
    for k, state in enumerate(states):
        positions = np.array(state, dtype=np.float64)
        metrics.add(k * dt_s, positions, np.zeros(len(state)), np.zeros(len(state)))


def test_separation_is_the_closest_pair_over_all_time_and_violations_count_pairs() -> None:
    metrics = accumulator()
    feed(
        metrics,
        [
            [(0, 0), (1, 0), (0, 1)],  # closest 1.0
            [(0, 0), (0.3, 0), (0, 0.4)],  # 0.3, 0.4, 0.5: two pairs below 0.5
            [(0, 0), (2, 0), (0, 2)],
        ],
    )
    result = metrics.result()
    assert result.min_separation_m == pytest.approx(0.3)
    assert result.separation_violations == 2
    assert result.success  # no criterion asks for separation


def test_fence_violations_count_robots_outside_and_the_time_any_was() -> None:
    metrics = accumulator()
    feed(
        metrics,
        [
            [(0, 0), (1, 1)],
            [(2.5, 0), (1, 1)],  # one robot out
            [(2.5, 0), (-3, 0)],  # two out
            [(0, 0), (1, 1)],  # back in
            [(0, 0), (1, 1)],
        ],
        dt_s=0.5,
    )
    result = metrics.result()
    assert result.fence_violations == 3
    assert result.time_outside_fence_s == pytest.approx(1.0)  # from t = 0.5 to t = 1.5


def test_criteria_may_require_no_violations() -> None:
    metrics = accumulator(max_separation_violations=0, max_fence_violations=0)
    feed(metrics, [[(0, 0), (1, 1)], [(0, 0), (0.1, 0)]])
    assert not metrics.result().success
    level = MetricsAccumulator(
        LevelCurveCriteria(max_level_curve_mae=10.0, max_fence_violations=0),
        SOURCE,
        0.0,
        fence=ROOM,
    )
    feed(level, [[(0, 0)], [(9, 9)]])
    assert not level.result().success


def test_one_robot_has_no_separation_and_nan_is_outside_the_fence() -> None:
    metrics = accumulator()
    feed(metrics, [[(0, 0)], [(float("nan"), 0)]])
    result = metrics.result()
    assert result.min_separation_m is None
    assert result.fence_violations == 1
    assert closest_approach(np.zeros((3, 1, 2))) is None


def test_closest_approach_finds_the_pair_and_the_moment() -> None:
    positions = np.array([[[0, 0], [3, 0]], [[1, 0], [1.2, 0]], [[0, 0], [3, 0]]], dtype=float)
    a, b = closest_approach(positions)  # type: ignore[misc]
    assert tuple(a) == (1.0, 0.0)
    assert tuple(b) == (1.2, 0.0)


@pytest.mark.slow
def test_swarm_sim_reports_separation_and_fence_and_draws_them(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from onboard.cli import main

    # Without the safety filter the strategy itself does not keep blimps apart: the metrics
    # must show it, not hide it, and the criteria (0 violations) fail the run.
    result = CliRunner().invoke(
        main,
        [
            "sim",
            "configs/scenarios/blimp_room.yaml",
            "--out",
            str(tmp_path / "off"),
            "--set",
            "safety.filter=false",
        ],
    )
    assert result.exit_code == 1, result.output
    metrics = json.loads((tmp_path / "off" / "metrics.json").read_text())
    assert 0 < metrics["min_separation_m"] < 0.4
    assert metrics["separation_violations"] > 0
    assert metrics["fence_violations"] == 0
    assert metrics["time_outside_fence_s"] == 0.0
    assert (tmp_path / "off" / "plot.png").stat().st_size > 10_000
    # With it (the default), the same mission keeps every pair 0.4 m apart and succeeds.
    result = CliRunner().invoke(
        main, ["sim", "configs/scenarios/blimp_room.yaml", "--out", str(tmp_path / "on")]
    )
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "on" / "metrics.json").read_text())
    assert metrics["min_separation_m"] >= 0.4
    assert metrics["separation_violations"] == 0
    assert metrics["success"] is True
