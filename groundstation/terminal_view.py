"""The ground station's live terminal view: one compact row per robot and a summary line.

Built for a swarm of 50 on an ordinary terminal: no borders between rows, one line per
robot, robots with alarms first (then by id, ``blimp2`` before ``blimp10``) and highlighted,
so a problem is at the top of the screen however many robots are fine. When the screen is
too short the healthy robots at the bottom are folded into one "... more" line, never the
alarmed ones. The summary line says how many robots are heard, alive and alarmed, and how
the ingest and the recording are doing.

``render_swarm`` is a pure function of snapshots, so it is tested without a terminal and
the live loop (rich.live.Live in groundstation.cli) only decides when to call it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rich import box
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from groundstation.alarms import Alarm, AlarmKind
from groundstation.robot_status import RobotStatus, natural_sort_key

MISSING = "-"
# Lines the view needs besides the robot rows: header, rule, "more", summary, bad, failure.
FIXED_LINES = 6


@dataclass(frozen=True)
class IngestSummary:
    """Figures for the summary line, taken from the ingest counters at render time."""

    messages_received: int = 0
    messages_recorded: int = 0
    bad_messages: int = 0
    message_rate_hz: float = 0.0
    queue_depth: int = 0
    recording: str | None = None
    last_bad: str | None = None
    last_record_failure: str | None = None


def _fmt(value: float | None, spec: str) -> str:
    return MISSING if value is None else format(value, spec)


def _armed_text(armed: bool | None) -> Text:
    if armed is None:
        return Text(MISSING)
    return Text("ARMED", style="bold yellow") if armed else Text("disarmed", style="dim")


def _row_style(alarms: Sequence[Alarm]) -> str:
    if any(alarm.kind is AlarmKind.SILENT for alarm in alarms):
        return "bold red reverse"
    return "bold red" if alarms else ""


def ordered_robots(
    statuses: Sequence[RobotStatus], alarms: Mapping[str, Sequence[Alarm]]
) -> list[RobotStatus]:
    """Robots with alarms first, then everyone else, each group in natural id order."""
    return sorted(
        statuses,
        key=lambda s: (not alarms.get(s.robot_id), natural_sort_key(s.robot_id)),
    )


def render_swarm(
    statuses: Sequence[RobotStatus],
    alarms: Mapping[str, Sequence[Alarm]],
    now_s: float,
    summary: IngestSummary,
    max_lines: int | None = None,
) -> RenderableType:
    """The whole view; ``max_lines`` is the terminal height (None: show every robot)."""
    robots = ordered_robots(statuses, alarms)
    shown = robots
    if max_lines is not None:
        room = max(1, max_lines - FIXED_LINES)
        alarmed = sum(1 for s in robots if alarms.get(s.robot_id))
        shown = robots[: max(room, alarmed)]
    table = Table(
        box=box.SIMPLE_HEAD,
        pad_edge=False,
        padding=(0, 1, 0, 0),
        show_edge=False,
        title=None,
        expand=False,
    )
    # The data columns keep their width (a truncated mode or z is misleading); only the
    # free-text warnings column gives way on a narrow terminal.
    for name, justify, width in (
        ("robot", "left", 6),
        ("mode", "left", 8),
        ("armed", "left", 8),
        ("link s", "right", 6),
        ("loop Hz", "right", 7),
        ("overruns", "right", 8),
        ("z", "right", 7),
        ("nbrs", "right", 4),
        ("speed m/s", "right", 9),
    ):
        table.add_column(name, justify=justify, no_wrap=True, min_width=width)  # type: ignore[arg-type]
    table.add_column("warnings", justify="left", no_wrap=True, overflow="ellipsis")
    for status in shown:
        robot_alarms = alarms.get(status.robot_id, ())
        notes = [f"{a.kind}: {a.detail}" for a in robot_alarms] + list(status.warnings)
        table.add_row(
            status.robot_id,
            status.mode or MISSING,
            _armed_text(status.armed),
            _fmt(status.link_age_s(now_s), ".1f"),
            _fmt(status.loop_rate_hz, ".1f"),
            MISSING if status.overruns is None else str(status.overruns),
            _fmt(status.z, ".4g"),
            str(len(status.neighbour_ids)),
            _fmt(status.speed_mps, ".2f"),
            "; ".join(notes),
            style=_row_style(robot_alarms),
        )
    parts: list[RenderableType] = [table]
    hidden = len(robots) - len(shown)
    if hidden:
        parts.append(Text(f"... and {hidden} more robots without alarms", style="dim"))
    parts.append(summary_line(robots, alarms, summary))
    if summary.last_bad:
        parts.append(Text(f"last bad message: {summary.last_bad}", style="red", no_wrap=True))
    if summary.last_record_failure:
        parts.append(Text(f"NOT RECORDING: {summary.last_record_failure}", style="bold red"))
    return Group(*parts)


def summary_line(
    statuses: Sequence[RobotStatus],
    alarms: Mapping[str, Sequence[Alarm]],
    summary: IngestSummary,
) -> Text:
    """``12 robots, 11 alive, 1 alarmed | 600 msg/s, 0 bad | recording ...``."""
    alive = sum(1 for s in statuses if s.alive is not False and not _silent(alarms, s))
    alarmed = sum(1 for s in statuses if alarms.get(s.robot_id))
    line = Text()
    line.append(f"{len(statuses)} robots, {alive} alive, ")
    line.append(f"{alarmed} alarmed", style="bold red" if alarmed else "green")
    line.append(
        f" | {summary.message_rate_hz:.0f} msg/s, {summary.messages_received} received, "
        f"{summary.messages_recorded} recorded, "
    )
    line.append(f"{summary.bad_messages} bad", style="bold red" if summary.bad_messages else "")
    if summary.queue_depth:
        line.append(f", {summary.queue_depth} queued")
    line.append(f" | recording {summary.recording}" if summary.recording else " | not recording")
    return line


def _silent(alarms: Mapping[str, Sequence[Alarm]], status: RobotStatus) -> bool:
    return any(a.kind is AlarmKind.SILENT for a in alarms.get(status.robot_id, ()))
