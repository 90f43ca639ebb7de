"""The mission figure: what a reader of a paper needs is on it (artists, not pixels)."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np

from onboard.arena import Arena
from sim_hil.plot import closest_pair_distance, trajectory_figure

ROOM = Arena.box((-2.0, 2.0), (-2.0, 2.0))


def mission(steps: int = 50, count: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 10.0, steps)
    start = np.array([[-1.5, -1.0 + 0.6 * i] for i in range(count)])
    positions = start[None] + np.linspace(0, 1, steps)[:, None, None] * np.array([2.5, 1.0])
    n_hat = np.broadcast_to(np.array([0.0, 1.0]), positions.shape).copy()
    return t, positions, n_hat


def labels(fig) -> list[str]:
    return [
        text.get_text()
        for ax in fig.axes
        if ax.get_legend() is not None
        for text in ax.get_legend().get_texts()
    ]


def test_the_map_names_every_robot_and_marks_its_start_and_end() -> None:
    t, positions, n_hat = mission()
    ids = ["r1", "r2", "r3", "r4"]
    fig = trajectory_figure(
        positions,
        n_hat=n_hat,
        source_m=np.array([1.0, 0.9]),
        field_z=lambda p: np.hypot(*(p - np.array([1.0, 0.9])).T) ** 2,
        title="blimp_room: 4 blimps, 0.3 m/s, 4 m x 4 m room, lamp through 1/I, noisy light, "
        "dropouts, and a description long enough to need wrapping",
        fence=ROOM,
        closest_approach=(positions[0, 0], positions[0, 1]),
        robot_ids=ids,
        times_s=t,
        min_separation_m=0.4,
    )
    try:
        shown = labels(fig)
        for name in [*ids, "start", "end", "fence", "source"]:
            assert name in shown, shown
        assert any(s.startswith("closest approach") for s in shown)
        the_map = fig.axes[0]
        starts = [
            ln for ln in the_map.get_lines() if ln.get_marker() == "o" and len(ln.get_xdata()) == 1
        ]
        ends = [
            ln for ln in the_map.get_lines() if ln.get_marker() == "s" and len(ln.get_xdata()) == 1
        ]
        assert len(starts) == len(ends) == 4  # one each per robot
        assert starts[2].get_xdata()[0] == positions[0, 2, 0]
        assert ends[2].get_xdata()[0] == positions[-1, 2, 0]
        # A colour bar for the field, titled; the three time series with their labels.
        assert any(ax.get_ylabel() == "field z" for ax in fig.axes)
        ylabels = [ax.get_ylabel() for ax in fig.axes]
        assert {"z at robot", "centre to source [m]", "closest pair [m]"} <= set(ylabels)
        # The title is wrapped, never cut.
        title = fig._suptitle.get_text()
        assert "\n" in title
        assert title.replace("\n", " ").endswith("need wrapping")
        # The separation limit is drawn on the closest-pair panel.
        sep = next(ax for ax in fig.axes if ax.get_ylabel() == "closest pair [m]")
        assert any(text.get_text() == "limit 0.4 m" for text in sep.get_legend().get_texts())
    finally:
        plt.close(fig)


def test_without_times_only_the_map_and_a_level_curve_is_named() -> None:
    _, positions, _ = mission()
    fig = trajectory_figure(
        positions,
        n_hat=None,
        source_m=None,
        field_z=lambda p: p[:, 0] ** 2 + p[:, 1] ** 2,
        z_desired=2.0,
    )
    try:
        assert [ax.get_ylabel() for ax in fig.axes] == ["y (east) [m]", "field z"]
        assert "level curve z = 2" in labels(fig)
        assert "robot 0" in labels(fig)
    finally:
        plt.close(fig)


def test_closest_pair_distance_per_state() -> None:
    positions = np.array(
        [[[0.0, 0.0], [3.0, 0.0], [0.0, 1.0]], [[0.0, 0.0], [0.5, 0.0], [9.0, 9.0]]]
    )
    assert closest_pair_distance(positions).tolist() == [1.0, 0.5]
    assert np.isnan(closest_pair_distance(positions[:, :1])).all()
