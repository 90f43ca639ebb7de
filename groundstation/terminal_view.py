"""The ground station's live terminal view: one compact row per robot and a summary line.

Built for a swarm of 50 on an ordinary terminal: no borders between rows, one line per
robot, robots with alarms first (then by id, ``blimp2`` before ``blimp10``) and highlighted,
so a problem is at the top of the screen however many robots are fine. When the screen is
too short the healthy robots at the bottom are folded into one "... more" line, never the
alarmed ones. Each row gives the robot's mission phase (``phase_of``), its position, the
distance to its nearest robot and its link, loop and field figures. The summary line says
how long the station has heard the swarm, how many robots are heard, alive, alarmed and in
each phase, and how the ingest and the recording are doing.

``render_swarm`` is a pure function of snapshots, so it is tested without a terminal and
the live loop (rich.live.Live in groundstation.cli) only decides when to call it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rich.console import RenderableType
from rich.control import strip_control_codes
from rich.text import Span, Text

from groundstation.alarms import Alarm, AlarmKind, bands_apart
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
    open_network: bool = False
    """The station's own network has no authentication (zenoh.security none or unset)."""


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


# (header, width, right-aligned). The data columns keep their width (a truncated mode or z
# would mislead); only the free-text warnings at the end give way on a narrow terminal.
COLUMNS = (
    ("phase", 7, False),
    ("n,e m", 11, True),
    ("near m", 6, True),
    ("mode", 10, False),
    ("armed", 8, False),
    ("link s", 6, True),
    ("loop Hz", 7, True),
    ("overruns", 8, True),
    ("z", 9, True),
    ("nbrs", 4, True),
    ("speed m/s", 9, True),
)
COLUMN_WIDTHS = {name: width for name, width, _ in COLUMNS}
ID_WIDTH_MAX = 24


def phase_of(status: RobotStatus) -> str:
    """The mission phase from the robot's telemetry flags (onboard/wiring.py):

    waiting (not in control yet: before the go), done (goal reached), holding (any other
    hold: no neighbours, no estimate, autopilot lost, fence breach, no own pose), seeking
    (moving under the strategy), or "-" before any telemetry."""
    flags = set(status.flags)
    if not flags and status.loop_rate_hz is None:
        return MISSING
    if "hold_autopilot_not_in_control" in flags:
        return "waiting"
    if "goal_reached" in flags:
        return "done"
    holds = {"no_neighbours", "no_estimate", "hold_no_own_pose", "hold_fence_breach"}
    if flags & holds or any(f.startswith("hold_autopilot") for f in flags):
        return "holding"
    return "seeking"


def nearest_robot_m(statuses: Sequence[RobotStatus]) -> dict[str, float]:
    """Each placed robot's distance to its nearest other placed robot (latest poses), among
    those whose altitude bands may overlap (a blimp passing over a ground robot is not near)."""
    # Every pair, at each refresh: plain tuples and math.hypot of the differences (what
    # math.dist computes, bit for bit) keep 100 robots' 4950 pairs to a few milliseconds.
    placed = [
        (s.robot_id, s.position_m, s.altitude_band_m) for s in statuses if s.position_m is not None
    ]
    nearest: dict[str, float] = {}
    for i, (a, (a_north, a_east), a_band) in enumerate(placed):
        for b, (b_north, b_east), b_band in placed[i + 1 :]:
            if bands_apart(a_band, b_band):
                continue
            gap = math.hypot(a_north - b_north, a_east - b_east)
            if gap < nearest.get(a, math.inf):
                nearest[a] = gap
            if gap < nearest.get(b, math.inf):
                nearest[b] = gap
    return nearest


def _position(status: RobotStatus) -> str:
    if status.position_m is None:
        return MISSING
    return f"{status.position_m[0]:.2f},{status.position_m[1]:.2f}"


def _cell(text: str, width: int, right: bool) -> str:
    if len(text) > width:
        text = text[: width - 1] + "…"
    return text.rjust(width) if right else text.ljust(width)


