"""Replay of recorded files: summary figures worked out by hand, merging, the plot, the .rrd
export, the command line, and files that are truncated, corrupt, foreign or not MCAP."""

from __future__ import annotations

import fnmatch
import json
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from matplotlib.figure import Figure
from mcap.reader import make_reader
from mcap.writer import Writer

from drivers.mcap_log.rotation import RotatingMcapLog
from drivers.zenoh_link.messages import EventMessage, PoseMessage, TelemetryMessage, WireMessage
from groundstation.recording import GcsRecording
from groundstation.replay.cli import replay_command
from groundstation.replay.plot import plot_recording, recording_figure, trajectory_arrays
from groundstation.replay.recording import load_recordings
from groundstation.replay.rerun_export import export_rrd
from groundstation.replay.summary import summarise
from onboard.blackbox import blackbox_stem

T0_NS = 1_800_000_000 * 10**9
MS = 10**6


def pose(robot_id: str, seq: int, t_s: float, north_m: float, east_m: float) -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=t_s,
        wall_time_s=1.8e9 + t_s,
        frame_id="local_ned",
        north_m=north_m,
        east_m=east_m,
        vn_mps=0.3,
        ve_mps=0.4,
    )


def telemetry(robot_id: str, seq: int, t_s: float, z: float) -> TelemetryMessage:
    others = tuple(r for r in ("b1", "b2", "b3") if r != robot_id)
    return TelemetryMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=t_s,
        wall_time_s=1.8e9 + t_s,
        z_measured=z,
        q=(1.0, 0.0),
        n=(0.0, 1.0),
        neighbour_ids=others,
        loop_rate_hz=50.0,
    )


def write(directory: Path, messages: list[tuple[float, WireMessage]]) -> Path:
    # Small chunks, so a damaged or cut file still holds complete chunks to recover.
    with GcsRecording.open(directory, chunk_size_bytes=4096) as recording:
        for t_s, message in messages:
            recording.record(message, message.encode(), T0_NS + round(t_s * 1000) * MS)
        path = recording.path
    assert path is not None
    return path


def flight() -> list[tuple[float, WireMessage]]:
    """3 robots, poses and telemetry at 10 Hz for 5 s (t = 0.0 ... 4.9 s), with:
    b2's telemetry silent from 1.0 s to 3.0 s (a 2.1 s gap: t = 0.9 -> 3.0), and
    b3's poses with seq 10, 11, 12 never sent (3 lost by seq, a 0.4 s hole, no gap)."""
    messages: list[tuple[float, WireMessage]] = []
    for k in range(50):
        t = k / 10
        for i, robot in enumerate(("b1", "b2", "b3")):
            if not (robot == "b3" and 10 <= k <= 12):
                messages.append((t, pose(robot, k, t, float(i), 0.1 * k)))
            if not (robot == "b2" and 10 <= k <= 29):
                messages.append((t, telemetry(robot, k, t, 5.0 - 0.1 * k)))
    messages.append(
        (
            2.5,
            EventMessage(
                robot_id="b1",
                seq=0,
                timestamp_s=2.5,
                wall_time_s=1.8e9 + 2.5,
                severity="warning",
                code="dark",
                text="no light",
            ),
        )
    )
    return messages


@pytest.fixture
def flight_file(tmp_path: Path) -> Path:
    return write(tmp_path / "gcs", flight())


def test_summary_figures_worked_by_hand(flight_file: Path) -> None:
    recordings = load_recordings([flight_file])
    summary = summarise(recordings.records, recordings.files, gap_threshold_s=1.0)
    assert summary.robots == ("b1", "b2", "b3")
    assert summary.duration_s == pytest.approx(4.9)
    topics = {t.topic: t for t in summary.topics}
    assert topics["pose"].messages == 150 - 3
    assert topics["pose"].lost_by_seq == 3
    assert topics["telemetry"].messages == 150 - 20
    assert topics["telemetry"].lost_by_seq == 20
    assert topics["event"].messages == 1
    # 147 poses over 4.9 s; each robot 10 Hz (b3: 47 messages, 46 intervals, over 4.9 s).
    assert topics["pose"].rate_hz == pytest.approx(147 / 4.9)
    assert topics["pose"].robot_rate_max_hz == pytest.approx(10.0)
    assert topics["pose"].robot_rate_min_hz == pytest.approx(46 / 4.9)
    (gap,) = summary.gaps
    assert (gap.robot_id, gap.topic) == ("b2", "telemetry")
    assert gap.start_s == pytest.approx(0.9)
    assert gap.length_s == pytest.approx(2.1)
    # Centre of (0, 4.9), (1, 4.9), (2, 4.9) at the end; it started at (1, 0).
    assert summary.mission.centre_start_m == pytest.approx((1.0, 0.0))
    assert summary.mission.centre_end_m == pytest.approx((1.0, 4.9))
    assert summary.mission.max_speed_mps == pytest.approx(0.5)
    assert summary.mission.z_first_last["b1"] == pytest.approx((5.0, 0.1))
    assert summary.metadata == {}
    assert recordings.metadata["swarm_seek"]["recorder"] == "swarm gcs"


