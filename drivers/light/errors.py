"""Errors at the light-sensor boundary, each carrying the data needed to act on it.

Two kinds of failure are kept apart on purpose. Opening a sensor (``open_light_sensor``)
raises: the ground crew or ``swarm doctor`` must learn, before take-off, that the chip is
missing, miswired or is another chip. Once a sensor is running, ``read()`` never raises: a
failed bus transaction becomes a reading with status ``"error"`` (a missing sample), because
one flaky wire must not take the agent down in the air.
"""

from __future__ import annotations


class LightSensorError(Exception):
    """Base of every light-sensor error; ``bus`` is the I2C bus number (``/dev/i2c-N``)."""

    def __init__(self, bus: int, message: str) -> None:
        self.bus = bus
        super().__init__(message)


class BusUnavailableError(LightSensorError):
    """The I2C bus cannot be opened: smbus2 missing, no ``/dev/i2c-N``, or no permission."""

    def __init__(self, bus: int, reason: str) -> None:
        self.reason = reason
        super().__init__(bus, f"I2C bus {bus} is unavailable: {reason}")


class SensorNotRespondingError(LightSensorError):
    """The chip did not answer at ``address`` after the configured retries."""

    def __init__(self, bus: int, address: int, chip: str, reason: str) -> None:
        self.address = address
        self.chip = chip
        self.reason = reason
        super().__init__(
            bus,
            f"{chip} at address 0x{address:02x} on I2C bus {bus} does not respond ({reason}); "
            "check power, SDA/SCL wiring and the address pin, and list devices with "
            f"`i2cdetect -y {bus}`",
        )


class WrongChipError(LightSensorError):
    """Something answered at ``address`` but its identification register is not the chip's."""

    def __init__(self, bus: int, address: int, chip: str, expected_id: int, found_id: int) -> None:
        self.address = address
        self.chip = chip
        self.expected_id = expected_id
        self.found_id = found_id
        super().__init__(
            bus,
            f"the device at 0x{address:02x} on I2C bus {bus} is not a {chip}: identification "
            f"register reads 0x{found_id:02x}, expected 0x{expected_id:02x}",
        )
