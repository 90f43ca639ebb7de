"""The swarm's wire messages: frozen dataclasses, UTF-8 JSON on the wire, a JSON Schema each.

Three message types, one per topic of keys.py:

- PoseMessage: a robot's own position and velocity in the swarm's shared frame (x = north,
  y = east, metres). The only inter-agent information of the strategy (docs/algorithm.md).
- TelemetryMessage: what the robot measured and decided (z, the filter, the body frame
  q/n and λ, the setpoint, the loop's health, the autopilot's state). Monitoring only; no
  agent ever subscribes to it.
- EventMessage: a health event or warning with a severity.

Every message carries ``schema_version``, ``robot_id``, ``seq`` (per robot and topic,
increasing by one per message, so a receiver sees gaps and reordering), ``timestamp_s`` (the
sender's monotonic clock, for rates and ages on that robot) and ``wall_time_s`` (UNIX time,
to merge logs of several machines).

JSON, not a binary format, so an MCAP recording opens in Foxglove with the schema below as
its channel schema (encoding ``jsonschema``, draft 2020-12). Each field is declared once as
a FieldSpec, from which both the validation and the JSON Schema are derived, so the two
cannot drift apart. Validation runs on construction as well as on decoding: an agent cannot
publish a NaN, and a receiver gets a FieldError naming the field, never a crash deep inside.
Missing values are ``null`` (JSON has no NaN).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Final, Literal, TypeVar

from pydantic_core import SchemaValidator, core_schema

from drivers.zenoh_link.errors import (
    FieldError,
    IdentityMismatchError,
    MalformedMessageError,
    SchemaVersionError,
    WireError,
)
from drivers.zenoh_link.fields import FieldSpec
from drivers.zenoh_link.keys import ID_PATTERN, Topic, TopicKey, parse_topic_key
from onboard.interfaces import Pose2D

SCHEMA_VERSION: Final = 1
MAX_PAYLOAD_BYTES: Final = 64 * 1024
JSON_SCHEMA_DIALECT: Final = "https://json-schema.org/draft/2020-12/schema"
_UINT63_MAX: Final = 2**63 - 1

Severity = Literal["debug", "info", "warning", "error", "critical"]
SEVERITIES: Final[tuple[Severity, ...]] = ("debug", "info", "warning", "error", "critical")
LinkState = Literal["ok", "stale", "lost", "unknown"]
LINK_STATES: Final[tuple[LinkState, ...]] = ("ok", "stale", "lost", "unknown")


HEADER_FIELDS: Final = (
    FieldSpec("robot_id", "id", "The sending robot's id (the same as in the key)."),
    FieldSpec("seq", "int", "Per robot and topic, +1 per message.", minimum=0, maximum=_UINT63_MAX),
    FieldSpec("timestamp_s", "float", "Sender's monotonic clock [s].", minimum=0.0),
    FieldSpec("wall_time_s", "float", "Sender's UNIX time [s], to merge logs.", minimum=0.0),
)

_M = TypeVar("_M", bound="WireMessage")


@dataclass(frozen=True, kw_only=True)
class WireMessage:
    """The header every message carries; subclasses add FIELDS and a TOPIC."""

    TOPIC: ClassVar[Topic]
    SCHEMA_NAME: ClassVar[str]
    DESCRIPTION: ClassVar[str]
    FIELDS: ClassVar[tuple[FieldSpec, ...]]

    robot_id: str
    seq: int
    timestamp_s: float
    wall_time_s: float

    def __post_init__(self) -> None:
        for spec in self.all_fields():
            # Canonical types (int -> float, list -> tuple) so equal messages compare equal.
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        self._check_across_fields()

    def _check_across_fields(self) -> None:
        """Constraints between fields, checked after each field's own (FieldError if not met)."""

    @classmethod
    def all_fields(cls) -> tuple[FieldSpec, ...]:
        return HEADER_FIELDS + cls.FIELDS

    def to_json_dict(self) -> dict[str, Any]:
        document: dict[str, Any] = {"schema_version": SCHEMA_VERSION}
        for spec in self.all_fields():
            value = getattr(self, spec.name)
            document[spec.name] = list(value) if isinstance(value, tuple) else value
        return document

    def encode(self) -> bytes:
        """Compact UTF-8 JSON; never NaN (validation already refused it)."""
        return json.dumps(
            self.to_json_dict(), allow_nan=False, separators=(",", ":"), ensure_ascii=False
        ).encode("utf-8")

    @classmethod
    def from_json_dict(cls: type[_M], document: Mapping[str, Any]) -> _M:
        """Build from a decoded JSON object; every problem is a WireError subclass."""
        version = document.get("schema_version")
        if version != SCHEMA_VERSION or isinstance(version, bool):
            raise SchemaVersionError(version, SCHEMA_VERSION)
        specs = cls.all_fields()
        if not _field_names(cls).issuperset(document):
            unknown = sorted(set(document) - _field_names(cls))
            raise FieldError(unknown[0], document[unknown[0]], f"unknown field in {cls.TOPIC}")
        values: dict[str, Any] = {}
        for spec in specs:
            if spec.name not in document and not spec.nullable:
                raise FieldError(spec.name, None, "required field is missing")
            values[spec.name] = document.get(spec.name)
        return cls(**values)

    @classmethod
    def decode(
        cls: type[_M], payload: bytes | bytearray | memoryview | str, key_expr: str | None = None
    ) -> _M:
        """Parse and validate one payload. Errors carry ``key_expr`` when it is given.

        With a key, the payload's robot_id must be the key's: a robot cannot speak for another.
        """
        try:
            message = cls.from_json_dict(parse_json_object(payload))
            if key_expr is not None:
                key = parse_topic_key(key_expr)
                if key.topic != cls.TOPIC:
                    raise MalformedMessageError(f"a {key.topic} key does not carry {cls.TOPIC}")
                if key.robot_id != message.robot_id:
                    raise IdentityMismatchError(key.robot_id, message.robot_id, key_expr=key_expr)
        except WireError as exc:
            raise (exc.at_key(key_expr) if key_expr else exc) from None
        return message

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON Schema (draft 2020-12) of this message, used as the MCAP channel schema."""
        specs = cls.all_fields()
        properties: dict[str, Any] = {
            "schema_version": {"const": SCHEMA_VERSION, "description": "Wire format version."}
        }
        properties.update({spec.name: spec.json_schema() for spec in specs})
        return {
            "$schema": JSON_SCHEMA_DIALECT,
            "$id": f"urn:swarm-seek:{cls.SCHEMA_NAME}:v{SCHEMA_VERSION}",
            "title": cls.SCHEMA_NAME,
            "description": cls.DESCRIPTION,
            "type": "object",
            "properties": properties,
            "required": ["schema_version", *(s.name for s in specs if not s.nullable)],
            "additionalProperties": False,
        }

    @classmethod
    def json_schema_bytes(cls) -> bytes:
        """The schema as UTF-8 JSON, computed once per message type."""
        return _schema_bytes(cls)


# Per message type, computed once: both are on the hot path of every decoded or logged message.
_FIELD_NAMES: dict[type[WireMessage], frozenset[str]] = {}
_SCHEMA_BYTES: dict[type[WireMessage], bytes] = {}


def _field_names(message_type: type[WireMessage]) -> frozenset[str]:
    names = _FIELD_NAMES.get(message_type)
    if names is None:
        names = frozenset(spec.name for spec in message_type.all_fields()) | {"schema_version"}
        _FIELD_NAMES[message_type] = names
    return names


def _schema_bytes(message_type: type[WireMessage]) -> bytes:
    schema = _SCHEMA_BYTES.get(message_type)
    if schema is None:
        schema = json.dumps(message_type.json_schema(), sort_keys=True).encode("utf-8")
        _SCHEMA_BYTES[message_type] = schema
    return schema


def parse_json_object(payload: bytes | bytearray | memoryview | str) -> dict[str, Any]:
    """A bounded UTF-8 JSON object, with NaN/Infinity refused; MalformedMessageError otherwise."""
    if isinstance(payload, str):
        text = payload
        if len(text) > MAX_PAYLOAD_BYTES:
            raise MalformedMessageError(f"payload longer than {MAX_PAYLOAD_BYTES} characters")
    else:
        raw = bytes(payload)
        if len(raw) > MAX_PAYLOAD_BYTES:
            raise MalformedMessageError(f"payload of {len(raw)} bytes > {MAX_PAYLOAD_BYTES}")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise MalformedMessageError(f"payload is not UTF-8: {exc.reason}") from None
    try:
        document = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        # ValueError, not only its JSONDecodeError: an integer of more than 4300 digits is
        # refused by int() inside the parser, and must be a WireError like any bad payload.
        raise MalformedMessageError(f"payload is not JSON: {exc}") from None
    if not isinstance(document, dict):
        raise MalformedMessageError(f"payload is a JSON {type(document).__name__}, not an object")
    return document


def _refuse_constant(name: str) -> Any:
    raise MalformedMessageError(f"payload contains {name}, which is not JSON")


_POSITION_LIMIT_M: Final = 1.0e6
_SPEED_LIMIT_MPS: Final = 1.0e3
_ALTITUDE_LIMIT_M: Final = 1.0e4


@dataclass(frozen=True, kw_only=True)
class PoseMessage(WireMessage):
    """A robot's own position and velocity in the swarm's shared frame (x north, y east)."""

    TOPIC: ClassVar[Topic] = "pose"
    SCHEMA_NAME: ClassVar[str] = "swarm_seek.Pose"
    DESCRIPTION: ClassVar[str] = (
        "A robot's own position and velocity in the swarm's shared horizontal frame "
        "(x = north, y = east, metres). The only inter-agent information."
    )
    FIELDS: ClassVar[tuple[FieldSpec, ...]] = (
        FieldSpec("frame_id", "id", "The shared frame, e.g. local_ned from a common origin."),
        FieldSpec(
            "north_m",
            "float",
            "Position north [m].",
            minimum=-_POSITION_LIMIT_M,
            maximum=_POSITION_LIMIT_M,
        ),
        FieldSpec(
            "east_m",
            "float",
            "Position east [m].",
            minimum=-_POSITION_LIMIT_M,
            maximum=_POSITION_LIMIT_M,
        ),
        FieldSpec(
            "vn_mps",
            "float",
            "Velocity north [m/s].",
            minimum=-_SPEED_LIMIT_MPS,
            maximum=_SPEED_LIMIT_MPS,
        ),
        FieldSpec(
            "ve_mps",
            "float",
            "Velocity east [m/s].",
            minimum=-_SPEED_LIMIT_MPS,
            maximum=_SPEED_LIMIT_MPS,
        ),
        FieldSpec(
            "session_id",
            "id",
            "Random id of the sending agent's run, new at every start: a restarted robot's seq "
            "starts over under a new one, and two at once for one robot id are two senders.",
            nullable=True,
        ),
        FieldSpec(
            "altitude_band_m",
            "vec2",
            "[low, high] heights [m] the robot's body occupies: robots whose bands do not "
            "overlap pass over one another and keep no separation. Null or absent (a sender "
            "from before the field): unknown, kept apart.",
            nullable=True,
            minimum=-_ALTITUDE_LIMIT_M,
            maximum=_ALTITUDE_LIMIT_M,
        ),
    )

    frame_id: str
    north_m: float
    east_m: float
    vn_mps: float
    ve_mps: float
    session_id: str | None = None
    altitude_band_m: tuple[float, float] | None = None

    def _check_across_fields(self) -> None:
        band = self.altitude_band_m
        if band is not None and band[0] > band[1]:
            raise FieldError("altitude_band_m", list(band), "must be [low, high], low <= high")

    def to_pose2d(self) -> Pose2D:
        """The pose as the agent's interfaces see it (timestamp on the sender's clock)."""
        return Pose2D(
            self.north_m,
            self.east_m,
            self.vn_mps,
            self.ve_mps,
            self.timestamp_s,
            self.altitude_band_m,
        )

    @classmethod
    def from_pose2d(
        cls,
        pose: Pose2D,
        *,
        robot_id: str,
        seq: int,
        wall_time_s: float,
        frame_id: str,
        session_id: str | None = None,
    ) -> PoseMessage:
        return cls(
            robot_id=robot_id,
            seq=seq,
            timestamp_s=pose.timestamp_s,
            wall_time_s=wall_time_s,
            frame_id=frame_id,
            north_m=pose.north_m,
            east_m=pose.east_m,
            vn_mps=pose.vn_mps,
            ve_mps=pose.ve_mps,
            session_id=session_id,
            altitude_band_m=pose.altitude_band_m,
        )


@dataclass(frozen=True, kw_only=True)
class TelemetryMessage(WireMessage):
    """What one agent measured and decided in a control step: for monitoring, never control."""

    TOPIC: ClassVar[Topic] = "telemetry"
    SCHEMA_NAME: ClassVar[str] = "swarm_seek.Telemetry"
    DESCRIPTION: ClassVar[str] = (
        "One agent's measurement, filter state, PCA body frame, setpoint and loop health. "
        "Monitoring only: agents never subscribe to it."
    )
    FIELDS: ClassVar[tuple[FieldSpec, ...]] = (
        FieldSpec(
            "z_measured",
            "float",
            "Field value z measured this step (1/I for light).",
            nullable=True,
        ),
        FieldSpec(
            "z_filtered",
            "float",
            "Filtered z used by the control law; null until the filter has an estimate.",
            nullable=True,
        ),
        FieldSpec(
            "z_filter_variance",
            "float",
            "Variance of the z filter's estimate.",
            nullable=True,
            minimum=0.0,
        ),
        FieldSpec(
            "q",
            "vec2",
            "Principal axis q (north, east), unit.",
            nullable=True,
            minimum=-1.000001,
            maximum=1.000001,
        ),
        FieldSpec(
            "n",
            "vec2",
            "Minor axis n = R q (north, east), unit.",
            nullable=True,
            minimum=-1.000001,
            maximum=1.000001,
        ),
        FieldSpec("lambda_q", "float", "Covariance eigenvalue along q [m^2].", nullable=True),
        FieldSpec("lambda_n", "float", "Covariance eigenvalue along n [m^2].", nullable=True),
        FieldSpec(
            "setpoint_vn_mps", "float", "Velocity setpoint sent, north [m/s].", nullable=True
        ),
        FieldSpec("setpoint_ve_mps", "float", "Velocity setpoint sent, east [m/s].", nullable=True),
        FieldSpec("neighbour_ids", "id_list", "Neighbours used this step.", max_length=1024),
        FieldSpec(
            "flags", "id_list", "Conditions in force, e.g. no_neighbours, holding.", max_length=64
        ),
        FieldSpec("loop_rate_hz", "float", "Measured control-loop rate [Hz].", minimum=0.0),
        FieldSpec(
            "deadline_overruns",
            "int",
            "Control steps that missed their deadline, cumulative.",
            minimum=0,
            maximum=_UINT63_MAX,
        ),
        FieldSpec(
            "autopilot_mode",
            "str",
            "The autopilot's flight mode name.",
            nullable=True,
            max_length=64,
        ),
        FieldSpec("armed", "bool", "Whether the autopilot reports armed.", nullable=True),
        FieldSpec(
            "autopilot_link_state", "enum", "State of the autopilot link.", choices=LINK_STATES
        ),
        FieldSpec(
            "autopilot_link_age_s",
            "float",
            "Age of the last autopilot heartbeat [s].",
            nullable=True,
            minimum=0.0,
        ),
        FieldSpec(
            "battery_voltage_v",
            "float",
            "Battery voltage [V], if known.",
            nullable=True,
            minimum=0.0,
        ),
        FieldSpec(
            "battery_remaining_pct",
            "float",
            "Battery remaining [%], if known.",
            nullable=True,
            minimum=0.0,
            maximum=100.0,
        ),
        FieldSpec(
            "pose_refusals",
            "counts",
            "Neighbour poses refused, cumulative, by reason (outside_arena, implausible_speed, "
            "out_of_order, other_source, duplicate_source, unknown_robot, undecodable ...).",
            nullable=True,
            max_length=32,
            maximum=_UINT63_MAX,
        ),
    )

    z_measured: float | None = None
    z_filtered: float | None = None
    z_filter_variance: float | None = None
    q: tuple[float, float] | None = None
    n: tuple[float, float] | None = None
    lambda_q: float | None = None
    lambda_n: float | None = None
    setpoint_vn_mps: float | None = None
    setpoint_ve_mps: float | None = None
    neighbour_ids: tuple[str, ...] = field(default_factory=tuple)
    flags: tuple[str, ...] = field(default_factory=tuple)
    loop_rate_hz: float = 0.0
    deadline_overruns: int = 0
    autopilot_mode: str | None = None
    armed: bool | None = None
    autopilot_link_state: LinkState = "unknown"
    autopilot_link_age_s: float | None = None
    battery_voltage_v: float | None = None
    battery_remaining_pct: float | None = None
    pose_refusals: dict[str, int] | None = None


@dataclass(frozen=True, kw_only=True)
class EventMessage(WireMessage):
    """A health event or warning, e.g. a neighbour lost, a dark sensor, a deadline overrun."""

    TOPIC: ClassVar[Topic] = "event"
    SCHEMA_NAME: ClassVar[str] = "swarm_seek.Event"
    DESCRIPTION: ClassVar[str] = "A health event or warning from one robot, with a severity."
    FIELDS: ClassVar[tuple[FieldSpec, ...]] = (
        FieldSpec("severity", "enum", "How serious it is.", choices=SEVERITIES),
        FieldSpec("code", "id", "A stable machine-readable name, e.g. autopilot_link_lost."),
        FieldSpec("text", "str", "What happened, for a person.", max_length=1000),
    )

    severity: Severity
    code: str
    text: str


MESSAGE_TYPES: Final[Mapping[Topic, type[WireMessage]]] = {
    "pose": PoseMessage,
    "telemetry": TelemetryMessage,
    "event": EventMessage,
}


def decode_for_key(key_expr: str, payload: bytes | bytearray | memoryview | str) -> WireMessage:
    """Decode a payload as the message type its key's topic names (the ground station's entry)."""
    try:
        key = parse_topic_key(key_expr)
    except WireError as exc:
        raise exc.at_key(key_expr) from None
    return MESSAGE_TYPES[key.topic].decode(payload, key_expr)


# ---------------------------------------------------------------------- the high-rate decoder


class WireDecoder:
    """``decode_for_key`` several times faster, for a receiver of every robot's messages.

    The ground station decodes everything the swarm publishes (100 robots x 50 Hz telemetry,
    and more). There, most of decode_for_key's cost is generic: the key parsed twice, the
    stdlib JSON parser building the document, then the dataclass constructor checking each
    field in Python. This decoder gives exactly what decode_for_key gives -- the same message
    for a payload it accepts, the same WireError and reason for one it refuses -- by taking
    a fast path only where it is exact and handing everything else to decode_for_key itself:

    - keys are parsed once and remembered, at most ``max_keys_kept`` of them (a flood of
      invented keys is parsed every time; it never grows the memory);
    - the payload is parsed and checked in one pass by pydantic-core (in Rust) against a
      schema derived from the same FieldSpecs (``field_core_schema``): strict types, no NaN
      or infinity, the same bounds, lengths, id pattern and choices, no unknown field;
    - the message is built from the checked values without checking them again.

    What the fast path accepts, decode_for_key accepts with the same values (a repeated key:
    the last one, as in the stdlib). What it refuses goes to decode_for_key, which refuses it
    with the reason it always had, or accepts the few things pydantic-core is stricter about
    (a schema_version of 1.0, an escaped lone surrogate). tests/groundstation/
    test_gcs_wire_decoder.py holds the two to the same verdicts, by property and by case.
    """

    def __init__(self, max_keys_kept: int = 4096) -> None:
        self._max_keys_kept = max_keys_kept
        self._keys: dict[str, TopicKey] = {}
        self._plans = {topic: _DecodePlan.of(kind) for topic, kind in MESSAGE_TYPES.items()}

    def decode(self, key_expr: str, payload: bytes | bytearray | memoryview | str) -> WireMessage:
        """As ``decode_for_key(key_expr, payload)``."""
        key = self._keys.get(key_expr)
        if key is None:
            try:
                key = parse_topic_key(key_expr)
            except WireError as exc:
                raise exc.at_key(key_expr) from None
            if len(self._keys) < self._max_keys_kept:
                self._keys[key_expr] = key
        message = self._plans[key.topic].decode(payload, key.robot_id)
        return decode_for_key(key_expr, payload) if message is None else message


@dataclass(frozen=True)
class _DecodePlan:
    """One message type's fast path: its pydantic-core validator, and its counts fields."""

    message_type: type[WireMessage]
    validator: SchemaValidator
    counts_fields: tuple[str, ...]

    @classmethod
    def of(cls, message_type: type[WireMessage]) -> _DecodePlan:
        specs = message_type.all_fields()
        # strict: schema_version 1, never true (bool is an int to Python, not to the wire).
        fields = {
            "schema_version": core_schema.typed_dict_field(
                core_schema.int_schema(strict=True, ge=SCHEMA_VERSION, le=SCHEMA_VERSION)
            )
        }
        fields.update({spec.name: field_core_schema(spec) for spec in specs})
        schema = core_schema.typed_dict_schema(fields, extra_behavior="forbid", strict=True)
        counts = tuple(spec.name for spec in specs if spec.kind == "counts")
        return cls(message_type, SchemaValidator(schema), counts)

    def decode(
        self, payload: bytes | bytearray | memoryview | str, robot_id: str
    ) -> WireMessage | None:
        """The message from ``robot_id``'s key, or None where decode_for_key must decide."""
        if type(payload) is not bytes or len(payload) > MAX_PAYLOAD_BYTES:
            return None
        try:
            values = self.validator.validate_json(payload)
        except ValueError:  # pydantic_core.ValidationError: not JSON, or a field refused
            return None
        del values["schema_version"]
        for name in self.counts_fields:
            counts = values[name]
            if counts is not None:  # in key order, as FieldSpec.check gives them
                values[name] = {reason: counts[reason] for reason in sorted(counts)}
        message = object.__new__(self.message_type)
        # What the dataclass constructor would store: every field, in canonical types.
        message.__dict__.update(values)
        try:
            message._check_across_fields()
        except FieldError:
            return None
        return message if message.robot_id == robot_id else None


