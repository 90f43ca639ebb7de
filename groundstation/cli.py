"""``swarm gcs``: watch and record the whole swarm; never command it.

    swarm gcs [--zenoh-config FILE | --attach RUN_DIR] [--swarm-id ID] [--out DIR]
              [--rrd FILE] [--no-tui] [--rerun/--no-rerun] [--max-file-mb MB] [--duration S]
              [--web [--web-port PORT] [--web-bind ADDRESS]] [--source N,E]

``--attach RUN_DIR`` joins a running ``swarm sitl`` mission as a second ground station: it
reads RUN_DIR/attach.yaml, which the run writes (its Zenoh session and the ground station's
credential from the run's PKI, the roster and the room's alarms), and records under
RUN_DIR/gcs-attached-<UTC time>/ unless ``--out`` says otherwise. Options given on the
command line win over the file's.

Listens to every key under the swarm id and to the agents' liveliness tokens, shows the
robots in the terminal (or prints a status line every few seconds with ``--no-tui``),
optionally in rerun (a viewer with ``--rerun``, a file with ``--rrd``, a browser with
``--web``: rerun's web viewer, read-only, groundstation.web_view), and records every
message to MCAP under DIR (default logs/gcs-<UTC time>/). SIGTERM and SIGINT stop it
cleanly: the queue is drained and the MCAP file closed with its index. A SIGKILL loses at
most the last second (the recording closes chunks on time as well as on size).

Exit codes: 0 after a clean stop, 2 for a bad configuration, a Zenoh session that cannot
be opened or a recording that cannot be created, 3 when the recording lost data (a write
failed: disk full, a file size limit); what was written before the failure stays readable and
DIR/recording.json says what was lost.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import math
import os
import signal
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import click
from pydantic import ValidationError

from drivers.mavlink.geodesy import GeodeticOrigin
from drivers.mcap_log.errors import McapLogError, StreamFailedError
from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.keys import validate_id
from groundstation.alarms import AlarmThresholds
from groundstation.foxglove_files import FOXGLOVE_DIR, FOXGLOVE_FILE_PREFIX
from groundstation.recording import DEFAULT_MAX_FILE_BYTES, GcsRecording
from groundstation.station import GroundStation, StationSettings
from groundstation.web_view import WebViewError, WebViewOptions, web_view_options
from onboard.arena import Arena
from onboard.config import ConfigError, format_validation_error, load_yaml_mapping
from onboard.output import OutputDirError, writable_directory

if TYPE_CHECKING:
    from groundstation.foxglove_view import FoxgloveView

EXIT_BAD_START = 2
EXIT_RECORDING_INCOMPLETE = 3


def load_zenoh_config(path: Path | None, swarm_id: str | None) -> ZenohConfig:
    """A bare ZenohConfig file, or any config with a ``zenoh:`` section (an agent's)."""
    document: dict[str, object] = {}
    if path is not None:
        loaded = load_yaml_mapping(path)
        section = loaded.get("zenoh", loaded)
        if not isinstance(section, dict):
            raise ConfigError(str(path), ["zenoh: must be a mapping"])
        document = dict(section)
    if swarm_id is not None:
        document["swarm_id"] = swarm_id
    try:
        return ZenohConfig.model_validate(document)
    except ValidationError as exc:
        raise ConfigError(
            str(path or "--swarm-id"), format_validation_error(exc, document)
        ) from exc


ATTACH_FILE = "attach.yaml"  # written by sim_hil.sitl.runner.write_attach_config


@dataclass(frozen=True)
class AttachedRun:
    """The options ``--attach RUN_DIR`` stands for, the command line's winning."""

    zenoh_config_path: Path
    robots: str | None
    min_separation_m: float | None
    fence_text: str | None
    out_dir: Path
    source_text: str | None = None


def resolve_attach(
    run_dir: Path,
    *,
    zenoh_config_path: Path | None = None,
    robots: str | None = None,
    min_separation_m: float | None = None,
    fence_text: str | None = None,
    out_dir: Path | None = None,
) -> AttachedRun:
    """RUN_DIR/attach.yaml (the Zenoh section is read by load_zenoh_config) with its
    ``station:`` defaults; ConfigError when the directory holds no attach file, the file is
    malformed, or --zenoh-config is given as well."""
    path = run_dir / ATTACH_FILE
    if zenoh_config_path is not None:
        raise ConfigError(str(path), ["--attach and --zenoh-config exclude each other"])
    if not path.is_file():
        raise ConfigError(str(path), ["no attach file: not a running `swarm sitl` directory"])
    station = load_yaml_mapping(path).get("station", {})
    if not isinstance(station, dict):
        raise ConfigError(str(path), ["station: must be a mapping"])
    listed = station.get("robots")
    if robots is None and isinstance(listed, list):
        robots = ",".join(str(r) for r in listed)
    separation = station.get("min_separation_m")
    if min_separation_m is None and isinstance(separation, (int, float)):
        min_separation_m = float(separation)
    fence = station.get("fence")
    if fence_text is None and isinstance(fence, str):
        fence_text = fence
    source = station.get("source")
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return AttachedRun(
        path,
        robots,
        min_separation_m,
        fence_text,
        out_dir or run_dir / f"gcs-attached-{stamp}",
        source if isinstance(source, str) else None,
    )


def default_out_dir() -> Path:
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    return Path("logs") / f"gcs-{stamp}"


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@contextlib.contextmanager
def stop_on_signals(station: GroundStation) -> Iterator[None]:
    """SIGTERM and SIGINT ask the station to stop; the previous handlers come back after."""

    def handle(signum: int, frame: FrameType | None) -> None:
        station.stop()

    previous = {sig: signal.signal(sig, handle) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def parse_fence(text: str) -> Arena:
    """'N,E N,E N,E ...' (metres, north and east) as a polygon; ValueError saying why not."""
    try:
        vertices = tuple(
            (float(n), float(e)) for n, e in (point.split(",") for point in text.split())
        )
    except ValueError:
        raise ValueError(f"{text!r} is not a list of N,E points") from None
    return Arena(vertices)


def parse_point(text: str) -> tuple[float, float]:
    """'N,E' in metres, as --source takes it."""
    try:
        north, east = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{text!r} is not N,E in metres") from None
    if not (math.isfinite(north) and math.isfinite(east)):
        raise ValueError(f"{text!r} is not a finite N,E")
    return north, east


def parse_origin(text: str) -> GeodeticOrigin:
    """'LAT,LON' in degrees, as --origin takes it."""
    try:
        latitude, longitude = (float(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"{text!r} is not LAT,LON in degrees") from None
    return GeodeticOrigin(latitude, longitude)  # refuses a pole or an out-of-range value


@click.command("gcs")
@click.option(
    "--zenoh-config",
    "zenoh_config_path",
    type=click.Path(path_type=Path),
    help="Zenoh settings (configs/zenoh/*.yaml, or an agent config's zenoh: section).",
)
@click.option(
    "--attach",
    "attach_dir",
    type=click.Path(path_type=Path, file_okay=False),
    help="Join the running `swarm sitl` mission in RUN_DIR (its attach.yaml).",
)
@click.option("--swarm-id", help="Override the swarm id of the Zenoh config.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path, file_okay=False),
    help="Directory for the MCAP recording [default: logs/gcs-<UTC time>].",
)
@click.option(
    "--rrd",
    "rrd_path",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Also save the rerun view to this .rrd file (works without a display).",
)
@click.option(
    "--robots",
    help="The swarm's robot ids, comma-separated: any other id is ignored, counted and not "
    "recorded [default: the secured network's roster; on an open network at most "
    "256 ids, first heard first kept].",
)
@click.option(
    "--foxglove",
    "serve_foxglove",
    is_flag=True,
    help="Serve the Foxglove view live over the Foxglove WebSocket protocol "
    "(Foxglove app: Open connection -> ws://HOST:PORT).",
)
@click.option(
    "--foxglove-port",
    type=click.IntRange(min=0, max=65535),
    default=8765,
    show_default=True,
    help="Port of the live Foxglove server (0: any free one, printed).",
)
@click.option(
    "--foxglove-host",
    default="127.0.0.1",
    show_default=True,
    help="Address the live Foxglove server binds to; forward it over SSH rather than "
    "binding to every interface.",
)
@click.option(
    "--origin",
    "origin_text",
    metavar="LAT,LON",
    help="Geodetic origin of the swarm frame [deg, WGS84]: the Foxglove view then places "
    "every robot on its Map panel (foxglove.LocationFix).",
)
@click.option(
    "--foxglove-mcap/--no-foxglove-mcap",
    "record_foxglove",
    default=True,
    show_default=True,
    help="Also record the Foxglove view (well-known schemas) as foxglove/foxglove_<time>.mcap "
    "in the output directory, for the Foxglove app.",
)
@click.option("--no-tui", is_flag=True, help="No live table: print a status line instead.")
@web_view_options(
    "Serve the live view to browsers (rerun's web viewer, read-only); the URL is printed."
)
@click.option(
    "--source",
    "source_text",
    metavar="N,E",
    help="Where the source is, when the operator knows it (swarm frame, metres): drawn on "
    "the rerun, web and Foxglove views. The robots never hear of it.",
)
@click.option(
    "--rerun/--no-rerun",
    "spawn_rerun",
    default=None,
    help="Open a rerun viewer [default: when a display is available].",
)
@click.option(
    "--max-file-mb",
    type=click.IntRange(min=1),
    default=512,
    show_default=True,
    help="Start a new MCAP file when the current one reaches this size.",
)
@click.option(
    "--duration",
    "duration_s",
    type=click.FloatRange(min=0, min_open=True),
    help="Stop after this many seconds.",
)
@click.option(
    "--silent-after-s",
    type=click.FloatRange(min=0, min_open=True),
    default=1.5,
    show_default=True,
    help="Alarm when nothing is heard from a robot for this long.",
)
@click.option(
    "--min-loop-rate-hz",
    type=click.FloatRange(min=0, min_open=True),
    help="Alarm when a robot's control loop runs slower than this "
    "[default: below 0.8 of the best rate that robot has sustained].",
)
@click.option(
    "--min-separation-m",
    type=click.FloatRange(min=0, min_open=True),
    help="Alarm when two robots come closer than this (centre to centre).",
)
@click.option(
    "--fence",
    "fence_text",
    metavar="'N,E N,E N,E ...'",
    help="Alarm when a robot is outside this polygon (the room, in the swarm frame, metres).",
)
def gcs_command(
    *,
    zenoh_config_path: Path | None,
    attach_dir: Path | None,
    swarm_id: str | None,
    out_dir: Path | None,
    rrd_path: Path | None,
    robots: str | None,
    serve_foxglove: bool,
    foxglove_port: int,
    foxglove_host: str,
    record_foxglove: bool,
    origin_text: str | None,
    no_tui: bool,
    serve_web: bool,
    web_port: int,
    web_bind: str,
    source_text: str | None,
    spawn_rerun: bool | None,
    max_file_mb: int,
    duration_s: float | None,
    silent_after_s: float,
    min_loop_rate_hz: float | None,
    min_separation_m: float | None,
    fence_text: str | None,
) -> None:
    """Monitor and record the swarm (never sends a command)."""
    if attach_dir is not None:
        try:
            attached = resolve_attach(
                attach_dir,
                zenoh_config_path=zenoh_config_path,
                robots=robots,
                min_separation_m=min_separation_m,
                fence_text=fence_text,
                out_dir=out_dir,
            )
        except ConfigError as exc:
            click.echo(f"swarm gcs: --attach: {exc}", err=True)
            sys.exit(EXIT_BAD_START)
        zenoh_config_path, robots, min_separation_m, fence_text, out_dir = (
            attached.zenoh_config_path,
            attached.robots,
            attached.min_separation_m,
            attached.fence_text,
            attached.out_dir,
        )
        source_text = source_text or attached.source_text
    try:
        zenoh_config = load_zenoh_config(zenoh_config_path, swarm_id)
    except ConfigError as exc:
        click.echo(f"swarm gcs: bad configuration: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    roster = zenoh_config.robot_roster()
    try:
        option = "--robots"
        if robots is not None:
            roster = tuple(validate_id(r.strip()) for r in robots.split(",") if r.strip())
        option = "--fence"
        fence = parse_fence(fence_text) if fence_text is not None else None
        option = "--origin"
        origin = parse_origin(origin_text) if origin_text is not None else None
        option = "--source"
        source_m = parse_point(source_text) if source_text is not None else None
        option = "--web-bind"
        web = WebViewOptions(bind=web_bind, port=web_port) if serve_web else None
    except (WireError, ValueError) as exc:
        click.echo(f"swarm gcs: {option}: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    if spawn_rerun is None:
        spawn_rerun = has_display()
    settings = StationSettings(
        swarm_id=zenoh_config.swarm_id,
        duration_s=duration_s,
        open_network=not zenoh_config.secured,
        roster=roster or None,
        thresholds=AlarmThresholds(
            silent_after_s=silent_after_s,
            min_loop_rate_hz=min_loop_rate_hz,
            min_separation_m=min_separation_m,
            fence=fence,
        ),
    )
    _record(
        zenoh_config,
        settings,
        out_dir or default_out_dir(),
        rrd_path=rrd_path,
        tui=not no_tui,
        spawn_rerun=spawn_rerun,
        max_file_bytes=max_file_mb * 1024 * 1024,
        foxglove=FoxgloveOptions(
            record=record_foxglove,
            serve=serve_foxglove,
            host=foxglove_host,
            port=foxglove_port,
            origin=origin,
        ),
        web=web,
        source_m=source_m,
    )


def _record(
    zenoh_config: ZenohConfig,
    settings: StationSettings,
    out_dir: Path,
    *,
    rrd_path: Path | None,
    tui: bool,
    spawn_rerun: bool,
    max_file_bytes: int,
    foxglove: FoxgloveOptions,
    web: WebViewOptions | None,
    source_m: tuple[float, float] | None,
) -> None:
    """Run the station into ``out_dir``; every failure to start or to record exits."""
    created = not out_dir.exists()
    try:
        writable_directory(out_dir)
    except OutputDirError as exc:
        click.echo(f"swarm gcs: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    try:
        recording = run_station(
            zenoh_config,
            settings,
            out_dir=out_dir,
            rrd_path=rrd_path,
            tui=tui,
            spawn_rerun=spawn_rerun,
            max_file_bytes=max_file_bytes,
            foxglove=foxglove,
            web=web,
            source_m=source_m,
        )
    except ZenohLinkError as exc:
        if created and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()  # a start that fails on the network leaves nothing behind
        click.echo(f"swarm gcs: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    except WebViewError as exc:
        click.echo(f"swarm gcs: --web: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    except (McapLogError, OSError) as exc:
        click.echo(f"swarm gcs: cannot record: {exc}", err=True)
        sys.exit(EXIT_BAD_START)
    if recording.failure is not None:
        report_incomplete(recording.failure, recording)
        sys.exit(EXIT_RECORDING_INCOMPLETE)


def _open_foxglove(
    stack: contextlib.ExitStack,
    options: FoxgloveOptions,
    out_dir: Path,
    settings: StationSettings,
    source_m: tuple[float, float] | None,
) -> FoxgloveView:
    """The Foxglove sinks (file and/or server) on ``stack``, and the view logging to them."""
    from groundstation.foxglove_view import FoxgloveView, foxglove_sinks

    path = None
    if options.record:
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        # A folder of its own: the typed recording's readers glob <out>/*.mcap.
        path = out_dir / FOXGLOVE_DIR / f"{FOXGLOVE_FILE_PREFIX}{stamp}.mcap"
    sinks = stack.enter_context(
        foxglove_sinks(path, options.serve, host=options.host, port=options.port)
    )
    if sinks.server is not None:
        # On stdout with the other status lines: a script (or swarm sitl) can read the port.
        print(f"gcs: foxglove live at ws://{options.host}:{sinks.port}", flush=True)
    return FoxgloveView(
        sinks.context,
        fence=settings.thresholds.fence,
        origin=options.origin,
        source_m=source_m,
        time_origin_s=sinks.opened_at_s,
    )


def report_incomplete(failure: StreamFailedError, recording: GcsRecording) -> None:
    """The last word of a recording that lost data, on stdout (the status log) and stderr."""
    summary = recording.summary_path or "not written (the disk refused it too)"
    text = (
        f"swarm gcs: RECORDING INCOMPLETE: {failure}; what was written before the failure "
        f"is readable; summary: {summary}"
    )
    click.echo(text)
    click.echo(text, err=True)


@dataclass(frozen=True)
class FoxgloveOptions:
    """The Foxglove view: recorded beside the MCAP (``record``), served live (``serve``)."""

    record: bool = False
    serve: bool = False
    host: str = "127.0.0.1"
    port: int = 8765
    origin: GeodeticOrigin | None = None  # None: no LocationFix


def run_station(
    zenoh_config: ZenohConfig,
    settings: StationSettings,
    *,
    out_dir: Path,
    rrd_path: Path | None,
    tui: bool,
    spawn_rerun: bool,
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
    foxglove: FoxgloveOptions | None = None,
    web: WebViewOptions | None = None,
    source_m: tuple[float, float] | None = None,
) -> GcsRecording:
    """Open the session, the recording and the views, run until stopped, close in order.

    Returns the (closed) recording: its ``failure`` says whether it lost data."""
    from drivers.zenoh_link.session import open_session
    from groundstation.rerun_view import SwarmRerunView, rerun_recording

    with contextlib.ExitStack() as stack:
        # The session first: a start that fails on the network leaves no empty recording.
        session = stack.enter_context(open_session(zenoh_config))
        recording = stack.enter_context(
            GcsRecording.open(out_dir, swarm_id=settings.swarm_id, max_file_bytes=max_file_bytes)
        )
        view = None
        if rrd_path is not None or spawn_rerun or web is not None:
            output = stack.enter_context(rerun_recording("swarm-gcs", rrd_path, spawn_rerun, web))
            view = SwarmRerunView(output.recording)
            view.log_room(settings.thresholds.fence, source_m)
            if output.web_url is not None:
                # On stdout with the other status lines: swarm sitl (or a script) reads it.
                print(f"gcs: web view at {output.web_url} (read-only)", flush=True)
        fox_view = None
        if foxglove is not None and (foxglove.record or foxglove.serve):
            fox_view = _open_foxglove(stack, foxglove, out_dir, settings, source_m)
        console = None
        if tui:
            from rich.console import Console

            console = Console(stderr=False)
        station = GroundStation(
            settings,
            session,
            recording,
            recording_name=str(recording.path),
            console=console,
            rerun_view=view,
            foxglove_view=fox_view,
            status_stream=sys.stdout,
        )
        stack.enter_context(stop_on_signals(station))
        station.run()
    return recording