def render_swarm(
    statuses: Sequence[RobotStatus],
    alarms: Mapping[str, Sequence[Alarm]],
    now_s: float,
    summary: IngestSummary,
    *,
    max_lines: int | None = None,
    width: int | None = None,
) -> RenderableType:
    """The whole view for a terminal of ``max_lines`` x ``width`` (None: no limit).

    Fixed-width lines, not a rich Table: a Table measures every cell on every render, about
    0.2 s for 100 robots, time the ingest thread would lose to the GIL; lines cost ~1 ms.
    """
    robots = ordered_robots(statuses, alarms)
    shown = robots
    if max_lines is not None:
        room = max(1, max_lines - FIXED_LINES)
        alarmed = sum(1 for s in robots if alarms.get(s.robot_id))
        shown = robots[: max(room, alarmed)]
    id_width = min(ID_WIDTH_MAX, max([5, *(len(s.robot_id) for s in shown)]))
    header = _cell("robot", id_width, False) + "".join(
        " " + _cell(name, width, right) for name, width, right in COLUMNS
    )
    lines = [Text(header + "  warnings", style="bold"), Text("─" * (len(header) + 10))]
    nearest = nearest_robot_m(statuses)
    for status in shown:
        lines.append(
            _row(
                status,
                alarms.get(status.robot_id, ()),
                now_s,
                id_width,
                nearest.get(status.robot_id),
            )
        )
    hidden = len(robots) - len(shown)
    if hidden:
        lines.append(Text(f"... and {hidden} more robots without alarms", style="dim"))
    lines.append(summary_line(robots, alarms, summary, now_s=now_s))
    if summary.last_bad:
        lines.append(Text(f"last bad message: {summary.last_bad}", style="red"))
    if summary.last_record_failure:
        lines.append(Text(f"NOT RECORDING: {summary.last_record_failure}", style="bold red"))
    if width is not None:
        # One terminal line per robot whatever the width: long warnings are cut, not wrapped.
        for line in lines:
            line.truncate(width, overflow="ellipsis")
    view = Text("\n").join(lines)
    if width is not None:
        # Every line fits now, so rich's word wrapping (a third of a refresh's time) would
        # change nothing.
        view.no_wrap = True
    return view


def _row(
    status: RobotStatus,
    robot_alarms: Sequence[Alarm],
    now_s: float,
    id_width: int,
    nearest_m: float | None,
) -> Text:
    notes = [f"{a.kind}: {a.detail}" for a in robot_alarms] + list(status.warnings)
    silent = any(a.kind is AlarmKind.SILENT for a in robot_alarms)
    armed = _armed_text(status.armed)
    values = (
        MISSING if silent else phase_of(status),  # a silent robot's flags are stale
        _position(status),
        _fmt(nearest_m, ".2f"),
        status.mode or MISSING,
        armed.plain,
        _fmt(status.link_age_s(now_s), ".1f"),
        _fmt(status.loop_rate_hz, ".1f"),
        MISSING if status.overruns is None else str(status.overruns),
        _fmt(status.z, ".4g"),
        str(len(status.neighbour_ids)),
        _fmt(status.speed_mps, ".2f"),
    )
    # One string and one span for the armed cell's colour, not an append per cell: the
    # same Text, built at a fraction of the cost (100 rows at every refresh). rich strips
    # control codes (a mode string is the robot's to choose), so the span starts where the
    # stripped text before it ends.
    cells = [_cell(status.robot_id, id_width, False)]
    armed_start = 0
    for (name, width, right), value in zip(COLUMNS, values, strict=True):
        if name == "armed":
            armed_start = len(strip_control_codes("".join(cells))) + 1
        cells.append(" " + _cell(value, width, right))
    armed_end = armed_start + COLUMN_WIDTHS["armed"]
    spans = [Span(armed_start, armed_end, armed.style)] if armed.style else []
    return Text(
        "".join(cells) + "  " + "; ".join(notes), style=_row_style(robot_alarms), spans=spans
    )


def summary_line(
    statuses: Sequence[RobotStatus],
    alarms: Mapping[str, Sequence[Alarm]],
    summary: IngestSummary,
    *,
    now_s: float | None = None,
) -> Text:
    """``t 01:23 | 12 robots, 11 alive, 1 alarmed (11 seeking, 1 holding) | 600 msg/s, 0 bad
    | recording ...``; the time is since the first robot was heard."""
    alive = sum(1 for s in statuses if s.alive is not False and not _silent(alarms, s))
    alarmed = sum(1 for s in statuses if alarms.get(s.robot_id))
    line = Text()
    if now_s is not None and statuses:
        elapsed = max(0.0, now_s - min(s.first_heard_s for s in statuses))
        line.append(f"t {int(elapsed // 60):02d}:{int(elapsed % 60):02d} | ")
    line.append(f"{len(statuses)} robots, {alive} alive, ")
    line.append(f"{alarmed} alarmed", style="bold red" if alarmed else "green")
    phases: dict[str, int] = {}
    for status in statuses:
        if not _silent(alarms, status):
            phase = phase_of(status)
            phases[phase] = phases.get(phase, 0) + 1
    shown = [f"{n} {p}" for p, n in sorted(phases.items()) if p != MISSING]
    if shown:
        line.append(f" ({', '.join(shown)})")
    line.append(
        f" | {summary.message_rate_hz:.0f} msg/s, {summary.messages_received} received, "
        f"{summary.messages_recorded} recorded, "
    )
    line.append(f"{summary.bad_messages} bad", style="bold red" if summary.bad_messages else "")
    if summary.queue_depth:
        line.append(f", {summary.queue_depth} queued")
    line.append(f" | recording {summary.recording}" if summary.recording else " | not recording")
    if summary.open_network:
        line.append(" | OPEN NETWORK: anyone on it can pose as a robot", style="bold red")
    return line


def _silent(alarms: Mapping[str, Sequence[Alarm]], status: RobotStatus) -> bool:
    return any(a.kind is AlarmKind.SILENT for a in alarms.get(status.robot_id, ()))
