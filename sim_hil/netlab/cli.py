"""``swarm netlab``: rehearse a swarm across machines on this one (docs/netlab.md).

    swarm netlab up [--name swarm] [--robot-hosts 2] [--delay-ms 50] [--jitter-ms 10]
                    [--loss-percent 5] [--state-dir DIR]
    swarm netlab status [--name NAME | --state-dir DIR]
    swarm netlab down [--name NAME | --state-dir DIR]

``up`` makes a network namespace for the ground station and one per robot host, joined by
a delayed, jittered and lossy network; ``swarm sitl --netlab DIR`` then runs a scenario
across them. Needs root. Exit code 2 for anything that could not be done (``error: ...``);
``status`` exits 1 when the lab's forwarder is not running (its network is down).

Only click is imported here; the lab's modules load when a command runs. The hidden
``forward`` command is the forwarder's process (started by ``up``, never by hand).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import click

if TYPE_CHECKING:
    from sim_hil.netlab.lab import LabSpec

EXIT_BAD_INPUT = 2
EXIT_NOT_RUNNING = 1


def _fail(message: str, code: int = EXIT_BAD_INPUT) -> NoReturn:
    click.echo(f"error: {message}", err=True)
    sys.exit(code)


def _name_option(function: Any) -> Any:
    return click.option(
        "--name",
        default=None,
        help="The lab's name (its state in /run/swarm-netlab/NAME) [default: swarm].",
    )(function)


def _state_dir_option(help_text: str) -> Any:
    return click.option(
        "--state-dir",
        "state_dir",
        type=click.Path(path_type=Path, file_okay=False),
        default=None,
        help=help_text,
    )


def _which_lab(name: str | None, state_dir: Path | None) -> Path | str:
    """The lab ``--name`` or ``--state-dir`` means: a state directory, or a name."""
    if name is not None and state_dir is not None:
        _fail("give --name or --state-dir, not both")
    return state_dir if state_dir is not None else (name or "swarm")


@click.group("netlab")
def netlab_command() -> None:
    """Emulate a swarm across machines: namespaces joined by a delayed, lossy network."""


@netlab_command.command("up")
@click.option("--name", default="swarm", show_default=True, help="The lab's name.")
@click.option(
    "--robot-hosts",
    type=click.IntRange(min=1, max=253),
    default=2,
    show_default=True,
    help="Robot hosts besides the ground station's.",
)
@click.option(
    "--delay-ms",
    type=click.FloatRange(min=0),
    default=50.0,
    show_default=True,
    help="One-way delay of every packet.",
)
@click.option(
    "--jitter-ms",
    type=click.FloatRange(min=0),
    default=10.0,
    show_default=True,
    help="Uniform jitter on the delay (at most the delay).",
)
@click.option(
    "--loss-percent",
    type=click.FloatRange(min=0, max=100, max_open=True),
    default=5.0,
    show_default=True,
    help="Chance of each packet being lost, each way.",
)
@_state_dir_option("Where lab.json, the counters and the log go [default: /run/swarm-netlab/NAME].")
def up_command(
    *,
    name: str,
    robot_hosts: int,
    delay_ms: float,
    jitter_ms: float,
    loss_percent: float,
    state_dir: Path | None,
) -> None:
    """Make the lab: the namespaces, their addresses and the impaired network."""
    from sim_hil.netlab.impairment import Impairment
    from sim_hil.netlab.lab import LabError, build_lab, default_state_dir, namespaces_supported

    if jitter_ms > delay_ms:
        _fail(
            f"--jitter-ms {jitter_ms:g} is more than --delay-ms {delay_ms:g}: packets "
            "would arrive before they were sent"
        )
    try:
        impairment = Impairment.from_netem(delay_ms, jitter_ms, loss_percent)
    except ValueError as exc:
        _fail(str(exc))
    why_not = namespaces_supported()
    if why_not is not None:
        _fail(f"cannot make a lab here: {why_not}")
    try:
        spec = build_lab(name, robot_hosts, impairment, state_dir)
    except LabError as exc:
        _fail(str(exc))
    where = Path(spec.stats_file).parent
    lab = f"--name {name}" if where == default_state_dir(name) else f"--state-dir {where}"
    click.echo(
        f"netlab {spec.name}: {len(spec.hosts)} hosts on {spec.subnet}, every packet "
        f"{impairment.netem} (userspace forwarder, PID {spec.forwarder_pid})"
    )
    _echo_hosts(spec)
    click.echo(f"lab: {where / 'lab.json'}")
    click.echo(f"a shell on a host: ip netns exec {spec.robot_hosts[0].netns} bash")
    click.echo(f"next: swarm sitl --netlab {where}")
    click.echo(f"when done: swarm netlab down {lab}")


@netlab_command.command("down")
@_name_option
@_state_dir_option("The lab's state directory (as given to up).")
def down_command(name: str | None, state_dir: Path | None) -> None:
    """Remove the lab: stop its forwarder, delete its namespaces and its state."""
    from sim_hil.netlab.lab import LabError, remove_lab

    lab = _which_lab(name, state_dir)
    try:
        removed = remove_lab(lab)
    except LabError as exc:
        _fail(str(exc))
    if not removed.namespaces and removed.forwarder_pid is None:
        click.echo(f"netlab {lab}: nothing to remove")
        return
    stopped = (
        "" if removed.forwarder_pid is None else f"; forwarder {removed.forwarder_pid} stopped"
    )
    click.echo(f"netlab {lab}: removed {', '.join(removed.namespaces) or 'no namespace'}{stopped}")


@netlab_command.command("status")
@_name_option
@_state_dir_option("The lab's state directory (as given to up).")
def status_command(name: str | None, state_dir: Path | None) -> None:
    """Show the lab and what its network did: packets and measured loss per direction."""
    from sim_hil.netlab.lab import LabError, default_state_dir, is_forwarder, load_lab

    lab = _which_lab(name, state_dir)
    where = lab if isinstance(lab, Path) else default_state_dir(lab)
    try:
        spec = load_lab(where / "lab.json")
    except LabError as exc:
        _fail(f"{exc} (make one: swarm netlab up)")
    impairment = spec.impairment.impairment()
    click.echo(f"netlab {spec.name} ({where / 'lab.json'}): every packet {impairment.netem}")
    _echo_hosts(spec)
    running = spec.forwarder_pid > 0 and is_forwarder(spec.forwarder_pid, where / "lab.json")
    state = "running" if running else "NOT RUNNING: no packet is carried"
    click.echo(f"forwarder: PID {spec.forwarder_pid}, {state}")
    try:
        stats = json.loads(Path(spec.stats_file).read_text())
    except (OSError, ValueError):
        click.echo("  no counters yet")
    else:
        try:
            _echo_counters(stats)
        except (AttributeError, KeyError, TypeError, ValueError):  # not the forwarder's file
            click.echo(f"  counters unreadable: {spec.stats_file} is not the forwarder's")
    if not running:
        sys.exit(EXIT_NOT_RUNNING)


@netlab_command.command("forward", hidden=True)
@click.option("--spec", "spec_path", required=True, type=click.Path(path_type=Path))
@click.option("--seed", type=int, default=None, help="Seed of the drops and delays.")
def forward_command(spec_path: Path, seed: int | None) -> None:
    """Run a lab's forwarder until SIGTERM (started by `swarm netlab up`)."""
    from sim_hil.netlab.forwarder import run_forwarder
    from sim_hil.netlab.lab import LabError, load_lab

    try:
        run_forwarder(load_lab(spec_path), seed=seed)
    except (LabError, OSError) as exc:
        _fail(str(exc))


