"""Doctor checks: the flight controller answers as the profile expects, and the setpoint path
works, all without arming.

``flight_controller`` opens the MAVLink driver exactly as the agent does (heartbeat within
the config's wait, MAV_TYPE and autopilot matching the profile, signing) and then runs
``swarm fc-check``'s read-only report (drivers.mavlink.cli): telemetry rates, the pose
source, SYS_STATUS health and, for the Blimp, the RC-override parameters. It adds the mode
list: the heartbeat's mode must be one the profile knows, which also shows that the mode can
be queried.

``setpoint_path`` proves that the vehicle takes our setpoints: with the vehicle DISARMED
(the doctor refuses to command an armed vehicle) it takes control the profile's way with
arming forced off (PX4: pre-stream, OFFBOARD; ArduPilot: GUIDED; Blimp: VELOCITY with the
RC override), streams zero velocity for ``stream_s``, and fails on a mode refusal, a
STATUSTEXT warning or worse during the stream, or no setpoints sent. Then it hands back
(hold mode, override released) and restores the mode it found, so the pilot's switch
position is what the vehicle shows afterwards.
"""

from __future__ import annotations

import contextlib
import io
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import click

from drivers.mavlink.blimp_bridge import bridge_from_vehicle
from drivers.mavlink.cli import RATE_WINDOW_S
from drivers.mavlink.cli import report_link as fc_check_report
from drivers.mavlink.driver import MavlinkDriver
from drivers.mavlink.errors import (
    BridgeMismatchError,
    CommandRefusedError,
    ConnectionOpenError,
    HeartbeatTimeoutError,
    MavlinkError,
    ProfileMismatchError,
    SigningKeyError,
)
from drivers.mavlink.profiles import VelocityCommand
from onboard.agent_config import AgentConfig
from onboard.doctor.report import CheckResult, failed, passed, skipped, warned

_LOG = logging.getLogger("onboard.doctor")
CHECK_FC = "flight_control"
CHECK_SETPOINT = "setpoint_path"
MAV_SEVERITY_WARNING = 4
"""STATUSTEXT severities up to WARNING (EMERGENCY 0 ... WARNING 4) count as a complaint."""


@dataclass(frozen=True)
class AutopilotCheckOptions:
    stream_s: float = 1.0
    command_setpoints: bool = True
    """False: read-only (``--read-only``), the setpoint path is skipped."""


def _fix_for(error: MavlinkError, connection: str) -> str:
    if isinstance(error, HeartbeatTimeoutError | ConnectionOpenError):
        return (
            f"check autopilot.connection ({connection}) and baud_rate, the cable, that the "
            "flight controller is powered, and that nothing else holds the port "
            "(stop the agent first: `sudo systemctl stop swarm-agent`)"
        )
    if isinstance(error, ProfileMismatchError):
        return "set autopilot.profile to the firmware really fitted (or flash the right one)"
    if isinstance(error, SigningKeyError):
        return "check autopilot.signing: the key must be the one set on the flight controller"
    if isinstance(error, BridgeMismatchError):
        return f"set the vehicle parameter {error.parameter} (or the matching autopilot.blimp key)"
    return "see the message; `swarm fc-check` shows the link in detail"


