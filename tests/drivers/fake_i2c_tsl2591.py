"""A TSL2591 that follows its datasheet at the register level, with settable light.

Every access starts with the command byte: CMD (bit 7) set and TRANSACTION (bits 6:5) 01
for a register access, 11 for a special function; anything else is a ProtocolViolationError.
Registers: ENABLE 0x00 (PON b0, AEN b1, AIEN b4, SAI b6, NPIEN b7), CONFIG 0x01 (SRESET
b7, AGAIN b5:4, ATIME b2:0), PID 0x11, ID 0x12 = 0x50, STATUS 0x13 (AVALID b0), C0DATAL to
C1DATAH 0x14-0x17; a block read auto-increments, and reading C0DATAL latches the other
three bytes. Reset state: all zero (powered off, low gain, 100 ms).

With PON and AEN set the ADC integrates cycle after cycle, each ATIME long (times
``time_factor``, the oscillator's error); AVALID is set when the first cycle ends and is
cleared with AEN. The datasheet does not say what a gain change in the middle of a cycle
does; the fake takes the physical worst case of an integrating ADC: the cycle goes on, and
its counts mix the two gains in proportion to the time spent at each (a new ATIME restarts
the cycle). The light is given as ``full_spectrum_lux`` (C0 / cpl) and ``ir_ratio``
(C1 / C0); counts are

    C0 = full_spectrum_lux · ATIME_ms · AGAIN / 408,    C1 = ir_ratio · C0,

with AGAIN the datasheet's typical 1, 24.5, 400, 9200, clipped at the datasheet's full
scale (37888 at 100 ms, else 65535). ``set_lux`` sets them from a visible lux.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fake_i2c import FakeChip, FakeClock, ProtocolViolationError

GAIN = {0: 1.0, 1: 24.5, 2: 400.0, 3: 9200.0}
WRITABLE = {0x00, 0x01, 0x04, 0x05, 0x06, 0x07, 0x08, 0x09, 0x0A, 0x0B, 0x0C}
READABLE = WRITABLE | {0x11, 0x12, 0x13, 0x14, 0x15, 0x16, 0x17}


class FakeTsl2591(FakeChip):
    name = "TSL2591"

    def __init__(self, clock: FakeClock, device_id: int = 0x50) -> None:
        super().__init__()
        self.clock = clock
        self.device_id = device_id
        self.full_spectrum_lux = 0.0
        self.ir_ratio = 0.1
        self.time_factor = 1.0
        self.cycles = 0
        self._reset_state()

    def _reset_state(self) -> None:
        self.registers = dict.fromkeys(WRITABLE, 0)
        self.avalid = False
        self.channels = (0, 0)
        self._latched = (0, 0)
        self._cycle_start: float | None = None
        self._segment_start = 0.0
        self._mixed_c0 = 0.0  # counts collected earlier in this cycle at another gain

    def brown_out(self) -> None:
        self._reset_state()

    def set_lux(self, lux: float, ir_ratio: float = 0.1) -> None:
        """Light whose visible lux by the (C0 − 1.64 C1) term is ``lux``."""
        assert ir_ratio < 0.5, "beyond C1/C0 = 0.53 the other term of the formula applies"
        self.ir_ratio = ir_ratio
        self.full_spectrum_lux = lux / (1.0 - 1.64 * ir_ratio)

    @property
    def gain_bits(self) -> int:
        return (self.registers[0x01] >> 4) & 0b11

    @property
    def integration_ms(self) -> int:
        atime = self.registers[0x01] & 0b111
        if atime > 5:
            raise ProtocolViolationError(f"ATIME {atime} is reserved")
        return 100 * (atime + 1)

    def _integrating(self) -> bool:
        return self.registers[0x00] & 0b11 == 0b11

    def _rate_c0(self) -> float:
        """C0 counts of a whole cycle at the current gain and light."""
        return self.full_spectrum_lux * self.integration_ms * GAIN[self.gain_bits] / 408.0

    def _clip(self, c0: float) -> tuple[int, int]:
        full_scale = 37888 if self.integration_ms == 100 else 65535
        c1 = c0 * self.ir_ratio
        return min(math.floor(c0), full_scale), min(math.floor(c1), full_scale)

    def _cycle_s(self) -> float:
        return self.integration_ms / 1000.0 * self.time_factor

    def _update(self) -> None:
        if self._cycle_start is None:
            return
        cycle_s = self._cycle_s()
        done = math.floor((self.clock() - self._cycle_start) / cycle_s)
        if done >= 1:
            cycle_end = self._cycle_start + cycle_s
            remaining = (cycle_end - self._segment_start) / cycle_s
            c0 = self._mixed_c0 + remaining * self._rate_c0() if done == 1 else self._rate_c0()
            self.channels = self._clip(c0)
            self.avalid = True
            self.cycles += done
            self._cycle_start += done * cycle_s
            self._segment_start = self._cycle_start
            self._mixed_c0 = 0.0

    def _change_gain_mid_cycle(self) -> None:
        assert self._cycle_start is not None
        now = self.clock()
        self._mixed_c0 += (now - self._segment_start) / self._cycle_s() * self._rate_c0()
        self._segment_start = now

    def _register(self, command: int) -> int:
        if command & 0xE0 != 0xA0:
            raise ProtocolViolationError(
                f"command byte 0x{command:02x} lacks CMD | normal transaction"
            )
        return command & 0x1F

    def write_byte_data(self, register: int, value: int) -> None:
        address = self._register(register)
        if address not in WRITABLE:
            raise ProtocolViolationError(f"TSL2591 register 0x{address:02x} is not writable")
        self._update()
        if address == 0x01 and value & 0x80:
            self._reset_state()
            return
        was_integrating = self._integrating()
        old_atime = self.registers[0x01] & 0b111
        if address == 0x01 and was_integrating:
            self._change_gain_mid_cycle()
        self.registers[address] = value
        if address == 0x01:
            _ = self.integration_ms  # reserved ATIME values are violations
        if not self._integrating():
            self.avalid = False
            self._cycle_start = None
        elif not was_integrating or (address == 0x01 and value & 0b111 != old_atime):
            self._cycle_start = self._segment_start = self.clock()
            self._mixed_c0 = 0.0

    def _read(self, address: int) -> int:
        if address not in READABLE:
            raise ProtocolViolationError(f"TSL2591 has no register 0x{address:02x}")
        if address == 0x12:
            return self.device_id
        if address == 0x11:
            return 0x00
        if address == 0x13:
            return int(self.avalid)
        if address in (0x14, 0x16):
            if address == 0x14:
                self._latched = self.channels
            value = self._latched[(address - 0x14) // 2]
            return value & 0xFF
        if address in (0x15, 0x17):
            return self._latched[(address - 0x15) // 2] >> 8
        return self.registers[address]

    def read_byte_data(self, register: int) -> int:
        address = self._register(register)
        self._update()
        return self._read(address)

    def read_i2c_block_data(self, register: int, length: int) -> list[int]:
        address = self._register(register)
        self._update()
        return [self._read(address + offset) for offset in range(length)]

    def write_i2c_block_data(self, register: int, data: Sequence[int]) -> None:
        for offset, value in enumerate(data):
            self.write_byte_data(register + offset, value)
