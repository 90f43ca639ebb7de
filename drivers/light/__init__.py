"""Light-sensor drivers (BH1750, TSL2591, photodiode on ADS1115) behind onboard's LightSensor.

Start at ``open_light_sensor`` (drivers.light.factory) with a config from
``parse_light_sensor_config`` (drivers.light.config); ``swarm calibrate`` fits the dark level
and noise of the sensor fitted (drivers.light.calibration, drivers.light.cli).
"""

from drivers.light.config import LightSensorConfig, parse_light_sensor_config
from drivers.light.errors import (
    BusUnavailableError,
    LightSensorError,
    SensorNotRespondingError,
    WrongChipError,
)
from drivers.light.factory import open_light_sensor
from drivers.light.sampling import LightSample, PolledLightSensor

__all__ = [
    "BusUnavailableError",
    "LightSample",
    "LightSensorConfig",
    "LightSensorError",
    "PolledLightSensor",
    "SensorNotRespondingError",
    "WrongChipError",
    "open_light_sensor",
    "parse_light_sensor_config",
]
