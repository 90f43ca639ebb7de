"""BH1750 driver against the opcode-level fake: lux, timing, status, ranging, bus errors."""

from __future__ import annotations

import itertools
import math

import pytest
from fake_i2c import FakeClock, FakeI2CBus, next_sample
from fake_i2c_bh1750 import FakeBh1750

from drivers.light.config import parse_light_sensor_config
from drivers.light.errors import SensorNotRespondingError
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import RECOVERY_INTERVAL_S, PolledLightSensor

ADDRESS = 0x23


def open_bh1750(chip: FakeBh1750, clock: FakeClock, **config: object) -> PolledLightSensor:
    bus = FakeI2CBus({ADDRESS: chip})
    return open_light_sensor(
        parse_light_sensor_config({"kind": "bh1750", **config}), clock, bus=bus
    )


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def test_normal_light_converts_count_by_the_datasheet_formula(clock: FakeClock) -> None:
    # 500 lx in H mode, MTreg 69: count = 500 · 1.2 = 600; lux = 600 / 1.2 = 500.
    chip = FakeBh1750(clock, lux=500.0)
    sensor = open_bh1750(chip, clock, auto_range=False)
    sample = next_sample(sensor, clock)
    assert (sample.status, sample.counts) == ("ok", 600)
    assert sample.lux == pytest.approx(500.0)


def test_high2_mode_and_mtreg_scale_the_count(clock: FakeClock) -> None:
    # H2 at MTreg 138: count = 100 · 1.2 · 138/69 · 2 = 480; lux = 480 / 1.2 · 69/138 / 2.
    chip = FakeBh1750(clock, lux=100.0)
    sensor = open_bh1750(chip, clock, auto_range=False, resolution="high2", mtreg=138)
    sample = next_sample(sensor, clock)
    assert sample.counts == 480
    assert sample.lux == pytest.approx(100.0)
    assert chip.mtreg == 138


def test_reading_waits_for_the_datasheet_maximum_and_is_timestamped_mid_window(
    clock: FakeClock,
) -> None:
    chip = FakeBh1750(clock, lux=300.0)
    chip.time_factor = 1.5  # a slow chip, at the datasheet's 180 ms maximum
    sensor = open_bh1750(chip, clock, auto_range=False)
    started = clock()
    clock.advance(0.17)
    assert sensor.read().status == "error"  # nothing finished yet: a missing sample
    clock.advance(0.011)
    reading = sensor.read()
    assert reading.status == "ok"
    assert reading.lux == pytest.approx(300.0)
    assert reading.timestamp_s == pytest.approx(started + 0.060)  # middle of typical 120 ms


def test_each_sample_is_fresh_not_the_previous_register_content(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=100.0)
    sensor = open_bh1750(chip, clock, auto_range=False)
    first = next_sample(sensor, clock)
    # Until the next conversion is read, the same sample (same timestamp) comes back.
    clock.advance(0.05)
    assert sensor.sample() == first
    chip.lux = 400.0
    second = next_sample(sensor, clock)
    assert first.lux == pytest.approx(100.0)
    assert second.lux == pytest.approx(400.0)
    assert second.timestamp_s > first.timestamp_s
    assert chip.measurements == 2


def test_darkness_is_reported_dark_with_no_lux(clock: FakeClock) -> None:
    sensor = open_bh1750(FakeBh1750(clock, lux=0.0), clock, auto_range=False)
    reading = next_sample(sensor, clock).reading()
    assert reading.status == "dark"
    assert math.isnan(reading.lux)
    assert not reading.usable


def test_below_one_count_over_the_dark_level_is_dark(clock: FakeClock) -> None:
    # dark_lux 2.0 (calibrated), light 2.5 lx: 0.5 lx above dark < one count (0.83 lx).
    sensor = open_bh1750(FakeBh1750(clock, lux=2.5), clock, auto_range=False, dark_lux=2.0)
    sample = next_sample(sensor, clock)
    assert sample.status == "dark"
    assert sample.raw_lux == pytest.approx(2.5)


def test_dark_lux_is_subtracted(clock: FakeClock) -> None:
    sensor = open_bh1750(FakeBh1750(clock, lux=500.0), clock, auto_range=False, dark_lux=5.0)
    assert next_sample(sensor, clock).lux == pytest.approx(495.0)


def test_saturation_is_reported_saturated_with_no_lux(clock: FakeClock) -> None:
    # Least sensitive setting (H, MTreg 31) saturates above 65535 / 1.2 · 69/31 = 121.6 klx.
    chip = FakeBh1750(clock, lux=150_000.0)
    sensor = open_bh1750(chip, clock, auto_range=False, resolution="high", mtreg=31)
    reading = next_sample(sensor, clock).reading()
    assert reading.status == "saturated"
    assert math.isnan(reading.lux)


