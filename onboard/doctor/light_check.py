"""Doctor check: the light sensor answers on its bus and reads plausibly on the ground.

It opens the sensor exactly as the agent does (drivers.light.factory.open_light_sensor) and
takes a few fresh samples (each counted once, by its timestamp, as the agent's filter does).
A sensor that answers but reads only darkness (covered, wrong window, dead photodiode), only
saturation (lamp too close, wrong gain) or only bus errors would make the filter run on
nothing in flight, so each of those is a FAIL. The noise is the samples' relative spread
σ/μ: above ``max_relative_noise`` the light flickers or a wire is loose; well above the
filter's configured ``relative_noise`` the calibration is not for this sensor.

Tests hand in a register-level fake bus and its clock (``LightProbe``); the command passes
nothing, so the production path is the agent's own.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.light.bus import I2CBus
from drivers.light.errors import LightSensorError
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import LightSample
from onboard.agent_config import AgentConfig
from onboard.doctor.report import CheckResult, failed, passed, skipped, warned

CHECK = "light_sensor"
POLL_S = 0.01
CALIBRATION_MISMATCH_FACTOR = 3.0
"""Measured σ/μ this many times the filter's relative_noise: the calibration is not this one."""


@dataclass
class LightProbe:
    """How the check reaches the sensor: the real bus (None) or a fake one, and the clock."""

    bus: I2CBus | None = None
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep


@dataclass(frozen=True)
class LightCheckOptions:
    samples: int = 5
    timeout_s: float = 10.0
    max_relative_noise: float = 0.2


@dataclass
class _Collected:
    fresh: list[LightSample] = field(default_factory=list)
    errors: int = 0


def _collect(
    read: Callable[[], LightSample], probe: LightProbe, options: LightCheckOptions
) -> _Collected:
    collected = _Collected()
    deadline = probe.clock() + options.timeout_s
    last_timestamp = -math.inf
    while len(collected.fresh) < options.samples and probe.clock() < deadline:
        sample = read()
        if sample.status == "error":
            # Before the first conversion ends "error" means "nothing yet"; after it, the
            # sensor returns its latest sample unless a bus step failed.
            collected.errors += 1 if collected.fresh else 0
        elif sample.timestamp_s > last_timestamp:
            last_timestamp = sample.timestamp_s
            collected.fresh.append(sample)
            continue
        probe.sleep(POLL_S)
    return collected


def check_light_sensor(
    config: AgentConfig, probe: LightProbe | None = None, options: LightCheckOptions | None = None
) -> CheckResult:
    probe = probe or LightProbe()
    options = options or LightCheckOptions()
    sensor_config = config.light_sensor
    kind = getattr(sensor_config, "kind", "?")
    if kind == "simulated":
        return skipped(CHECK, "light_sensor.kind is simulated (SITL): no hardware to check")
    where = f"{kind} at 0x{sensor_config.address:02x} on I2C bus {sensor_config.bus}"
    try:
        with open_light_sensor(sensor_config, probe.clock, bus=probe.bus) as sensor:
            collected = _collect(sensor.sample, probe, options)
    except LightSensorError as exc:
        return failed(
            CHECK,
            f"{where}: {exc}",
            "check the wiring (SDA, SCL, 3.3 V, GND), `i2cdetect -y "
            f"{sensor_config.bus}` shows 0x{sensor_config.address:02x}, and light_sensor.kind / "
            "address match the chip fitted",
        )
    return _judge(where, collected, config, options)


def _judge(
    where: str, collected: _Collected, config: AgentConfig, options: LightCheckOptions
) -> CheckResult:
    fresh = collected.fresh
    counts = {
        status: sum(1 for s in fresh if s.status == status)
        for status in ("ok", "dark", "saturated")
    }
    tally = (
        f"{len(fresh)} samples: {counts['ok']} ok, {counts['dark']} dark, "
        f"{counts['saturated']} saturated; {collected.errors} bus errors"
    )
    if not fresh:
        return failed(
            CHECK,
            f"{where}: no sample in {options.timeout_s:g} s ({tally})",
            "the chip answered at setup but not since: check for a loose wire or "
            "a second program using the bus",
        )
    if counts["ok"] == 0:
        return _unusable(where, tally, saturated=counts["saturated"] >= counts["dark"])
    values = [s.lux for s in fresh if s.status == "ok"]
    mean_lux = statistics.fmean(values)
    spread = statistics.pstdev(values) / mean_lux if len(values) > 1 else 0.0
    summary = f"{where}: {mean_lux:.4g} lx, noise σ/μ {100 * spread:.2g} % ({tally})"
    if spread > options.max_relative_noise:
        return warned(
            CHECK,
            summary,
            "the reading jumps: hold the robot still under steady light; a "
            "flickering lamp or a loose wire looks like this",
        )
    configured = getattr(config.controller.filter, "relative_noise", None)
    if configured and spread > CALIBRATION_MISMATCH_FACTOR * configured and len(values) > 2:
        return warned(
            CHECK,
            summary,
            f"controller.filter.relative_noise is {configured:g}: recalibrate "
            "this sensor with `swarm calibrate --config ...`",
        )
    if counts["ok"] < len(fresh) or collected.errors:
        return warned(
            CHECK,
            summary,
            "some samples were not usable: check the light level "
            "where the robot stands and the wiring",
        )
    return passed(CHECK, summary)


def _unusable(where: str, tally: str, *, saturated: bool) -> CheckResult:
    if saturated:
        return failed(
            CHECK,
            f"{where}: only saturated readings ({tally})",
            "the light is above the sensor's range: move the lamp, or lower "
            "the gain / integration time (or set auto_range: true)",
        )
    return failed(
        CHECK,
        f"{where}: only dark readings ({tally})",
        "uncover the sensor window and switch the lamp on; if it stays dark, "
        "check light_sensor.dark_lux (rerun `swarm calibrate`)",
    )