def field_core_schema(spec: FieldSpec) -> core_schema.TypedDictField:
    """``spec`` as a pydantic-core typed-dict field: what it accepts from JSON, spec.check
    accepts with the same value (in the same canonical type: an int for a float becomes that
    float, a list of ids a tuple). It may refuse more (an int too large for a float, which
    spec.check does not refuse as a WireError), never accept more."""
    number = core_schema.float_schema(
        strict=True, allow_inf_nan=False, ge=spec.minimum, le=spec.maximum
    )
    # An integer n >= minimum is n >= ceil(minimum), and n <= maximum is n <= floor(maximum).
    int_ge = None if spec.minimum is None else math.ceil(spec.minimum)
    int_le = None if spec.maximum is None else math.floor(spec.maximum)
    an_id = core_schema.str_schema(strict=True, pattern=ID_PATTERN)
    kind = spec.kind
    schema: core_schema.CoreSchema
    if kind == "float":
        schema = number
    elif kind == "int":
        schema = core_schema.int_schema(strict=True, ge=int_ge, le=int_le)
    elif kind == "str":
        schema = core_schema.str_schema(strict=True, max_length=spec.max_length)
    elif kind == "id":
        schema = an_id
    elif kind == "bool":
        schema = core_schema.bool_schema(strict=True)
    elif kind == "vec2":
        schema = core_schema.tuple_schema([number, number], strict=True)
    elif kind == "id_list":
        schema = core_schema.tuple_schema(
            [an_id], variadic_item_index=0, max_length=spec.max_length, strict=True
        )
    elif kind == "enum":
        schema = core_schema.literal_schema(list(spec.choices))
    elif kind == "counts":
        count_ge = 0 if int_ge is None else max(0, int_ge)
        count = core_schema.int_schema(strict=True, ge=count_ge, le=int_le)
        schema = core_schema.dict_schema(an_id, count, max_length=spec.max_length, strict=True)
    else:
        raise ValueError(f"field {spec.name}: no core schema for kind {kind!r}")
    if not spec.nullable:
        return core_schema.typed_dict_field(schema, required=True)
    # Absent or null: None, as decode_for_key gives it.
    nullable = core_schema.with_default_schema(core_schema.nullable_schema(schema), default=None)
    return core_schema.typed_dict_field(nullable, required=False)
