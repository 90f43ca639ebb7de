"""``swarm doctor --config ROBOT.yaml``: preflight on the robot; exit 1 on any FAIL.

    swarm doctor --config /etc/swarm/blimp1.yaml                 # everything
    swarm doctor --config ... --inventory swarm.yaml             # expect the inventory's robots
    swarm doctor --config ... --read-only                        # command nothing (no setpoints)
    swarm doctor --config ... --skip ground_station --skip clocks

Run it with this robot's agent stopped (it opens the same flight-controller port) and the
other robots' agents running (their liveliness tokens and poses are what the network checks
see). The vehicle must be disarmed for the setpoint check; the doctor never arms.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from onboard.doctor.autopilot_check import AutopilotCheckOptions
from onboard.doctor.light_check import LightCheckOptions
from onboard.doctor.network_check import NetworkCheckOptions
from onboard.doctor.report import Verdict, exit_code
from onboard.doctor.runner import CHECKS, DoctorOptions, run_doctor


def _expected_robots(expect: tuple[str, ...], inventory: Path | None) -> tuple[str, ...]:
    robots = list(expect)
    if inventory is not None:
        from onboard.config import ConfigError
        from onboard.deploy.inventory import load_inventory

        try:
            robots += [robot.robot_id for robot in load_inventory(inventory).robots]
        except ConfigError as exc:
            raise click.ClickException(str(exc)) from exc
    return tuple(dict.fromkeys(robots))


@click.command("doctor")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="The robot's agent config.",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY.PATH=VALUE",
    help="Override a config key, as `swarm agent --set`. Repeatable.",
)
@click.option("--skip", multiple=True, type=click.Choice(CHECKS), help="Do not run a check.")
@click.option(
    "--expect",
    multiple=True,
    metavar="ROBOT_ID",
    help="A robot whose agent must be alive on Zenoh. Repeatable.",
)
@click.option(
    "--inventory",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Expect every robot of this swarm inventory.",
)
@click.option(
    "--timeout",
    "timeout_s",
    type=click.FloatRange(min=0.5),
    default=5.0,
    show_default=True,
    help="How long to listen on Zenoh [s].",
)
@click.option(
    "--clock-tolerance-ms",
    type=click.FloatRange(min=0.1),
    default=20.0,
    show_default=True,
    help="Largest clock offset to another robot.",
)
@click.option(
    "--min-free-mb",
    type=click.FloatRange(min=0.0),
    default=512.0,
    show_default=True,
    help="Free space the black-box disk must have.",
)
@click.option("--light-samples", type=click.IntRange(min=2), default=5, show_default=True)
@click.option("--read-only", is_flag=True, help="Command nothing: skip the setpoint-path check.")
@click.option(
    "--no-ground-station",
    is_flag=True,
    help="A missing ground station is a WARN, not a FAIL (bench tests).",
)
@click.option(
    "--log-level",
    default="WARNING",
    show_default=True,
    type=click.Choice(["DEBUG", "INFO", "WARNING", "ERROR"]),
)
def doctor_command(
    *,
    config_path: Path,
    overrides: tuple[str, ...],
    skip: tuple[str, ...],
    expect: tuple[str, ...],
    inventory: Path | None,
    timeout_s: float,
    clock_tolerance_ms: float,
    min_free_mb: float,
    light_samples: int,
    read_only: bool,
    no_ground_station: bool,
    log_level: str,
) -> None:
    """Preflight checks on this robot: each prints PASS/WARN/FAIL with the fix."""
    logging.basicConfig(level=log_level, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    options = DoctorOptions(
        overrides=list(overrides),
        skip=frozenset(skip),
        light=LightCheckOptions(samples=light_samples),
        autopilot=AutopilotCheckOptions(command_setpoints=not read_only),
        network=NetworkCheckOptions(
            timeout_s=timeout_s,
            expected_robots=_expected_robots(expect, inventory),
            clock_tolerance_s=clock_tolerance_ms / 1000.0,
            require_ground_station=not no_ground_station,
        ),
        min_free_mb=min_free_mb,
    )
    results = run_doctor(config_path, options)
    tally = {v: sum(1 for r in results if r.verdict is v) for v in Verdict}
    code = exit_code(results)
    click.echo(
        f"doctor: {tally[Verdict.PASS]} pass, {tally[Verdict.WARN]} warn, "
        f"{tally[Verdict.FAIL]} fail, {tally[Verdict.SKIP]} skipped"
        + ("" if code == 0 else " - do not fly until every FAIL is fixed")
    )
    sys.exit(code)
