"""``swarm fc-check``: check a flight controller link before flying, with the robot's config.

On the field the first question is whether the companion computer and the autopilot agree:
right port and baud, the profile the firmware really is, signing keys that match, telemetry
at useful rates, and for ArduPilot Blimp the parameters the RC-override bridge depends on
(above all that our system id is the blimp's GCS id, without which every override is
silently dropped). This command opens the driver exactly as the agent would, reports what it
finds and exits non-zero if anything would stop the agent flying.

    swarm fc-check robot.yaml                      # read-only
    swarm fc-check robot.yaml --take-control 3     # also: velocity mode (arming if the
                                                   # config says arm), hold zero velocity
                                                   # for 3 s, then hand back
    swarm fc-check robot.yaml --install-signing-key   # put autopilot.signing's key into
                                                   # the (disarmed) flight controller and
                                                   # check a signed command is ACKed

Read-only by default: nothing is commanded unless --take-control is given.
--install-signing-key does only the installation (drivers.mavlink.signing_install).
"""

from __future__ import annotations

import logging
import time

import click

from drivers.mavlink.blimp_bridge import bridge_from_vehicle
from drivers.mavlink.config import MavlinkConfig, load_mavlink_config
from drivers.mavlink.driver import MavlinkDriver
from drivers.mavlink.errors import CommandTimeoutError, MavlinkError
from drivers.mavlink.profiles import VelocityCommand
from onboard.config import ConfigError

_LOG = logging.getLogger("drivers.mavlink")
RATE_WINDOW_S = 2.5
"""Listen this long before reporting rates (the rate meter's window is 2 s)."""
MIN_POSITION_RATE_HZ = 5.0


def report_link(driver: MavlinkDriver, config: MavlinkConfig) -> list[str]:
    """Print what the link shows; return the problems that would stop the agent."""
    problems: list[str] = []
    telemetry = driver.telemetry
    heartbeat = telemetry.heartbeat
    if heartbeat is not None:
        click.echo(
            f"vehicle: system {heartbeat.system_id}, MAV_TYPE {heartbeat.mav_type}, "
            f"autopilot {heartbeat.autopilot}, mode {heartbeat.mode_name}, "
            f"{'armed' if heartbeat.armed else 'disarmed'}"
        )
    health = driver.health()
    rates = ", ".join(
        f"{name} {rate:.1f}" for name, rate in sorted(health.message_rates_hz.items())
    )
    click.echo(f"link: {health.state.value}, heartbeat age {health.heartbeat_age_s or 0:.2f} s")
    click.echo(f"rates [Hz]: {rates}")
    if config.signing is not None:
        click.echo(
            f"signing: {health.unsigned_rejected} unsigned and "
            f"{health.bad_signature_rejected} wrongly signed frames rejected"
        )
    source = (
        "LOCAL_POSITION_NED"
        if config.pose.source == "local_position_ned"
        else "GLOBAL_POSITION_INT"
    )
    source_rate_hz = health.message_rates_hz.get(source, 0.0)
    if source_rate_hz < MIN_POSITION_RATE_HZ:
        problems.append(
            f"pose source {config.pose.source} arrives at {source_rate_hz:.1f} Hz "
            f"(< {MIN_POSITION_RATE_HZ:g}); check the EKF origin / SRn_ or MAV_*_RATE settings"
        )
    pose = driver.latest_pose()
    click.echo(
        "pose: none"
        if pose is None
        else f"pose: north {pose.north_m:.2f} m, east {pose.east_m:.2f} m, "
        f"v ({pose.vn_mps:.2f}, {pose.ve_mps:.2f}) m/s"
    )
    problems += command_path_problems(driver, config)
    status = telemetry.system_status
    if status is not None and status.unhealthy_sensors:
        problems.append(f"SYS_STATUS: unhealthy sensors, bits 0x{status.unhealthy_sensors:x}")
    for text in driver.status_texts()[-5:]:
        click.echo(f"  {text.log_line()}")
    return problems


