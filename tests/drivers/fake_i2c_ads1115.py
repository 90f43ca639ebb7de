"""An ADS1115 that follows its datasheet at the register level, with settable input volts.

Pointer registers: 0x00 Conversion (read-only), 0x01 Config (reset 0x8583), 0x02 Lo_thresh
(0x8000), 0x03 Hi_thresh (0x7FFF); all 16-bit, MSB first, written and read as two-byte
blocks. Config: OS b15, MUX b14:12, PGA b11:9, MODE b8, DR b7:5, comparator b4:0.

Writing Config with OS = 1 in single-shot mode (MODE = 1) starts one conversion lasting
1/DR (times ``time_factor``: the datasheet allows the rate to be 10 % off); OS reads 0 until
it ends, then 1, and the Conversion register holds

    code = clamp(round(V · 32768 / FS), −32768, 32767),   V = V(AINp) − V(AINn),

with the inputs set in ``volts`` (AIN0-AIN3, volts against GND) at the end of the
conversion. Continuous mode (MODE = 0) converts again and again. ``volts_noise`` adds
Gaussian noise per conversion.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from fake_i2c import FakeChip, FakeClock, ProtocolViolationError

MUX = {
    0: (0, 1),
    1: (0, 3),
    2: (1, 3),
    3: (2, 3),
    4: (0, None),
    5: (1, None),
    6: (2, None),
    7: (3, None),
}
FULL_SCALE = {0: 6.144, 1: 4.096, 2: 2.048, 3: 1.024, 4: 0.512, 5: 0.256, 6: 0.256, 7: 0.256}
RATE = {0: 8, 1: 16, 2: 32, 3: 64, 4: 128, 5: 250, 6: 475, 7: 860}
RESET = {0x00: 0x0000, 0x01: 0x8583, 0x02: 0x8000, 0x03: 0x7FFF}


class FakeAds1115(FakeChip):
    name = "ADS1115"

    def __init__(self, clock: FakeClock, seed: int = 0) -> None:
        super().__init__()
        self.clock = clock
        self.volts = [0.0, 0.0, 0.0, 0.0]
        self.volts_noise = 0.0
        self.time_factor = 1.0
        self.conversions = 0
        self._rng = np.random.default_rng(seed)
        self._reset_state()

    def _reset_state(self) -> None:
        self.registers = dict(RESET)
        self._busy_until: float | None = None

    def brown_out(self) -> None:
        self._reset_state()

    @property
    def config(self) -> int:
        return self.registers[0x01]

    def _conversion_s(self) -> float:
        return 1.0 / RATE[(self.config >> 5) & 0b111] * self.time_factor

    def _code(self) -> int:
        positive, negative = MUX[(self.config >> 12) & 0b111]
        volts = self.volts[positive] - (0.0 if negative is None else self.volts[negative])
        if self.volts_noise > 0.0:
            volts += self.volts_noise * self._rng.standard_normal()
        code = round(volts * 32768 / FULL_SCALE[(self.config >> 9) & 0b111])
        return max(-32768, min(32767, code))

    def _update(self) -> None:
        while self._busy_until is not None and self.clock() >= self._busy_until:
            code = self._code()
            self.registers[0x00] = code & 0xFFFF
            self.conversions += 1
            if self.config & 0x0100:  # single-shot: done, powered down
                self._busy_until = None
            else:
                self._busy_until += self._conversion_s()

    def write_i2c_block_data(self, register: int, data: Sequence[int]) -> None:
        if register not in (0x01, 0x02, 0x03):
            raise ProtocolViolationError(f"ADS1115 pointer 0x{register:02x} is not writable")
        if len(data) != 2:
            raise ProtocolViolationError(f"ADS1115 registers are 16 bits, wrote {len(data)} bytes")
        self._update()
        value = data[0] << 8 | data[1]
        if register != 0x01:
            self.registers[register] = value
            return
        single_shot = bool(value & 0x0100)
        start = bool(value & 0x8000)
        self.registers[0x01] = value & 0x7FFF
        # Continuous mode converts at once; single-shot only on OS = 1 and when idle.
        if not single_shot or (start and self._busy_until is None):
            self._busy_until = self.clock() + self._conversion_s()

    def read_i2c_block_data(self, register: int, length: int) -> list[int]:
        if register not in RESET:
            raise ProtocolViolationError(f"ADS1115 has no pointer register 0x{register:02x}")
        if length != 2:
            raise ProtocolViolationError(f"ADS1115 registers are 16 bits, read {length} bytes")
        self._update()
        value = self.registers[register]
        if register == 0x01:
            # OS reads 1 only when a single-shot device is not converting.
            value &= 0x7FFF
            if self.config & 0x0100 and self._busy_until is None:
                value |= 0x8000
        return [value >> 8, value & 0xFF]
