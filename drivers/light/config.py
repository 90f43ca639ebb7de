"""Configuration of the light sensor fitted to a robot: one model per chip, chosen by ``kind``.

A robot config holds it under ``light_sensor:``; it is validated where it enters
(``parse_light_sensor_config``) and errors name the dotted key. Defaults live here only.

    light_sensor:
      kind: bh1750              # or tsl2591, ads1115_photodiode
      bus: 1                    # /dev/i2c-1
      address: 0x23
      auto_range: true          # false: fix the range with resolution/mtreg (gain, ...)
      dark_lux: 0.0             # written by `swarm calibrate`
      min_lux: 0.0              # readings below this (after dark_lux) are reported dark
      i2c_retries: 2            # retries of a failed bus step before a missing sample

Chip-specific keys: BH1750 ``resolution`` (high, high2, low), ``mtreg`` (31-254) and
``max_measurement_time_ms`` (bounds the auto-ranging ladder); TSL2591
``integration_time_ms`` (100-600), ``gain`` (low, medium, high, max) and ``quantity``
(lux, or full_spectrum for infrared-rich lamps); ADS1115 ``channel``, ``full_scale_volts``
(PGA), ``data_rate_sps``, ``lux_per_volt`` and ``saturation_volts``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, TypeAdapter, ValidationError, field_validator, model_validator

from onboard.config import ConfigError, StrictModel, format_validation_error

BH1750_ADDRESSES = (0x23, 0x5C)
TSL2591_ADDRESS = 0x29
ADS1115_ADDRESSES = (0x48, 0x49, 0x4A, 0x4B)
# ADS1115 PGA full-scale ranges (datasheet SBAS444, Table "Full-Scale Range and LSB Size").
ADS1115_FULL_SCALE_VOLTS = (6.144, 4.096, 2.048, 1.024, 0.512, 0.256)

Bh1750Resolution = Literal["high", "high2", "low"]
Tsl2591Gain = Literal["low", "medium", "high", "max"]
Ads1115Channel = Literal[
    "ain0", "ain1", "ain2", "ain3", "ain0-ain1", "ain0-ain3", "ain1-ain3", "ain2-ain3"
]


def _hex_list(addresses: tuple[int, ...]) -> str:
    return ", ".join(f"0x{a:02x}" for a in addresses)


class _I2CLightSensorBase(StrictModel):
    bus: int = Field(1, ge=0)
    auto_range: bool = True
    min_lux: float = Field(0.0, ge=0)
    i2c_retries: int = Field(2, ge=0, le=10)


class Bh1750Config(_I2CLightSensorBase):
    """ROHM BH1750FVI: one channel, 16-bit count, range set by resolution mode and MTreg."""

    kind: Literal["bh1750"] = "bh1750"
    address: int = 0x23
    resolution: Bh1750Resolution | None = None
    mtreg: int | None = Field(None, ge=31, le=254)
    max_measurement_time_ms: float = Field(400.0, ge=81.0)
    dark_lux: float = Field(0.0, ge=0)

    @field_validator("address")
    @classmethod
    def _known_address(cls, address: int) -> int:
        if address not in BH1750_ADDRESSES:
            raise ValueError(
                f"must be {_hex_list(BH1750_ADDRESSES)} (ADDR pin low or high), got 0x{address:02x}"
            )
        return address

    @model_validator(mode="after")
    def _range_or_auto(self) -> Bh1750Config:
        if self.auto_range and (self.resolution is not None or self.mtreg is not None):
            raise ValueError(
                "resolution and mtreg fix the range: set auto_range: false to use them"
            )
        return self


class Tsl2591Config(_I2CLightSensorBase):
    """ams TSL2591: full-spectrum and infrared channels, gain and integration time."""

    kind: Literal["tsl2591"] = "tsl2591"
    address: int = TSL2591_ADDRESS
    integration_time_ms: Literal[100, 200, 300, 400, 500, 600] = 100
    gain: Tsl2591Gain | None = None
    quantity: Literal["lux", "full_spectrum"] = "lux"
    dark_lux: float = Field(0.0, ge=0)

    @field_validator("address")
    @classmethod
    def _fixed_address(cls, address: int) -> int:
        if address != TSL2591_ADDRESS:
            raise ValueError(f"the TSL2591 answers only at 0x29, got 0x{address:02x}")
        return address

    @model_validator(mode="after")
    def _gain_or_auto(self) -> Tsl2591Config:
        if self.auto_range and self.gain is not None:
            raise ValueError("gain fixes the range: set auto_range: false to use it")
        return self


class Ads1115PhotodiodeConfig(_I2CLightSensorBase):
    """A photodiode or phototransistor circuit read by a TI ADS1115 16-bit ADC.

    lux = lux_per_volt · V − dark_lux: the circuit (transimpedance amplifier, or a load
    resistor) must give a voltage that rises in proportion to the light. dark_lux is
    lux_per_volt times the voltage in darkness (amplifier offset, dark current); it may be
    negative for a differential channel. saturation_volts: where the circuit itself stops
    being linear (amplifier output near its supply rail); None if only the ADC limits.
    """

    kind: Literal["ads1115_photodiode"] = "ads1115_photodiode"
    address: int = 0x48
    channel: Ads1115Channel = "ain0"
    full_scale_volts: float | None = None
    data_rate_sps: Literal[8, 16, 32, 64, 128, 250, 475, 860] = 128
    lux_per_volt: float = Field(gt=0)
    saturation_volts: float | None = Field(None, gt=0)
    dark_lux: float = 0.0

    @field_validator("address")
    @classmethod
    def _known_address(cls, address: int) -> int:
        if address not in ADS1115_ADDRESSES:
            raise ValueError(
                f"must be one of {_hex_list(ADS1115_ADDRESSES)} (ADDR pin to GND, VDD, SDA, "
                f"SCL), got 0x{address:02x}"
            )
        return address

    @field_validator("full_scale_volts")
    @classmethod
    def _pga_setting(cls, volts: float | None) -> float | None:
        if volts is not None and volts not in ADS1115_FULL_SCALE_VOLTS:
            raise ValueError(f"must be one of {ADS1115_FULL_SCALE_VOLTS} (the PGA settings)")
        return volts

    @model_validator(mode="after")
    def _range_or_auto(self) -> Ads1115PhotodiodeConfig:
        if self.auto_range and self.full_scale_volts is not None:
            raise ValueError("full_scale_volts fixes the range: set auto_range: false to use it")
        return self


LightSensorConfig = Annotated[
    Bh1750Config | Tsl2591Config | Ads1115PhotodiodeConfig, Field(discriminator="kind")
]
LIGHT_SENSOR_CONFIG: TypeAdapter[Bh1750Config | Tsl2591Config | Ads1115PhotodiodeConfig] = (
    TypeAdapter(LightSensorConfig)
)
"""Validates a ``light_sensor:`` mapping, raising pydantic's ValidationError: a schema that
holds a light_sensor section validates it with this so problems keep their key paths."""


def parse_light_sensor_config(
    section: Any, source: str = "light_sensor"
) -> Bh1750Config | Tsl2591Config | Ads1115PhotodiodeConfig:
    """Validate a ``light_sensor:`` mapping; ConfigError names each bad key as light_sensor.x."""
    try:
        return LIGHT_SENSOR_CONFIG.validate_python(section)
    except ValidationError as exc:
        problems = format_validation_error(exc, section, root="light_sensor")
        raise ConfigError(source, problems) from None  # the problems say all the error did
