"""`swarm sitl`'s verdict is only as good as its recording: one that lost data is no success.

The recordings here are real (the ground station's GcsRecording writing MCAP into a folder);
the loss is made the way a full disk makes it, by a file that refuses writes past a size.
"""

from __future__ import annotations

import dataclasses
import errno
import io
import json
from pathlib import Path

import pytest

from drivers.mcap_log.errors import McapLogError
from drivers.zenoh_link.messages import PoseMessage
from groundstation.recording import GcsRecording
from sim_hil.metrics import MissionMetrics
from sim_hil.sitl.recorded import recording_incomplete, sample_recording

ROBOTS = ["r1", "r2"]


def pose(robot_id: str, seq: int) -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=seq * 0.1,
        wall_time_s=1.8e9 + seq * 0.1,
        frame_id="swarm",
        north_m=float(seq) * 0.01,
        east_m=0.0,
        vn_mps=0.1,
        ve_mps=0.0,
    )


def record(gcs_dir: Path, count: int) -> None:
    with GcsRecording.open(gcs_dir, max_chunk_age_s=0.01) as recording:
        for seq in range(count):
            for robot_id in ROBOTS:
                message = pose(robot_id, seq)
                try:
                    recording.record(message, message.encode(), round((1.8e9 + seq * 0.1) * 1e9))
                except McapLogError:
                    return  # the log stopped, as the ingest would see it


class FullDisk(io.FileIO):
    """A file on a disk that fills at ``LIMIT`` bytes: a write past it fails with ENOSPC."""

    LIMIT = 6000

    def write(self, data: object) -> int:
        chunk = bytes(data)  # type: ignore[call-overload]
        room = self.LIMIT - self.tell()
        if len(chunk) > room:
            if room > 0:
                super().write(chunk[:room])
            raise OSError(errno.ENOSPC, "No space left on device")
        return int(super().write(chunk))


def metrics() -> MissionMetrics:
    return MissionMetrics(
        success=True,
        time_to_goal_s=3.0,
        final_center_distance=0.1,
        min_center_distance=0.1,
        level_curve_mae=None,
        max_speed=0.2,
        steps=30,
        duration_s=3.0,
    )


def test_a_complete_recording_keeps_the_criteria_verdict(tmp_path: Path) -> None:
    record(tmp_path, 50)
    swarm = sample_recording(sorted(tmp_path.glob("*.mcap")), ROBOTS, period_s=0.1)
    assert recording_incomplete(tmp_path, 0, swarm) == []
    judged = metrics().with_recording([])
    assert judged.success
    assert judged.to_json()["verdict"] == "success"
    assert judged.to_json()["recording_complete"] is True


def test_a_recording_cut_by_a_full_disk_makes_the_verdict_incomplete(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def open_on_full_disk(self: Path, mode: str = "r", *args: object, **kwargs: object) -> object:
        if mode == "xb":
            return io.BufferedWriter(FullDisk(self, "x"))
        return io.open(self, mode, *args, **kwargs)  # noqa: UP020 - not Path.open: patched

    monkeypatch.setattr(Path, "open", open_on_full_disk)
    record(tmp_path, 2000)
    monkeypatch.undo()
    summary = json.loads((tmp_path / "recording.json").read_text())
    assert summary["complete"] is False

    swarm = sample_recording(sorted(tmp_path.glob("*.mcap")), ROBOTS, period_s=0.1)
    problems = recording_incomplete(tmp_path, 3, swarm)
    text = "\n".join(problems)
    assert "No space left on device" in text  # the summary's reason
    assert "exited 3" in text
    assert "unreadable to its end" in text  # the MCAP file itself says so too
    judged = metrics().with_recording(problems)
    document = json.loads(json.dumps(judged.to_json()))
    assert document["success"] is False
    assert document["verdict"] == "recording_incomplete"
    assert document["recording_complete"] is False
    assert document["recording_problems"] == problems


def test_a_station_that_left_no_summary_or_was_killed_is_not_trusted(tmp_path: Path) -> None:
    record(tmp_path, 20)
    (tmp_path / "recording.json").unlink()
    swarm = sample_recording(sorted(tmp_path.glob("*.mcap")), ROBOTS, period_s=0.1)
    problems = recording_incomplete(tmp_path, -9, swarm)
    assert any("no recording summary" in p for p in problems)
    assert any("exited -9" in p for p in problems)
    assert metrics().with_recording(problems).verdict == "recording_incomplete"


def test_criteria_that_failed_stay_failed_with_a_complete_recording() -> None:
    failed = MissionMetrics(
        success=False,
        time_to_goal_s=None,
        final_center_distance=3.0,
        min_center_distance=2.0,
        level_curve_mae=None,
        max_speed=0.2,
        steps=30,
        duration_s=3.0,
    )
    assert failed.with_recording([]).verdict == "criteria_failed"
    assert failed.to_json()["verdict"] == "criteria_failed"  # swarm sim: no recording
    assert failed.to_json()["recording_complete"] is None


def test_an_impostors_poses_for_a_robot_id_are_left_out_of_the_verdict(tmp_path: Path) -> None:
    # r1's agent (session "real") flies along north; a second process with r1's credentials
    # (session "impostor") says r1 is 100 km away. The first sender keeps the id, as in every
    # agent: the impostor can neither fake the swarm's state nor spoil it, and it is reported.
    with GcsRecording.open(tmp_path, max_chunk_age_s=0.01) as recording:
        for seq in range(40):
            for robot_id in ROBOTS:
                message = dataclasses.replace(pose(robot_id, seq), session_id="real")
                recording.record(message, message.encode(), round((1.8e9 + seq * 0.1) * 1e9))
            if seq >= 10:
                fake = dataclasses.replace(
                    pose("r1", 1000 + seq), session_id="impostor", north_m=1e5, east_m=1e5
                )
                recording.record(fake, fake.encode(), round((1.8e9 + seq * 0.1 + 0.05) * 1e9))
    swarm = sample_recording(sorted(tmp_path.glob("*.mcap")), ROBOTS, period_s=0.1)
    assert swarm.positions_m[:, 0, 0].max() < 1.0  # never the impostor's 100 km
    assert any("r1: 30 poses from a second sender left out" in p for p in swarm.problems)