def _echo_hosts(spec: LabSpec) -> None:
    rows = [("ground station", spec.ground_station)]
    rows += [("robot host", host) for host in spec.robot_hosts]
    width = max(len(host.netns) for _, host in rows)
    for role, host in rows:
        click.echo(f"  {role:<15} {host.netns:<{width}}  {host.address}")


def _echo_counters(stats: dict[str, Any]) -> None:
    directions = stats.get("directions", {})
    width = max((len(key) for key in directions), default=9)
    click.echo(f"  {'direction':<{width}}  offered  dropped  delivered  loss")
    for key, counts in directions.items():
        offered, dropped = counts["offered"], counts["dropped"]
        loss = f"{100.0 * dropped / offered:5.1f} %" if offered else "    -"
        click.echo(
            f"  {key:<{width}}  {offered:>7}  {dropped:>7}  {counts['delivered']:>9}  {loss}"
        )
    click.echo(
        f"  not carried: {stats.get('non_ipv4_dropped', 0)} not IPv4, "
        f"{stats.get('too_short_dropped', 0)} too short, "
        f"{stats.get('unknown_destination_dropped', 0)} to no host's address; "
        f"{stats.get('write_errors', 0)} lost writing to a TUN"
    )


if __name__ == "__main__":
    netlab_command()
