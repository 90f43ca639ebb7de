"""``swarm sitl``: the whole swarm as real processes on 127.0.0.1, the project's main job.

    swarm sitl [SCENARIO.yaml] [--out DIR] [--duration S] [--headless] [--set key=value ...]

With no scenario it runs the default demo: four blimps find a lamp in a 4 m × 4 m room
(configs/scenarios/blimp_room.yaml of the checkout, found from any working folder).
Writes to DIR (default logs/<UTC time>-<scenario>/): the ground station's MCAP (gcs/), each
robot's black box (blackbox/), per-process logs (logs/), metrics.json with the keys of
``swarm sim`` computed from the recording, plot.png and swarm.rrd.

Secure by default: the run makes its own swarm CA (DIR/pki), every process joins the Zenoh
network with mutual TLS and per-robot access control; ``--insecure`` (or the scenario key
``process.security: none``) runs an open network instead, and says so.

Exit codes: 0 success, 1 criteria failed, 2 bad scenario or a failed start (a child that
could not start or died is named with its exit code and the tail of its log), 3 the
recording lost data (disk full, a write error): no verdict can be given from it; 130 (143)
interrupted by SIGINT, Ctrl-C (SIGTERM): metrics.json then holds the part that ran, verdict
"interrupted".
"""

from __future__ import annotations

import datetime as dt
import json
import os
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, NoReturn

import click
from rich.console import Console
from rich.live import Live
from rich.text import Text

from onboard.config import OFFBOARD_STRATEGIES
from onboard.extras import require_extras
from onboard.output import OutputDirError, writable_directory
from sim_hil.cli import (
    EXIT_BAD_INPUT,
    EXIT_CRITERIA_FAILED,
    EXIT_SUCCESS,
    SignalStop,
    interrupted_exit_code,
    load_or_exit,
)

if TYPE_CHECKING:
    from sim_hil.scenario import Scenario
    from sim_hil.sitl.runner import Progress, SitlResult

DEFAULT_SCENARIO = "blimp_room.yaml"


def default_scenario_path() -> Path:
    """configs/scenarios/blimp_room.yaml of the checkout this package runs from."""
    return Path(__file__).resolve().parents[2] / "configs" / "scenarios" / DEFAULT_SCENARIO


def refuse(message: str) -> NoReturn:
    """``error: message`` on stderr (one line for a path: soft-wrapped), exit 2."""
    Console(stderr=True).print(f"[red]error:[/red] {message}", soft_wrap=True)
    sys.exit(EXIT_BAD_INPUT)


def default_scenario_or_exit() -> Path:
    """The default scenario, or exit 2 saying where it lives: an installed wheel has no
    configs/ (the scenarios come with a checkout of the repository)."""
    path = default_scenario_path()
    if not path.is_file():
        refuse(
            f"no SCENARIO given, and the default ({DEFAULT_SCENARIO}) is not "
            f"here: this install has no {path.parent} (the shipped scenarios come with a "
            "checkout of the repository); pass a scenario file",
        )
    return path


def describe(progress: Progress) -> Text:
    parts = [f"t = {progress.elapsed_s:6.1f} s", f"robots alive {progress.alive}/{progress.robots}"]
    if progress.level_error is not None:
        parts.append(f"level-curve error {progress.level_error:.3f}")
    elif progress.center_distance_m is not None:
        parts.append(f"centre to source {progress.center_distance_m:.2f} m")
    else:
        parts.append("waiting for poses")
    if progress.web_url is not None:
        parts.append(f"web view {progress.web_url}")
    return Text("  ".join(parts))


def load_for_processes(path: Path, overrides: list[str]) -> Scenario:
    """The scenario, or exit 2: also for a strategy the robots' agents refuse (a baseline),
    said once here before any process starts, not by every agent. Also exit 2 without the
    station's modules: the ground station records Foxglove's MCAP, a run ends in a plot and
    an .rrd."""
    require_extras("sitl", "matplotlib", "scipy", "rerun", "foxglove")
    scenario = load_or_exit(path, overrides)
    refused = OFFBOARD_STRATEGIES.get(scenario.controller.strategy)
    if refused is not None:
        refuse(
            f"{path}: controller.strategy: {scenario.controller.strategy} "
            f"cannot run on the robots' agents: {refused}; run it with `swarm sim`",
        )
    return scenario


def scenario_for_run(
    scenario_path: Path | None, overrides: tuple[str, ...], *, insecure: bool, netlab: Path | None
) -> Scenario:
    """The scenario with the options' overrides, this process on its ground station's host;
    or exit 2."""
    path = scenario_path or default_scenario_or_exit()
    if insecure:
        overrides = (*overrides, "process.security=none")
    if netlab is not None:
        overrides = (*overrides, *netlab_overrides(netlab))
    scenario = load_for_processes(path, list(overrides))
    enter_ground_station_host(scenario)
    return scenario


