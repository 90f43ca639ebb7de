"""The vehicle's parameters and the MAVLink parameter protocol that reads and writes them.

A real autopilot has hundreds of parameters; the SITL vehicle carries the few that its
behaviour and its clients depend on: the MAVLink ids (SYSID_THISMAV / MAV_SYS_ID), the GCS
system id RC override is accepted from, the setpoint timeout of the profile (GUID_TIMEOUT,
COM_OF_LOSS_T, RC_OVERRIDE_TIME), the Blimp's maximum velocities and stick calibration. The
defaults of the behaviour-bearing ones come from drivers.mavlink.profiles, the facts the
driver shares; the rest are the firmware's documented defaults.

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

from drivers.mavlink.profiles import MAV_AUTOPILOT_PX4, AutopilotProfile, RcChannelCalibration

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


def _real(
    name: str, default: float, minimum: float = -math.inf, maximum: float = math.inf
) -> ParameterSpec:
    return ParameterSpec(name, MAV_PARAM_TYPE_REAL32, default, minimum, maximum)


def _int(name: str, default: float, param_type: int = MAV_PARAM_TYPE_INT16) -> ParameterSpec:
    low, high = _INTEGER_RANGE[param_type]
    return ParameterSpec(name, param_type, default, low, high)


def _ardupilot_common(system_id: int, gcs_system_id: int) -> list[ParameterSpec]:
    # Every ArduPilot vehicle: ids (AP_Vehicle / GCS_MAVLink parameters), arming checks.
    return [
        _int("FORMAT_VERSION", 0),
        ParameterSpec("SYSID_THISMAV", MAV_PARAM_TYPE_INT16, system_id, 1, 255),
        ParameterSpec("SYSID_MYGCS", MAV_PARAM_TYPE_INT16, gcs_system_id, 1, 255),
        _int("ARMING_CHECK", 1, MAV_PARAM_TYPE_INT32),
        # GCS failsafe: off by default, as shipped; FS_GCS_TIMEOUT [s] (ArduCopter/Rover 4.x).
        ParameterSpec("FS_GCS_ENABLE", MAV_PARAM_TYPE_INT8, 0, 0, 7),
        _real("FS_GCS_TIMEOUT", 5.0, 2.0, 120.0),
    ]


def _blimp_rc_calibration() -> list[ParameterSpec]:
    # RC1..RC4 stick calibration, defaults as drivers.mavlink.profiles.RcChannelCalibration
    # (libraries/RC_Channel defaults; Blimp's dead zones 20 us, 30 us on throttle).
    specs = []
    for channel in range(1, 5):
        calibration = RcChannelCalibration(dead_zone_pwm=30 if channel == 3 else 20)
        specs += [
            ParameterSpec(f"RC{channel}_MIN", MAV_PARAM_TYPE_INT16, calibration.min_pwm, 800, 2200),
            ParameterSpec(
                f"RC{channel}_TRIM", MAV_PARAM_TYPE_INT16, calibration.trim_pwm, 800, 2200
            ),
            ParameterSpec(f"RC{channel}_MAX", MAV_PARAM_TYPE_INT16, calibration.max_pwm, 800, 2200),
            ParameterSpec(
                f"RC{channel}_DZ", MAV_PARAM_TYPE_INT16, calibration.dead_zone_pwm, 0, 200
            ),
            ParameterSpec(f"RC{channel}_REVERSED", MAV_PARAM_TYPE_INT8, 0, 0, 1),
        ]
    return specs


def profile_parameters(
    profile: AutopilotProfile, system_id: int, gcs_system_id: int
) -> list[ParameterSpec]:
    """The parameter set a vehicle impersonating ``profile`` carries, with its defaults."""
    shared = dict(profile.parameters)
    if profile.mav_autopilot == MAV_AUTOPILOT_PX4:
        # PX4 parameter reference: MAV_SYS_ID, COM_OF_LOSS_T [s], COM_OBL_RC_ACT (0: position
        # mode), MPC_XY_VEL_MAX [m/s]; all INT32 or FLOAT.
        return [
            ParameterSpec("MAV_SYS_ID", MAV_PARAM_TYPE_INT32, system_id, 1, 250),
            _int("MAV_COMP_ID", 1, MAV_PARAM_TYPE_INT32),
            _real("COM_OF_LOSS_T", shared.pop("COM_OF_LOSS_T", 1.0), 0.0, 60.0),
            ParameterSpec(
                "COM_OBL_RC_ACT", MAV_PARAM_TYPE_INT32, shared.pop("COM_OBL_RC_ACT", 0.0), 0, 7
            ),
            _real("MPC_XY_VEL_MAX", 12.0, 0.0, 20.0),
            # Heading and the vertical model (heading.py, altitude.py): mc_att_control's
            # MC_YAWRATE_MAX [deg/s], mc_pos_control's MPC_TKO_SPEED and MPC_LAND_SPEED [m/s].
            _real("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0),
            _real("MPC_TKO_SPEED", 1.5, 1.0, 5.0),
            _real("MPC_LAND_SPEED", 0.7, 0.6, 10.0),
            _int("SYS_AUTOSTART", 10016, MAV_PARAM_TYPE_INT32),
        ]
    specs = _ardupilot_common(system_id, gcs_system_id)
    if profile.fence is not None:
        # AC_Fence.cpp var_info: ENABLE 0, TYPE AC_FENCE_TYPE_DEFAULT, ACTION 1 (RTL), and
        # ALT_MAX 100 m (10..1000) on Copter only.
        specs += [
            ParameterSpec("FENCE_ENABLE", MAV_PARAM_TYPE_INT8, 0, 0, 1),
            ParameterSpec("FENCE_TYPE", MAV_PARAM_TYPE_INT8, profile.fence.type_default, 0, 15),
            ParameterSpec(
                "FENCE_ACTION", MAV_PARAM_TYPE_INT8, 1, 0, max(profile.fence.actions.values())
            ),
        ]
        if profile.fence.has_altitude_max:
            specs.append(_real("FENCE_ALT_MAX", 100.0, 10.0, 1000.0))
    if profile.name == "ardupilot_copter":
        specs.append(_real("GUID_TIMEOUT", shared.pop("GUID_TIMEOUT", 3.0), 0.1, 5.0))
        specs.append(_real("WPNAV_SPEED", 1000.0, 10.0, 2000.0))
        # Heading and the vertical model (heading.py, altitude.py), Copter 4.x defaults:
        # WP_YAW_BEHAVIOR 2 look at next waypoint except RTL (ArduCopter/Parameters.cpp),
        # ATC_SLEW_YAW 6000 cdeg/s (AC_AttitudeControl.h), WPNAV_SPEED_UP 250 cm/s
        # (AC_WPNav.cpp), LAND_SPEED 50 cm/s (ArduCopter/Parameters.cpp).
        specs.append(ParameterSpec("WP_YAW_BEHAVIOR", MAV_PARAM_TYPE_INT8, 2, 0, 3))
        specs.append(_real("ATC_SLEW_YAW", 6000.0, 500.0, 18000.0))
        specs.append(_real("WPNAV_SPEED_UP", 250.0, 10.0, 1000.0))
        specs.append(ParameterSpec("LAND_SPEED", MAV_PARAM_TYPE_INT16, 50, 30, 200))
    if profile.name == "ardupilot_rover":
        specs.append(_real("CRUISE_SPEED", 2.0, 0.0, 100.0))
    if profile.name == "ardupilot_blimp":
        for name in ("LOIT_MAX_VELX", "LOIT_MAX_VELY", "LOIT_MAX_VELZ", "LOIT_MAX_VELYAW"):
            specs.append(_real(name, shared.pop(name), 0.0, 10.0))
        specs.append(ParameterSpec("SIMPLE", MAV_PARAM_TYPE_INT8, shared.pop("SIMPLE", 0.0), 0, 1))
        specs.append(_real("RC_OVERRIDE_TIME", shared.pop("RC_OVERRIDE_TIME", 3.0), -1.0, 120.0))
        # The profile lists both names of the GCS id (SYSID_MYGCS up to 4.6, MAV_GCS_SYSID
        # from 4.7); the vehicle keeps them equal so either firmware's client finds it.
        shared.pop("SYSID_MYGCS", None)
        shared.pop("MAV_GCS_SYSID", None)
        specs.append(ParameterSpec("MAV_GCS_SYSID", MAV_PARAM_TYPE_INT16, gcs_system_id, 1, 255))
        for axis in ("ROLL", "PITCH", "THROTTLE", "YAW"):
            name = f"RCMAP_{axis}"
            specs.append(ParameterSpec(name, MAV_PARAM_TYPE_INT8, shared.pop(name), 1, 8))
        specs += _blimp_rc_calibration()
    known = {spec.name for spec in specs}
    # Anything else the profile declares is carried as a float, so no shared fact is lost.
    specs += [_real(name, value) for name, value in shared.items() if name not in known]
    return specs


# Parameters that are one value under two names (see profile_parameters).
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
