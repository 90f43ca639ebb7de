"""The terminal view: sorted, alarms first and highlighted, readable at 50 robots."""

from __future__ import annotations

from rich.console import Console

from groundstation.alarms import AlarmThresholds, swarm_alarms
from groundstation.robot_status import RobotStatus, natural_sort_key
from groundstation.terminal_view import IngestSummary, ordered_robots, render_swarm


def swarm(count: int, silent: set[int] = frozenset()) -> list[RobotStatus]:  # type: ignore[assignment]
    robots = []
    for i in range(1, count + 1):
        robots.append(
            RobotStatus(
                robot_id=f"blimp{i}",
                first_heard_s=0.0,
                last_heard_s=0.0 if i in silent else 99.9,
                mode="VELOCITY",
                armed=True,
                loop_rate_hz=50.0,
                overruns=0,
                z=0.0123,
                neighbour_ids=("blimp1", "blimp2"),
                velocity_mps=(0.3, 0.4),
            )
        )
    return robots


def render_text(robots: list[RobotStatus], height: int | None) -> str:
    alarms = swarm_alarms(robots, 100.0, AlarmThresholds())
    console = Console(width=140, record=True, force_terminal=False)
    summary = IngestSummary(message_rate_hz=2500)
    console.print(render_swarm(robots, alarms, 100.0, summary, max_lines=height, width=140))
    return console.export_text()


def test_ids_sort_naturally() -> None:
    ids = ["b10", "b2", "b1", "a3"]
    assert sorted(ids, key=natural_sort_key) == ["a3", "b1", "b2", "b10"]


def test_robots_with_alarms_come_first() -> None:
    robots = swarm(5, silent={4})
    alarms = swarm_alarms(robots, 100.0, AlarmThresholds())
    order = [r.robot_id for r in ordered_robots(robots, alarms)]
    assert order == ["blimp4", "blimp1", "blimp2", "blimp3", "blimp5"]


def test_fifty_robots_fit_one_line_each_with_a_summary() -> None:
    text = render_text(swarm(50, silent={17, 33}), height=None)
    lines = [line for line in text.splitlines() if line.strip()]
    robot_lines = [line for line in lines if line.lstrip().startswith("blimp")]
    assert len(robot_lines) == 50
    assert all(len(line) <= 140 for line in lines)
    # The silent robots head the table and the summary counts them.
    assert robot_lines[0].split()[0] == "blimp17"
    assert robot_lines[1].split()[0] == "blimp33"
    assert "silent: nothing heard for 100.0 s" in robot_lines[0]
    assert "50 robots, 48 alive, 2 alarmed" in lines[-1]
    # Every column is there: speed |(0.3, 0.4)| = 0.5 m/s, 2 neighbours, z 0.0123.
    assert "0.50" in robot_lines[2]
    assert "0.0123" in robot_lines[2]


def test_short_terminal_folds_healthy_robots_never_alarmed_ones() -> None:
    text = render_text(swarm(50, silent={40, 45}), height=16)
    robot_lines = [line for line in text.splitlines() if line.lstrip().startswith("blimp")]
    assert len(robot_lines) == 10
    assert {line.split()[0] for line in robot_lines[:2]} == {"blimp40", "blimp45"}
    assert "... and 40 more robots without alarms" in text


def test_an_open_network_is_shown_on_every_status_line() -> None:
    from groundstation.terminal_view import IngestSummary, summary_line

    assert "OPEN NETWORK" in summary_line([], {}, IngestSummary(open_network=True)).plain
    assert "OPEN NETWORK" not in summary_line([], {}, IngestSummary()).plain


def test_rows_give_phase_position_and_nearest_robot_and_the_summary_the_time() -> None:
    from groundstation.terminal_view import nearest_robot_m, phase_of

    robots = swarm(4)
    positions = [(0.0, 0.0), (0.3, 0.4), (2.0, 0.0), (-1.25, 1.5)]
    flags = [(), ("speed_limited",), ("no_neighbours",), ("hold_autopilot_not_in_control",)]
    for robot, position, flag in zip(robots, positions, flags, strict=True):
        robot.position_m, robot.flags = position, flag
    robots[1].first_heard_s = -42.0
    assert [phase_of(r) for r in robots] == ["seeking", "seeking", "holding", "waiting"]
    robots[0].flags = ("goal_reached",)
    assert phase_of(robots[0]) == "done"
    assert nearest_robot_m(robots)["blimp1"] == 0.5
    text = render_text(robots, height=None)
    row = next(line for line in text.splitlines() if line.startswith("blimp4"))
    assert "waiting" in row
    assert "-1.25,1.50" in row
    assert "1.90" in row  # blimp2 at (0.3, 0.4) is its nearest
    assert "t 02:22 | 4 robots" in text  # 100 s now, first heard at -42 s
    assert "(1 done, 1 holding, 1 seeking, 1 waiting)" in text