def netlab_overrides(path: Path) -> list[str]:
    """The scenario keys that place a run on a lab's hosts (process.hosts, router mode),
    or exit 2 with what is wrong with the lab."""
    from sim_hil.netlab.lab import LabError, load_lab

    try:
        lab = load_lab(path / "lab.json" if path.is_dir() else path)
    except LabError as exc:
        refuse(f"--netlab {path}: {exc}")
    hosts = {
        "ground_station": lab.ground_station.model_dump(mode="json", include={"netns", "address"}),
        "robot_hosts": [
            host.model_dump(mode="json", include={"netns", "address"}) for host in lab.robot_hosts
        ],
    }
    return ["process.zenoh_mode=router", f"process.hosts={json.dumps(hosts)}"]


def enter_ground_station_host(scenario: Scenario) -> None:
    """With process.hosts, the runner is the ground station host's (it hosts the Zenoh
    router the robots reach over the network): start over inside that network namespace if
    this process is not there yet (``ip netns exec`` keeps the PID, so whoever started the
    run still holds it and its signals), or exit 2 if it cannot be entered."""
    hosts = scenario.process.hosts
    if hosts is None:
        return
    from sim_hil.netlab.lab import current_netns_is

    netns = hosts.ground_station.netns
    if current_netns_is(netns):
        return
    if os.geteuid() != 0:
        refuse(
            f"process.hosts: entering the ground station's network namespace "
            f"{netns} needs root (run with sudo, or inside it: ip netns exec {netns} swarm sitl "
            "...)",
        )
    if not Path("/run/netns", netns).exists():
        refuse(
            f"process.hosts.ground_station.netns: no network namespace "
            f"{netns} (make the lab first: swarm netlab up)",
        )
    argv = ["ip", "netns", "exec", netns, sys.executable, "-m", "onboard.cli", *sys.argv[1:]]
    try:
        os.execvp(argv[0], argv)  # noqa: S606 - argv is this command's own, into the namespace
    except OSError as exc:
        refuse(
            f"cannot enter the ground station's network namespace {netns}: {exc}",
        )


def say_what_runs(console: Console, scenario: Scenario, out: Path) -> None:
    """The first lines: what runs where, how the network is secured, what keeps robots safe."""
    console.print(f"swarm sitl: {scenario.name} ({scenario.swarm.count} robots) -> {out}")
    if scenario.process.security == "none":
        console.print(
            "[yellow]warning:[/yellow] security none: the swarm's Zenoh network is "
            "OPEN; any process on this machine can join it and steer the robots"
        )
    else:
        console.print(
            f"security: mutual TLS with a CA made for this run ({out / 'pki'}), "
            "per-robot access control"
        )
    hosts = scenario.process.hosts
    if hosts is not None:
        count = scenario.swarm.count
        placed: dict[str, list[str]] = {}
        for i in range(count):
            placed.setdefault(hosts.robot_host_of(i, count).netns, []).append(f"r{i + 1}")
        robots = "; ".join(f"{', '.join(ids)} on {netns}" for netns, ids in placed.items())
        console.print(
            f"hosts: the ground station and its Zenoh router on {hosts.ground_station.netns} "
            f"({hosts.ground_station.address}); {robots}"
        )
    safety = scenario.safety
    if not safety.filter:
        console.print(
            "[yellow]warning:[/yellow] safety filter off: nothing keeps the robots "
            "apart or inside the fence"
        )
    else:
        keep = (
            "no separation"
            if safety.min_separation_m is None
            else f"{safety.min_separation_m + safety.separation_buffer_m:g} m apart"
        )
        console.print(f"safety filter: {keep}, {safety.fence_margin_m:g} m inside the fence")


def exit_if_interrupted(
    console: Console, name: str, result: SitlResult, out: Path, signum: int | None
) -> None:
    """A run a signal stopped gets no verdict, whatever its part shows (criteria not met
    yet, a child the Ctrl-C reached too): say so, exit 128 + the signal's number."""
    if signum is None:
        return
    kept = "" if result.metrics is None else f"; the part that ran: {out / 'metrics.json'}"
    console.print(f"{name}: INTERRUPTED by {signal.Signals(signum).name}{kept}")
    sys.exit(interrupted_exit_code(signum))


