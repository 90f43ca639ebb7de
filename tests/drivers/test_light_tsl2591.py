"""TSL2591 driver against the register-level fake: lux formula, status, gain ranging, errors."""

from __future__ import annotations

import logging
import math

import pytest
from fake_i2c import FakeClock, FakeI2CBus, next_sample
from fake_i2c_tsl2591 import FakeTsl2591

from drivers.light.config import parse_light_sensor_config
from drivers.light.errors import SensorNotRespondingError, WrongChipError
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import PolledLightSensor
from drivers.light.tsl2591 import lux_from_counts

ADDRESS = 0x29


def open_tsl2591(chip: FakeTsl2591, clock: FakeClock, **config: object) -> PolledLightSensor:
    bus = FakeI2CBus({ADDRESS: chip})
    return open_light_sensor(
        parse_light_sensor_config({"kind": "tsl2591", **config}), clock, bus=bus
    )


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def test_lux_formula_worked_by_hand() -> None:
    # Medium gain, 100 ms: cpl = 100 · 24.5 / 408 = 6.0049. C0 = 1000, C1 = 200:
    # (1000 − 328) / cpl = 111.91; (590 − 172) / cpl = 69.61; the larger is the lux.
    assert lux_from_counts(1000, 200, 100, "medium", "lux") == pytest.approx(111.91, abs=0.01)
    assert lux_from_counts(1000, 200, 100, "medium", "full_spectrum") == pytest.approx(
        166.53, abs=0.01
    )
    # Infrared-heavy (C1/C0 = 0.8): both terms negative.
    assert lux_from_counts(1000, 800, 100, "medium", "lux") < 0.0


def test_normal_light_reads_its_lux(clock: FakeClock) -> None:
    chip = FakeTsl2591(clock)
    chip.set_lux(250.0, ir_ratio=0.2)
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="medium", integration_time_ms=200)
    sample = next_sample(sensor, clock)
    assert sample.status == "ok"
    assert sample.lux == pytest.approx(250.0, abs=2 * sample.lux_per_count)
    assert chip.registers[0x01] == 0x10 | 0x01  # AGAIN medium, ATIME 200 ms


def test_sample_waits_for_avalid_and_is_timestamped_mid_integration(clock: FakeClock) -> None:
    chip = FakeTsl2591(clock)
    chip.set_lux(100.0)
    chip.time_factor = 1.15  # an oscillator running 15 % slow: beyond the driver's margin
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="medium")
    started = clock()
    clock.advance(0.111)
    assert sensor.read().status == "error"  # AVALID not set yet: nothing to report
    clock.advance(0.005)
    reading = sensor.read()
    assert reading.status == "ok"
    assert reading.timestamp_s == pytest.approx(started + 0.05)


def test_darkness_is_reported_dark_with_no_lux(clock: FakeClock) -> None:
    sensor = open_tsl2591(FakeTsl2591(clock), clock, auto_range=False, gain="max")
    reading = next_sample(sensor, clock).reading()
    assert (reading.status, math.isnan(reading.lux)) == ("dark", True)


def test_infrared_only_light_is_dark_in_lux_but_measured_as_full_spectrum(
    clock: FakeClock, caplog: pytest.LogCaptureFixture
) -> None:
    chip = FakeTsl2591(clock)
    chip.full_spectrum_lux, chip.ir_ratio = 50.0, 0.8  # a halogen lamp, mostly infrared
    with caplog.at_level(logging.WARNING, logger="drivers.light"):
        in_lux = next_sample(open_tsl2591(chip, clock, auto_range=False, gain="medium"), clock)
    assert in_lux.status == "dark"
    assert "full_spectrum" in caplog.text
    full = open_tsl2591(chip, clock, auto_range=False, gain="medium", quantity="full_spectrum")
    sample = next_sample(full, clock)
    assert (sample.status, sample.lux) == ("ok", pytest.approx(50.0, abs=sample.lux_per_count))


