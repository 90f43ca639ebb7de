"""``swarm replay``: look at recorded runs again.

    swarm replay FILE.mcap|FILE.tlog|RUN_DIR [...] [--summary] [--plot PNG] [--rrd FILE]
                 [--web [--web-port PORT] [--web-bind ADDRESS]]
                 [--republish [--speed X] [--swarm-id ID] [--zenoh-config FILE]]

``--web`` serves the run to browsers as ``swarm gcs --web`` serves a live swarm (rerun's web
viewer, read-only, with the run's timeline), until Ctrl-C or SIGTERM.

Several files (the ground station's parts, the robots' black boxes) are merged by time; a
directory stands for every .mcap and .tlog file under it (run_files.py). With no action
given, ``--summary`` is implied; the summary also lists the robots' MAVLink traffic logs
(.tlog: packets from and to the vehicle, duration), read with pymavlink. Damaged, truncated
or foreign files are named with what is wrong with them, and everything readable in them is
still used.

Exit codes: 0 when every file was read completely; 1 when some file was damaged, foreign
or partly undecodable (a .tlog with a torn last record too; the outputs were still produced
from what could be read); 2 when nothing usable was found or the options are wrong; 3 when
``--reexecute`` found a robot whose logged setpoints the core does not reproduce exactly (or
could not re-execute one).
"""

from __future__ import annotations

import datetime as dt
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import click
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from groundstation.replay.recording import FileReport, RecordingSet, describe
from groundstation.replay.run_files import TlogListing, list_tlogs, run_files
from groundstation.replay.summary import RunSummary, mission_metrics_beside, summarise
from groundstation.web_view import web_view_options

if TYPE_CHECKING:
    from groundstation.replay.rerun_export import Room

EXIT_OK, EXIT_DAMAGED, EXIT_UNUSABLE = 0, 1, 2
EXIT_DEVIATION = 3  # --reexecute: a robot's setpoints differ from the re-executed core's


def render_summary(summary: RunSummary, console: Console) -> None:
    """The summary as a few compact tables."""
    if summary.start_ns is not None:
        start = dt.datetime.fromtimestamp(summary.start_ns / 1e9, dt.UTC)
        console.print(
            f"[bold]{len(summary.robots)} robots[/] over {summary.duration_s:.1f} s, "
            f"from {start.isoformat(timespec='seconds')}: {', '.join(summary.robots)}"
        )
    topics = Table(title="messages per topic", title_justify="left", box=None)
    for column in ("topic", "messages", "swarm Hz", "per robot Hz", "lost (seq)", "restarts"):
        topics.add_column(column, justify="left" if column == "topic" else "right")
    for figures in summary.topics:
        topics.add_row(
            figures.topic,
            str(figures.messages),
            f"{figures.rate_hz:.1f}",
            f"{figures.robot_rate_min_hz:.1f}-{figures.robot_rate_max_hz:.1f}",
            str(figures.lost_by_seq),
            str(figures.restarts),
        )
    console.print(topics)
    if summary.gaps:
        gaps = Table(title=f"gaps ({len(summary.gaps)})", title_justify="left", box=None)
        for column in ("robot", "topic", "at s", "length s"):
            gaps.add_column(column)
        for gap in summary.gaps[:30]:
            gaps.add_row(gap.robot_id, gap.topic, f"{gap.start_s:.1f}", f"{gap.length_s:.2f}")
        console.print(gaps)
        if len(summary.gaps) > 30:
            console.print(f"... and {len(summary.gaps) - 30} more gaps")
    else:
        console.print("no gaps")
    mission = summary.mission
    if mission.centre_end_m is not None and mission.centre_start_m is not None:
        console.print(
            "swarm centre (north, east) m: "
            f"({mission.centre_start_m[0]:.2f}, {mission.centre_start_m[1]:.2f}) -> "
            f"({mission.centre_end_m[0]:.2f}, {mission.centre_end_m[1]:.2f}), "
            f"travelled {mission.centre_travel_m:.2f} m; max speed {mission.max_speed_mps:.2f} m/s"
        )
    if mission.z_first_last:
        console.print(
            "z first -> last: "
            + ", ".join(f"{r} {a:.4g}->{b:.4g}" for r, (a, b) in mission.z_first_last.items())
        )
    if summary.mission_metrics:
        console.print(
            "[bold]mission metrics[/]: "
            + escape(", ".join(f"{k}={_figure(v)}" for k, v in summary.mission_metrics.items()))
        )
    for name, values in summary.metadata.items():
        line = f"metadata {name}: " + ", ".join(f"{k}={v}" for k, v in values.items())
        console.print(escape(line))


