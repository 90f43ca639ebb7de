"""Re-execution of robots' black boxes from recorded files (``swarm replay --reexecute``).

The black-box channels of every file (``/<robot>/config`` once per run, ``/<robot>/tick``
every control step) are grouped per robot in log order and fed through onboard.reexecute,
which runs the deterministic core over the logged inputs and compares its setpoints with the
logged ones. A robot whose run restarted (a second config record) is re-executed per run.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from drivers.mcap_log.reader import LoggedMessage
from onboard.reexecute import Reexecution, ReexecutionError, reexecute


@dataclass
class _Run:
    config: dict[str, Any] | None
    ticks: list[dict[str, Any]]


@dataclass(frozen=True)
class RobotReexecution:
    robot_id: str
    result: Reexecution | None
    problem: str | None = None


def reexecute_blackboxes(messages: Iterable[LoggedMessage]) -> list[RobotReexecution]:
    """One result per robot run found in the black-box messages (already in log order)."""
    runs: dict[str, list[_Run]] = {}
    for message in messages:
        robot = message.robot_id or "?"
        try:
            document = message.json()
        except ValueError:
            continue
        if message.topic == "config":
            runs.setdefault(robot, []).append(_Run(document, []))
        elif message.topic == "tick":
            robot_runs = runs.setdefault(robot, [])
            if not robot_runs:
                robot_runs.append(_Run(None, []))
            robot_runs[-1].ticks.append(document)
    results = []
    for robot, robot_runs in sorted(runs.items()):
        for run in robot_runs:
            if run.config is None:
                results.append(
                    RobotReexecution(
                        robot,
                        None,
                        "ticks without a config record (the start of the black box is missing)",
                    )
                )
                continue
            try:
                results.append(RobotReexecution(robot, reexecute(robot, run.config, run.ticks)))
            except ReexecutionError as exc:
                results.append(RobotReexecution(robot, None, str(exc)))
    return results
