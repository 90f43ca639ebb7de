"""The ``swarm`` command: one entry point whose subcommands live in their own packages.

Subcommands are registered as entry points in the ``swarm.commands`` group (pyproject.toml)
and imported only when invoked, so ``swarm agent`` on a robot never imports the ground
station or the simulator, and a missing optional dependency breaks only its own command.
"""

from __future__ import annotations

import logging
import os
import sys
from importlib.metadata import entry_points

import click

from onboard.extras import missing_extra_message

DISTRIBUTION = "active-perception-swarm"
"""This project's distribution name (pyproject.toml): its version is the git tag's."""

COMMAND_SUMMARIES: dict[str, str] = {
    "agent": "Run the onboard agent of one robot.",
    "calibrate": "Record the light sensor's dark level and noise and write them to the robot "
    "config.",
    "deploy": "Render configs and the systemd unit; push releases to the robots; roll back.",
    "doctor": "Preflight checks on this robot: each prints PASS/WARN/FAIL with the fix.",
    "fc-check": "Check the flight-controller link described by a robot config.",
    "gcs": "Monitor and record the swarm (never sends a command).",
    "replay": "Summarise, plot, export, re-publish or re-execute recorded MCAP files.",
    "sim": "Run SCENARIO.yaml in the deterministic lockstep simulator.",
    "sitl": "Run a scenario with real agent processes, SITL vehicles and the ground station.",
    "sitl-vehicle": "Run SITL MAVLink vehicles (ArduPilot Rover/Copter/Blimp or PX4) until "
    "stopped.",
    "netlab": "Emulate a swarm across machines: namespaces joined by a delayed, lossy network.",
    "sweep": "Run a parameter sweep of lockstep simulations; resumable.",
    "warmup": "Compile the core, the safety filter and the simulator (and its threaded loops, "
    "for swarms of hundreds) ahead of their first use.",
}
"""Each subcommand's one-line help, as its docstring says it (tests/test_cli_start.py keeps
them equal): ``swarm --help`` lists the commands without importing a single one of them."""


class EntryPointGroup(click.Group):
    """A click group whose commands are the ``swarm.commands`` entry points, loaded lazily.

    Listing them (``swarm --help``) takes their summaries from COMMAND_SUMMARIES; a command's
    module is imported only to run it or show its own help.
    """

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(name) for name in names)
        rows = []
        for name in names:
            summary = COMMAND_SUMMARIES.get(name)
            if summary is None:  # a command this table does not know: ask it
                command = self.get_command(ctx, name)
                summary = "" if command is None else command.get_short_help_str(10_000)
            # click's own truncation, as a loaded command would show it
            rows.append((name, click.Command(name, help=summary).get_short_help_str(limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def _entry_points(self) -> dict[str, object]:
        return {ep.name: ep for ep in entry_points(group="swarm.commands")}

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(self._entry_points()))

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        command = super().get_command(ctx, cmd_name)
        if command is not None:
            return command
        ep = self._entry_points().get(cmd_name)
        if ep is None:
            return None
        try:
            loaded = ep.load()  # type: ignore[attr-defined]
        except ImportError as exc:
            return _unavailable(cmd_name, exc)
        if not isinstance(loaded, click.Command):
            raise click.ClickException(f"entry point {cmd_name!r} is not a click command")
        return loaded


def _unavailable(name: str, error: ImportError) -> click.Command:
    """A stand-in that says why a subcommand cannot run here, instead of a traceback."""

    why = missing_extra_message(error) or str(error)

    def explain() -> None:
        raise click.UsageError(f"swarm {name} is not available in this install: {why}")

    return click.Command(name, callback=explain, help=f"(unavailable: {error})")


@click.group(cls=EntryPointGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name=DISTRIBUTION)
def main() -> None:
    """Communication-free source seeking and level curve tracking for robot swarms."""


DIE_WITH_PARENT_ENV = "SWARM_DIE_WITH_PARENT"
"""Set by a supervisor (swarm sitl) to its own pid: the child asks the kernel for SIGTERM
when that parent dies, even by SIGKILL, so that no vehicle or agent outlives its run."""


def die_with_parent() -> None:
    """PR_SET_PDEATHSIG (Linux prctl(2)) when DIE_WITH_PARENT_ENV names our parent."""
    expected = os.environ.get(DIE_WITH_PARENT_ENV)
    if not expected or not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)
    if str(os.getppid()) != expected:  # it died before the prctl took effect
        os._exit(1)


def run() -> None:
    """The console entry point: run the command, then leave at once with its exit code.

    Every command closes what it opened (the agent hands its vehicle back, recordings are
    closed) before it returns; what remains is the interpreter's teardown of native
    libraries' objects (Zenoh, numba), which took 2-9 s under load and pushed supervisors
    into SIGKILL. In-process callers (tests with click's CliRunner) call ``main`` instead and
    are not affected.
    """
    code: int = 0
    die_with_parent()
    try:
        main()
    except ImportError as exc:  # a heavy module imported where it is used, not installed
        why = missing_extra_message(exc)
        if why is None:
            raise
        print(f"swarm: {why}", file=sys.stderr)
        code = 1
    except SystemExit as exc:
        if isinstance(exc.code, int):
            code = exc.code
        elif exc.code is not None:
            print(exc.code, file=sys.stderr)
            code = 1
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    run()