def render_tlogs(listings: list[TlogListing], console: Console) -> None:
    """The MAVLink traffic logs, one row each (their problems go to report_tlogs)."""
    table = Table(title=f"MAVLink logs ({len(listings)} .tlog)", title_justify="left", box=None)
    for column in ("robot", "packets in", "packets out", "duration s", "start UTC"):
        table.add_column(column, justify="left" if column == "robot" else "right")
    table.add_column("file", overflow="fold")  # the name is the one thing to copy: never cut
    for listing in listings:
        summary = listing.summary
        start = (
            "-"
            if summary.first_time_s is None
            else dt.datetime.fromtimestamp(summary.first_time_s, dt.UTC).strftime("%H:%M:%S")
        )
        table.add_row(
            escape(listing.robot_id or "?"),
            str(summary.received),
            str(summary.sent),
            f"{summary.duration_s:.1f}",
            start,
            escape(Path(summary.path).name),
        )
    console.print(table)


def report_tlogs(listings: list[TlogListing]) -> bool:
    """One warning per .tlog that could not be read to its end; True if all were."""
    for listing in listings:
        if not listing.summary.complete:
            click.echo(
                f"warning: {listing.summary.path}: {listing.summary.packets} packets "
                f"read; PROBLEM: {listing.summary.problem}",
                err=True,
            )
    return all(listing.summary.complete for listing in listings)


def _figure(value: object) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def report_files(reports: list[FileReport]) -> bool:
    """Print one line per incomplete file on stderr; True if every file was read completely."""
    complete = True
    for report in reports:
        if not report.complete:
            complete = False
            click.echo(f"warning: {describe(report)}", err=True)
    return complete


@click.command("replay")
@click.argument("paths", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--summary", "show_summary", is_flag=True, help="Print the run's summary.")
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Write the trajectory plot (PNG).",
)
@click.option(
    "--scenario",
    "scenario_path",
    type=click.Path(path_type=Path, dir_okay=False, exists=True),
    help="The run's scenario, for --plot's field, source and room [default: the "
    "scenario.yaml swarm sitl wrote beside the recording, if any].",
)
@click.option(
    "--rrd",
    "rrd_path",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Export to a rerun .rrd file.",
)
@web_view_options(
    "Serve the run to browsers (rerun's web viewer, read-only) until Ctrl-C; the URL is printed."
)
@click.option("--republish", is_flag=True, help="Publish the run on Zenoh again.")
@click.option(
    "--speed",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Republish this many times faster than recorded.",
)
@click.option(
    "--swarm-id",
    default=None,
    help="Swarm id to republish on [default: replay]; never a live swarm's.",
)
@click.option(
    "--zenoh-config",
    "zenoh_config_path",
    type=click.Path(path_type=Path),
    help="Zenoh settings for --republish (as for swarm gcs).",
)
@click.option(
    "--reexecute",
    is_flag=True,
    help="Feed each robot's black-box inputs through the core and compare the setpoints.",
)
@click.option(
    "--gap-threshold-s",
    type=click.FloatRange(min=0, min_open=True),
    default=1.0,
    show_default=True,
    help="Report silences longer than this per robot and topic.",
)
def replay_command(
    *,
    paths: tuple[Path, ...],
    show_summary: bool,
    plot_path: Path | None,
    scenario_path: Path | None,
    rrd_path: Path | None,
    serve_web: bool,
    web_port: int,
    web_bind: str,
    republish: bool,
    speed: float,
    swarm_id: str | None,
    zenoh_config_path: Path | None,
    reexecute: bool,
    gap_threshold_s: float,
) -> None:
    """Summarise, plot, export, re-publish or re-execute recorded MCAP files.

    PATHS are MCAP files, the robots' MAVLink logs (.tlog: listed with the summary) or a
    run's directory (every .mcap and .tlog under it).
    """
    actions = bool(plot_path or rrd_path or republish or reexecute or serve_web)
    show_summary = show_summary or not actions
    run = run_files(paths)
    for directory in run.empty_directories:
        click.echo(f"warning: {directory}: no .mcap or .tlog file in it", err=True)
    tlogs = list_tlogs(run.tlogs) if show_summary else []
    tlogs_complete = report_tlogs(tlogs)
    files = run.mcap
    if not files:
        if tlogs and not actions:
            render_tlogs(tlogs, Console(highlight=False))
            sys.exit(EXIT_OK if tlogs_complete else EXIT_DAMAGED)
        click.echo("error: no MCAP recording in " + ", ".join(map(str, paths)), err=True)
        sys.exit(EXIT_UNUSABLE)
    # Every action is one pass over the files (RecordingSet streams, so a long run never has
    # to fit in memory); the summary pass comes first, because it also finds what is wrong
    # with the files and whether anything in them is usable.
    recordings = RecordingSet(files)
    summary = summarise(recordings.records(), gap_threshold_s=gap_threshold_s)
    beside = mission_metrics_beside(files)
    summary = replace(
        summary,
        files=tuple(recordings.files),
        metadata=recordings.metadata,
        mission_metrics=beside[1] if beside else recordings.metadata.get("mission_metrics"),
    )
    complete = report_files(recordings.files) and tlogs_complete
    if summary.start_ns is None and not reexecute:  # a black box may hold only ticks
        if tlogs:
            render_tlogs(tlogs, Console(highlight=False))
        click.echo("error: no usable message in " + ", ".join(map(str, files)), err=True)
        sys.exit(EXIT_UNUSABLE)
    if show_summary:
        if beside is not None:
            click.echo(f"mission metrics from {beside[0]}")
        render_summary(summary, Console(highlight=False))
        if tlogs:
            render_tlogs(tlogs, Console(highlight=False))
    if not _act(
        recordings,
        summary,
        files,
        scenario_path or find_scenario(paths),
        plot_path=plot_path,
        rrd_path=rrd_path,
        republish=(speed, swarm_id, zenoh_config_path) if republish else None,
        reexecute=reexecute,
        web=(web_bind, web_port) if serve_web else None,
    ):
        sys.exit(EXIT_DEVIATION)
    sys.exit(EXIT_OK if complete else EXIT_DAMAGED)


