"""The ground station under a flood of invented ids, two senders for one id, refused poses."""

from __future__ import annotations

from drivers.zenoh_link.messages import PoseMessage, TelemetryMessage
from groundstation.alarms import AlarmKind, AlarmThresholds, robot_alarms
from groundstation.swarm_state import MAX_ROBOTS, SwarmState


def pose(robot_id: str, seq: int = 0, session_id: str | None = "s1") -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=0.0,
        wall_time_s=0.0,
        frame_id="swarm",
        north_m=0.0,
        east_m=0.0,
        vn_mps=0.0,
        ve_mps=0.0,
        session_id=session_id,
    )


def telemetry(robot_id: str, refusals: dict[str, int]) -> TelemetryMessage:
    return TelemetryMessage(
        robot_id=robot_id,
        seq=0,
        timestamp_s=0.0,
        wall_time_s=0.0,
        neighbour_ids=(),
        flags=(),
        loop_rate_hz=20.0,
        deadline_overruns=0,
        autopilot_link_state="ok",
        pose_refusals=refusals,
    )


def test_a_flood_of_new_ids_is_capped_and_the_real_robots_are_kept() -> None:
    state = SwarmState()
    for robot_id in ("r1", "r2"):
        state.apply(pose(robot_id), 0.0)
    for k in range(20_000):
        state.apply(pose(f"x{k}"), 0.001 * k)
        state.set_alive(f"x{k}", True, 0.001 * k)
    assert len(state) == MAX_ROBOTS
    assert state.ignored_ids == 2 * (20_000 - (MAX_ROBOTS - 2))
    assert {"r1", "r2"} <= {s.robot_id for s in state.snapshot(20.0)}


def test_with_a_roster_only_its_robots_are_kept() -> None:
    state = SwarmState(roster=("r1", "r2"))
    for robot_id in ("r1", "r9", "r2"):
        state.apply(pose(robot_id), 0.0)
    state.set_alive("r10", True, 0.0)
    assert sorted(s.robot_id for s in state.snapshot(0.0)) == ["r1", "r2"]
    assert state.ignored_ids == 2


def test_two_senders_for_one_id_raise_the_duplicate_alarm() -> None:
    state = SwarmState()
    thresholds = AlarmThresholds()
    for k in range(10):
        state.apply(pose("r1", k, session_id="first"), 0.1 * k)
    (status,) = state.snapshot(1.0)
    assert robot_alarms(status, 1.0, thresholds) == ()
    for k in range(10):
        state.apply(pose("r1", 10 + k, session_id="first"), 1.0 + 0.1 * k)
        state.apply(pose("r1", 10 + k, session_id="second"), 1.05 + 0.1 * k)
    (status,) = state.snapshot(2.0)
    assert [a.kind for a in robot_alarms(status, 2.0, thresholds)] == [AlarmKind.DUPLICATE_ID]


def test_a_restart_is_not_a_duplicate() -> None:
    state = SwarmState()
    state.apply(pose("r1", 500, session_id="before"), 0.0)
    state.apply(pose("r1", 0, session_id="after"), 3.0)  # a new interpreter, seconds later
    (status,) = state.snapshot(3.0)
    assert robot_alarms(status, 3.0, AlarmThresholds()) == ()


def test_an_agent_refusing_poses_raises_an_alarm_that_fades() -> None:
    state = SwarmState()
    thresholds = AlarmThresholds(refusals_memory_s=10.0)
    state.apply(telemetry("r1", {}), 0.0)
    state.apply(telemetry("r1", {"outside_arena": 40, "other_source": 2}), 1.0)
    (status,) = state.snapshot(1.0)
    (alarm,) = robot_alarms(status, 1.0, thresholds)
    assert alarm.kind == AlarmKind.POSES_REFUSED
    assert alarm.detail == "42 refused, most outside_arena"
    for t in (5.0, 11.4):  # heard, with no new refusals
        state.apply(telemetry("r1", {"outside_arena": 40, "other_source": 2}), t)
    (status,) = state.snapshot(11.5)
    assert robot_alarms(status, 11.5, thresholds) == ()
