"""Light sensor kinds come from a registry (entry points), not from imports in the agent."""

from __future__ import annotations

import pytest

from onboard.config import ConfigError
from onboard.light_sensors import LightSensorKind, installed_kinds, light_sensor_kind


def test_the_chips_and_the_simulated_sensor_are_registered() -> None:
    assert set(installed_kinds()) == {"bh1750", "tsl2591", "ads1115_photodiode", "simulated"}
    for kind in installed_kinds():
        assert isinstance(light_sensor_kind(kind), LightSensorKind)
    assert light_sensor_kind("no_such_chip") is None


def test_each_kind_validates_its_own_section() -> None:
    from drivers.light.config import Bh1750Config
    from sim_hil.simulated_sensor import SimulatedLightSensorConfig

    chip = light_sensor_kind("bh1750")
    simulated = light_sensor_kind("simulated")
    assert chip is not None
    assert simulated is not None
    assert isinstance(chip.validate({"kind": "bh1750", "bus": 1}), Bh1750Config)
    config = simulated.validate({"kind": "simulated", "field": {"kind": "convex"}})
    assert isinstance(config, SimulatedLightSensorConfig)


def test_an_unregistered_kind_is_refused_naming_the_key() -> None:
    from onboard.agent_config import parse_agent_config

    document = {"robot_id": "r1", "light_sensor": {"kind": "no_such_chip"}}
    with pytest.raises(ConfigError) as raised:
        parse_agent_config(document)
    assert any(p.startswith("light_sensor.kind") for p in raised.value.problems), (
        raised.value.problems
    )