def _act(
    recordings: RecordingSet,
    summary: RunSummary,
    files: tuple[Path, ...],
    scenario_path: Path | None,
    *,
    plot_path: Path | None,
    rrd_path: Path | None,
    republish: tuple[float, str | None, Path | None] | None,
    reexecute: bool,
    web: tuple[str, int] | None,
) -> bool:
    """The actions asked for, in order; False when --reexecute found a deviation."""
    if plot_path is not None:
        _plot(plot_path, recordings, files, scenario_path)
    if rrd_path is not None:
        from groundstation.replay.rerun_export import export_rrd

        frames = export_rrd(rrd_path, recordings.records(), room=_room(scenario_path))
        click.echo(f"wrote {rrd_path} ({frames} frames)")
    if republish is not None:
        messages = sum(topic.messages for topic in summary.topics)
        _republish(recordings, messages, *republish)
    if reexecute and not _reexecute(recordings):
        return False
    if web is not None:
        _serve_web(recordings, *web, scenario_path)
    return True


def _serve_web(recordings: RecordingSet, bind: str, port: int, scenario_path: Path | None) -> None:
    """The run in the web view until Ctrl-C or SIGTERM."""
    from groundstation.replay.rerun_export import serve_web
    from groundstation.web_view import WebViewError, WebViewOptions

    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def on_url(url: str, frames: int) -> None:
        click.echo(f"replay: web view at {url} (read-only, {frames} frames); Ctrl-C stops")

    try:
        options = WebViewOptions(bind=bind, port=port)
        serve_web(recordings.records(), options, stop, on_url, room=_room(scenario_path))
    except (WebViewError, ValueError) as exc:
        click.echo(f"error: --web: {exc}", err=True)
        sys.exit(EXIT_UNUSABLE)


def _room(scenario_path: Path | None) -> Room | None:
    """The fence, the source and the alarm thresholds of the run's scenario, if readable."""
    if scenario_path is None:
        return None
    from groundstation.alarms import AlarmThresholds
    from groundstation.replay.rerun_export import Room
    from sim_hil.fields import make_field
    from sim_hil.scenario import load_scenario

    try:
        scenario = load_scenario(scenario_path, [])
    except Exception as exc:  # a damaged file must not cost the view: draw it without
        click.echo(
            f"warning: {scenario_path}: not a scenario ({exc}); no fence or source", err=True
        )
        return None
    fence = scenario.arena.arena() if scenario.arena is not None else None
    north, east = make_field(scenario.field).source_m
    return Room(
        fence=fence,
        source_m=(float(north), float(east)),
        thresholds=AlarmThresholds(min_separation_m=scenario.safety.min_separation_m, fence=fence),
    )


