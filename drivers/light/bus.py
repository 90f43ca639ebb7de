"""The I2C bus as the light-sensor drivers see it: the small part of smbus2 they use.

Drivers take an ``I2CBus`` rather than an ``smbus2.SMBus``, so tests hand them a
register-level fake (tests/drivers/fake_i2c*.py) and machines without I2C never import
smbus2. The method names and signatures are smbus2's, so an ``smbus2.SMBus`` fits the SMBus
part unchanged.

One operation is not SMBus: a plain I2C read with no command byte in front. The BH1750 has
no registers; it answers a bare two-byte read with its result, and any SMBus read would
first send a command byte that the chip takes as an opcode. smbus2 does it with
``i2c_rdwr(i2c_msg.read(address, n))``; ``SMBus2Bus`` wraps that as ``read_bytes``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

from drivers.light.errors import BusUnavailableError


class I2CBus(Protocol):
    """The bus operations the drivers use. Every method may raise OSError (NACK, timeout)."""

    def write_byte(self, i2c_addr: int, value: int) -> None:
        """SMBus send byte: one byte, no register (BH1750 opcodes)."""
        ...

    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None: ...

    def read_bytes(self, i2c_addr: int, length: int) -> bytes:
        """A plain I2C read of ``length`` bytes with no command byte (not an SMBus call)."""
        ...

    def close(self) -> None: ...


class SMBus2Bus:
    """An ``smbus2.SMBus`` with ``read_bytes`` added; owns the SMBus and closes it.

    ``read_message`` is ``smbus2.i2c_msg.read``, passed in so this module never imports
    smbus2 (the factory does, lazily).
    """

    def __init__(self, smbus: Any, read_message: Callable[[int, int], Any]) -> None:
        self._smbus = smbus
        self._read_message = read_message

    def write_byte(self, i2c_addr: int, value: int) -> None:
        self._smbus.write_byte(i2c_addr, value)

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        return int(self._smbus.read_byte_data(i2c_addr, register))

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        self._smbus.write_byte_data(i2c_addr, register, value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        return list(self._smbus.read_i2c_block_data(i2c_addr, register, length))

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None:
        self._smbus.write_i2c_block_data(i2c_addr, register, list(data))

    def read_bytes(self, i2c_addr: int, length: int) -> bytes:
        message = self._read_message(i2c_addr, length)
        self._smbus.i2c_rdwr(message)
        return bytes(message)

    def close(self) -> None:
        self._smbus.close()

    def __enter__(self) -> SMBus2Bus:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def open_i2c_bus(bus: int) -> SMBus2Bus:
    """Open ``/dev/i2c-<bus>`` with smbus2, imported here so only hardware needs it."""
    try:
        import smbus2
    except ImportError as exc:
        raise BusUnavailableError(
            bus,
            f"smbus2 is not installed ({exc}); install the robot extra: pip install "
            "'.[robot]' in the checkout, or the release's wheelhouse",
        ) from exc
    try:
        smbus = smbus2.SMBus(bus)
    except FileNotFoundError as exc:
        raise BusUnavailableError(
            bus,
            f"/dev/i2c-{bus} does not exist: enable I2C (Raspberry Pi: raspi-config, "
            "Interface Options, I2C) or check the bus number",
        ) from exc
    except PermissionError as exc:
        raise BusUnavailableError(
            bus, f"no permission to open /dev/i2c-{bus}: add the user to the i2c group"
        ) from exc
    except OSError as exc:
        raise BusUnavailableError(bus, f"cannot open /dev/i2c-{bus}: {exc}") from exc
    return SMBus2Bus(smbus, smbus2.i2c_msg.read)
