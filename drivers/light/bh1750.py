"""ROHM BH1750FVI ambient light sensor: a register-less I2C chip driven by opcodes.

The chip has no registers and no identification: the host sends one-byte opcodes and reads
the 16-bit result with a bare two-byte read (drivers.light.bus). Opcodes (datasheet,
"Instruction Set Architecture"):

    0x00 power down    0x01 power on    0x07 reset (clears the data register; not in power down)
    0x10/0x11/0x13 continuous H / H2 / L resolution mode
    0x20/0x21/0x23 one-time   H / H2 / L resolution mode (powers down when done)
    0b01000_xxx    MTreg bits 7-5       0b011_xxxxx    MTreg bits 4-0

MTreg (31-254, default 69) scales the measurement time and the sensitivity (datasheet,
"Adjust measurement result for influence of optical window"):

    lux = count / 1.2 · (69 / MTreg)        in H and L mode,
    lux = count / 1.2 · (69 / MTreg) / 2    in H2 mode.

Measurement time at MTreg 69 (datasheet, "Electrical Characteristics"): H and H2 typically
120 ms, at most 180 ms; L typically 16 ms, at most 24 ms; both proportional to MTreg.

Why one-time mode: the chip gives no data-ready signal, so in continuous mode the host
cannot know when the value it reads was integrated. A one-time measurement started by the
driver has a known window (start to start + typical time) and is read after the maximum
time, so the reading is fresh and its timestamp is its window's middle. A count of 0xFFFF is
saturation.
"""

from __future__ import annotations

from collections.abc import Sequence

from drivers.light.bus import I2CBus
from drivers.light.config import Bh1750Config, Bh1750Resolution
from drivers.light.ranging import SensorRange
from drivers.light.sampling import ChipResult

POWER_DOWN = 0x00
POWER_ON = 0x01
RESET = 0x07
ONE_TIME = {"high": 0x20, "high2": 0x21, "low": 0x23}
MTREG_HIGH_BITS = 0x40  # | MTreg[7:5]
MTREG_LOW_BITS = 0x60  # | MTreg[4:0]
MTREG_DEFAULT = 69
FULL_SCALE_COUNTS = 0xFFFF

# (typical, maximum) measurement time at MTreg 69 [ms], "Electrical Characteristics".
MEASUREMENT_TIME_MS = {"high": (120.0, 180.0), "high2": (120.0, 180.0), "low": (16.0, 24.0)}

# Auto-ranging ladder, most sensitive first: 0.11 to 1.9 lx per count, 7.4 klx to 122 klx
# full scale; each step about 2x (see drivers.light.ranging for the hysteresis).
AUTO_RANGE_LADDER: tuple[tuple[Bh1750Resolution, int], ...] = (
    ("high2", 254),
    ("high2", 138),
    ("high2", 69),
    ("high", 69),
    ("high", 31),
)
AUTO_RANGE_START = ("high", 69)


def lux_per_count(resolution: Bh1750Resolution, mtreg: int) -> float:
    """lux of one count: 1 / 1.2 · 69 / MTreg, halved in H2 mode (module docstring)."""
    lux = 1.0 / 1.2 * MTREG_DEFAULT / mtreg
    return lux / 2.0 if resolution == "high2" else lux


def sensor_range(resolution: Bh1750Resolution, mtreg: int) -> SensorRange:
    typical_ms, maximum_ms = MEASUREMENT_TIME_MS[resolution]
    scale = mtreg / MTREG_DEFAULT
    return SensorRange(
        label=f"{resolution}/MTreg={mtreg}",
        lux_per_count=lux_per_count(resolution, mtreg),
        full_scale_counts=FULL_SCALE_COUNTS,
        integration_s=typical_ms * scale / 1000.0,
        ready_s=maximum_ms * scale / 1000.0,
    )


def range_settings(config: Bh1750Config) -> tuple[list[tuple[Bh1750Resolution, int]], int]:
    """The chip settings the driver may use, and the index to start at."""
    if not config.auto_range:
        return [(config.resolution or "high", config.mtreg or MTREG_DEFAULT)], 0
    limit_s = config.max_measurement_time_ms / 1000.0
    ladder = [s for s in AUTO_RANGE_LADDER if sensor_range(*s).ready_s <= limit_s]
    start = ladder.index(AUTO_RANGE_START) if AUTO_RANGE_START in ladder else len(ladder) - 1
    return ladder, start


class Bh1750:
    """The BH1750 as a drivers.light.sampling.Chip. Does no I/O until setup()."""

    name = "BH1750"
    free_running = False

    def __init__(
        self, bus: I2CBus, address: int, settings: Sequence[tuple[Bh1750Resolution, int]]
    ) -> None:
        for resolution, mtreg in settings:
            if resolution not in ONE_TIME or not 31 <= mtreg <= 254:
                raise ValueError(f"not a BH1750 setting: {resolution}, MTreg {mtreg}")
        self._bus = bus
        self.address = address
        self._settings = tuple(settings)
        self.ranges = tuple(sensor_range(r, m) for r, m in self._settings)

    def setup(self) -> None:
        # No identity register: an acknowledged opcode is all the chip can show.
        self._bus.write_byte(self.address, POWER_ON)
        self._bus.write_byte(self.address, RESET)

    def start(self, range_index: int) -> None:
        resolution, mtreg = self._settings[range_index]
        # One-time mode left the chip powered down; MTreg is written every time because a
        # brown-out would silently reset it to 69 and scale every reading by 69 / MTreg.
        self._bus.write_byte(self.address, POWER_ON)
        self._bus.write_byte(self.address, MTREG_HIGH_BITS | (mtreg >> 5))
        self._bus.write_byte(self.address, MTREG_LOW_BITS | (mtreg & 0x1F))
        self._bus.write_byte(self.address, ONE_TIME[resolution])

    def fetch(self, range_index: int) -> ChipResult:
        high, low = self._bus.read_bytes(self.address, 2)
        count = (high << 8) | low
        saturated = count >= FULL_SCALE_COUNTS
        return ChipResult(count, count * self.ranges[range_index].lux_per_count, saturated)

    def shutdown(self) -> None:
        self._bus.write_byte(self.address, POWER_DOWN)
