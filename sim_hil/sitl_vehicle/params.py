"""The vehicle's parameters and the MAVLink parameter protocol that reads and writes them.

A real autopilot has hundreds of parameters; the SITL vehicle carries the few that its
behaviour and its clients depend on: the MAVLink ids (SYSID_THISMAV / MAV_SYS_ID), the GCS
system id RC override is accepted from, the setpoint timeout of the profile (GUID_TIMEOUT,
COM_OF_LOSS_T, RC_OVERRIDE_TIME), the Blimp's maximum velocities and stick calibration.
Which parameters each firmware carries is its behaviour (sim_hil.sitl_vehicle.firmware,
ParameterSpec lists built from the helpers here); the defaults of the behaviour-bearing ones
come from drivers.mavlink.profiles, the facts the driver shares; the rest are the firmware's
documented defaults. This module is the table and the protocol.

The protocol (https://mavlink.io/en/services/parameter.html): PARAM_REQUEST_LIST streams
every PARAM_VALUE with its index and the count; PARAM_REQUEST_READ answers one, by name or,
when param_index >= 0, by index; PARAM_SET stores the value and echoes the PARAM_VALUE (the
echo is the acknowledgement). Unknown names and indices get no answer, as on ArduPilot.

Integer parameters travel in a float field. ArduPilot casts them (1 -> 1.0); PX4 copies
their bytes (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), which the vehicle advertises
in AUTOPILOT_VERSION so that MAVSDK and QGroundControl decode them the same way.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

_INTEGER_RANGE = {
    MAV_PARAM_TYPE_INT8: (-(2**7), 2**7 - 1),
    MAV_PARAM_TYPE_INT16: (-(2**15), 2**15 - 1),
    MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}
PARAM_ID_MAX_CHARS = 16


class ParameterError(ValueError):
    """A parameter could not be set: ``name`` and ``value`` say which, ``reason`` why."""

    def __init__(self, name: str, value: float, reason: str) -> None:
        self.name = name
        self.value = value
        self.reason = reason
        super().__init__(f"parameter {name} = {value}: {reason}")


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its name, MAV_PARAM_TYPE, default and allowed range."""

    name: str
    param_type: int
    default: float
    minimum: float = -math.inf
    maximum: float = math.inf


@dataclass(frozen=True)
class ParameterValue:
    """What a PARAM_VALUE carries: name, value on the wire, type, index and count."""

    name: str
    wire_value: float
    param_type: int
    index: int
    count: int


def real_parameter(
    name: str, default: float, minimum: float = -math.inf, maximum: float = math.inf
) -> ParameterSpec:
    """A REAL32 parameter."""
    return ParameterSpec(name, MAV_PARAM_TYPE_REAL32, default, minimum, maximum)


def int_parameter(
    name: str, default: float, param_type: int = MAV_PARAM_TYPE_INT16
) -> ParameterSpec:
    """An integer parameter allowed its type's whole range."""
    low, high = _INTEGER_RANGE[param_type]
    return ParameterSpec(name, param_type, default, low, high)


# Parameters that are one value under two names (see firmware.profile_parameters).
_ALIASES = {"SYSID_MYGCS": "MAV_GCS_SYSID", "MAV_GCS_SYSID": "SYSID_MYGCS"}


class ParameterTable:
    """Named values in a fixed order (the index the protocol uses), with typed validation."""

    def __init__(self, specs: list[ParameterSpec], bytewise_integers: bool) -> None:
        for spec in specs:
            if len(spec.name) > PARAM_ID_MAX_CHARS:
                raise ValueError(f"parameter name {spec.name!r} is over 16 characters")
        self._specs = {spec.name: spec for spec in specs}
        self._order = [spec.name for spec in specs]
        self._values = {spec.name: float(spec.default) for spec in specs}
        self.bytewise_integers = bytewise_integers

    def __contains__(self, name: object) -> bool:
        return name in self._specs

    def __len__(self) -> int:
        return len(self._order)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str, default: float) -> float:
        return self._values.get(name, default)

    def names(self) -> list[str]:
        return list(self._order)

    def set(self, name: str, value: float) -> float:
        """Store a validated value (integers rounded); returns what was stored."""
        spec = self._specs.get(name)
        if spec is None:
            raise ParameterError(name, value, "no such parameter")
        if not math.isfinite(value):
            raise ParameterError(name, value, "not a finite number")
        if spec.param_type != MAV_PARAM_TYPE_REAL32:
            value = float(round(value))
        if not spec.minimum <= value <= spec.maximum:
            raise ParameterError(name, value, f"outside {spec.minimum}..{spec.maximum}")
        self._values[name] = float(value)
        alias = _ALIASES.get(name)
        if alias is not None and alias in self._values:
            self._values[alias] = float(value)
        return float(value)

    def override(self, values: Mapping[str, float]) -> None:
        """Apply configured overrides; ParameterError names the first bad one."""
        for name, value in values.items():
            self.set(name, value)

    # ---------------------------------------------------------------- the wire encoding
    def _to_wire(self, spec: ParameterSpec, value: float) -> float:
        if self.bytewise_integers and spec.param_type == MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
        return value

    def from_wire(self, name: str, wire_value: float, param_type: int) -> float:
        """The value a PARAM_SET means, undoing PX4's bytewise integer encoding."""
        spec = self._specs.get(name)
        if (
            self.bytewise_integers
            and spec is not None
            and spec.param_type == MAV_PARAM_TYPE_INT32
            and param_type == MAV_PARAM_TYPE_INT32
        ):
            return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
        return wire_value

    def value_at(self, index: int) -> ParameterValue | None:
        if not 0 <= index < len(self._order):
            return None
        return self.value_of(self._order[index])

    def value_of(self, name: str) -> ParameterValue | None:
        spec = self._specs.get(name)
        if spec is None:
            return None
        return ParameterValue(
            name=name,
            wire_value=self._to_wire(spec, self._values[name]),
            param_type=spec.param_type,
            index=self._order.index(name),
            count=len(self._order),
        )

    def __iter__(self) -> Iterator[ParameterValue]:
        for index in range(len(self._order)):
            value = self.value_at(index)
            assert value is not None
            yield value


def parameter_request(
    table: ParameterTable, message: Any, on_refused: Callable[[str], None]
) -> list[ParameterValue]:
    """The PARAM_VALUEs that answer one PARAM_* message (the protocol above).

    PARAM_SET of a known name stores the value and echoes what is now held, accepted or
    not (the echo is the acknowledgement; a refusal's reason goes to ``on_refused``).
    Unknown names and indices get nothing: ArduPilot and PX4 ignore them and the client
    times out.
    """
    kind = message.get_type()
    if kind == "PARAM_REQUEST_LIST":
        return list(table)
    if kind == "PARAM_REQUEST_READ":
        if message.param_index >= 0:
            value = table.value_at(message.param_index)
        else:
            value = table.value_of(param_id(message.param_id))
        return [] if value is None else [value]
    if kind == "PARAM_SET":
        name = param_id(message.param_id)
        if name not in table:
            return []
        try:
            table.set(name, table.from_wire(name, message.param_value, message.param_type))
        except ValueError as exc:
            on_refused(f"Param {name}: {exc}")
        value = table.value_of(name)
        return [] if value is None else [value]
    return []


def param_id(raw: str | bytes) -> str:
    """A PARAM_* message's param_id as text, up to its first NUL."""
    text = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
    return text.split("\0", 1)[0]
