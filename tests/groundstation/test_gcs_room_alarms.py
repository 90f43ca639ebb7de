"""The ground station's alarms for a real room: close approach and fence breach."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from groundstation.alarms import Alarm, AlarmKind, AlarmThresholds, swarm_alarms
from groundstation.cli import parse_fence
from groundstation.robot_status import RobotStatus
from onboard.arena import Arena

ROOM = Arena.box((-2.0, 2.0), (-2.0, 2.0))


def robot(robot_id: str, north_m: float, east_m: float, heard_s: float = 10.0) -> RobotStatus:
    return RobotStatus(
        robot_id=robot_id,
        first_heard_s=0.0,
        last_heard_s=heard_s,
        alive=True,
        position_m=(north_m, east_m),
    )


def kinds(alarms: dict[str, tuple[Alarm, ...]]) -> dict[str, list[str]]:
    return {rid: [str(a.kind) for a in found] for rid, found in alarms.items()}


def test_a_close_pair_alarms_on_both_and_names_the_nearest() -> None:
    thresholds = AlarmThresholds(min_separation_m=0.7)
    statuses = [
        robot("b1", 0.0, 0.0),
        robot("b2", 0.5, 0.0),
        robot("b3", 0.0, 0.6),
        robot("b4", 1.8, 1.8),
    ]
    alarms = swarm_alarms(statuses, 10.0, thresholds)
    assert kinds(alarms) == {
        "b1": ["close approach"],
        "b2": ["close approach"],
        "b3": ["close approach"],
        "b4": [],
    }
    (b1,) = alarms["b1"]
    assert b1.detail == "0.50 m from b2 (minimum 0.70 m)"


def test_a_blimp_over_a_ground_robot_is_no_close_approach() -> None:
    """Only robots whose altitude bands (from their poses) overlap, or are unknown, count."""
    from dataclasses import replace

    blimp = replace(robot("b1", 0.0, 0.0), altitude_band_m=(0.8, 2.5))
    ground = replace(robot("g1", 0.1, 0.0), altitude_band_m=(0.0, 0.5))
    unknown = robot("g2", 0.0, 0.5)
    alarms = swarm_alarms([blimp, ground, unknown], 10.0, AlarmThresholds(min_separation_m=0.7))
    assert kinds(alarms) == {
        "b1": ["close approach"],
        "g1": ["close approach"],
        "g2": ["close approach"],
    }
    assert alarms["b1"][0].detail.endswith("from g2 (minimum 0.70 m)")  # not g1, under it
    assert alarms["g1"][0].detail.startswith("0.51 m from g2")


def test_a_silent_robot_is_not_counted_close_and_without_a_limit_nothing_is() -> None:
    statuses = [robot("b1", 0.0, 0.0), robot("b2", 0.1, 0.0, heard_s=0.0)]
    alarms = swarm_alarms(statuses, 10.0, AlarmThresholds(min_separation_m=0.7))
    assert kinds(alarms) == {"b1": [], "b2": ["silent"]}
    assert kinds(swarm_alarms(statuses[:1] * 2, 10.0, AlarmThresholds())) == {"b1": []}


def test_a_robot_outside_the_fence_is_a_breach() -> None:
    alarms = swarm_alarms(
        [robot("b1", 0.0, 0.0), robot("b2", 2.3, 0.0)], 10.0, AlarmThresholds(fence=ROOM)
    )
    assert kinds(alarms) == {"b1": [], "b2": ["fence breach"]}
    assert alarms["b2"][0].kind is AlarmKind.FENCE_BREACH


def test_the_fence_option_parses_and_bad_text_is_a_clear_exit_2() -> None:
    assert parse_fence("-2,-2 2,-2 2,2 -2,2").vertices == ROOM.vertices
    with pytest.raises(ValueError, match="not a list of N,E points"):
        parse_fence("1,2 3")
    from onboard.cli import main

    result = CliRunner().invoke(main, ["gcs", "--fence", "0,0 1,1", "--no-tui", "--no-rerun"])
    assert result.exit_code == 2
    assert "--fence" in result.output


def test_the_robots_own_safety_flags_alarm_and_say_what_is_wrong() -> None:
    boxed = robot("r1", 0.0, 0.0)
    boxed.flags = (
        "speed_limited",
        "safety_separation_active",
        "safety_infeasible",
        "safety_too_close",
    )
    unfiltered = robot("r2", 1.0, 1.0)
    unfiltered.flags = ("safety_filter_off",)
    working = robot("r3", -1.0, 1.0)
    working.flags = ("safety_separation_active", "safety_fence_active")  # it acts: no alarm
    alarms = swarm_alarms([boxed, unfiltered, working], 10.0, AlarmThresholds())
    assert kinds(alarms) == {"r1": ["safety filter"], "r2": ["safety filter"], "r3": []}
    assert alarms["r1"][0].detail == (
        "boxed in: no velocity keeps every distance; nearer than its separation to another robot"
    )
    assert alarms["r2"][0].detail == "flying without a safety filter"
