"""A photodiode or phototransistor read through a TI ADS1115 16-bit delta-sigma ADC.

The light is measured as a voltage from the sensor's circuit (a photodiode on a
transimpedance amplifier, or a phototransistor with a load resistor), converted with a
configured linear law, lux = lux_per_volt · V − dark_lux.

Registers (datasheet SBAS444, "Register Map"): a pointer byte selects 0x00 Conversion
(16-bit two's complement, big-endian) or 0x01 Config; both are 16 bits, MSB first:

    bit 15     OS        write 1: start a single conversion; read 0: converting, 1: idle
    bits 14:12 MUX       000 AIN0-AIN1, 001 AIN0-AIN3, 010 AIN1-AIN3, 011 AIN2-AIN3,
                         100..111 AIN0..AIN3 against GND
    bits 11:9  PGA       000 ±6.144 V, 001 ±4.096, 010 ±2.048, 011 ±1.024, 100 ±0.512,
                         101 ±0.256 V full scale
    bit 8      MODE      1 single-shot (power-down between conversions), 0 continuous
    bits 7:5   DR        8, 16, 32, 64, 128, 250, 475, 860 samples per second
    bits 4:0   COMP_*    comparator; COMP_QUE = 11 disables it (the ALERT pin is unused)

V = code · FS / 32768; the code saturates at 0x7FFF and 0x8000. Single-shot mode gives
each sample a known window (one conversion, 1/DR long, which the datasheet allows to run
10 % slow) and the OS bit says when it is done. The PGA is the ADC's auto-ranging; at
±6.144 and ±4.096 V the inputs still must stay within the supply (datasheet, "Absolute
Maximum Ratings"), which is why ``saturation_volts`` exists for the circuit's own limit.
There is no identification register: setup writes an idle configuration and checks it
reads back, which a different chip at the same address would not do.
"""

from __future__ import annotations

from drivers.light.bus import I2CBus
from drivers.light.config import ADS1115_FULL_SCALE_VOLTS, Ads1115Channel, Ads1115PhotodiodeConfig
from drivers.light.ranging import SensorRange
from drivers.light.sampling import ChipIdentityError, ChipResult

CONVERSION = 0x00
CONFIG = 0x01
OS_START = 0x8000
OS_IDLE = 0x8000
MODE_SINGLE_SHOT = 0x0100
COMP_QUE_DISABLE = 0x0003
MUX_BITS: dict[Ads1115Channel, int] = {
    "ain0-ain1": 0b000,
    "ain0-ain3": 0b001,
    "ain1-ain3": 0b010,
    "ain2-ain3": 0b011,
    "ain0": 0b100,
    "ain1": 0b101,
    "ain2": 0b110,
    "ain3": 0b111,
}
PGA_BITS = {6.144: 0b000, 4.096: 0b001, 2.048: 0b010, 1.024: 0b011, 0.512: 0b100, 0.256: 0b101}
DR_BITS = {8: 0, 16: 1, 32: 2, 64: 3, 128: 4, 250: 5, 475: 6, 860: 7}
CODE_MAX = 0x7FFF
CODE_MIN = -0x8000
DATA_RATE_TOLERANCE = 1.1
# Auto-ranging over the PGA, most sensitive first; start at ±4.096 V, which covers a 3.3 V
# circuit without saturating.
PGA_LADDER = tuple(sorted(ADS1115_FULL_SCALE_VOLTS))
DEFAULT_FULL_SCALE_VOLTS = 4.096


def config_word(channel: Ads1115Channel, full_scale_volts: float, data_rate_sps: int) -> int:
    """The Config register for one single-shot conversion (module docstring)."""
    return (
        OS_START
        | MUX_BITS[channel] << 12
        | PGA_BITS[full_scale_volts] << 9
        | MODE_SINGLE_SHOT
        | DR_BITS[data_rate_sps] << 5
        | COMP_QUE_DISABLE
    )


def volts_from_code(code: int, full_scale_volts: float) -> float:
    return code * full_scale_volts / 32768.0


def range_settings(config: Ads1115PhotodiodeConfig) -> tuple[list[float], int]:
    """The PGA full scales the driver may use, and the index to start at."""
    if not config.auto_range:
        return [config.full_scale_volts or DEFAULT_FULL_SCALE_VOLTS], 0
    return list(PGA_LADDER), PGA_LADDER.index(DEFAULT_FULL_SCALE_VOLTS)


class Ads1115Photodiode:
    """The ADS1115 and the light sensor on one of its inputs, as a sampling.Chip."""

    name = "ADS1115"
    free_running = False

    def __init__(
        self,
        bus: I2CBus,
        address: int,
        *,
        channel: Ads1115Channel,
        full_scales_volts: list[float],
        data_rate_sps: int,
        lux_per_volt: float,
        saturation_volts: float | None,
    ) -> None:
        for volts in full_scales_volts:
            if volts not in PGA_BITS:
                raise ValueError(f"not an ADS1115 full scale: {volts} V")
        if data_rate_sps not in DR_BITS:
            raise ValueError(f"not an ADS1115 data rate: {data_rate_sps} SPS")
        self._bus = bus
        self.address = address
        self._channel = channel
        self._full_scales = tuple(full_scales_volts)
        self._data_rate_sps = data_rate_sps
        self._lux_per_volt = lux_per_volt
        self._saturation_volts = saturation_volts
        conversion_s = 1.0 / data_rate_sps
        self.ranges = tuple(
            SensorRange(
                label=f"±{volts}V/{channel}",
                lux_per_count=lux_per_volt * volts / 32768.0,
                full_scale_counts=CODE_MAX,
                integration_s=conversion_s,
                ready_s=conversion_s * DATA_RATE_TOLERANCE,
            )
            for volts in self._full_scales
        )

    def _write_config(self, word: int) -> None:
        self._bus.write_i2c_block_data(self.address, CONFIG, [word >> 8, word & 0xFF])

    def _read_register(self, register: int) -> int:
        high, low = self._bus.read_i2c_block_data(self.address, register, 2)
        return (high << 8) | low

    def setup(self) -> None:
        idle = config_word(self._channel, self._full_scales[0], self._data_rate_sps) & ~OS_START
        self._write_config(idle)
        found = self._read_register(CONFIG)
        # OS reads 1 when idle; every other bit must read back as written.
        if found & ~OS_IDLE != idle:
            raise ChipIdentityError(idle, found & ~OS_IDLE)

    def start(self, range_index: int) -> None:
        volts = self._full_scales[range_index]
        self._write_config(config_word(self._channel, volts, self._data_rate_sps))

    def fetch(self, range_index: int) -> ChipResult | None:
        if not self._read_register(CONFIG) & OS_IDLE:
            return None
        code = self._read_register(CONVERSION)
        if code & 0x8000:
            code -= 0x10000
        volts = volts_from_code(code, self._full_scales[range_index])
        saturated = (
            code >= CODE_MAX
            or code <= CODE_MIN
            or (self._saturation_volts is not None and volts >= self._saturation_volts)
        )
        raw_lux = float("nan") if saturated else self._lux_per_volt * volts
        return ChipResult(abs(code), raw_lux, saturated)

    def shutdown(self) -> None:
        # Single-shot mode powers down after each conversion; leave it idle in that mode.
        idle = config_word(self._channel, self._full_scales[0], self._data_rate_sps) & ~OS_START
        self._write_config(idle)
