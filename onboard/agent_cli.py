"""``swarm agent --config ROBOT.yaml``: run one robot's agent until stopped.

With ``start.trigger: flag`` the agent takes control only when started with ``--go`` (the
ground crew's explicit go on the command line); without it, or with --go under any other
trigger, it exits 2 before opening anything. With ``start.trigger: signal`` it runs and
waits for SIGUSR1, the crew's go sent to the running agent (every robot's at once). On
SIGTERM, SIGINT, --duration or an exception in the loop it hands the vehicle back
(Agent.shutdown: hold, then the profile's hold mode or the Blimp's RC override released)
before exiting.

Exit codes: 0 after a clean stop (SIGINT, SIGTERM or --duration), 2 for a bad config, 3 when
the agent cannot start (no vehicle heartbeat, no sensor, Zenoh unreachable), with one
message that says which part failed and why.

``--config`` given several times hosts several robots' agents in this one process (SITL and
tests only: ``process.agents_per_process`` of ``swarm sitl``). Each is the same agent a robot
runs, on its own thread, with its own Agent, MAVLink driver, Zenoh session and credentials,
black box and simulated light sensor; only the interpreter, the compiled core and Zenoh's
runtime threads are shared, which is what makes a hundred robots fit on one machine. Every
config must use the simulated light sensor (a real robot carries one sensor and runs one
agent). The signals reach all of them; one agent that fails stops the others (exit 3).
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import click

from onboard.config import ConfigError

if TYPE_CHECKING:
    from onboard.agent import LoopStats
    from onboard.agent_config import AgentConfig

EXIT_BAD_CONFIG, EXIT_START_FAILED = 2, 3


@click.command("agent")
@click.option(
    "--config",
    "config_paths",
    required=True,
    multiple=True,
    type=click.Path(path_type=Path),
    help="The robot's agent config (YAML). Repeat it to host several simulated robots' "
    "agents in this process (SITL only).",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a config key; the value is parsed as YAML. Repeatable.",
)
@click.option("--duration", type=float, default=None, help="Stop after this many seconds.")
@click.option(
    "--go",
    is_flag=True,
    help="The crew's go for start.trigger: flag (required with it, refused without).",
)
@click.option(
    "--log-level",
    default="INFO",
    show_default=True,
    type=click.Choice(["DEBUG", "INFO", "WARNING", "ERROR"]),
)
def agent_command(
    config_paths: tuple[Path, ...],
    overrides: tuple[str, ...],
    duration: float | None,
    go: bool,
    log_level: str,
) -> None:
    """Run the onboard agent of one robot."""
    hosted = len(config_paths) > 1
    # Hosted agents share one log: each line says whose it is (the agent's thread is named
    # after its robot).
    robot_field = "%(threadName)s " if hosted else ""
    logging.basicConfig(
        level=log_level, format=f"%(asctime)s {robot_field}%(name)s %(levelname)s %(message)s"
    )
    configs = [_load_config(path, overrides, go) for path in config_paths]
    if hosted:
        _refuse_unless_hostable(configs)

    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        logging.getLogger("onboard.agent").info("signal %d: stopping", signum)
        stop.set()

    crew_go = threading.Event()
    trigger = configs[0].start.trigger

    def on_go(_signum: int, _frame: FrameType | None) -> None:
        if trigger != "signal":
            logging.getLogger("onboard.agent").warning(
                "SIGUSR1 ignored: it is the go of start.trigger signal, and this config's "
                "trigger is %s",
                trigger,
            )
            return
        logging.getLogger("onboard.agent").info("SIGUSR1: the crew's go")
        crew_go.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, on_go)
    from onboard.warmup import ONBOARD_UNITS, warm_up

    # Compiled before anything is opened, and said in the log when the cache is cold: the
    # first tick then runs at the control rate, not after seconds of compiling.
    warm_up(ONBOARD_UNITS, report=logging.getLogger("onboard.warmup").info)
    if not hosted:
        outcome = _run_one(configs[0], stop, crew_go, duration)
    else:
        outcome = _run_hosted(configs, stop, crew_go, duration)
    if any(isinstance(result, str) for result in outcome.values()):
        sys.exit(EXIT_START_FAILED)
    # The process leaves without the interpreter's slow teardown: see onboard.cli.run.


def _load_config(path: Path, overrides: tuple[str, ...], go: bool) -> AgentConfig:
    from onboard.agent_config import load_agent_config

    try:
        config = load_agent_config(path, list(overrides))
    except ConfigError as exc:
        click.echo(f"error: bad agent config {exc.source}:", err=True)
        for problem in exc.problems:
            click.echo(f"  {problem}", err=True)
        sys.exit(EXIT_BAD_CONFIG)
    if go != (config.start.trigger == "flag"):
        # The go and the trigger must agree: a --go that a config ignores, or a flag-trigger
        # agent started without one (e.g. by a service), would hide whose go started it.
        click.echo(
            f"error: --go {'given' if go else 'missing'}: it is the go of "
            f"start.trigger flag, and this config's trigger is {config.start.trigger}",
            err=True,
        )
        sys.exit(EXIT_BAD_CONFIG)
    return config


def _refuse_unless_hostable(configs: list[AgentConfig]) -> None:
    """Several agents in one process are simulated robots, each its own robot id, under one
    start trigger (the process has one go); anything else exits 2."""
    problems = [
        f"{config.robot_id}: light_sensor.kind is {config.light_sensor.kind}; only simulated "
        "robots share a process (a robot runs one agent)"
        for config in configs
        if config.light_sensor.kind != "simulated"
    ]
    ids = [config.robot_id for config in configs]
    problems += [f"robot id {rid} given twice" for rid in sorted(set(ids)) if ids.count(rid) > 1]
    triggers = sorted({config.start.trigger for config in configs})
    if len(triggers) > 1:
        problems.append(f"start triggers differ ({', '.join(triggers)}); the process has one go")
    if problems:
        click.echo("error: these agents cannot share a process:", err=True)
        for problem in problems:
            click.echo(f"  {problem}", err=True)
        sys.exit(EXIT_BAD_CONFIG)


def _run_one(
    config: AgentConfig, stop: threading.Event, crew_go: threading.Event, duration: float | None
) -> dict[str, LoopStats | str]:
    """One robot's agent until stopped: its stats, or why it could not run (said)."""
    from onboard.wiring import open_agent

    try:
        with open_agent(config, crew_go) as running:
            click.echo(f"AGENT-READY robot_id={config.robot_id}", err=False)
            sys.stdout.flush()
            stats = running.agent.run(stop, duration)
    except Exception as exc:
        why = f"{type(exc).__name__}: {exc}"
        click.echo(f"error: agent {config.robot_id} could not run: {why}", err=True)
        return {config.robot_id: why}
    click.echo(
        f"agent {config.robot_id}: {stats.ticks} ticks, {stats.overruns} overruns, "
        f"holds {stats.holds}"
    )
    return {config.robot_id: stats}


def _run_hosted(
    configs: list[AgentConfig],
    stop: threading.Event,
    crew_go: threading.Event,
    duration: float | None,
) -> dict[str, LoopStats | str]:
    """Every config's agent on its own thread until stopped; one that fails stops them all
    (as one robot process that exits ends a SITL run)."""
    import resource

    # Every hosted agent holds its Zenoh links (a peer's to every other robot), its MAVLink
    # socket and its logs: more than a default soft limit of 1024 descriptors for a few tens.
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard != resource.RLIM_INFINITY:
        resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    outcome: dict[str, LoopStats | str] = {}

    def run(config: AgentConfig) -> None:
        result = _run_one(config, stop, crew_go, duration)
        outcome.update(result)
        if isinstance(result[config.robot_id], str):
            stop.set()

    threads = [
        threading.Thread(target=run, args=(config,), name=config.robot_id) for config in configs
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        # A timed wait keeps the main thread running Python, where signal handlers run.
        while thread.is_alive():
            thread.join(0.5)
    return outcome
