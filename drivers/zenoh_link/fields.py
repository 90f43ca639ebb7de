"""A wire field's type and bounds, declared once: its validation and its JSON Schema.

Each message type of messages.py lists its fields as FieldSpecs. ``check`` validates one
decoded value (exact JSON types: a JSON ``true`` is never a number; numbers finite and in
range; ids matching the key-space pattern) and returns it in its canonical Python type;
``json_schema`` gives the same constraints as JSON Schema (draft 2020-12). Deriving both
from one declaration is what keeps a recording's channel schema and the decoder in step.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Final, Literal

from drivers.zenoh_link.errors import FieldError
from drivers.zenoh_link.keys import ID_PATTERN

Kind = Literal["int", "float", "str", "id", "bool", "vec2", "id_list", "enum", "counts"]
_ID_RE: Final = re.compile(ID_PATTERN)


@dataclass(frozen=True)
class FieldSpec:
    """One field's type and bounds, the single source of its validation and its JSON Schema."""

    name: str
    kind: Kind
    description: str
    nullable: bool = False
    minimum: float | None = None
    maximum: float | None = None
    max_length: int | None = None
    choices: tuple[str, ...] = ()

    def check(self, value: Any) -> Any:
        """Return the value in its canonical Python type, or raise FieldError."""
        if value is None:
            if self.nullable:
                return None
            raise FieldError(self.name, value, "must not be null")
        checker = _CHECKERS[self.kind]
        return checker(self, value)

    def json_schema(self) -> dict[str, Any]:
        schema = _schema_of_kind(self)
        schema["description"] = self.description
        if self.nullable:
            schema = {"anyOf": [schema, {"type": "null"}], "description": self.description}
        return schema


def _check_number(spec: FieldSpec, value: Any) -> float:
    # Exact type tests: bool is an int in Python, and a JSON true is never a number here.
    kind = type(value)
    if kind is float:
        number = value
    elif kind is int:
        try:
            number = float(value)
        except OverflowError:  # an integer beyond any float (JSON allows 400 digits)
            raise FieldError(spec.name, "<huge integer>", "must be finite") from None
    else:
        raise FieldError(spec.name, value, "must be a number")
    if not math.isfinite(number):
        raise FieldError(spec.name, value, "must be finite")
    _check_range(spec, number)
    return number


def _check_int(spec: FieldSpec, value: Any) -> int:
    if type(value) is not int:
        raise FieldError(spec.name, value, "must be an integer")
    _check_range(spec, value)
    return value


def _check_range(spec: FieldSpec, number: float) -> None:
    if spec.minimum is not None and number < spec.minimum:
        raise FieldError(spec.name, number, f"must be >= {spec.minimum}")
    if spec.maximum is not None and number > spec.maximum:
        raise FieldError(spec.name, number, f"must be <= {spec.maximum}")


def _check_str(spec: FieldSpec, value: Any) -> str:
    if not isinstance(value, str):
        raise FieldError(spec.name, value, "must be a string")
    if spec.max_length is not None and len(value) > spec.max_length:
        raise FieldError(spec.name, value, f"must be at most {spec.max_length} characters")
    return value


def _check_id(spec: FieldSpec, value: Any) -> str:
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        raise FieldError(spec.name, value, f"must match {ID_PATTERN}")
    return value


def _check_bool(spec: FieldSpec, value: Any) -> bool:
    if not isinstance(value, bool):
        raise FieldError(spec.name, value, "must be true or false")
    return value


def _check_vec2(spec: FieldSpec, value: Any) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise FieldError(spec.name, value, "must be a pair of numbers")
    first, second = (_check_number(spec, item) for item in value)
    return (first, second)


def _check_id_list(spec: FieldSpec, value: Any) -> tuple[str, ...]:
    if not isinstance(value, list | tuple):
        raise FieldError(spec.name, value, "must be a list of ids")
    if spec.max_length is not None and len(value) > spec.max_length:
        raise FieldError(spec.name, value, f"must hold at most {spec.max_length} ids")
    return tuple(_check_id(spec, item) for item in value)


def _check_counts(spec: FieldSpec, value: Any) -> dict[str, int]:
    """A map of id -> non-negative integer (e.g. refusals per reason), in key order."""
    if not isinstance(value, dict):
        raise FieldError(spec.name, value, "must be an object of counts")
    if spec.max_length is not None and len(value) > spec.max_length:
        raise FieldError(spec.name, value, f"must hold at most {spec.max_length} counts")
    counts = {}
    for key in sorted(value, key=str):
        _check_id(spec, key)
        count = value[key]
        if type(count) is not int or count < 0:
            raise FieldError(spec.name, value, f"{key}: must be an integer >= 0")
        _check_range(spec, count)
        counts[key] = count
    return counts


def _check_enum(spec: FieldSpec, value: Any) -> str:
    if value not in spec.choices:
        raise FieldError(spec.name, value, f"must be one of {', '.join(spec.choices)}")
    return str(value)


_CHECKERS: Final = {
    "int": _check_int,
    "float": _check_number,
    "str": _check_str,
    "id": _check_id,
    "bool": _check_bool,
    "vec2": _check_vec2,
    "id_list": _check_id_list,
    "enum": _check_enum,
    "counts": _check_counts,
}


def _bounds(spec: FieldSpec) -> dict[str, Any]:
    bounds: dict[str, Any] = {}
    if spec.minimum is not None:
        bounds["minimum"] = spec.minimum
    if spec.maximum is not None:
        bounds["maximum"] = spec.maximum
    return bounds


def _schema_of_kind(spec: FieldSpec) -> dict[str, Any]:
    number = {"type": "number", **_bounds(spec)}
    id_string = {"type": "string", "pattern": ID_PATTERN}
    by_kind: dict[str, dict[str, Any]] = {
        "int": {"type": "integer", **_bounds(spec)},
        "float": number,
        "str": {"type": "string", **({"maxLength": spec.max_length} if spec.max_length else {})},
        "id": id_string,
        "bool": {"type": "boolean"},
        "vec2": {"type": "array", "prefixItems": [number, number], "items": False, "minItems": 2},
        "id_list": {
            "type": "array",
            "items": id_string,
            **({"maxItems": spec.max_length} if spec.max_length else {}),
        },
        "enum": {"type": "string", "enum": list(spec.choices)},
        "counts": {
            "type": "object",
            "propertyNames": {"pattern": ID_PATTERN},
            "additionalProperties": {"type": "integer", "minimum": 0, **_bounds(spec)},
            **({"maxProperties": spec.max_length} if spec.max_length else {}),
        },
    }
    return dict(by_kind[spec.kind])
