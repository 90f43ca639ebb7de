"""Property-based fuzzing of the swarm's wire decoders (hypothesis): whatever arrives, a
receiver gets either a valid message with finite numbers or a WireError, never anything else.

The inputs: arbitrary bytes; valid messages with one field replaced by any JSON value
(including NaN and infinities spelt the JSON way, huge integers, wrong types); documents
nested far beyond Python's recursion limit; payloads over the size bound.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.messages import (
    MAX_PAYLOAD_BYTES,
    EventMessage,
    PoseMessage,
    TelemetryMessage,
    WireMessage,
)

VALID: dict[type[WireMessage], dict[str, Any]] = {
    PoseMessage: {
        "schema_version": 1,
        "robot_id": "r1",
        "seq": 3,
        "timestamp_s": 1.0,
        "wall_time_s": 2.0,
        "frame_id": "swarm",
        "north_m": 1.0,
        "east_m": -2.0,
        "vn_mps": 0.1,
        "ve_mps": 0.0,
    },
    EventMessage: {
        "schema_version": 1,
        "robot_id": "r1",
        "seq": 3,
        "timestamp_s": 1.0,
        "wall_time_s": 2.0,
        "severity": "warning",
        "code": "low_rate",
        "text": "slow",
    },
    TelemetryMessage: {
        "schema_version": 1,
        "robot_id": "r1",
        "seq": 3,
        "timestamp_s": 1.0,
        "wall_time_s": 2.0,
        "neighbour_ids": ["r2"],
        "flags": [],
        "loop_rate_hz": 20.0,
        "deadline_overruns": 0,
        "autopilot_link_state": "ok",
        "q": [1.0, 0.0],
    },
}
KEYS = {
    PoseMessage: "swarm/s/r1/pose",
    EventMessage: "swarm/s/r1/event",
    TelemetryMessage: "swarm/s/r1/telemetry",
}
MESSAGE_TYPES = list(VALID)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def assert_decodes_safely(kind: type[WireMessage], payload: bytes | str) -> None:
    try:
        message = kind.decode(payload, KEYS[kind])
    except WireError:
        return
    for value in vars(message).values():
        for number in value if isinstance(value, tuple) else (value,):
            if isinstance(number, float):
                assert math.isfinite(number), message


def to_json(document: dict[str, Any]) -> str:
    # JSON has no NaN; a hostile sender writes it anyway: keep it, spelt as Python spells it.
    return json.dumps(document, allow_nan=True)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(MESSAGE_TYPES), payload=st.binary(max_size=512))
def test_arbitrary_bytes_never_escape_as_anything_but_a_wire_error(
    kind: type[WireMessage], payload: bytes
) -> None:
    assert_decodes_safely(kind, payload)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(MESSAGE_TYPES), data=st.data(), value=json_values)
def test_one_mutated_field_is_refused_or_yields_finite_values(
    kind: type[WireMessage], data: st.DataObject, value: Any
) -> None:
    document = dict(VALID[kind])
    field = data.draw(st.sampled_from([*document, "extra_field"]))
    document[field] = value
    assert_decodes_safely(kind, to_json(document))


@pytest.mark.parametrize("kind", MESSAGE_TYPES)
@pytest.mark.parametrize("depth", [1_000, 100_000])
def test_deep_nesting_is_a_wire_error_not_a_recursion_error(
    kind: type[WireMessage], depth: int
) -> None:
    nested = '{"schema_version": 1, "robot_id": ' + "[" * depth + "]" * depth + "}"
    with pytest.raises(WireError):
        kind.decode(nested[: MAX_PAYLOAD_BYTES * 2], KEYS[kind])


@pytest.mark.parametrize("kind", MESSAGE_TYPES)
def test_an_oversized_payload_is_refused_before_parsing(kind: type[WireMessage]) -> None:
    with pytest.raises(WireError, match="payload"):
        kind.decode(b" " * (MAX_PAYLOAD_BYTES + 1) + b"{}", KEYS[kind])


@pytest.mark.parametrize("kind", MESSAGE_TYPES)
@pytest.mark.parametrize("spelling", ["NaN", "Infinity", "-Infinity", "1e999"])
def test_non_finite_numbers_never_get_through(kind: type[WireMessage], spelling: str) -> None:
    document = to_json(dict(VALID[kind], timestamp_s=0.0)).replace(
        '"timestamp_s": 0.0', f'"timestamp_s": {spelling}'
    )
    with pytest.raises(WireError):
        kind.decode(document, KEYS[kind])