def test_auto_range_steps_up_in_dim_light(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=20.0)
    sensor = open_bh1750(chip, clock)
    first = next_sample(sensor, clock)
    assert first.range_label == "high/MTreg=69"
    later = [next_sample(sensor, clock) for _ in range(3)]
    # max_measurement_time_ms 400 allows H2 with MTreg 138 (360 ms), not 254 (663 ms).
    assert [s.range_label for s in later] == ["high2/MTreg=138"] * 3
    assert all(s.lux == pytest.approx(20.0, abs=s.lux_per_count) for s in later)


def test_auto_range_steps_down_out_of_saturation(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=60_000.0)  # 72000 counts at H/69: saturated
    sensor = open_bh1750(chip, clock)
    first = next_sample(sensor, clock)
    second = next_sample(sensor, clock)
    assert first.status == "saturated"
    assert (second.status, second.range_label) == ("ok", "high/MTreg=31")
    assert second.lux == pytest.approx(60_000.0, abs=second.lux_per_count)


def test_auto_range_does_not_hunt_with_noisy_light_near_a_threshold(clock: FakeClock) -> None:
    # From high/69 the driver steps up to high2/69 below 0.4 · 65535 · 0.417 = 10922 lx; at
    # 10900 lx ± 3 % the readings straddle that, and hysteresis must keep the range still.
    chip = FakeBh1750(clock, lux=10_900.0, seed=3)
    chip.relative_noise = 0.03
    sensor = open_bh1750(chip, clock)
    labels = [next_sample(sensor, clock).range_label for _ in range(60)]
    changes = sum(a != b for a, b in itertools.pairwise(labels))
    assert changes <= 1


def test_mtreg_survives_a_brown_out(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=100.0)
    sensor = open_bh1750(chip, clock, auto_range=False, resolution="high2", mtreg=138)
    next_sample(sensor, clock)
    chip.brown_out()  # MTreg back to 69 and the measurement lost, without any bus error
    interrupted = next_sample(sensor, clock)
    after = next_sample(sensor, clock)
    # The lost measurement reads 0 (dark, no lux); the next is right because MTreg is
    # written again: at 69 it would read 50 lx, a plausible but wrong value.
    assert interrupted.status == "dark"
    assert (after.status, after.lux) == ("ok", pytest.approx(100.0))


def test_transient_bus_errors_are_retried_without_losing_the_sample(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=250.0)
    sensor = open_bh1750(chip, clock, auto_range=False, i2c_retries=2)
    next_sample(sensor, clock)
    chip.fail_next(2)
    statuses = []
    for _ in range(40):
        clock.advance(0.01)
        statuses.append(sensor.read().status)
    assert "error" not in statuses


def test_persistent_bus_errors_become_missing_samples_then_recover(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=250.0)
    sensor = open_bh1750(chip, clock, auto_range=False, i2c_retries=2)
    next_sample(sensor, clock)
    chip.fail_always()
    readings = []
    while not readings or readings[-1].status != "error":
        clock.advance(0.01)
        readings.append(sensor.read())  # never raises
    assert math.isnan(readings[-1].lux)
    # While failing, the bus is left alone for the recovery interval, however often the
    # agent reads; then one setup is tried (1 + 2 retries transactions).
    attempts = chip.transactions
    for _ in range(int(RECOVERY_INTERVAL_S / 0.01) - 1):
        clock.advance(0.01)
        assert sensor.read().status == "error"
    assert chip.transactions == attempts
    clock.advance(0.02)
    assert sensor.read().status == "error"
    assert chip.transactions == attempts + 3
    chip.fail_always(False)
    sample = next_sample(sensor, clock)
    assert (sample.status, sample.lux) == ("ok", pytest.approx(250.0))


def test_open_raises_when_no_chip_answers(clock: FakeClock) -> None:
    config = parse_light_sensor_config({"kind": "bh1750", "address": 0x5C})
    with pytest.raises(SensorNotRespondingError) as raised:
        open_light_sensor(config, clock, bus=FakeI2CBus({ADDRESS: FakeBh1750(clock)}))
    assert raised.value.address == 0x5C
    assert "0x5c" in str(raised.value)


def test_close_powers_the_chip_down(clock: FakeClock) -> None:
    chip = FakeBh1750(clock, lux=100.0)
    with open_bh1750(chip, clock, auto_range=False) as sensor:
        next_sample(sensor, clock)
        chip.powered = True
    assert not chip.powered
