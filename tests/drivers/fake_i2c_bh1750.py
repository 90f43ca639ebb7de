"""A BH1750FVI that follows its datasheet at the opcode level, with a settable true lux.

State machine ("Measurement sequence" and "Instruction Set Architecture"): after power-up
the chip is powered down; only Power On is accepted there (measurement, reset and MTreg
opcodes are ignored, as reset is documented to be). A measurement opcode starts a
measurement taking the typical time (120 ms H/H2, 16 ms L, times MTreg/69, times
``time_factor`` to model a slow chip up to the datasheet maximum of 1.5); until it ends the
data register keeps its previous content, as on the real chip. One-time mode powers down
when done; continuous mode measures again. The count is

    count = floor(lux · 1.2 · MTreg / 69 · (2 in H2 mode)), at most 0xFFFF,

the inverse of the datasheet's lux = count / 1.2 · 69 / MTreg (/ 2 in H2); L mode keeps
only multiples of 4 counts (4 lx resolution). ``relative_noise`` adds Gaussian noise.
"""

from __future__ import annotations

import math

import numpy as np
from fake_i2c import FakeChip, FakeClock, ProtocolViolationError

ONE_TIME = {0x20: "high", 0x21: "high2", 0x23: "low"}
CONTINUOUS = {0x10: "high", 0x11: "high2", 0x13: "low"}
TYPICAL_MS = {"high": 120.0, "high2": 120.0, "low": 16.0}


class FakeBh1750(FakeChip):
    name = "BH1750"

    def __init__(self, clock: FakeClock, lux: float = 0.0, seed: int = 0) -> None:
        super().__init__()
        self.clock = clock
        self.lux = lux
        self.relative_noise = 0.0
        self.time_factor = 1.0
        self._rng = np.random.default_rng(seed)
        self.measurements = 0
        self._reset_state()

    def _reset_state(self) -> None:
        self.powered = False
        self.mtreg = 69
        self.data = 0
        self._measuring: tuple[float, str, bool] | None = None  # start, resolution, one-time

    def brown_out(self) -> None:
        self._reset_state()

    def _count(self, resolution: str) -> int:
        lux = self.lux
        if self.relative_noise > 0.0:
            lux *= 1.0 + self.relative_noise * self._rng.standard_normal()
        count = max(lux, 0.0) * 1.2 * self.mtreg / 69.0 * (2.0 if resolution == "high2" else 1.0)
        count = min(math.floor(count), 0xFFFF)
        return count - count % 4 if resolution == "low" else count

    def _update(self) -> None:
        while self._measuring is not None:
            start, resolution, one_time = self._measuring
            duration_s = TYPICAL_MS[resolution] * self.mtreg / 69.0 * self.time_factor / 1000.0
            if self.clock() < start + duration_s:
                return
            self.data = self._count(resolution)
            self.measurements += 1
            if one_time:
                self._measuring = None
                self.powered = False
            else:
                self._measuring = (start + duration_s, resolution, False)

    def write_byte(self, value: int) -> None:
        self._update()
        if value == 0x00:
            self.powered = False
            self._measuring = None
        elif value == 0x01:
            self.powered = True
        elif not self.powered and (
            value == 0x07
            or value in ONE_TIME
            or value in CONTINUOUS
            or value >> 3 == 0b01000
            or value >> 5 == 0b011
        ):
            return  # ignored in power down
        elif value == 0x07:
            self.data = 0
        elif value >> 3 == 0b01000:
            self.mtreg = (value & 0b111) << 5 | (self.mtreg & 0x1F)
        elif value >> 5 == 0b011:
            self.mtreg = (self.mtreg & 0xE0) | (value & 0x1F)
        elif value in ONE_TIME:
            self._start(ONE_TIME[value], one_time=True)
        elif value in CONTINUOUS:
            self._start(CONTINUOUS[value], one_time=False)
        else:
            raise ProtocolViolationError(f"BH1750 has no opcode 0x{value:02x}")

    def _start(self, resolution: str, one_time: bool) -> None:
        if not 31 <= self.mtreg <= 254:
            raise ProtocolViolationError(
                f"measurement started with MTreg {self.mtreg} outside 31-254"
            )
        self._measuring = (self.clock(), resolution, one_time)

    def read_bytes(self, length: int) -> bytes:
        if length != 2:
            raise ProtocolViolationError(f"BH1750 result is 2 bytes, read {length}")
        self._update()
        return bytes([self.data >> 8, self.data & 0xFF])
