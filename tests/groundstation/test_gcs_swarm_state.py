"""Decoded messages and liveliness changes folded into the robots' statuses."""

from __future__ import annotations

from drivers.zenoh_link.messages import EventMessage, PoseMessage, TelemetryMessage
from groundstation.swarm_state import SwarmState

HEADER = {"robot_id": "b1", "timestamp_s": 5.0, "wall_time_s": 1.7e9}


def test_pose_sets_position_velocity_and_trail() -> None:
    state = SwarmState()
    for seq, north in enumerate((1.0, 1.5)):
        state.apply(
            PoseMessage(
                seq=seq,
                frame_id="local_ned",
                north_m=north,
                east_m=2.0,
                vn_mps=0.3,
                ve_mps=0.4,
                **HEADER,
            ),
            received_s=10.0 + seq,
        )
    (robot,) = state.snapshot(11.0)
    assert robot.position_m == (1.5, 2.0)
    assert robot.speed_mps == 0.5
    assert list(robot.trail_m) == [(1.0, 2.0), (1.5, 2.0)]
    assert robot.messages_received == 2
    assert robot.last_heard_s == 11.0


def test_telemetry_sets_the_columns_of_the_view() -> None:
    state = SwarmState()
    state.apply(
        TelemetryMessage(
            seq=0,
            z_measured=0.2,
            z_filtered=0.19,
            q=(1.0, 0.0),
            n=(0.0, 1.0),
            neighbour_ids=("b2", "b3"),
            flags=("holding",),
            loop_rate_hz=49.5,
            deadline_overruns=3,
            autopilot_mode="VELOCITY",
            armed=True,
            autopilot_link_state="lost",
            autopilot_link_age_s=4.0,
            **HEADER,
        ),
        received_s=10.0,
    )
    (robot,) = state.snapshot(10.0)
    assert (robot.mode, robot.armed, robot.loop_rate_hz, robot.overruns) == (
        "VELOCITY",
        True,
        49.5,
        3,
    )
    assert robot.z == 0.19  # the filtered value the control law used
    assert robot.neighbour_ids == ("b2", "b3")
    assert robot.autopilot_link_ok is False
    assert robot.warnings == ("holding",)


def test_serious_events_are_shown_for_a_while_then_forgotten() -> None:
    state = SwarmState(event_memory_s=10.0)
    state.apply(
        EventMessage(seq=0, severity="warning", code="dark_sensor", text="no light", **HEADER),
        received_s=10.0,
    )
    state.apply(
        EventMessage(seq=1, severity="info", code="started", text="hello", **HEADER),
        received_s=10.0,
    )
    assert state.snapshot(19.0)[0].warnings == ("dark_sensor: no light",)
    assert state.snapshot(20.5)[0].warnings == ()


def test_liveliness_marks_robots_alive_and_gone() -> None:
    state = SwarmState()
    state.set_alive("b7", True, 3.0)
    (robot,) = state.snapshot(3.0)
    assert robot.alive is True
    assert robot.last_heard_s == 3.0
    state.set_alive("b7", False, 4.0)
    assert state.snapshot(4.0)[0].alive is False


def test_snapshot_is_a_copy_the_ingest_can_go_on_updating() -> None:
    state = SwarmState()
    state.apply(
        PoseMessage(seq=0, frame_id="f", north_m=0.0, east_m=0.0, vn_mps=0.0, ve_mps=0.0, **HEADER),
        received_s=1.0,
    )
    (before,) = state.snapshot(1.0)
    state.apply(
        PoseMessage(seq=1, frame_id="f", north_m=5.0, east_m=0.0, vn_mps=0.0, ve_mps=0.0, **HEADER),
        received_s=2.0,
    )
    assert before.position_m == (0.0, 0.0)
    assert len(before.trail_m) == 1


def test_target_loop_rate_is_the_best_sustained_median() -> None:
    state = SwarmState()

    def report(seq: int, rate_hz: float) -> None:
        state.apply(TelemetryMessage(seq=seq, loop_rate_hz=rate_hz, **HEADER), received_s=seq)

    # 19 reports: not yet a window of 20, so no target.
    for seq in range(19):
        report(seq, 20.0)
    assert state.snapshot(0.0)[0].target_loop_rate_hz is None
    # One fast report completes the window; the median stays 20 Hz.
    report(19, 35.0)
    assert state.snapshot(0.0)[0].target_loop_rate_hz == 20.0
    # The loop slows to 12 Hz: the target remembers the 20 Hz it sustained.
    for seq in range(20, 60):
        report(seq, 12.0)
    robot = state.snapshot(0.0)[0]
    assert robot.target_loop_rate_hz == 20.0
    assert robot.loop_rate_hz == 12.0
