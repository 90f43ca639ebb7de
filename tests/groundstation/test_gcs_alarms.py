"""Alarm rules, checked on hand-worked cases (times on the ground station's clock)."""

from __future__ import annotations

import pytest

from groundstation.alarms import (
    AlarmKind,
    AlarmThresholds,
    autopilot_link_lost,
    low_loop_rate,
    robot_alarms,
    silent_robot,
    swarm_alarms,
)
from groundstation.robot_status import RobotStatus

THRESHOLDS = AlarmThresholds(
    silent_after_s=1.5, min_loop_rate_fraction=0.8, autopilot_link_timeout_s=2.0
)


def status(**values: object) -> RobotStatus:
    base: dict[str, object] = {"robot_id": "b1", "first_heard_s": 0.0, "last_heard_s": 10.0}
    base.update(values)
    return RobotStatus(**base)  # type: ignore[arg-type]


def test_robot_heard_1_4_s_ago_is_not_silent_but_1_6_s_is() -> None:
    robot = status(last_heard_s=10.0)
    assert silent_robot(robot, 11.4, THRESHOLDS) is None
    alarm = silent_robot(robot, 11.6, THRESHOLDS)
    assert alarm is not None
    assert alarm.kind is AlarmKind.SILENT
    assert "1.6 s" in alarm.detail


def test_dropped_liveliness_token_is_silent_at_once() -> None:
    robot = status(last_heard_s=10.0, alive=False)
    alarm = silent_robot(robot, 10.01, THRESHOLDS)
    assert alarm is not None
    assert alarm.detail == "liveliness token lost"


def test_robot_never_seen_with_a_token_is_judged_by_messages_only() -> None:
    assert silent_robot(status(alive=None), 10.5, THRESHOLDS) is None


def test_loop_rate_against_the_target_rate() -> None:
    # Target 50 Hz: the floor is 0.8 * 50 = 40 Hz.
    assert low_loop_rate(status(loop_rate_hz=40.0, target_loop_rate_hz=50.0), THRESHOLDS) is None
    alarm = low_loop_rate(status(loop_rate_hz=39.9, target_loop_rate_hz=50.0), THRESHOLDS)
    assert alarm is not None
    assert alarm.kind is AlarmKind.LOW_LOOP_RATE
    assert alarm.detail == "loop at 39.9 Hz of 50.0 Hz"


def test_the_operators_floor_overrides_the_target() -> None:
    floor = AlarmThresholds(min_loop_rate_hz=8.0)
    assert low_loop_rate(status(loop_rate_hz=8.0, target_loop_rate_hz=50.0), floor) is None
    alarm = low_loop_rate(status(loop_rate_hz=7.5, target_loop_rate_hz=50.0), floor)
    assert alarm is not None
    assert alarm.detail == "loop at 7.5 Hz, below 8.0 Hz"


def test_no_target_and_no_floor_raises_nothing() -> None:
    assert low_loop_rate(status(loop_rate_hz=0.5), THRESHOLDS) is None


def test_autopilot_heartbeat_age_grows_with_the_age_of_the_report() -> None:
    # Reported 1.5 s old at t = 10.0; at t = 10.4 it is 1.9 s old, at 10.6 s 2.1 s old.
    robot = status(autopilot_link_age_s=1.5, telemetry_heard_s=10.0)
    assert autopilot_link_lost(robot, 10.4, THRESHOLDS) is None
    alarm = autopilot_link_lost(robot, 10.6, THRESHOLDS)
    assert alarm is not None
    assert alarm.kind is AlarmKind.AUTOPILOT_LINK_LOST
    assert "2.1 s" in alarm.detail


def test_agent_reporting_link_down_raises_the_link_alarm() -> None:
    robot = status(autopilot_link_ok=False, autopilot_link_age_s=0.0, telemetry_heard_s=10.0)
    alarm = autopilot_link_lost(robot, 10.0, THRESHOLDS)
    assert alarm is not None
    assert alarm.detail == "agent reports link down"


def test_silent_robot_raises_only_the_silence_alarm() -> None:
    robot = status(
        last_heard_s=10.0,
        loop_rate_hz=1.0,
        target_loop_rate_hz=50.0,
        autopilot_link_ok=False,
    )
    assert [a.kind for a in robot_alarms(robot, 20.0, THRESHOLDS)] == [AlarmKind.SILENT]
    assert {a.kind for a in robot_alarms(robot, 10.5, THRESHOLDS)} == {
        AlarmKind.LOW_LOOP_RATE,
        AlarmKind.AUTOPILOT_LINK_LOST,
    }


def test_swarm_alarms_lists_every_robot() -> None:
    robots = [status(robot_id="b1"), status(robot_id="b2", last_heard_s=0.0)]
    alarms = swarm_alarms(robots, 10.5, THRESHOLDS)
    assert alarms["b1"] == ()
    assert [a.kind for a in alarms["b2"]] == [AlarmKind.SILENT]


@pytest.mark.parametrize(
    "values",
    [
        {"silent_after_s": 0.0},
        {"autopilot_link_timeout_s": -1.0},
        {"min_loop_rate_fraction": 1.5},
        {"min_loop_rate_hz": 0.0},
    ],
)
def test_thresholds_refuse_meaningless_values(values: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="must be"):
        AlarmThresholds(**values)  # type: ignore[arg-type]
