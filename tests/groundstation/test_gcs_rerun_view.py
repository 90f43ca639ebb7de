"""The rerun view writes every entity of a swarm frame to an .rrd file, without a display."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from groundstation.alarms import Alarm, AlarmKind
from groundstation.rerun_view import (
    SwarmFrame,
    SwarmRerunView,
    ZColourScale,
    decimate,
    frame_from_statuses,
    rerun_recording,
    to_screen,
)
from groundstation.robot_status import RobotStatus
from onboard.arena import Arena


def entity_rows(path: Path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows: dict[str, int] = {}
        for chunk in RrdReader(path).stream():
            rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def robots() -> list[RobotStatus]:
    a = RobotStatus(
        "b1",
        0.0,
        1.0,
        position_m=(1.0, 2.0),
        z=0.5,
        n_hat=(0.0, 1.0),
        q_hat=(-1.0, 0.0),
        neighbour_ids=("b2", "ghost"),
    )
    b = RobotStatus("b2", 0.0, 1.0, position_m=(0.0, 0.0), z=None, neighbour_ids=("b1",))
    unplaced = RobotStatus("b3", 0.0, 1.0)
    a.trail_m.extend([(0.0, 0.0), (1.0, 2.0)])
    return [b, unplaced, a]


def test_frame_from_statuses_keeps_placed_robots_and_their_undirected_edges() -> None:
    frame = frame_from_statuses(3.0, robots())
    assert frame.robot_ids == ("b1", "b2")
    # b1 -> b2 and b2 -> b1 are one edge; "ghost" is not in the frame and is left out.
    assert frame.edges == ((0, 1),)
    np.testing.assert_array_equal(frame.positions_m, [[1.0, 2.0], [0.0, 0.0]])
    assert np.isnan(frame.z[1])
    assert np.isnan(frame.n_hat[1]).all()
    assert frame.trails_m[0].shape == (2, 2)
    assert frame.trails_m[1].shape == (0, 2)


def test_screen_frame_draws_north_up_and_east_right() -> None:
    np.testing.assert_array_equal(to_screen(np.array([[1.0, 2.0]])), [[2.0, -1.0]])


def test_z_colours_span_the_range_on_a_log_scale_and_grey_for_unknown() -> None:
    colours = ZColourScale().colours(np.array([0.01, 0.1, 1.0, np.nan]))
    assert tuple(colours[3]) == (128, 128, 128, 255)
    # viridis: the smallest z is dark purple, the largest yellow, the middle in between.
    assert colours[0][2] > colours[0][1]
    assert colours[2][0] > 200
    assert colours[2][1] > 200
    assert not np.array_equal(colours[1], colours[0])


def test_shape_mismatch_is_refused() -> None:
    with pytest.raises(ValueError, match="positions_m"):
        SwarmFrame(0.0, ("a",), np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1))


def test_frames_are_saved_to_an_rrd_file_without_a_viewer(tmp_path: Path) -> None:
    path = tmp_path / "view.rrd"
    with rerun_recording("gcs-test", path, spawn_viewer=False) as output:
        assert output.web_url is None
        view = SwarmRerunView(output.recording)
        view.log_room(Arena(((0.0, 0.0), (0.0, 4.0), (4.0, 4.0))), (1.0, 2.0))
        for k in range(3):
            view.log_frame(frame_from_statuses(float(k), robots()))
        view.log_alarm(2.5, Alarm(AlarmKind.SILENT, "b2", "nothing heard for 2.0 s"))
        view.log_event(2.6, "b1", "warning", "pose stale")
    rows = entity_rows(path)
    # The room is static (every timeline, any late viewer), the log has both lines.
    assert rows.get("/swarm/fence") == 1
    assert rows.get("/swarm/source") == 1
    assert rows.get("/alarms") == 2
    for entity in ("/swarm/robots", "/swarm/n", "/swarm/q", "/swarm/graph"):
        assert rows.get(entity) == 3, entity
    # Trails go out every 10th frame only (they are most of the bytes): frame 0 here.
    assert rows.get("/swarm/trails") == 1
    # z is logged only where it is known: b1 has it, b2 does not.
    assert rows.get("/robots/b1/z") == 3
    assert "/robots/b2/z" not in rows


def test_trails_are_decimated_keeping_both_ends() -> None:
    path = np.column_stack((np.arange(300.0), np.zeros(300)))
    short = decimate(path, 60)
    assert short.shape == (60, 2)
    assert short[0, 0] == 0.0
    assert short[-1, 0] == 299.0
    np.testing.assert_array_equal(decimate(path[:10], 60), path[:10])
