"""``swarm calibrate``: fit the light sensor's dark level and noise and write them to the config.

    swarm calibrate --config robots/blimp3.yaml [--samples 50] [--reference-lux 40]

Thin wiring around drivers.light.calibration: read the robot config, open the sensor it
names, record the dark phase (sensor covered) and the lit phase (steady light where the
robots fly), fit, check that the updated config is still valid, and write it (the previous
file is kept as ``<file>.bak``; YAML comments are not preserved by the rewrite).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click
import yaml
from pydantic import ValidationError

from drivers.light.calibration import (
    CalibrationError,
    SensorCalibration,
    apply_calibration,
    collect_samples,
    fit_sensor_noise,
)
from drivers.light.config import parse_light_sensor_config
from drivers.light.errors import LightSensorError
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import LightSample, PolledLightSensor
from onboard.config import ConfigError, ControllerConfig, format_validation_error, load_yaml_mapping

# The clock and sleep of the sampling loop; tests replace them with a fake clock.
clock: Callable[[], float] = time.monotonic
sleep: Callable[[float], None] = time.sleep

DARK_INSTRUCTIONS = (
    "Dark phase: cover the light sensor completely (an opaque cap or black tape over the "
    "window; a hand lets light through)."
)
LIT_INSTRUCTIONS = (
    "Lit phase: uncover the sensor and hold the robot still under steady light, at the "
    "dimmest place it will fly (or give --reference-lux for that light level)."
)


def wait_for_operator(message: str, skip: bool) -> None:
    click.echo(message)
    if not skip:
        click.prompt("Press Enter when ready", default="", show_default=False)


def _phase(sensor: PolledLightSensor, count: int, phase: str) -> list[LightSample]:
    slowest_s = max(r.ready_s for r in sensor.chip.ranges)
    timeout_s = 10.0 + 3.0 * slowest_s * count
    click.echo(f"  recording {count} samples (at most {timeout_s:.0f} s) ...")
    samples = collect_samples(
        sensor, count, phase=phase, clock=clock, sleep=sleep, timeout_s=timeout_s
    )
    click.echo(f"  done, range {samples[-1].range_label}")
    return samples


def _validated(document: dict[str, Any], source: str) -> None:
    """The updated config must still load: light_sensor and controller sections."""
    parse_light_sensor_config(document["light_sensor"], source=source)
    try:
        ControllerConfig.model_validate(document["controller"])
    except ValidationError as exc:
        lines = format_validation_error(exc, document["controller"], root="controller")
        raise ConfigError(source, lines) from None


def write_config(path: Path, document: dict[str, Any]) -> Path:
    """Replace ``path`` atomically with ``document``; the old file is kept as path.bak."""
    backup = path.with_name(path.name + ".bak")
    shutil.copy2(path, backup)
    text = yaml.safe_dump(document, sort_keys=False, default_flow_style=False)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(handle, "w") as stream:
            stream.write(text)
        shutil.copymode(path, temporary)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return backup


def _report(calibration: SensorCalibration) -> None:
    c = calibration
    click.echo(
        "\n".join(
            [
                "Calibration:",
                f"  dark level       dark_lux       = {c.dark_lux:.4g} lx "
                f"(noise {c.dark_noise_lux:.3g} lx, {c.dark_samples} samples)",
                f"  lit level        {c.lit_lux:.4g} lx above dark "
                f"(noise {c.lit_noise_lux:.3g} lx, {c.lit_samples} samples)",
                f"  relative noise   relative_noise = {c.relative_noise:.4g}",
                f"  z noise floor    noise_floor    = {c.noise_floor:.4g} (1/lx, at "
                f"{c.reference_lux:.4g} lx)",
            ]
        )
    )


@click.command("calibrate")
@click.option(
    "--config",
    "config_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The robot's config file; its light_sensor and controller.filter are updated.",
)
@click.option(
    "--samples", default=50, show_default=True, type=click.IntRange(min=10), help="Per phase."
)
@click.option(
    "--reference-lux",
    type=click.FloatRange(min=0.0, min_open=True),
    default=None,
    help="Dimmest light the robots will read in flight [lx]; default: the lit phase's.",
)
@click.option("--yes", "skip_prompts", is_flag=True, help="Do not wait for Enter between phases.")
@click.option("--dry-run", is_flag=True, help="Print the calibration, do not write the file.")
def calibrate_command(
    config_path: Path,
    samples: int,
    reference_lux: float | None,
    skip_prompts: bool,
    dry_run: bool,
) -> None:
    """Record the light sensor's dark level and noise and write them to the robot config."""
    try:
        document = load_yaml_mapping(config_path)
        light_config = parse_light_sensor_config(
            document.get("light_sensor"), source=str(config_path)
        )
        with open_light_sensor(light_config, clock) as sensor:
            wait_for_operator(DARK_INSTRUCTIONS, skip_prompts)
            dark = _phase(sensor, samples, "dark")
            wait_for_operator(LIT_INSTRUCTIONS, skip_prompts)
            lit = _phase(sensor, samples, "lit")
        calibration = fit_sensor_noise(
            [s.raw_lux for s in dark],
            [s.raw_lux for s in lit],
            dark_resolution_lux=dark[-1].lux_per_count,
            lit_resolution_lux=lit[-1].lux_per_count,
            reference_lux=reference_lux,
        )
        updated = apply_calibration(document, calibration)
        _validated(updated, str(config_path))
    except (ConfigError, LightSensorError, CalibrationError) as exc:
        raise click.ClickException(str(exc)) from exc
    _report(calibration)
    if dry_run:
        click.echo("Dry run: the config file is unchanged.")
        return
    backup = write_config(config_path, updated)
    click.echo(f"Wrote {config_path} (previous version: {backup}).")
