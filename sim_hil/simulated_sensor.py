"""A simulated light sensor for process mode: the field evaluated where the vehicle says it is.

In ``swarm sitl`` (and with external SITL or hardware-in-the-loop vehicles) only the light
sensor is simulated. It reads the field at the position the vehicle's autopilot reports (the
agent's own pose source, so the same path as on a robot), with the scenario's noise, clipping
and dropouts, from its own seeded generator. It implements onboard.interfaces.LightSensor;
the agent cannot tell it from a BH1750.

For the paper's virtual fields (convex, non-convex) the "lux" it reports is z itself, as the
Robotarium's projected fields were read.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from pydantic import Field

from onboard.config import StrictModel
from onboard.interfaces import LightReading, LightSensor, OwnPoseSource
from onboard.light_sensors import LightSensorKind
from sim_hil.fields import make_field
from sim_hil.scenario import FieldConfig, SensingConfig
from sim_hil.sensing import SimulatedSensing


class SimulatedLightSensorConfig(StrictModel):
    kind: Literal["simulated"] = "simulated"
    field: FieldConfig
    sensing: SensingConfig = Field(default_factory=SensingConfig)
    seed: int = 0


class SimulatedLightSensor:
    def __init__(
        self,
        config: SimulatedLightSensorConfig,
        pose: OwnPoseSource,
        clock: Callable[[], float],
    ) -> None:
        self._field = make_field(config.field)
        self._sensing = SimulatedSensing(config.sensing, np.random.default_rng(config.seed))
        self._saturation = config.sensing.saturation
        self._pose = pose
        self._clock = clock

    def read(self) -> LightReading:
        now = self._clock()
        pose = self._pose.latest_pose()
        if pose is None:  # no position yet: as a sensor that has not answered
            return LightReading(math.nan, "error", now)
        true = self._field.reading(np.array([[pose.north_m, pose.east_m]]))
        value = float(self._sensing.readings(true)[0])
        if math.isnan(value):
            return LightReading(math.nan, "error", now)
        if self._saturation is not None and value >= self._saturation:
            return LightReading(math.nan, "saturated", now)
        if self._field.measurement == "inverse_intensity" and value <= 0.0:
            return LightReading(math.nan, "dark", now)
        return LightReading(value, "ok", now)

    def close(self) -> None:
        return None


def _open(
    config: SimulatedLightSensorConfig, own_pose: OwnPoseSource, clock: Callable[[], float]
) -> contextlib.AbstractContextManager[LightSensor]:
    return contextlib.nullcontext(SimulatedLightSensor(config, own_pose, clock))


SIMULATED = LightSensorKind(validate=SimulatedLightSensorConfig.model_validate, open=_open)
"""``light_sensor.kind: simulated``, registered as a ``swarm.light_sensors`` entry point."""