def test_files_merge_by_time_and_shared_messages_count_once(tmp_path: Path) -> None:
    everything = flight()
    gcs = write(tmp_path / "gcs", everything[: len(everything) // 2])
    # b1's black box holds its own telemetry for the whole flight, half of it also in gcs.
    black_box = write(
        tmp_path / "b1",
        [(t, m) for t, m in everything if m.robot_id == "b1" and m.TOPIC == "telemetry"],
    )
    merged = load_recordings([gcs, black_box])
    times = [r.log_time_ns for r in merged.records]
    assert times == sorted(times)
    b1_telemetry = [
        r.message.seq for r in merged.records if r.robot_id == "b1" and r.topic == "telemetry"
    ]
    assert b1_telemetry == list(range(50))


def test_trajectory_arrays_hold_positions_on_a_common_grid(flight_file: Path) -> None:
    ids, positions, n_hat, edges = trajectory_arrays(load_recordings([flight_file]).records)
    assert ids == ("b1", "b2", "b3")
    assert positions.shape == (50, 3, 2)
    assert np.isfinite(positions).all()
    np.testing.assert_allclose(positions[-1], [[0.0, 4.9], [1.0, 4.9], [2.0, 4.9]])
    # b3 sent nothing at 1.0-1.2 s: its position is held at the 0.9 s one meanwhile.
    np.testing.assert_allclose(positions[11, 2], [2.0, 0.9])
    np.testing.assert_allclose(n_hat[-1], [[0.0, 1.0]] * 3)
    assert edges == [(0, 1), (0, 2), (1, 2)]


def test_plot_and_rrd_are_written(flight_file: Path, tmp_path: Path) -> None:
    records = load_recordings([flight_file]).records
    png = tmp_path / "plot.png"
    assert plot_recording(png, records) == ("b1", "b2", "b3")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rrd = tmp_path / "run.rrd"
    frames = export_rrd(rrd, records)
    assert frames == 50
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        entities = {str(chunk.entity_path) for chunk in RrdReader(rrd).stream()}
    assert {"/swarm/robots", "/swarm/n", "/swarm/graph", "/robots/b1/z"} <= entities


def test_command_line_summary_plot_and_rrd(flight_file: Path, tmp_path: Path) -> None:
    png, rrd = tmp_path / "p.png", tmp_path / "r.rrd"
    result = CliRunner().invoke(
        replay_command, [str(flight_file), "--summary", "--plot", str(png), "--rrd", str(rrd)]
    )
    assert result.exit_code == 0, result.output
    assert "3 robots over 4.9 s" in result.output
    assert "b2" in result.output
    assert png.exists()
    assert rrd.exists()


def test_truncated_file_is_named_and_its_complete_part_used(
    flight_file: Path, tmp_path: Path
) -> None:
    cut = tmp_path / "cut.mcap"
    data = flight_file.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.6)])
    recordings = load_recordings([cut])
    (report,) = recordings.files
    assert report.problem is not None
    assert report.mode == "streaming"
    assert 0 < report.messages_used < 278
    result = CliRunner().invoke(replay_command, [str(cut), "--summary"])
    assert result.exit_code == 1
    assert "warning: " in result.output
    assert "cut.mcap" in result.output
    assert "robots over" in result.output


