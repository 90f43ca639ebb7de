"""``swarm replay`` on a run's directory: its MCAP merged as before, its .tlog files listed.

The run is made by hand: a ground-station MCAP of a few poses and a robot's .tlog written by
the link's writer (drivers.mavlink.tlog), both in the layout ``swarm sitl`` writes.
"""

from __future__ import annotations

import io
from pathlib import Path

from click.testing import CliRunner

from drivers.mavlink import wire
from drivers.mavlink.tlog import TlogWriter
from drivers.mcap_log.writer import McapLogWriter
from drivers.zenoh_link.messages import PoseMessage
from groundstation.replay.cli import replay_command
from groundstation.replay.run_files import run_files

WALL_S = 1_800_000_000.0


class Clock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def write_tlog(path: Path, seconds: int) -> None:
    """One vehicle heartbeat a second in, one of ours out: 2 x seconds packets."""
    vehicle, vehicle_sink = wire.new_codec(1, 1)
    ours, our_sink = wire.new_codec(255, 191)
    clock, stream = Clock(), io.BytesIO()
    tlog = TlogWriter(stream, flush_period_s=None, wall_time_s=lambda: WALL_S, monotonic=clock)
    tlog.open()
    vehicle_sink.write_frame = tlog.received
    our_sink.write_frame = tlog.sent
    for second in range(seconds):
        clock.now_s = float(second)
        vehicle.heartbeat_send(10, 3, 0, 0, 4)
        ours.heartbeat_send(18, 8, 0, 0, 4)
    tlog.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(stream.getvalue())


def write_gcs(path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as stream, McapLogWriter(stream) as writer:
        for seq in range(20):
            t_s = seq * 0.1
            writer.write_message(
                PoseMessage(
                    robot_id="b1",
                    seq=seq,
                    timestamp_s=t_s,
                    wall_time_s=WALL_S + t_s,
                    frame_id="local_ned",
                    north_m=0.1 * seq,
                    east_m=0.0,
                    vn_mps=1.0,
                    ve_mps=0.0,
                ),
                log_time_s=WALL_S + t_s,
            )


def a_run(root: Path) -> Path:
    run = root / "20261221T000000Z-blimp_room"
    write_gcs(run / "gcs" / "gcs_0000.mcap")
    write_tlog(run / "blackbox" / "mavlink-b1_0000.tlog", seconds=11)
    write_tlog(run / "blackbox" / "mavlink-b2_0000.tlog", seconds=4)
    return run


def test_a_run_directory_stands_for_its_mcap_and_tlog_files(tmp_path: Path) -> None:
    run = a_run(tmp_path)
    files = run_files([run])
    assert files.mcap == (run / "gcs" / "gcs_0000.mcap",)
    assert [p.name for p in files.tlogs] == ["mavlink-b1_0000.tlog", "mavlink-b2_0000.tlog"]


def test_replay_of_a_run_lists_its_tlogs_beside_the_summary(tmp_path: Path) -> None:
    run = a_run(tmp_path)
    result = CliRunner().invoke(replay_command, [str(run)])
    assert result.exit_code == 0, result.output
    assert "messages per topic" in result.output  # what it listed before
    assert "MAVLink logs (2 .tlog)" in result.output
    rows = [line.split() for line in result.output.splitlines() if line.strip().endswith(".tlog")]
    # robot, packets in, packets out, duration s, start UTC, file
    assert rows == [
        ["b1", "11", "11", "10.0", "08:00:00", "mavlink-b1_0000.tlog"],
        ["b2", "4", "4", "3.0", "08:00:00", "mavlink-b2_0000.tlog"],
    ]


def test_tlogs_alone_are_listed(tmp_path: Path) -> None:
    run = a_run(tmp_path)
    result = CliRunner().invoke(replay_command, [str(run / "blackbox" / "mavlink-b2_0000.tlog")])
    assert result.exit_code == 0, result.output
    assert "MAVLink logs (1 .tlog)" in result.output


def test_a_torn_tlog_is_named_and_the_exit_says_damaged(tmp_path: Path) -> None:
    run = a_run(tmp_path)
    torn = run / "blackbox" / "mavlink-b1_0000.tlog"
    torn.write_bytes(torn.read_bytes()[:-3])
    result = CliRunner().invoke(replay_command, [str(run)])
    assert result.exit_code == 1, result.output
    assert f"warning: {torn}: 21 packets read; PROBLEM:" in result.output
    assert "torn record" in result.output


def test_a_directory_without_recordings_is_unusable(tmp_path: Path) -> None:
    result = CliRunner().invoke(replay_command, [str(tmp_path)])
    assert result.exit_code == 2, result.output
    assert "no .mcap or .tlog file" in result.output