def command_path_problems(driver: MavlinkDriver, config: MavlinkConfig) -> list[str]:
    """The SET_MESSAGE_INTERVAL requests that went unanswered or were refused, with the
    likeliest cause: telemetry may flow while every command we send is dropped, which is
    what a vehicle requiring signing does to a driver without the key."""
    problems = []
    for failure in driver.message_interval_failures:
        if not isinstance(failure, CommandTimeoutError):
            problems.append(str(failure))
            continue
        if config.signing is None:
            signs = driver.health().vehicle_signs
            cause = (
                "the vehicle signs its frames: it requires MAVLink 2 signing and drops our "
                "unsigned commands; set autopilot.signing to its key"
                if signs
                else "the vehicle may require MAVLink 2 signing (autopilot.signing)"
            )
        else:
            cause = "check that autopilot.signing holds the key set on the flight controller"
        problems.append(f"no COMMAND_ACK for {failure.command}: {cause}")
    return problems


_report = report_link  # the name onboard.doctor imported first; kept so it keeps working


@click.command("fc-check")
@click.argument("config_path", type=click.Path(exists=True, dir_okay=False))
@click.option("--set", "overrides", multiple=True, help="key.path=value override (repeatable)")
@click.option(
    "--take-control",
    "hold_s",
    type=float,
    default=None,
    help="Also take control and hold zero velocity for this many seconds, then hand back.",
)
@click.option(
    "--install-signing-key",
    is_flag=True,
    help="Send autopilot.signing's key to the disarmed flight controller (SETUP_SIGNING), "
    "then check that a signed command is ACKed.",
)
def fc_check_command(
    config_path: str, overrides: tuple[str, ...], hold_s: float | None, install_signing_key: bool
) -> None:
    """Check the flight-controller link described by a robot config.

    CONFIG_PATH: a robot's agent config (its autopilot section, e.g.
    configs/agents/blimp.yaml), a file with a flight_controller section, or a bare MAVLink
    config (configs/mavlink/). --set takes the file's key paths (autopilot.arm=true) or
    the section's (arm=true).
    """
    try:
        config = load_mavlink_config(config_path, list(overrides))
    except ConfigError as exc:
        raise click.ClickException(str(exc)) from exc
    if install_signing_key:
        from drivers.mavlink.signing_install import install_signing_key as install

        _finish(install(config, click.echo))
        return
    click.echo(
        f"connecting to {config.connection} as {config.system_id}/{config.component_id}, "
        f"profile {config.profile}"
    )
    problems: list[str] = []
    try:
        with MavlinkDriver(config) as driver:
            time.sleep(RATE_WINDOW_S)  # let the rate meter fill before reporting rates
            problems += report_link(driver, config)
            if config.autopilot_profile.velocity_command is VelocityCommand.RC_CHANNELS_OVERRIDE:
                bridge = bridge_from_vehicle(
                    driver.read_parameter, config.system_id, config.blimp, _LOG
                )
                front = bridge.front
                click.echo(
                    f"blimp bridge: right ch{bridge.right_channel}, front ch{bridge.front_channel}"
                    f", up ch{bridge.up_channel}, yaw ch{bridge.yaw_channel}; LOIT_MAX_VELX "
                    f"{bridge.max_vel_x_mps:.2f}, LOIT_MAX_VELY {bridge.max_vel_y_mps:.2f} m/s; "
                    f"{'earth' if bridge.simple_mode else 'body'}-frame sticks; front stick "
                    f"{front.min_pwm}/{front.trim_pwm}/{front.max_pwm} us, dead zone "
                    f"{front.dead_zone_pwm}{', reversed' if front.reversed else ''}"
                )
            if hold_s is not None:
                driver.take_control()
                click.echo(f"in control ({config.autopilot_profile.velocity_mode}); holding")
                deadline_s = time.monotonic() + hold_s
                while time.monotonic() < deadline_s:
                    driver.hold()
                    time.sleep(0.1)
                driver.release_control()
                click.echo(f"handed back in {config.effective_hold_mode}")
    except MavlinkError as exc:
        problems.append(str(exc))
    _finish(problems)


def _finish(problems: list[str]) -> None:
    for problem in problems:
        click.echo(f"PROBLEM: {problem}", err=True)
    if problems:
        raise SystemExit(1)
    click.echo("OK")