def test_corrupt_file_is_named_and_what_is_readable_used(flight_file: Path, tmp_path: Path) -> None:
    # Garbage written over the middle of the last chunk.
    damaged = tmp_path / "damaged.mcap"
    shutil.copy(flight_file, damaged)
    with damaged.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    last = max(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = bytearray(damaged.read_bytes())
    middle = last.chunk_start_offset + last.chunk_length // 2
    data[middle : middle + 64] = b"\xff" * 64
    damaged.write_bytes(bytes(data))
    recordings = load_recordings([damaged])
    (report,) = recordings.files
    assert report.problem is not None
    assert recordings.records, "nothing before the damage was used"
    result = CliRunner().invoke(replay_command, [str(damaged)])
    assert result.exit_code == 1
    assert "PROBLEM" in result.output


def test_foreign_files_are_reported_and_skipped(flight_file: Path, tmp_path: Path) -> None:
    foreign = tmp_path / "camera.mcap"
    with foreign.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("sensor_msgs/Image", "ros2msg", b"uint8[] data")
        channel = writer.register_channel("/camera/image", "cdr", schema)
        for k in range(5):
            writer.add_message(channel, T0_NS + k, b"\x00\x01", T0_NS + k)
        writer.finish()
    text = tmp_path / "notes.mcap"
    text.write_text("this is not a recording\n")
    recordings = load_recordings([flight_file, foreign, text])
    reports = {Path(r.path).name: r for r in recordings.files}
    assert reports["camera.mcap"].foreign_messages == 5
    assert reports["notes.mcap"].problem is not None
    assert "not an MCAP file" in reports["notes.mcap"].problem
    assert len(recordings.records) == 278
    result = CliRunner().invoke(replay_command, [str(foreign), str(text)])
    assert result.exit_code == 2
    assert "no usable message" in result.output
    assert "not ours" in result.output


def test_missing_file_is_reported_not_a_traceback(tmp_path: Path) -> None:
    result = CliRunner().invoke(replay_command, [str(tmp_path / "nope.mcap")])
    assert result.exit_code == 2
    assert "cannot open" in result.output


def test_mission_metrics_beside_the_recording_are_shown(flight_file: Path) -> None:
    # swarm sitl's layout: DIR/metrics.json beside DIR/gcs/gcs_0000.mcap.
    metrics = {"success": True, "time_to_goal_s": 12.5, "final_center_distance": 0.1}
    (flight_file.parent.parent / "metrics.json").write_text(json.dumps(metrics))
    result = CliRunner().invoke(replay_command, [str(flight_file)])
    assert result.exit_code == 0, result.output
    assert "mission metrics" in result.output
    assert "time_to_goal_s=12.5" in result.output


def test_no_mission_metrics_without_a_metrics_file(flight_file: Path) -> None:
    result = CliRunner().invoke(replay_command, [str(flight_file)])
    assert "mission metrics" not in result.output


def test_black_box_channels_are_ours_and_kept_for_reexecution(
    flight_file: Path, tmp_path: Path
) -> None:
    from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
    from onboard.blackbox import TICK_SCHEMA, schema_bytes

    black_box = tmp_path / "b1_blackbox.mcap"
    tick_schema = ChannelSchema("swarm_seek.BlackBoxTick", schema_bytes(TICK_SCHEMA))
    with black_box.open("wb") as stream, McapLogWriter(stream, flush_period_s=None) as writer:
        for k in range(5):
            writer.write(
                "b1",
                "tick",
                tick_schema,
                b'{"version": 1}',
                log_time_ns=T0_NS + k * 10**8,
                publish_time_ns=T0_NS,
            )
            message = telemetry("b1", k, k / 10, 5.0 - 0.1 * k)
            writer.write_message(message, log_time_s=(T0_NS + k * 10**8) / 1e9)
    recordings = load_recordings([flight_file, black_box])
    assert len(recordings.blackbox) == 5
    assert {m.topic for m in recordings.blackbox} == {"tick"}
    assert all(report.complete for report in recordings.files)
    result = CliRunner().invoke(replay_command, [str(flight_file), str(black_box)])
    assert result.exit_code == 0, result.output


def test_silence_between_events_is_not_a_gap() -> None:
    from groundstation.replay.recording import ReplayRecord

    def event(seq: int, t_s: float) -> ReplayRecord:
        message = EventMessage(
            robot_id="b1",
            seq=seq,
            timestamp_s=t_s,
            wall_time_s=1.8e9,
            severity="info",
            code="note",
            text="x",
        )
        return ReplayRecord(T0_NS + round(t_s * 1e9), "b1", "event", message, message.encode())

    summary = summarise([event(0, 0.0), event(1, 30.0)])
    assert summary.gaps == ()
    assert summary.duration_s == 30.0


def test_an_agent_restart_is_counted_not_taken_for_lost_messages() -> None:
    from groundstation.replay.recording import ReplayRecord

    records = []
    for k, seq in enumerate([0, 1, 2, 3, 4, 0, 1, 2, 5]):
        message = pose("b1", seq, k / 10, 0.0, 0.0)
        records.append(ReplayRecord(T0_NS + k * 10**8, "b1", "pose", message, message.encode()))
    (figures,) = summarise(records).topics
    assert figures.restarts == 1
    assert figures.lost_by_seq == 2  # 3 and 4 of the second run never came


def test_a_recording_set_reads_again_on_every_pass(flight_file: Path, tmp_path: Path) -> None:
    from groundstation.replay.recording import RecordingSet

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(flight_file.read_bytes()[:4000])
    recordings = RecordingSet([flight_file, cut])
    assert recordings.files == []  # nothing is read before a pass
    first = [r.payload for r in recordings.records()]
    assert [Path(f.path).name for f in recordings.files] == ["gcs_0000.mcap", "cut.mcap"]
    assert recordings.files[1].problem is not None
    second = [r.payload for r in recordings.records()]
    assert first == second
    assert len(first) == 278  # the cut file's messages are all copies of the intact one's


def legend_texts(fig: Figure) -> list[str]:
    return [
        text.get_text()
        for ax in fig.axes
        if (legend := ax.get_legend()) is not None
        for text in legend.get_texts()
    ]


def test_the_replay_plot_draws_the_field_and_room_of_the_run_scenario(
    flight_file: Path, tmp_path: Path
) -> None:
    """With the run's scenario (swarm sitl writes scenario.yaml beside its recordings), the
    replay's figure is swarm sitl's: field with its colour bar, source, fence, robot ids and
    the time series; without it, the trajectories and the robot ids alone."""
    import matplotlib.pyplot as plt

    from sim_hil.scenario import load_scenario

    records = load_recordings([flight_file]).records
    ids, bare = recording_figure(records)
    assert ids == ("b1", "b2", "b3")
    assert {"b1", "b2", "b3"} <= set(legend_texts(bare))
    assert "source" not in legend_texts(bare)
    assert not any(ax.get_ylabel() == "field z" for ax in bare.axes)
    plt.close(bare)
    scenario = load_scenario(Path(__file__).parents[2] / "configs/scenarios/blimp_room.yaml", [])
    _, fig = recording_figure(records, scenario=scenario, title="flight")
    texts = legend_texts(fig)
    assert {"b1", "b2", "b3", "source", "fence", "start", "end"} <= set(texts)
    assert any(ax.get_ylabel() == "field z" for ax in fig.axes)  # the colour bar
    ylabels = {ax.get_ylabel() for ax in fig.axes}
    assert {"z at robot", "centre to source [m]", "closest pair [m]"} <= ylabels
    assert "blimp_room" in fig.get_suptitle().replace("\n", " ")
    plt.close(fig)


def test_swarm_replay_plot_finds_the_run_scenario(flight_file: Path, tmp_path: Path) -> None:
    """swarm replay RUN_DIR --plot uses RUN_DIR/scenario.yaml; a damaged one is warned about
    and the trajectories are still drawn."""
    import shutil

    from click.testing import CliRunner

    from groundstation.replay.cli import replay_command

    run = flight_file.parent.parent
    shutil.copy(
        Path(__file__).parents[2] / "configs/scenarios/blimp_room.yaml", run / "scenario.yaml"
    )
    result = CliRunner().invoke(replay_command, [str(run), "--plot", str(tmp_path / "a.png")])
    assert result.exit_code == 0, result.output
    assert "field and room of" in result.output
    (run / "scenario.yaml").write_text("name: [not a scenario\n")
    result = CliRunner().invoke(
        replay_command, [str(flight_file), "--plot", str(tmp_path / "b.png")]
    )
    assert result.exit_code == 0, result.output
    assert "not a scenario" in result.output
    assert (tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"


def test_the_readmes_black_box_glob_matches_the_files_the_black_box_writes(tmp_path):
    robot = tmp_path / "robot-b1"
    with RotatingMcapLog(robot, blackbox_stem("b1"), max_file_bytes=64 * 1024) as log:
        written = log.current_path
    assert written is not None
    assert written.exists()
    readme = (Path(__file__).resolve().parents[2] / "groundstation" / "README.md").read_text()
    globs = re.findall(r"\S*blackbox\S*\.mcap", readme)
    assert globs, "groundstation/README.md shows no black-box file"
    for documented in globs:
        assert fnmatch.fnmatch(f"robot-b1/{written.name}", documented), (documented, written)
