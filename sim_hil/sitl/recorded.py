"""Mission metrics of a process-mode run, computed from the ground station's MCAP recording.

Not from simulator internals: the poses are the ones the agents published over Zenoh (from
their autopilots' LOCAL_POSITION_NED) and the ground station recorded, so the figures check
the whole path — vehicle, MAVLink, agent, Zenoh, recording. The swarm state is sampled on a
regular grid at each robot's latest pose (zero-order hold), starting when every robot has
been heard; the metrics are sim_hil.metrics' with the same keys as ``swarm sim``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from drivers.mcap_log.reader import merge_by_log_time, read_log
from sim_hil.fields import ScalarField
from sim_hil.metrics import MetricsAccumulator, MissionMetrics
from sim_hil.scenario import Scenario

FloatArray = NDArray[np.float64]


@dataclass
class RecordedSwarm:
    robot_ids: list[str]
    times_s: FloatArray  # (T,) from the first complete state
    positions_m: FloatArray  # (T, N, 2)
    speeds_mps: FloatArray  # (T, N)
    n_hat: FloatArray  # (T, N, 2), from telemetry (zero where none yet)
    problems: list[str]
    unreadable: list[str] = field(default_factory=list)
    """Files that could not be read to their end (truncated, corrupt): data is missing."""


SENDER_TAKEOVER_S = 2.0
"""A robot id's poses from a new sender (session id) count once its kept sender has been
silent this long (a restarted agent), as the agents' PoseBook rule (2 x max_pose_age_s)."""


def sample_recording(paths: list[Path], robot_ids: list[str], period_s: float) -> RecordedSwarm:
    """Poses and n̂ of every robot on a grid of ``period_s``, from MCAP files merged by time.

    A robot id's first sender (the pose's session id) keeps it, as in every agent: poses for
    that id from another sender while the first is still heard are an impostor's (a second
    process with the robot's credentials) and are left out of the swarm's state, so they can
    neither fake a verdict nor spoil it; how many were left out is one of the problems."""
    logs = [read_log(p) for p in paths]
    problems = [f"{log.source}: {log.problem}" for log in logs if log.problem is not None]
    unreadable = list(problems)
    index = {rid: i for i, rid in enumerate(robot_ids)}
    count = len(robot_ids)
    pos = np.full((count, 2), np.nan)
    vel = np.zeros((count, 2))
    n_hat = np.zeros((count, 2))
    times: list[float] = []
    rows_p: list[FloatArray] = []
    rows_v: list[FloatArray] = []
    rows_n: list[FloatArray] = []
    next_t: float | None = None
    sender: dict[int, tuple[object, float]] = {}  # robot -> (kept session id, last heard)
    impostor_poses = [0] * count
    for message in merge_by_log_time(logs):
        i = index.get(message.robot_id or "")
        if i is None or message.topic not in ("pose", "telemetry"):
            continue
        try:
            doc = message.json()
        except ValueError:
            problems.append(f"undecodable {message.channel_topic} message")
            continue
        t = message.log_time_s
        if next_t is not None:
            while t >= next_t:
                times.append(next_t)
                rows_p.append(pos.copy())
                rows_v.append(np.hypot(vel[:, 0], vel[:, 1]))
                rows_n.append(n_hat.copy())
                next_t += period_s
        if message.topic == "pose":
            session = doc.get("session_id")
            kept = sender.get(i)
            if kept is not None and session != kept[0] and t - kept[1] < SENDER_TAKEOVER_S:
                impostor_poses[i] += 1
                continue
            sender[i] = (session, t)
            pos[i] = (doc["north_m"], doc["east_m"])
            vel[i] = (doc["vn_mps"], doc["ve_mps"])
            if next_t is None and not np.isnan(pos).any():
                next_t = t
        elif doc.get("n") is not None:
            n_hat[i] = doc["n"]
    problems.extend(
        f"{robot_ids[i]}: {n} poses from a second sender left out (the first sender of an id "
        "keeps it, as in every agent; a duplicate robot id, or an impostor with its "
        "credentials)"
        for i, n in enumerate(impostor_poses)
        if n
    )
    if not times:
        return RecordedSwarm(
            robot_ids,
            np.zeros(0),
            np.zeros((0, count, 2)),
            np.zeros((0, count)),
            np.zeros((0, count, 2)),
            [*problems, "no complete swarm state was recorded"],
            unreadable,
        )
    t0 = times[0]
    return RecordedSwarm(
        robot_ids,
        np.array(times) - t0,
        np.array(rows_p),
        np.array(rows_v),
        np.array(rows_n),
        problems,
        unreadable,
    )


RECORDING_SUMMARY = "recording.json"  # groundstation.recording.SUMMARY_NAME
GCS_EXIT_RECORDING_INCOMPLETE = 3  # groundstation.cli.EXIT_RECORDING_INCOMPLETE


def recording_incomplete(
    gcs_dir: Path, gcs_exit_code: int | None, swarm: RecordedSwarm
) -> list[str]:
    """Why the ground station's recording does not hold the whole run, or [] if it does.

    Three witnesses, any one enough, so a disk too full for one of them is still caught: the
    station's own summary (``recording.json``: what failed, and where), its exit code (3
    after a failed write; anything but 0 means it did not close the recording cleanly),
    and the MCAP files themselves (a file that cannot be read to its end is missing data).
    """
    problems: list[str] = []
    summary_path = gcs_dir / RECORDING_SUMMARY
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        problems.append(
            f"no recording summary from the ground station ({summary_path}: {type(exc).__name__})"
        )
    else:
        if not isinstance(summary, dict) or summary.get("complete") is not True:
            failure = summary.get("failure") if isinstance(summary, dict) else None
            reason = failure.get("reason") if isinstance(failure, dict) else None
            where = failure.get("file") if isinstance(failure, dict) else None
            problems.append(
                f"the ground station's recording stopped early"
                f"{f' in {where}' if where else ''}: {reason or 'no reason given'}"
            )
    if gcs_exit_code == GCS_EXIT_RECORDING_INCOMPLETE:
        problems.append("the ground station exited 3: its recording is incomplete")
    elif gcs_exit_code != 0:
        problems.append(
            f"the ground station exited {gcs_exit_code}: it did not close its recording cleanly"
        )
    problems.extend(f"unreadable to its end: {problem}" for problem in swarm.unreadable)
    return problems


def metrics_from_recording(
    scenario: Scenario, swarm: RecordedSwarm, field: ScalarField
) -> MissionMetrics:
    metrics = MetricsAccumulator.for_scenario(scenario, field.source_m)
    for t, positions, speeds in zip(
        swarm.times_s, swarm.positions_m, swarm.speeds_mps, strict=True
    ):
        metrics.add(float(t), positions, field.z(positions), speeds)
    return metrics.result()
