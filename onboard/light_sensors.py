"""Light sensor kinds: a registry, so the agent opens whatever ``light_sensor.kind`` names
without knowing which package implements it.

Each kind is an entry point of the ``swarm.light_sensors`` group (pyproject.toml) naming a
``LightSensorKind``: how to validate a ``light_sensor:`` mapping of that kind, and how to
open it as an onboard.interfaces.LightSensor. drivers.light registers the I2C chips
(bh1750, tsl2591, ads1115_photodiode); sim_hil registers ``simulated``, the sensor of SITL
runs. The agent's config and wiring look a kind up here and never import either package for
it, so the agent cannot tell a simulated sensor from a chip.
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any

from onboard.interfaces import LightSensor, OwnPoseSource

ENTRY_POINT_GROUP = "swarm.light_sensors"


@dataclass(frozen=True)
class LightSensorKind:
    """One kind of light sensor, as its package registers it."""

    validate: Callable[[Any], Any]
    """A ``light_sensor:`` mapping of this kind -> its config model (pydantic's
    ValidationError when it is bad, so problems keep their key paths)."""
    open: Callable[[Any, OwnPoseSource, Callable[[], float]], AbstractContextManager[LightSensor]]
    """(validated config, the robot's own pose source, monotonic clock) -> the sensor, as a
    context manager that closes it."""


def light_sensor_kind(kind: str) -> LightSensorKind | None:
    """The registered kind, or None when no installed package registers it."""
    for entry in entry_points(group=ENTRY_POINT_GROUP, name=kind):
        found = entry.load()
        if not isinstance(found, LightSensorKind):
            raise TypeError(
                f"entry point {entry.value} of {ENTRY_POINT_GROUP} is not a LightSensorKind"
            )
        return found
    return None


def installed_kinds() -> tuple[str, ...]:
    return tuple(sorted(entry.name for entry in entry_points(group=ENTRY_POINT_GROUP)))