def _reexecute(recordings: RecordingSet) -> bool:
    """Print each robot's largest setpoint deviation; True when every one is exactly zero."""
    from groundstation.replay.reexecution import reexecute_blackboxes

    results = reexecute_blackboxes(recordings.blackbox())
    if not results:
        click.echo(
            "re-execution: no black-box ticks in these files (pass the robots' blackbox-*.mcap)",
            err=True,
        )
        return False
    exact = True
    worst = 0.0
    for item in results:
        if item.result is None:
            exact = False
            click.echo(f"re-execution {item.robot_id}: not possible: {item.problem}", err=True)
            continue
        r = item.result
        worst = max(worst, r.max_setpoint_deviation_mps)
        exact &= r.exact
        where = (
            "" if r.first_deviation_t_s is None else f", first at t = {r.first_deviation_t_s:.3f} s"
        )
        click.echo(
            f"re-execution {r.robot_id}: {r.ticks} ticks, largest setpoint deviation "
            f"{r.max_setpoint_deviation_mps:.3g} m/s{where}"
        )
    click.echo(
        f"re-execution: largest deviation over all robots {worst:.3g} m/s"
        + (" (exact)" if exact else "")
    )
    return exact


SCENARIO_FILE = "scenario.yaml"  # what swarm sitl writes into its run directory


def find_scenario(paths: tuple[Path, ...]) -> Path | None:
    """The run's scenario.yaml: in a directory given, or beside a file given, or one level
    up (a run's gcs/ and blackbox/ folders)."""
    for path in paths:
        folder = path if path.is_dir() else path.parent
        for candidate in (folder / SCENARIO_FILE, folder.parent / SCENARIO_FILE):
            if candidate.is_file():
                return candidate
    return None


def _plot(
    plot_path: Path, recordings: RecordingSet, files: tuple[Path, ...], scenario_path: Path | None
) -> None:
    from groundstation.replay.plot import NothingToPlotError, plot_recording

    scenario = None
    if scenario_path is not None:
        from sim_hil.scenario import load_scenario

        try:
            scenario = load_scenario(scenario_path, [])
        except Exception as exc:  # a damaged file must not cost the plot: draw it without
            click.echo(
                f"warning: {scenario_path}: not a scenario ({exc}); plotting the "
                "trajectories without the field",
                err=True,
            )
    try:
        robots = plot_recording(
            plot_path,
            recordings.records(),
            recordings.metadata,
            title=_title(files),
            scenario=scenario,
        )
    except NothingToPlotError as exc:
        click.echo(f"warning: no plot: {exc}", err=True)
        return
    what = f", field and room of {scenario_path}" if scenario is not None else ""
    click.echo(f"wrote {plot_path} ({len(robots)} robots{what})")


def _title(files: tuple[Path, ...]) -> str:
    """The run's directory and how many files: file names alone would not fit a title."""
    first = files[0].resolve()
    run = (
        first.parent.parent.name if first.parent.name in {"gcs", "blackbox"} else first.parent.name
    )
    return f"{run} ({len(files)} file{'s' if len(files) > 1 else ''})"


def _republish(
    recordings: RecordingSet,
    messages: int,
    speed: float,
    swarm_id: str | None,
    zenoh_config_path: Path | None,
) -> None:
    from drivers.zenoh_link.errors import ZenohLinkError
    from drivers.zenoh_link.session import open_session
    from groundstation.cli import load_zenoh_config
    from groundstation.replay.republish import DEFAULT_REPLAY_SWARM_ID, Republisher
    from onboard.config import ConfigError

    try:
        config = load_zenoh_config(zenoh_config_path, swarm_id or DEFAULT_REPLAY_SWARM_ID)
    except ConfigError as exc:
        click.echo(f"error: bad configuration: {exc}", err=True)
        sys.exit(EXIT_UNUSABLE)
    try:
        with open_session(config) as session:
            republisher = Republisher(session, config.swarm_id, speed)
            click.echo(
                f"republishing {messages} messages on swarm {config.swarm_id!r} at {speed:g}x",
                err=True,
            )
            try:
                result = republisher.run(recordings.records())
            except KeyboardInterrupt:
                republisher.stop()
                raise
    except ZenohLinkError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(EXIT_UNUSABLE)
    click.echo(
        f"republished {result.messages} messages in {result.duration_s:.1f} s "
        f"(at most {result.max_lateness_s * 1e3:.1f} ms late)"
    )