@click.command("sitl")
@click.argument(
    "scenario_path", metavar="[SCENARIO.yaml]", required=False, type=click.Path(path_type=Path)
)
@click.option(
    "--out",
    type=click.Path(path_type=Path, file_okay=False),
    default=None,
    help="Output directory (default logs/<UTC time>-<scenario>/).",
)
@click.option("--duration", type=float, default=None, help="Run at most this long [s].")
@click.option("--headless", is_flag=True, help="No live display: one progress line a second.")
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a scenario key; the value is parsed as YAML. Repeatable.",
)
@click.option("--no-stop-at-goal", is_flag=True, help="Run the full duration even on success.")
# The ground station's web options (groundstation.web_view.web_view_options), written out
# here: the simulator may not import the ground station (pyproject's contracts).
@click.option(
    "--web",
    "serve_web",
    is_flag=True,
    help="The ground station serves the live view to browsers (read-only); the URL "
    "is printed with the progress line.",
)
@click.option(
    "--web-port",
    type=click.IntRange(min=0, max=65535),
    default=9090,
    show_default=True,
    help="The web view's port (0: any free one).",
)
@click.option(
    "--web-bind",
    default="127.0.0.1",
    show_default=True,
    metavar="ADDRESS",
    help="Address the web view listens on (see swarm gcs --web-bind).",
)
@click.option(
    "--insecure",
    is_flag=True,
    help="An open Zenoh network (no TLS, no access control): any local process can "
    "join and steer the swarm. Default: a CA for the run, mutual TLS, access rules.",
)
@click.option(
    "--netlab",
    "netlab",
    type=click.Path(path_type=Path, exists=True),
    default=None,
    metavar="DIR",
    help="Run across the hosts of a lab made by `swarm netlab up` (its state folder or its "
    "lab.json): the ground station and its Zenoh router in one network namespace, the robots "
    "spread over the others, over the lab's delayed and lossy network. Needs root.",
)
def sitl_command(
    *,
    scenario_path: Path | None,
    out: Path | None,
    duration: float | None,
    headless: bool,
    overrides: tuple[str, ...],
    no_stop_at_goal: bool,
    serve_web: bool,
    web_port: int,
    web_bind: str,
    insecure: bool,
    netlab: Path | None,
) -> None:
    """Run a scenario with real agent processes, SITL vehicles and the ground station."""
    scenario = scenario_for_run(scenario_path, overrides, insecure=insecure, netlab=netlab)
    if out is None:
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
        out = Path("logs") / f"{stamp}-{scenario.name}"
    console = Console(stderr=True)
    try:
        writable_directory(out)
    except OutputDirError as exc:
        console.print(f"[red]error:[/red] {exc}", soft_wrap=True)  # a path stays one line
        sys.exit(EXIT_BAD_INPUT)
    stop = SignalStop()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set_by(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    say_what_runs(console, scenario, out)
    from onboard.warmup import warm_up
    from sim_hil.sitl.runner import WebView, run_sitl  # the runner (numba...) only to run

    web = WebView(bind=web_bind, port=web_port) if serve_web else None

    # Once here, before any process starts: every agent and vehicle then loads the cache
    # instead of compiling the same code at once on the same cores, and a cold cache is said.
    warm_up(report=console.print)

    last_line = [0.0]

    if headless or not console.is_terminal:

        def show(progress: Progress) -> None:
            if progress.elapsed_s - last_line[0] >= 1.0:
                last_line[0] = progress.elapsed_s
                console.print(describe(progress), soft_wrap=True)  # a URL stays whole

        result = run_sitl(
            scenario,
            out,
            duration_s=duration,
            stop_at_goal=not no_stop_at_goal,
            on_progress=show,
            stop_event=stop,
            web=web,
            on_status=lambda line: console.print(line, soft_wrap=True),
        )
    else:
        with Live(Text("starting..."), console=console, refresh_per_second=4) as live:
            result = run_sitl(
                scenario,
                out,
                duration_s=duration,
                stop_at_goal=not no_stop_at_goal,
                on_progress=lambda p: live.update(describe(p)),
                stop_event=stop,
                on_status=lambda line: live.update(Text(line)),
                web=web,
            )
    exit_if_interrupted(console, scenario.name, result, out, stop.signum)
    if result.failure is not None:
        console.print(f"[red]error:[/red] {result.failure}")
        sys.exit(EXIT_BAD_INPUT)
    if result.metrics is None:
        console.print("[red]error:[/red] nothing was recorded")
        sys.exit(EXIT_BAD_INPUT)
    for problem in result.problems:
        console.print(f"[yellow]warning:[/yellow] {problem}")
    if result.security is not None:
        console.print(f"security: {result.security.summary()} (security.json)")
    m = result.metrics
    ttg = "n/a" if m.time_to_goal_s is None else f"{m.time_to_goal_s:.1f} s"
    mae = "" if m.level_curve_mae is None else f", level-curve MAE {m.level_curve_mae:.3f}"
    verdict = {
        "success": "success",
        "criteria_failed": "criteria FAILED",
        "recording_incomplete": "NO VERDICT: the recording is incomplete",
    }[m.verdict]
    console.print(
        f"{scenario.name}: {verdict} (stopped: {result.stopped_because}): time to "
        f"goal {ttg}, final centre distance {m.final_center_distance:.2f} m{mae} "
        f"-> {out}"
    )
    sys.exit(
        {
            "success": EXIT_SUCCESS,
            "criteria_failed": EXIT_CRITERIA_FAILED,
            "recording_incomplete": EXIT_RECORDING_INCOMPLETE,
        }[m.verdict]
    )


EXIT_RECORDING_INCOMPLETE = 3
