"""A register-level fake I2C bus for the light-sensor driver tests, and a settable clock.

``FakeI2CBus`` has the surface of drivers.light.bus.I2CBus and routes each call to the fake
chip at that address (fake_i2c_bh1750, fake_i2c_tsl2591, fake_i2c_ads1115); an address with
no chip NACKs with OSError(EREMOTEIO), as Linux i2c-dev does. Every fake chip can be told to
fail its next n transactions or all of them (``fail_next``, ``fail_always``), and to lose
its state as in a brown-out (``brown_out``).

A driver that talks to a chip in a way its datasheet does not allow (a command byte without
the command bit, a register that does not exist, an SMBus read on a register-less chip)
raises ``ProtocolViolationError``: an AssertionError, which no driver catches, so the test fails.
"""

from __future__ import annotations

import errno
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any


class ProtocolViolationError(AssertionError):
    """The driver did something the chip's datasheet does not allow."""


class FakeClock:
    """Monotonic seconds that move only when the test says so; callable like time.monotonic."""

    def __init__(self, start_s: float = 100.0) -> None:
        self.now_s = start_s

    def __call__(self) -> float:
        return self.now_s

    def advance(self, seconds: float) -> None:
        assert seconds >= 0.0
        self.now_s += seconds


def nack() -> OSError:
    return OSError(errno.EREMOTEIO, "Remote I/O error")


@dataclass
class Transaction:
    operation: str
    address: int
    register: int | None
    data: tuple[int, ...]


class FakeChip:
    """Base of the fake chips: fault injection; each transaction calls ``_transaction``."""

    name = "chip"

    def __init__(self) -> None:
        self._fail_next = 0
        self.failing = False
        self.transactions = 0

    def fail_next(self, count: int) -> None:
        """The next ``count`` transactions NACK (a glitch, a loose wire for a moment)."""
        self._fail_next = count

    def fail_always(self, failing: bool = True) -> None:
        """Every transaction NACKs until called with False (unplugged, dead chip)."""
        self.failing = failing

    def brown_out(self) -> None:
        """The chip loses power for a moment and comes back in its reset state."""
        raise NotImplementedError

    def _transaction(self) -> None:
        self.transactions += 1
        if self.failing:
            raise nack()
        if self._fail_next > 0:
            self._fail_next -= 1
            raise nack()

    def _unsupported(self, what: str) -> ProtocolViolationError:
        return ProtocolViolationError(f"{self.name} does not support {what}")

    # The bus surface, without the address. Chips override what their datasheet allows.
    def write_byte(self, value: int) -> None:
        raise self._unsupported("SMBus send byte")

    def read_byte_data(self, register: int) -> int:
        raise self._unsupported("SMBus read byte data")

    def write_byte_data(self, register: int, value: int) -> None:
        raise self._unsupported("SMBus write byte data")

    def read_i2c_block_data(self, register: int, length: int) -> list[int]:
        raise self._unsupported("I2C block read")

    def write_i2c_block_data(self, register: int, data: Sequence[int]) -> None:
        raise self._unsupported("I2C block write")

    def read_bytes(self, length: int) -> bytes:
        raise self._unsupported("a plain I2C read")


@dataclass
class FakeI2CBus:
    """An I2C bus with fake chips at their addresses (see the module docstring)."""

    chips: dict[int, FakeChip]
    log: list[Transaction] = field(default_factory=list)
    closed: bool = False

    def _chip(
        self, operation: str, address: int, register: int | None, data: Sequence[int]
    ) -> FakeChip:
        if self.closed:
            raise ProtocolViolationError(f"{operation} on a closed bus")
        for value in (address, *(() if register is None else (register,)), *data):
            if not 0 <= value <= 0xFF:
                raise ProtocolViolationError(f"{operation}: {value} is not a byte")
        self.log.append(Transaction(operation, address, register, tuple(data)))
        chip = self.chips.get(address)
        if chip is None:
            raise nack()
        chip._transaction()
        return chip

    def write_byte(self, i2c_addr: int, value: int) -> None:
        self._chip("write_byte", i2c_addr, None, [value]).write_byte(value)

    def read_byte_data(self, i2c_addr: int, register: int) -> int:
        return self._chip("read_byte_data", i2c_addr, register, []).read_byte_data(register)

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None:
        self._chip("write_byte_data", i2c_addr, register, [value]).write_byte_data(register, value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]:
        chip = self._chip("read_i2c_block_data", i2c_addr, register, [])
        return chip.read_i2c_block_data(register, length)

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None:
        chip = self._chip("write_i2c_block_data", i2c_addr, register, data)
        chip.write_i2c_block_data(register, data)

    def read_bytes(self, i2c_addr: int, length: int) -> bytes:
        return self._chip("read_bytes", i2c_addr, None, []).read_bytes(length)

    def close(self) -> None:
        self.closed = True

    def writes(self, operation: str) -> list[Transaction]:
        return [t for t in self.log if t.operation == operation]


def next_sample(sensor: Any, clock: FakeClock, step_s: float = 0.01, timeout_s: float = 5.0) -> Any:
    """Read as a control loop would, advancing the clock by ``step_s``, until a sample other
    than the one held before arrives; "error" samples (nothing yet) are skipped."""
    before = sensor.sample()
    previous = None if before.status == "error" else before.timestamp_s
    waited = 0.0
    while waited < timeout_s:
        clock.advance(step_s)
        waited += step_s
        current = sensor.sample()
        if current.status != "error" and current.timestamp_s != previous:
            return current
    raise AssertionError(f"no new sample within {timeout_s} s")
