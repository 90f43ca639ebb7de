"""Calibration maths on synthetic readings with known noise, the config update, collection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fake_i2c import FakeClock, FakeI2CBus
from fake_i2c_bh1750 import FakeBh1750

from drivers.light.calibration import (
    CalibrationError,
    SensorCalibration,
    apply_calibration,
    collect_samples,
    fit_sensor_noise,
)
from drivers.light.config import parse_light_sensor_config
from drivers.light.factory import open_light_sensor
from onboard.config import ControllerConfig


def test_statistics_worked_by_hand() -> None:
    # dark 1, 3, ...: mean 2, var = 10 · 1 / 9; lit 102, 98, ...: I = 100 − 2 = 98,
    # var = 10 · 4 / 9; ρ = sqrt(40/9 − 10/9) / 98; σ_0 = sqrt(10/9) / 98².
    calibration = fit_sensor_noise(
        [1.0, 3.0] * 5, [102.0, 98.0] * 5, dark_resolution_lux=0.01, lit_resolution_lux=0.01
    )
    assert calibration.dark_lux == pytest.approx(2.0)
    assert calibration.lit_lux == pytest.approx(98.0)
    assert calibration.relative_noise == pytest.approx(math.sqrt(30 / 9) / 98)
    assert calibration.noise_floor == pytest.approx(math.sqrt(10 / 9) / 98**2)


def test_known_noise_is_recovered_from_synthetic_readings() -> None:
    rng = np.random.default_rng(7)
    dark_std, intensity, rho = 0.5, 200.0, 0.03
    dark = 2.0 + dark_std * rng.standard_normal(4000)
    lit = (
        2.0
        + intensity * (1 + rho * rng.standard_normal(4000))
        + dark_std * rng.standard_normal(4000)
    )
    calibration = fit_sensor_noise(dark, lit, dark_resolution_lux=0.1, lit_resolution_lux=0.1)
    assert calibration.dark_lux == pytest.approx(2.0, abs=4 * dark_std / math.sqrt(4000))
    assert calibration.relative_noise == pytest.approx(rho, rel=0.05)
    assert calibration.noise_floor == pytest.approx(dark_std / intensity**2, rel=0.05)


def test_the_fitted_model_predicts_the_noise_of_z_at_the_reference_intensity() -> None:
    # The filter's R = σ_0² + (ρ z)² must match the spread of z = 1/(reading − dark_lux).
    rng = np.random.default_rng(11)
    dark_std, intensity, rho = 2.0, 60.0, 0.02
    dark = 5.0 + dark_std * rng.standard_normal(5000)
    lit = (
        5.0
        + intensity * (1 + rho * rng.standard_normal(5000))
        + dark_std * rng.standard_normal(5000)
    )
    calibration = fit_sensor_noise(dark, lit, dark_resolution_lux=0.1, lit_resolution_lux=0.1)
    z = 1.0 / (lit - calibration.dark_lux)
    z_mean = 1.0 / intensity
    predicted = math.hypot(calibration.noise_floor, calibration.relative_noise * z_mean)
    assert float(np.std(z)) == pytest.approx(predicted, rel=0.05)


def test_reference_lux_sets_where_the_noise_floor_is_exact() -> None:
    calibration = fit_sensor_noise(
        [1.0, 3.0] * 5,
        [102.0, 98.0] * 5,
        dark_resolution_lux=0.01,
        lit_resolution_lux=0.01,
        reference_lux=20.0,
    )
    assert calibration.noise_floor == pytest.approx(math.sqrt(10 / 9) / 20.0**2)


def test_a_sensor_that_reads_zero_in_the_dark_gets_the_rounding_noise() -> None:
    # BH1750 in H mode: 0.833 lx per count; all-zero dark readings still round by q/sqrt(12).
    q = 1 / 1.2
    calibration = fit_sensor_noise(
        [0.0] * 20, [300.0, 301.0] * 10, dark_resolution_lux=q, lit_resolution_lux=q
    )
    assert calibration.dark_noise_lux == pytest.approx(q / math.sqrt(12))
    assert calibration.noise_floor > 0.0
    assert calibration.relative_noise > 0.0


def test_lit_phase_no_brighter_than_dark_is_refused() -> None:
    with pytest.raises(CalibrationError) as raised:
        fit_sensor_noise(
            [1.0, 3.0] * 10, [2.0, 4.0] * 10, dark_resolution_lux=1, lit_resolution_lux=1
        )
    assert raised.value.phase == "lit"
    assert "uncovered" in str(raised.value)


@pytest.mark.parametrize(
    ("dark", "lit", "phase"),
    [([0.0] * 5, [100.0] * 20, "dark"), ([0.0] * 20, [100.0] * 19 + [math.nan], "lit")],
)
def test_too_few_or_invalid_readings_are_refused(
    dark: list[float], lit: list[float], phase: str
) -> None:
    with pytest.raises(CalibrationError) as raised:
        fit_sensor_noise(dark, lit, dark_resolution_lux=1.0, lit_resolution_lux=1.0)
    assert raised.value.phase == phase


ROBOT = {
    "robot_id": "blimp3",
    "light_sensor": {"kind": "bh1750", "address": 0x23, "dark_lux": 0.0},
    "controller": {
        "mission": {"kind": "source_seeking", "k1": 1.0},
        "measurement": {"kind": "inverse_intensity"},
        "filter": {"kind": "kalman", "process_accel_std": 0.5, "relative_noise": 0.05},
    },
    "autopilot": {"profile": "ardupilot_blimp"},
}


def _calibration() -> SensorCalibration:
    return fit_sensor_noise(
        [1.0, 3.0] * 5, [102.0, 98.0] * 5, dark_resolution_lux=0.01, lit_resolution_lux=0.01
    )


def test_apply_calibration_writes_the_filter_and_dark_level_and_keeps_the_rest() -> None:
    updated = apply_calibration(ROBOT, _calibration())
    assert updated["light_sensor"] == {"kind": "bh1750", "address": 0x23, "dark_lux": 2.0}
    filter_section = updated["controller"]["filter"]
    assert filter_section["kind"] == "kalman"
    assert filter_section["process_accel_std"] == 0.5  # the operator's tuning is kept
    assert filter_section["relative_noise"] == pytest.approx(0.01863, rel=1e-3)
    assert filter_section["noise_floor"] == pytest.approx(1.098e-4, rel=1e-3)
    assert updated["autopilot"] == ROBOT["autopilot"]
    assert updated["controller"]["mission"] == ROBOT["controller"]["mission"]
    assert ROBOT["light_sensor"]["dark_lux"] == 0.0  # the input is not modified
    ControllerConfig.model_validate(updated["controller"])
    parse_light_sensor_config(updated["light_sensor"])


def test_apply_calibration_replaces_a_disabled_filter_and_creates_a_missing_controller() -> None:
    no_filter = {**ROBOT, "controller": {"filter": {"kind": "none"}}}
    assert apply_calibration(no_filter, _calibration())["controller"]["filter"]["kind"] == "kalman"
    bare = {"light_sensor": {"kind": "bh1750"}}
    updated = apply_calibration(bare, _calibration())
    assert set(updated["controller"]["filter"]) == {"kind", "relative_noise", "noise_floor"}


def test_apply_calibration_needs_a_light_sensor_section() -> None:
    with pytest.raises(CalibrationError):
        apply_calibration({"controller": {}}, _calibration())


def _bh1750(clock: FakeClock, chip: FakeBh1750, **config: object):
    settings = parse_light_sensor_config({"kind": "bh1750", **config})
    return open_light_sensor(settings, clock, bus=FakeI2CBus({0x23: chip}))


def test_collection_takes_each_sample_once_and_only_in_one_range() -> None:
    clock = FakeClock()
    chip = FakeBh1750(clock, lux=20.0)
    sensor = _bh1750(clock, chip)  # starts at high/69, steps up to high2/138 in dim light
    samples = collect_samples(
        sensor, 5, phase="lit", clock=clock, sleep=clock.advance, timeout_s=30.0
    )
    assert len({s.timestamp_s for s in samples}) == 5
    assert {s.range_label for s in samples} == {"high2/MTreg=138"}


def test_collection_refuses_saturation_and_gives_up_on_a_silent_sensor() -> None:
    clock = FakeClock()
    chip = FakeBh1750(clock, lux=200_000.0)
    sensor = _bh1750(clock, chip, auto_range=False, resolution="high", mtreg=31)
    with pytest.raises(CalibrationError, match="saturated"):
        collect_samples(sensor, 5, phase="lit", clock=clock, sleep=clock.advance, timeout_s=30.0)
    silent_chip = FakeBh1750(clock, lux=100.0)
    sensor = _bh1750(clock, silent_chip)
    silent_chip.fail_always()
    with pytest.raises(CalibrationError, match="only 0 of 5"):
        collect_samples(sensor, 5, phase="dark", clock=clock, sleep=clock.advance, timeout_s=5.0)


def test_collection_ignores_the_sample_held_from_before_the_phase() -> None:
    # The operator uncovers the sensor: the sample the driver still holds, and the one
    # integrating meanwhile, are from the covered sensor and must not enter the lit phase.
    clock = FakeClock()
    chip = FakeBh1750(clock, lux=0.0)
    sensor = _bh1750(clock, chip, auto_range=False)
    collect_samples(sensor, 3, phase="dark", clock=clock, sleep=clock.advance, timeout_s=30.0)
    chip.lux = 400.0
    lit = collect_samples(sensor, 5, phase="lit", clock=clock, sleep=clock.advance, timeout_s=30.0)
    assert all(s.raw_lux == pytest.approx(400.0) for s in lit)
