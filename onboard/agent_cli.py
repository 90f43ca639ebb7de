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
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
from pathlib import Path
from types import FrameType

import click

from onboard.config import ConfigError

EXIT_BAD_CONFIG, EXIT_START_FAILED = 2, 3


@click.command("agent")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=click.Path(path_type=Path),
    help="The robot's agent config (YAML).",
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
    config_path: Path, overrides: tuple[str, ...], duration: float | None, go: bool, log_level: str
) -> None:
    """Run the onboard agent of one robot."""
    logging.basicConfig(level=log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from onboard.agent_config import load_agent_config

    try:
        config = load_agent_config(config_path, list(overrides))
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

    stop = threading.Event()

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        logging.getLogger("onboard.agent").info("signal %d: stopping", signum)
        stop.set()

    crew_go = threading.Event()

    def on_go(_signum: int, _frame: FrameType | None) -> None:
        if config.start.trigger != "signal":
            logging.getLogger("onboard.agent").warning(
                "SIGUSR1 ignored: it is the go of start.trigger signal, and this config's "
                "trigger is %s",
                config.start.trigger,
            )
            return
        logging.getLogger("onboard.agent").info("SIGUSR1: the crew's go")
        crew_go.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, on_go)
    from onboard.warmup import ONBOARD_UNITS, warm_up
    from onboard.wiring import open_agent

    # Compiled before anything is opened, and said in the log when the cache is cold: the
    # first tick then runs at the control rate, not after seconds of compiling.
    warm_up(ONBOARD_UNITS, report=logging.getLogger("onboard.warmup").info)

    try:
        with open_agent(config, crew_go) as running:
            click.echo(f"AGENT-READY robot_id={config.robot_id}", err=False)
            sys.stdout.flush()
            stats = running.agent.run(stop, duration)
    except Exception as exc:
        click.echo(
            f"error: agent {config.robot_id} could not run: {type(exc).__name__}: {exc}", err=True
        )
        sys.exit(EXIT_START_FAILED)
    click.echo(
        f"agent {config.robot_id}: {stats.ticks} ticks, {stats.overruns} overruns, "
        f"holds {stats.holds}"
    )
    # The process leaves without the interpreter's slow teardown: see onboard.cli.run.
