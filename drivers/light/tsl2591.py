"""ams TSL2591 light-to-digital converter: two photodiode channels, gain and integration time.

Channel 0 sees visible and infrared light, channel 1 infrared only; the lux estimate
subtracts the infrared share. Registers (datasheet DS000338, "Register Set"), each
addressed through the command byte 0xA0 | register (CMD bit 7, TRANSACTION 01 = normal):

    0x00 ENABLE   NPIEN b7, SAI b6, AIEN b4, AEN b1 (ALS on), PON b0 (oscillator on)
    0x01 CONFIG   SRESET b7, AGAIN b5:4, ATIME b2:0 (100 ms · (ATIME + 1))
    0x12 ID       reads 0x50
    0x13 STATUS   AVALID b0: an integration has finished since AEN was set
    0x14-0x17     C0DATAL, C0DATAH, C1DATAL, C1DATAH (reading C0DATAL latches the rest,
                  so the four bytes are read in one block to get one consistent pair)

Gain scaling relative to low gain (datasheet, "Optical Characteristics", typical): low 1,
medium 24.5, high 400, maximum 9200 (channel 0; Adafruit's library uses 25, 428 and 9876,
which differ within the datasheet's spread: a range change can step the reading by a few
percent). Full scale: 65535 counts, but less at 100 ms, where the ADC runs fewer cycles
(the datasheet's ATIME table gives 37888; Adafruit's library uses 36863 = 0x8FFF). We take
the lower of the two, so a saturated reading is never mistaken for a valid one.

Lux (ams/TAOS application note, coefficients as in Adafruit's TSL2591 library), with the
counts per lux cpl = ATIME_ms · AGAIN / DF and DF = 408:

    lux = max((C0 − 1.64 C1) / cpl, (0.59 C0 − 0.86 C1) / cpl)

With an infrared-rich lamp (incandescent, halogen) both terms can be ≤ 0 while the chip is
far from dark: the visible estimate is then reported "dark". For source seeking only a
monotone intensity matters, and ``quantity: full_spectrum`` reports C0 / cpl instead, which
does not cancel out. Per sample the driver clears AEN, writes CONFIG and sets AEN again, so
AVALID means "integrated in the range just set" and the window starts when the driver says.
"""

from __future__ import annotations

import logging
from typing import Literal

from drivers.light.bus import I2CBus
from drivers.light.config import Tsl2591Config, Tsl2591Gain
from drivers.light.ranging import SensorRange
from drivers.light.sampling import ChipIdentityError, ChipResult

LOG = logging.getLogger("drivers.light")

COMMAND = 0xA0
ENABLE = 0x00
CONFIG = 0x01
DEVICE_ID = 0x12
STATUS = 0x13
C0DATAL = 0x14
ENABLE_PON = 0x01
ENABLE_AEN = 0x02
STATUS_AVALID = 0x01
EXPECTED_ID = 0x50

GAIN_BITS: dict[Tsl2591Gain, int] = {"low": 0x00, "medium": 0x10, "high": 0x20, "max": 0x30}
GAIN_FACTOR: dict[Tsl2591Gain, float] = {"low": 1.0, "medium": 24.5, "high": 400.0, "max": 9200.0}
LUX_DF = 408.0
LUX_COEF_B = 1.64
LUX_COEF_C = 0.59
LUX_COEF_D = 0.86
FULL_SCALE_100MS = 36863
FULL_SCALE = 65535
# The AVALID flag decides when data are ready; this margin only avoids polling too early
# on an oscillator that runs a little slow.
READY_MARGIN = 1.1
# Auto-ranging over gain, most sensitive first; the integration time stays as configured
# because it sets the sample rate.
GAIN_LADDER: tuple[Tsl2591Gain, ...] = ("max", "high", "medium", "low")
IR_WARNING_COUNTS = 100

Quantity = Literal["lux", "full_spectrum"]


def counts_per_lux(integration_time_ms: int, gain: Tsl2591Gain) -> float:
    return integration_time_ms * GAIN_FACTOR[gain] / LUX_DF


def full_scale_counts(integration_time_ms: int) -> int:
    return FULL_SCALE_100MS if integration_time_ms == 100 else FULL_SCALE


