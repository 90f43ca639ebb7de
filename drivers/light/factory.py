"""``open_light_sensor``: from a validated ``light_sensor:`` config to a running sensor.

The one place that opens hardware. It imports smbus2 only when no bus is handed in (tests
and ``swarm doctor`` with a fake pass one), builds the chip driver for the config's kind,
and sets the chip up, so that a missing or wrong chip is an exception here, on the
ground, and never later in ``read()``.

    with open_light_sensor(config.light_sensor, clock=time.monotonic) as sensor:
        reading = sensor.read()
"""

from __future__ import annotations

from drivers.light import ads1115, bh1750, tsl2591
from drivers.light.bus import I2CBus, open_i2c_bus
from drivers.light.config import Ads1115PhotodiodeConfig, Bh1750Config, Tsl2591Config
from drivers.light.sampling import Chip, MonotonicClock, PolledLightSensor

AnyLightSensorConfig = Bh1750Config | Tsl2591Config | Ads1115PhotodiodeConfig


def build_chip(config: AnyLightSensorConfig, bus: I2CBus) -> tuple[Chip, int]:
    """The chip driver for ``config`` on ``bus`` and its starting range (no I/O)."""
    if isinstance(config, Bh1750Config):
        settings, start = bh1750.range_settings(config)
        return bh1750.Bh1750(bus, config.address, settings), start
    if isinstance(config, Tsl2591Config):
        gains, start = tsl2591.range_settings(config)
        chip = tsl2591.Tsl2591(
            bus, config.address, config.integration_time_ms, gains, config.quantity
        )
        return chip, start
    full_scales, start = ads1115.range_settings(config)
    chip_ads = ads1115.Ads1115Photodiode(
        bus,
        config.address,
        channel=config.channel,
        full_scales_volts=full_scales,
        data_rate_sps=config.data_rate_sps,
        lux_per_volt=config.lux_per_volt,
        saturation_volts=config.saturation_volts,
    )
    return chip_ads, start


def open_light_sensor(
    config: AnyLightSensorConfig, clock: MonotonicClock, *, bus: I2CBus | None = None
) -> PolledLightSensor:
    """Open the configured sensor and start sampling; a context manager.

    clock: monotonic seconds (``time.monotonic``, or the agent's clock), for timestamps.
    bus: an already open bus (a fake in tests); the sensor then does not close it.
    Raises drivers.light.errors.BusUnavailableError, SensorNotRespondingError or WrongChipError.
    """
    owned = bus is None
    active_bus = open_i2c_bus(config.bus) if bus is None else bus
    try:
        chip, start = build_chip(config, active_bus)
        sensor = PolledLightSensor(
            chip,
            clock,
            bus_number=config.bus,
            auto_range=config.auto_range,
            start_range_index=start,
            dark_lux=config.dark_lux,
            min_lux=config.min_lux,
            retries=config.i2c_retries,
            owned_bus=active_bus if owned else None,
        )
        return sensor.open()
    except BaseException:
        if owned:
            active_bus.close()
        raise