def test_saturation_at_100ms_uses_the_lower_full_scale(clock: FakeClock) -> None:
    # Low gain, 100 ms: cpl = 100 / 408 = 0.2451; 152 klx gives C0 = 37254, below the
    # datasheet's 37888 but above the conservative 36863 (0x8FFF): not a valid reading.
    chip = FakeTsl2591(clock)
    chip.full_spectrum_lux, chip.ir_ratio = 152_000.0, 0.1
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="low", integration_time_ms=100)
    reading = next_sample(sensor, clock).reading()
    assert (reading.status, math.isnan(reading.lux)) == ("saturated", True)


def test_saturation_at_full_scale_counts(clock: FakeClock) -> None:
    chip = FakeTsl2591(clock)
    chip.set_lux(5_000.0)
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="max", integration_time_ms=300)
    assert next_sample(sensor, clock).status == "saturated"


def test_auto_range_raises_gain_in_dim_light_and_lowers_it_in_bright(clock: FakeClock) -> None:
    chip = FakeTsl2591(clock)
    chip.set_lux(0.5)
    sensor = open_tsl2591(chip, clock)
    assert next_sample(sensor, clock).range_label == "gain=medium/100ms"
    dim = next_sample(sensor, clock)
    assert dim.range_label == "gain=max/100ms"
    assert dim.lux == pytest.approx(0.5, rel=0.01)
    chip.set_lux(2_000.0)  # saturates max gain
    bright = [next_sample(sensor, clock) for _ in range(4)]
    assert bright[0].status == "saturated"
    assert bright[-1].range_label in ("gain=medium/100ms", "gain=low/100ms")
    assert bright[-1].lux == pytest.approx(2_000.0, rel=0.01)
    assert all(s.status in ("saturated", "ok") for s in bright)


def test_a_gain_change_applies_to_the_next_integration_only(clock: FakeClock) -> None:
    # AEN is cleared before CONFIG is written, so no sample mixes two gains.
    chip = FakeTsl2591(clock)
    chip.set_lux(0.5)
    sensor = open_tsl2591(chip, clock)
    samples = [next_sample(sensor, clock) for _ in range(3)]
    assert all(s.lux == pytest.approx(0.5, rel=0.05) for s in samples if s.status == "ok")


def test_wrong_chip_is_refused_at_open(clock: FakeClock) -> None:
    with pytest.raises(WrongChipError) as raised:
        open_tsl2591(FakeTsl2591(clock, device_id=0x12), clock)
    assert (raised.value.expected_id, raised.value.found_id) == (0x50, 0x12)


def test_missing_chip_is_refused_at_open(clock: FakeClock) -> None:
    chip = FakeTsl2591(clock)
    chip.fail_always()
    with pytest.raises(SensorNotRespondingError):
        open_tsl2591(chip, clock)


def test_transient_errors_are_retried_and_persistent_ones_are_missing_samples(
    clock: FakeClock,
) -> None:
    chip = FakeTsl2591(clock)
    chip.set_lux(80.0)
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="medium", i2c_retries=1)
    next_sample(sensor, clock)
    chip.fail_next(1)
    assert next_sample(sensor, clock).status == "ok"
    chip.fail_always()
    statuses = set()
    for _ in range(50):
        clock.advance(0.01)
        statuses.add(sensor.read().status)
    assert "error" in statuses
    chip.fail_always(False)
    assert next_sample(sensor, clock).lux == pytest.approx(80.0, abs=0.5)


def test_a_chip_reset_in_flight_is_set_up_again(clock: FakeClock) -> None:
    # After a brown-out PON and AEN are clear: AVALID never comes; the driver must notice
    # the stalled conversion, report it missing and set the chip up again.
    chip = FakeTsl2591(clock)
    chip.set_lux(80.0)
    sensor = open_tsl2591(chip, clock, auto_range=False, gain="medium")
    next_sample(sensor, clock)
    chip.brown_out()
    chip.set_lux(80.0)
    statuses = []
    for _ in range(150):
        clock.advance(0.01)
        statuses.append(sensor.read().status)
    assert "error" in statuses
    assert statuses[-1] == "ok"
