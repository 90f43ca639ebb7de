"""Runs the doctor's checks in order and prints each as it ends.

Order: the config first (nothing else can run without it), then the checks that only read
(the safety filter's settings, light sensor, black box), then the flight controller, then
the network, which listens the longest. A check that raises unexpectedly is reported as a
FAIL of that check, never allowed to hide the others' results.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from onboard.agent_config import AgentConfig
from onboard.doctor.autopilot_check import (
    CHECK_FC,
    CHECK_SETPOINT,
    AutopilotCheckOptions,
    check_autopilot,
)
from onboard.doctor.config_check import check_config
from onboard.doctor.light_check import CHECK as CHECK_LIGHT
from onboard.doctor.light_check import LightCheckOptions, LightProbe, check_light_sensor
from onboard.doctor.network_check import (
    CHECK_CLOCKS,
    CHECK_GCS,
    CHECK_ROBOTS,
    NetworkCheckOptions,
    check_network,
)
from onboard.doctor.report import CheckResult, echo_result, failed, skipped
from onboard.doctor.safety_check import CHECK as CHECK_SAFETY
from onboard.doctor.safety_check import check_safety
from onboard.doctor.storage_check import CHECK as CHECK_BLACKBOX
from onboard.doctor.storage_check import check_blackbox

CHECKS = (
    CHECK_SAFETY,
    CHECK_LIGHT,
    CHECK_BLACKBOX,
    CHECK_FC,
    CHECK_SETPOINT,
    CHECK_ROBOTS,
    CHECK_GCS,
    CHECK_CLOCKS,
)
"""Every check after ``config``, by name (the names ``--skip`` takes)."""
GROUPS = {
    CHECK_SAFETY: (CHECK_SAFETY,),
    CHECK_LIGHT: (CHECK_LIGHT,),
    CHECK_BLACKBOX: (CHECK_BLACKBOX,),
    CHECK_FC: (CHECK_FC, CHECK_SETPOINT),
    CHECK_ROBOTS: (CHECK_ROBOTS, CHECK_GCS, CHECK_CLOCKS),
}


@dataclass
class DoctorOptions:
    overrides: list[str] = field(default_factory=list)
    skip: frozenset[str] = frozenset()
    light: LightCheckOptions = field(default_factory=LightCheckOptions)
    light_probe: LightProbe | None = None
    """Test hook: a fake I2C bus and its clock. None: the real bus, as the agent opens it."""
    autopilot: AutopilotCheckOptions = field(default_factory=AutopilotCheckOptions)
    network: NetworkCheckOptions = field(default_factory=NetworkCheckOptions)
    min_free_mb: float = 512.0


def _guarded(names: tuple[str, ...], run: Callable[[], list[CheckResult]]) -> list[CheckResult]:
    try:
        return run()
    except Exception as exc:  # a bug in one check must not hide the others
        return [
            failed(
                names[0],
                f"the check itself crashed: {type(exc).__name__}: {exc}",
                "report this with the output of `swarm doctor --log-level DEBUG`",
            )
        ]


def run_doctor(config_path: Path, options: DoctorOptions | None = None) -> list[CheckResult]:
    """Every check's result, printed as each ends."""
    options = options or DoctorOptions()
    config_result, config = check_config(config_path, options.overrides)
    results = [config_result]
    echo_result(config_result)
    for head, names in GROUPS.items():
        if config is None:
            group = [skipped(name, "the config does not load") for name in names]
        else:
            group = _run_group(head, names, config, options)
        for result in group:
            echo_result(result)
        results += group
    return results


def _run_group(
    head: str, names: tuple[str, ...], config: AgentConfig, options: DoctorOptions
) -> list[CheckResult]:
    wanted = [name for name in names if name not in options.skip]
    if not wanted:
        return [skipped(name, "--skip") for name in names]
    runs: dict[str, Callable[[], list[CheckResult]]] = {
        CHECK_SAFETY: lambda: [check_safety(config)],
        CHECK_LIGHT: lambda: [check_light_sensor(config, options.light_probe, options.light)],
        CHECK_BLACKBOX: lambda: [check_blackbox(config, options.min_free_mb)],
        CHECK_FC: lambda: check_autopilot(config, _autopilot_options(options)),
        CHECK_ROBOTS: lambda: check_network(config, _network_options(options)),
    }
    group = _guarded(names, runs[head])
    return [skipped(r.check, "--skip") if r.check in options.skip else r for r in group]


def _autopilot_options(options: DoctorOptions) -> AutopilotCheckOptions:
    if CHECK_SETPOINT in options.skip:
        return AutopilotCheckOptions(options.autopilot.stream_s, command_setpoints=False)
    return options.autopilot


def _network_options(options: DoctorOptions) -> NetworkCheckOptions:
    if CHECK_GCS in options.skip:
        n = options.network
        return NetworkCheckOptions(n.timeout_s, n.expected_robots, n.clock_tolerance_s, False)
    return options.network