def lux_from_counts(
    channel0: int, channel1: int, integration_time_ms: int, gain: Tsl2591Gain, quantity: Quantity
) -> float:
    """The formula of the module docstring (may be ≤ 0 for infrared-rich light)."""
    cpl = counts_per_lux(integration_time_ms, gain)
    if quantity == "full_spectrum":
        return channel0 / cpl
    lux1 = (channel0 - LUX_COEF_B * channel1) / cpl
    lux2 = (LUX_COEF_C * channel0 - LUX_COEF_D * channel1) / cpl
    return max(lux1, lux2)


def range_settings(config: Tsl2591Config) -> tuple[list[Tsl2591Gain], int]:
    """The gains the driver may use, and the index to start at."""
    if not config.auto_range:
        return [config.gain or "medium"], 0
    return list(GAIN_LADDER), GAIN_LADDER.index("medium")


class Tsl2591:
    """The TSL2591 as a drivers.light.sampling.Chip. Does no I/O until setup()."""

    name = "TSL2591"
    free_running = True  # with AEN set it integrates cycle after cycle

    def __init__(
        self,
        bus: I2CBus,
        address: int,
        integration_time_ms: int,
        gains: list[Tsl2591Gain],
        quantity: Quantity,
    ) -> None:
        if integration_time_ms not in (100, 200, 300, 400, 500, 600):
            raise ValueError(f"not a TSL2591 integration time: {integration_time_ms} ms")
        self._bus = bus
        self.address = address
        self._integration_time_ms = integration_time_ms
        self._gains = tuple(gains)
        self._quantity = quantity
        self._warned_infrared = False
        integration_s = integration_time_ms / 1000.0
        self.ranges = tuple(
            SensorRange(
                label=f"gain={gain}/{integration_time_ms}ms",
                lux_per_count=1.0 / counts_per_lux(integration_time_ms, gain),
                full_scale_counts=full_scale_counts(integration_time_ms),
                integration_s=integration_s,
                ready_s=integration_s * READY_MARGIN,
            )
            for gain in self._gains
        )

    def _write(self, register: int, value: int) -> None:
        self._bus.write_byte_data(self.address, COMMAND | register, value)

    def setup(self) -> None:
        found = self._bus.read_byte_data(self.address, COMMAND | DEVICE_ID)
        if found != EXPECTED_ID:
            raise ChipIdentityError(EXPECTED_ID, found)
        self._write(ENABLE, ENABLE_PON)

    def start(self, range_index: int) -> None:
        atime = self._integration_time_ms // 100 - 1
        # AEN off clears AVALID, so the next AVALID belongs to the configuration written now.
        self._write(ENABLE, ENABLE_PON)
        self._write(CONFIG, GAIN_BITS[self._gains[range_index]] | atime)
        self._write(ENABLE, ENABLE_PON | ENABLE_AEN)

    def fetch(self, range_index: int) -> ChipResult | None:
        status = self._bus.read_byte_data(self.address, COMMAND | STATUS)
        if not status & STATUS_AVALID:
            return None
        c0l, c0h, c1l, c1h = self._bus.read_i2c_block_data(self.address, COMMAND | C0DATAL, 4)
        channel0 = (c0h << 8) | c0l
        channel1 = (c1h << 8) | c1l
        full_scale = self.ranges[range_index].full_scale_counts
        if max(channel0, channel1) >= full_scale:
            return ChipResult(max(channel0, channel1), float("nan"), saturated=True)
        gain = self._gains[range_index]
        lux = lux_from_counts(channel0, channel1, self._integration_time_ms, gain, self._quantity)
        if lux <= 0.0 and channel0 >= IR_WARNING_COUNTS and not self._warned_infrared:
            self._warned_infrared = True
            LOG.warning(
                "TSL2591: %d counts but no visible lux (infrared-rich light, C1/C0 = %.2f); "
                "set light_sensor.quantity: full_spectrum for such lamps",
                channel0,
                channel1 / channel0,
            )
        return ChipResult(max(channel0, channel1), max(lux, 0.0), saturated=False)

    def shutdown(self) -> None:
        self._write(ENABLE, 0x00)
