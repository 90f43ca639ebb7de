"""light_sensor: config validation: defaults, every kind, and errors that name the key."""

from __future__ import annotations

import pytest
import yaml

from drivers.light.config import (
    Ads1115PhotodiodeConfig,
    Bh1750Config,
    Tsl2591Config,
    parse_light_sensor_config,
)
from onboard.config import ConfigError


def test_each_kind_parses_with_its_defaults() -> None:
    bh = parse_light_sensor_config({"kind": "bh1750"})
    tsl = parse_light_sensor_config({"kind": "tsl2591"})
    ads = parse_light_sensor_config({"kind": "ads1115_photodiode", "lux_per_volt": 500})
    assert isinstance(bh, Bh1750Config)
    assert (bh.bus, bh.address, bh.auto_range) == (1, 0x23, True)
    assert isinstance(tsl, Tsl2591Config)
    assert (tsl.address, tsl.integration_time_ms) == (0x29, 100)
    assert isinstance(ads, Ads1115PhotodiodeConfig)
    assert (ads.channel, ads.data_rate_sps) == (
        "ain0",
        128,
    )


def test_hex_addresses_in_yaml_are_read() -> None:
    section = yaml.safe_load("kind: bh1750\naddress: 0x5c\n")
    assert parse_light_sensor_config(section).address == 0x5C


@pytest.mark.parametrize(
    ("section", "expected"),
    [
        ({"kind": "bh1750", "address": 0x24}, "light_sensor.address: "),
        ({"kind": "bh1750", "adress": 0x23}, "light_sensor.adress: unknown key"),
        ({"kind": "bh1750", "mtreg": 100}, "set auto_range: false"),
        ({"kind": "bh1750", "auto_range": False, "mtreg": 300}, "light_sensor.mtreg: "),
        ({"kind": "bh1750", "dark_lux": -1.0}, "light_sensor.dark_lux: "),
        ({"kind": "tsl2591", "address": 0x28}, "only at 0x29"),
        ({"kind": "tsl2591", "integration_time_ms": 150}, "light_sensor.integration_time_ms: "),
        ({"kind": "tsl2591", "gain": "medium"}, "set auto_range: false"),
        ({"kind": "ads1115_photodiode"}, "light_sensor.lux_per_volt: required key is missing"),
        (
            {
                "kind": "ads1115_photodiode",
                "lux_per_volt": 1,
                "auto_range": False,
                "full_scale_volts": 3.3,
            },
            "the PGA settings",
        ),
        ({"kind": "ads1115_photodiode", "lux_per_volt": -2.0}, "light_sensor.lux_per_volt: "),
        (
            {"kind": "ads1115_photodiode", "lux_per_volt": 1, "channel": "ain4"},
            "light_sensor.channel",
        ),
        ({"kind": "photoresistor"}, "does not match any of the expected tags"),
        ({"kind": "bh1750", "i2c_retries": 50}, "light_sensor.i2c_retries: "),
    ],
)
def test_bad_config_is_refused_naming_the_key(section: dict[str, object], expected: str) -> None:
    with pytest.raises(ConfigError) as raised:
        parse_light_sensor_config(section, source="blimp3.yaml")
    assert raised.value.source == "blimp3.yaml"
    assert expected in str(raised.value)


def test_fixed_range_settings_are_accepted_without_auto_range() -> None:
    bh = parse_light_sensor_config(
        {"kind": "bh1750", "auto_range": False, "resolution": "high2", "mtreg": 254}
    )
    assert isinstance(bh, Bh1750Config)
    assert (bh.resolution, bh.mtreg) == ("high2", 254)
