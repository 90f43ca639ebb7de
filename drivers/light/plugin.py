"""The I2C light sensors as kinds of the agent's registry (onboard.light_sensors)."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any

from drivers.light.config import LIGHT_SENSOR_CONFIG
from onboard.interfaces import LightSensor, OwnPoseSource
from onboard.light_sensors import LightSensorKind


def _open(
    config: Any, own_pose: OwnPoseSource, clock: Callable[[], float]
) -> AbstractContextManager[LightSensor]:
    from drivers.light.factory import open_light_sensor  # the chip drivers, only to open one

    return open_light_sensor(config, clock)


I2C_LIGHT_SENSOR = LightSensorKind(validate=LIGHT_SENSOR_CONFIG.validate_python, open=_open)
"""bh1750, tsl2591 and ads1115_photodiode: one validator (the kinds' tagged union) and one
opener (drivers.light.factory) serve all three."""
