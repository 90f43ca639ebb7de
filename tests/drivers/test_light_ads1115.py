"""Photodiode on an ADS1115 against the register-level fake: config bits, volts to lux,
status, PGA ranging, bus errors."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import pytest
from fake_i2c import FakeChip, FakeClock, FakeI2CBus, next_sample
from fake_i2c_ads1115 import FakeAds1115

from drivers.light.config import parse_light_sensor_config
from drivers.light.errors import SensorNotRespondingError, WrongChipError
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import PolledLightSensor

ADDRESS = 0x48


def open_ads(chip: FakeChip, clock: FakeClock, **config: object) -> PolledLightSensor:
    settings = {"kind": "ads1115_photodiode", "lux_per_volt": 1000.0, **config}
    bus = FakeI2CBus({ADDRESS: chip})
    return open_light_sensor(parse_light_sensor_config(settings), clock, bus=bus)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


def test_volts_convert_to_lux_with_the_configured_law(clock: FakeClock) -> None:
    # 1.5 V at ±4.096 V: code = 1.5 · 32768 / 4.096 = 12000; lux = 1000 lx/V · 1.5 V.
    chip = FakeAds1115(clock)
    chip.volts[0] = 1.5
    sample = next_sample(open_ads(chip, clock, auto_range=False, full_scale_volts=4.096), clock)
    assert (sample.status, sample.counts) == ("ok", 12000)
    assert sample.lux == pytest.approx(1500.0)


def test_config_register_follows_the_datasheet_bit_layout(clock: FakeClock) -> None:
    # OS 1, MUX 110 (AIN2-GND), PGA 010 (±2.048 V), MODE 1, DR 101 (250 SPS), COMP_QUE 11:
    # 1110 0101 1010 0011 = 0xE5A3.
    chip = FakeAds1115(clock)
    chip.volts[2] = 0.5
    bus = FakeI2CBus({ADDRESS: chip})
    config = parse_light_sensor_config(
        {
            "kind": "ads1115_photodiode",
            "lux_per_volt": 10.0,
            "channel": "ain2",
            "auto_range": False,
            "full_scale_volts": 2.048,
            "data_rate_sps": 250,
        }
    )
    sensor = open_light_sensor(config, clock, bus=bus)
    starts = [t.data for t in bus.writes("write_i2c_block_data") if t.data[0] & 0x80]
    assert starts[0] == (0xE5, 0xA3)
    assert next_sample(sensor, clock).lux == pytest.approx(5.0, abs=0.01)


def test_differential_channel_reads_the_difference(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0], chip.volts[1] = 1.25, 0.25
    sensor = open_ads(chip, clock, channel="ain0-ain1", auto_range=False, full_scale_volts=2.048)
    assert next_sample(sensor, clock).lux == pytest.approx(1000.0, abs=0.1)


def test_waits_for_the_os_bit_of_a_slow_conversion(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 1.0
    chip.time_factor = 1.3  # slower than the datasheet's 10 %
    sensor = open_ads(chip, clock, auto_range=False, data_rate_sps=8)
    started = clock()
    clock.advance(1.2 / 8)
    assert sensor.read().status == "error"  # OS still 0: nothing yet
    clock.advance(0.1 / 8 + 0.001)
    reading = sensor.read()
    assert (reading.status, reading.timestamp_s) == ("ok", pytest.approx(started + 0.5 / 8))


def test_dark_offset_is_subtracted_and_darkness_reported(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 0.050  # amplifier offset: 50 lx by the law
    sensor = open_ads(chip, clock, auto_range=False, full_scale_volts=0.256, dark_lux=50.0)
    dark = next_sample(sensor, clock)
    assert (dark.status, math.isnan(dark.lux)) == ("dark", True)
    assert dark.raw_lux == pytest.approx(50.0, abs=0.01)
    chip.volts[0] = 0.150
    assert next_sample(sensor, clock).lux == pytest.approx(100.0, abs=0.01)


def test_adc_full_scale_is_saturation(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 0.3
    sensor = open_ads(chip, clock, auto_range=False, full_scale_volts=0.256)
    reading = next_sample(sensor, clock).reading()
    assert (reading.status, math.isnan(reading.lux)) == ("saturated", True)


def test_circuit_saturation_volts_is_saturation(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 3.2  # the amplifier is at its rail, the ADC is not at full scale
    sensor = open_ads(chip, clock, auto_range=False, saturation_volts=3.1)
    assert next_sample(sensor, clock).status == "saturated"


def test_auto_range_picks_the_pga_for_small_and_large_signals(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 0.1
    sensor = open_ads(chip, clock)
    assert next_sample(sensor, clock).range_label == "±4.096V/ain0"
    small = next_sample(sensor, clock)
    # 0.1 V is 0.39 of ±0.256 V: the most sensitive range, 16x finer than ±4.096 V.
    assert small.range_label == "±0.256V/ain0"
    assert small.lux == pytest.approx(100.0, abs=small.lux_per_count)
    chip.volts[0] = 1.0
    labels = [(s.status, s.range_label) for s in (next_sample(sensor, clock) for _ in range(4))]
    assert labels == [
        ("saturated", "±0.256V/ain0"),
        ("saturated", "±0.512V/ain0"),
        ("ok", "±1.024V/ain0"),  # 0.98 of full scale: above 0.8, one step more
        ("ok", "±2.048V/ain0"),
    ]


def test_auto_range_holds_still_on_a_steady_noisy_signal(clock: FakeClock) -> None:
    chip = FakeAds1115(clock, seed=5)
    chip.volts[0], chip.volts_noise = 0.2048, 0.01  # at 0.4 of ±0.512 V, the step-up point
    sensor = open_ads(chip, clock)
    labels = [next_sample(sensor, clock).range_label for _ in range(80)]
    assert sum(a != b for a, b in itertools.pairwise(labels)) <= 2


class _OtherChip(FakeChip):
    """Something else at 0x48 that acknowledges writes but does not read them back."""

    def write_i2c_block_data(self, register: int, data: Sequence[int]) -> None:
        pass

    def read_i2c_block_data(self, register: int, length: int) -> list[int]:
        return [0x00] * length


def test_a_chip_that_does_not_read_its_config_back_is_refused(clock: FakeClock) -> None:
    with pytest.raises(WrongChipError):
        open_ads(_OtherChip(), clock)


def test_missing_adc_is_refused_at_open(clock: FakeClock) -> None:
    with pytest.raises(SensorNotRespondingError):
        open_ads(FakeAds1115(clock), clock, address=0x49)


def test_bus_errors_transient_then_persistent(clock: FakeClock) -> None:
    chip = FakeAds1115(clock)
    chip.volts[0] = 1.0
    sensor = open_ads(chip, clock, auto_range=False, i2c_retries=3)
    next_sample(sensor, clock)
    chip.fail_next(3)
    assert next_sample(sensor, clock).status == "ok"
    chip.fail_always()
    clock.advance(0.02)
    assert sensor.read().status == "error"
    chip.fail_always(False)
    assert next_sample(sensor, clock).lux == pytest.approx(1000.0, abs=0.2)


def test_an_adc_reset_in_flight_never_gives_a_plausible_lux(clock: FakeClock) -> None:
    # After a power-on reset the ADC is idle with Conversion = 0: the driver reads 0 V
    # (dark, no lux) once, then its next conversion rewrites the whole configuration.
    chip = FakeAds1115(clock)
    chip.volts[0] = 0.1
    sensor = open_ads(chip, clock, auto_range=False, full_scale_volts=0.256)
    next_sample(sensor, clock)
    chip.brown_out()
    interrupted = next_sample(sensor, clock)
    after = next_sample(sensor, clock)
    assert interrupted.status == "dark"
    assert (after.status, after.lux) == ("ok", pytest.approx(100.0, abs=0.01))