def check_autopilot(
    config: AgentConfig,
    options: AutopilotCheckOptions | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> list[CheckResult]:
    """The flight-controller and setpoint-path results, in that order."""
    options = options or AutopilotCheckOptions()
    # Arming is never part of a preflight check, whatever the config says for flight.
    fc_config = config.autopilot.model_copy(update={"arm": False})
    connection = fc_config.connection
    try:
        with MavlinkDriver(fc_config) as driver:
            sleep(RATE_WINDOW_S)  # fc-check's rate window: rates are meaningless before it
            first = _flight_control(driver, config)
            if first.verdict.value == "FAIL":
                return [first, skipped(CHECK_SETPOINT, "the flight-controller check failed")]
            if not options.command_setpoints:
                return [first, skipped(CHECK_SETPOINT, "--read-only: nothing commanded")]
            return [first, _setpoint_path(driver, options, sleep)]
    except MavlinkError as exc:
        return [
            failed(CHECK_FC, str(exc), _fix_for(exc, connection)),
            skipped(CHECK_SETPOINT, "no flight controller"),
        ]


def _flight_control(driver: MavlinkDriver, config: AgentConfig) -> CheckResult:
    profile = driver.profile
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        try:
            problems = fc_check_report(driver, config.autopilot)
            if profile.velocity_command is VelocityCommand.RC_CHANNELS_OVERRIDE:
                # As fc-check does: the Blimp ignores every override unless these agree.
                bridge = bridge_from_vehicle(
                    driver.read_parameter, config.autopilot.system_id, config.autopilot.blimp, _LOG
                )
                click.echo(f"blimp bridge: {bridge}")  # captured into the details
        except MavlinkError as exc:
            problems = [str(exc)]
    details = [line for line in buffer.getvalue().splitlines() if line.strip()]
    heartbeat = driver.telemetry.heartbeat
    modes = ", ".join(profile.modes)
    details.append(f"modes of {profile.name}: {modes}")
    if heartbeat is None or heartbeat.mode_name is None:
        custom = None if heartbeat is None else heartbeat.custom_mode
        problems.append(f"heartbeat custom_mode {custom} is not a {profile.name} mode")
    if problems:
        return failed(
            CHECK_FC,
            "; ".join(problems),
            "fix the flight controller's settings named above (`swarm fc-check` "
            "repeats this report)",
            details,
        )
    assert heartbeat is not None
    return passed(
        CHECK_FC,
        f"{profile.name} on {config.autopilot.connection}: mode {heartbeat.mode_name}, "
        f"{'armed' if heartbeat.armed else 'disarmed'}",
        details,
    )


def _complaints(driver: MavlinkDriver, since_s: float) -> list[str]:
    return [
        t.log_line()
        for t in driver.status_texts()
        if t.received_s >= since_s and t.severity <= MAV_SEVERITY_WARNING
    ]


def _setpoint_path(
    driver: MavlinkDriver, options: AutopilotCheckOptions, sleep: Callable[[float], None]
) -> CheckResult:
    heartbeat = driver.telemetry.heartbeat
    if heartbeat is None:
        return skipped(CHECK_SETPOINT, "no heartbeat")
    if heartbeat.armed:
        return warned(
            CHECK_SETPOINT,
            "the vehicle is ARMED: the doctor commands only a disarmed vehicle",
            "disarm and run `swarm doctor` again",
        )
    found_mode = heartbeat.mode_name
    profile = driver.profile
    started_s = time.monotonic()
    sent_before = driver.health().sent_setpoints
    try:
        driver.take_control()
        in_control = driver.in_control
        deadline_s = time.monotonic() + options.stream_s
        while time.monotonic() < deadline_s:
            driver.hold()
            sleep(0.1)
        in_control = in_control and driver.in_control
        sent = driver.health().sent_setpoints - sent_before
    except CommandRefusedError as exc:
        return failed(
            CHECK_SETPOINT,
            f"{profile.velocity_mode} refused: {exc}",
            "fix what the autopilot says (pre-arm text, EKF origin, mode allowed)",
        )
    except MavlinkError as exc:
        return failed(CHECK_SETPOINT, str(exc), _fix_for(exc, driver.config.connection))
    finally:
        restored = _hand_back(driver, found_mode)
    summary = (
        f"{profile.velocity_mode} entered disarmed, {sent} zero setpoints streamed "
        f"via {profile.velocity_command.name}; {restored}"
    )
    return _stream_verdict(summary, _complaints(driver, started_s), in_control and sent > 0)


def _stream_verdict(summary: str, complaints: list[str], stayed: bool) -> CheckResult:
    if complaints:
        return failed(
            CHECK_SETPOINT,
            summary + "; the autopilot complained",
            "read the STATUSTEXT above: the setpoint message is not what this firmware takes",
            complaints,
        )
    if not stayed:
        return failed(
            CHECK_SETPOINT,
            summary + "; the vehicle did not stay in the mode",
            "the vehicle left the velocity mode while streaming: check its "
            "guided/offboard timeout parameters",
        )
    return passed(CHECK_SETPOINT, summary)


def _hand_back(driver: MavlinkDriver, found_mode: str | None) -> str:
    """Hold mode and override released as the agent does, then the mode it was found in."""
    try:
        driver.release_control()
        if found_mode is not None and found_mode != driver.config.effective_hold_mode:
            driver.set_mode(found_mode)
    except MavlinkError as exc:
        return f"hand-back failed ({exc}); check the vehicle's mode"
    heartbeat = driver.telemetry.heartbeat
    return f"handed back, mode {None if heartbeat is None else heartbeat.mode_name}"
