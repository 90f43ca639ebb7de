"""The ingest's fast decoder (drivers.zenoh_link.messages.WireDecoder) is decode_for_key,
only faster: the same message for every payload one accepts, the same refusal and reason
for every payload one refuses; and the ingest built on it folds, records and shows exactly
what the reference path (decode_for_key per message) does, losing nothing.
"""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic_core import SchemaValidator, core_schema

from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.fields import FieldSpec
from drivers.zenoh_link.keys import ID_PATTERN, event_key, pose_key, telemetry_key
from drivers.zenoh_link.messages import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    EventMessage,
    PoseMessage,
    TelemetryMessage,
    WireDecoder,
    WireMessage,
    decode_for_key,
    field_core_schema,
)
from groundstation.alarms import AlarmThresholds, swarm_alarms
from groundstation.ingest import BATCH_SIZE, SwarmIngest
from groundstation.swarm_state import SwarmState
from groundstation.terminal_view import IngestSummary, render_swarm

KINDS = list(MESSAGE_TYPES.values())
KEY_OF = {PoseMessage: pose_key, TelemetryMessage: telemetry_key, EventMessage: event_key}


def outcome(decode: Any, key_expr: str, payload: Any) -> tuple[object, ...]:
    """What a decoder makes of one payload, types included (1 is not 1.0, a list no tuple)."""
    try:
        message = decode(key_expr, payload)
    except WireError as exc:
        return ("refused", type(exc).__name__, str(exc))
    return ("accepted", type(message).__name__, repr(vars(message)))


def assert_same_as_reference(key_expr: str, payload: Any) -> None:
    assert outcome(WireDecoder().decode, key_expr, payload) == outcome(
        decode_for_key, key_expr, payload
    )


# ------------------------------------------------------------------ documents, valid and not


def spec_values(spec: FieldSpec) -> st.SearchStrategy[Any]:
    """Values ``spec`` accepts, as a conforming sender writes them (and ints for floats)."""
    low = -1e300 if spec.minimum is None else spec.minimum
    high = 1e300 if spec.maximum is None else spec.maximum
    number = st.floats(low, high, allow_nan=False) | st.integers(
        math.ceil(low) if spec.minimum is not None else -(2**70),
        math.floor(high) if spec.maximum is not None else 2**70,
    )
    ids = st.from_regex(ID_PATTERN, fullmatch=True)
    longest = spec.max_length or 30
    by_kind: dict[str, st.SearchStrategy[Any]] = {
        "float": number,
        "int": st.integers(int(low), int(high)),
        "str": st.text(max_size=min(longest, 30)),
        "id": ids,
        "bool": st.booleans(),
        "vec2": st.lists(number, min_size=2, max_size=2),
        "id_list": st.lists(ids, max_size=min(longest, 5)),
        "enum": st.sampled_from(spec.choices),
        "counts": st.dictionaries(ids, st.integers(0, 2**63 - 1), max_size=4),
    }
    values = by_kind[spec.kind]
    return values | st.none() if spec.nullable else values


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


@st.composite
def documents(draw: st.DrawFn, kind: type[WireMessage]) -> dict[str, Any]:
    document: dict[str, Any] = {"schema_version": 1}
    for spec in kind.all_fields():
        document[spec.name] = draw(spec_values(spec))
    document["robot_id"] = "r1"
    return document


def to_json(document: dict[str, Any]) -> bytes:
    # JSON has no NaN; a hostile sender writes it anyway: kept, spelt as Python spells it.
    return json.dumps(document, allow_nan=True, separators=(",", ":")).encode()


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), kind=st.sampled_from(KINDS))
def test_a_valid_message_decodes_to_the_same_message(
    data: st.DataObject, kind: type[WireMessage]
) -> None:
    assert_same_as_reference(KEY_OF[kind]("s", "r1"), to_json(data.draw(documents(kind))))


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data(), kind=st.sampled_from(KINDS), value=json_values)
def test_one_mutated_field_gets_the_same_verdict_and_reason(
    data: st.DataObject, kind: type[WireMessage], value: Any
) -> None:
    document = data.draw(documents(kind))
    field = data.draw(st.sampled_from([*document, "extra_field"]))
    if data.draw(st.booleans()):
        document[field] = value
    else:
        document.pop(field, None)
    assert_same_as_reference(KEY_OF[kind]("s", "r1"), to_json(document))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(kind=st.sampled_from(KINDS), payload=st.binary(max_size=512))
def test_arbitrary_bytes_get_the_same_verdict(kind: type[WireMessage], payload: bytes) -> None:
    assert_same_as_reference(KEY_OF[kind]("s", "r1"), payload)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.data())
def test_bytes_cut_or_flipped_in_a_valid_payload_get_the_same_verdict(
    kind: type[WireMessage], data: st.DataObject
) -> None:
    payload = bytearray(to_json(data.draw(documents(kind))))
    at = data.draw(st.integers(0, len(payload) - 1))
    if data.draw(st.booleans()):
        payload[at] = data.draw(st.integers(0, 255))
    else:
        del payload[at:]
    assert_same_as_reference(KEY_OF[kind]("s", "r1"), bytes(payload))


TELEMETRY = TelemetryMessage(
    robot_id="r1",
    seq=1,
    timestamp_s=1.0,
    wall_time_s=2.0,
    loop_rate_hz=50.0,
    neighbour_ids=("r2",),
    q=(0.6, 0.8),
    pose_refusals={"outside_arena": 2, "duplicate_source": 1},
)
GOOD = TELEMETRY.encode().decode()


@pytest.mark.parametrize(
    ("key_expr", "payload"),
    [
        pytest.param("swarm/s/r1/telemetry", GOOD.encode(), id="valid"),
        pytest.param("swarm/s/r1/telemetry", GOOD, id="a str payload"),
        pytest.param("swarm/s/r1/telemetry", bytearray(GOOD.encode()), id="a bytearray"),
        pytest.param("swarm/s/r2/telemetry", GOOD.encode(), id="another robot's key"),
        pytest.param("swarm/s/r1/pose", GOOD.encode(), id="another topic's key"),
        pytest.param("swarm/s/r1/nonsense", GOOD.encode(), id="an unknown topic"),
        pytest.param("swarm/s/r*/telemetry", GOOD.encode(), id="a wildcard id"),
        pytest.param("swarm/s/alive/telemetry", GOOD.encode(), id="a reserved id"),
        pytest.param(
            "swarm/s/r1/telemetry", GOOD.replace('"seq":1', '"seq":1.0').encode(), id="a float seq"
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"loop_rate_hz":50.0', '"loop_rate_hz":50').encode(),
            id="an int for a float",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"schema_version":1', '"schema_version":1.0').encode(),
            id="schema_version 1.0",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"schema_version":1', '"schema_version":true').encode(),
            id="schema_version true",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"loop_rate_hz":50.0', '"loop_rate_hz":NaN').encode(),
            id="NaN",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"loop_rate_hz":50.0', '"loop_rate_hz":-Infinity').encode(),
            id="-Infinity",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"loop_rate_hz":50.0', '"loop_rate_hz":1e999').encode(),
            id="1e999",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":1' + "0" * 5000).encode(),
            id="an int of 5001 digits",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"autopilot_mode":null', '"autopilot_mode":"\\ud800"').encode(),
            id="an escaped lone surrogate",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"autopilot_mode":null', '"autopilot_mode":"\x01"').encode(),
            id="a raw control character",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":1,"seq":2').encode(),
            id="a repeated key",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":1,"seq":"x"').encode(),
            id="a repeated key, the last one bad",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":"x","seq":1').encode(),
            id="a repeated key, the first one bad",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"robot_id":"r1"', '"robot_id":"r1","robot_id":"r2"').encode(),
            id="a repeated robot_id, the last another robot's",
        ),
        pytest.param("swarm/s/r1/telemetry", b"\xef\xbb\xbf" + GOOD.encode(), id="a BOM"),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"r2"', '"r2\\n"').encode(),
            id="an id with a newline",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"outside_arena":2', '"outside_arena":-2').encode(),
            id="a negative count",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"q":[0.6,0.8]', '"q":[0.6,0.8,0.0]').encode(),
            id="a vec2 of three",
        ),
        pytest.param(
            "swarm/s/r1/telemetry", GOOD.replace('"flags":[],', "").encode(), id="a missing field"
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":1,"extra":0').encode(),
            id="an extra field",
        ),
        pytest.param("swarm/s/r1/telemetry", b"[" * 100_000 + b"]" * 100_000, id="deep nesting"),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace(
                '"autopilot_mode":null', '"autopilot_mode":' + "[" * 20_000 + "]" * 20_000
            ).encode(),
            id="deep nesting within the size bound",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"loop_rate_hz":50.0', '"loop_rate_hz":9007199254740993').encode(),
            id="an int a float cannot hold exactly",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.replace('"seq":1', '"seq":9223372036854775808').encode(),
            id="seq past 2**63-1",
        ),
        pytest.param(
            "swarm/s/r1/telemetry",
            GOOD.encode() + b" " * MAX_PAYLOAD_BYTES,
            id="over the size bound",
        ),
        pytest.param(
            "swarm/s/r1/pose",
            PoseMessage(
                robot_id="r1",
                seq=0,
                timestamp_s=0.0,
                wall_time_s=0.0,
                frame_id="f",
                north_m=0.0,
                east_m=0.0,
                vn_mps=0.0,
                ve_mps=0.0,
                altitude_band_m=(0.0, 1.0),
            )
            .encode()
            .replace(b"[0.0,1.0]", b"[1.0,0.0]"),
            id="an upside-down altitude band",
        ),
    ],
)
def test_hostile_and_unusual_payloads_get_the_same_verdict(key_expr: str, payload: Any) -> None:
    assert_same_as_reference(key_expr, payload)


@settings(max_examples=800, deadline=None)
@given(
    spec=st.sampled_from([s for kind in KINDS for s in kind.all_fields()]),
    value=json_values | st.integers(-(2**1100), 2**1100),
)
def test_what_a_fields_core_schema_accepts_its_check_accepts_with_the_same_value(
    spec: FieldSpec, value: Any
) -> None:
    validator = SchemaValidator(
        core_schema.typed_dict_schema(
            {spec.name: field_core_schema(spec)}, extra_behavior="forbid", strict=True
        )
    )
    try:
        fast = validator.validate_json(json.dumps({spec.name: value}, allow_nan=True))
    except ValueError:
        return  # refused: decode_for_key decides, the reason is its own
    assert repr(fast[spec.name]) == repr(spec.check(value))


def test_a_flood_of_invented_keys_is_still_decoded_right_with_bounded_memory() -> None:
    decoder = WireDecoder(max_keys_kept=3)
    for i in range(20):
        robot_id = f"x{i}"
        message = TelemetryMessage(robot_id=robot_id, seq=i, timestamp_s=0.0, wall_time_s=0.0)
        assert decoder.decode(telemetry_key("s", robot_id), message.encode()) == message
        with pytest.raises(WireError, match="differs from the key"):
            decoder.decode(telemetry_key("s", robot_id), TELEMETRY.encode())
    assert len(decoder._keys) == 3  # the bound is the behaviour under test


# ------------------------------------------------------------------ the ingest built on it


class ListRecorder:
    def __init__(self) -> None:
        self.recorded: list[tuple[str, bytes, int]] = []

    def record(self, message: WireMessage, payload: bytes, log_time_ns: int) -> None:
        self.recorded.append((repr(vars(message)), payload, log_time_ns))


def swarm_traffic() -> list[tuple[str, float, int, str, bytes]]:
    """Three robots' poses, telemetry and events, with bad samples in between."""
    items = []
    for step in range(60):
        now_s = 100.0 + 0.05 * step
        for robot in ("r1", "r2", "r10"):
            header = {
                "robot_id": robot,
                "seq": step,
                "timestamp_s": step * 0.05,
                "wall_time_s": 1.8e9 + step,
            }
            pose = PoseMessage(
                **header,
                frame_id="f",
                north_m=0.1 * step,
                east_m=1.0,
                vn_mps=2.0,
                ve_mps=0.0,
                session_id=f"s{step // 40}{robot}",
                altitude_band_m=(0.0, 0.5),
            )
            telemetry = TelemetryMessage(
                **header,
                z_measured=0.5,
                z_filtered=0.4 + step * 1e-3,
                q=(1.0, 0.0),
                n=(0.0, 1.0),
                neighbour_ids=("r1", "r2"),
                flags=("goal_reached",) * (step > 50),
                loop_rate_hz=50.0 - (step > 30) * 30,
                deadline_overruns=step,
                autopilot_mode="GUIDED",
                armed=True,
                autopilot_link_state="ok" if step < 45 else "lost",
                pose_refusals={"outside_arena": step // 10},
            )
            event = EventMessage(
                **header,
                severity="warning" if step % 7 else "info",
                code="dark_sensor",
                text=f"dark at {step}",
            )
            for message in (pose, telemetry, event):
                key = KEY_OF[type(message)]("s", robot)
                items.append(("sample", now_s, step, key, message.encode()))
        items.append(("sample", now_s, 0, pose_key("s", "r1"), b'{"schema_version":1}'))
        items.append(("sample", now_s, 0, telemetry_key("s", "r2"), b"\xff"))
        items.append(("sample", now_s, 0, "swarm/s/r1/nonsense", b"{}"))
        items.append(("gone" if step == 50 else "alive", now_s, 0, "swarm/s/alive/r2", b""))
    return items


@pytest.mark.parametrize("batch_size", [1, 7, BATCH_SIZE, 10_000])
def test_the_ingest_folds_records_and_shows_what_the_reference_path_does(batch_size: int) -> None:
    """In batches of any size (decoded, folded, recorded in phases, liveliness in between)."""
    items = swarm_traffic()
    fast_recorder, reference_recorder = ListRecorder(), ListRecorder()
    fast = SwarmIngest(SwarmState(), fast_recorder)
    for start in range(0, len(items), batch_size):
        fast.process_batch(items[start : start + batch_size])
    reference_state = SwarmState()
    bad_kinds = []
    for item in items:
        kind, received_s, received_ns, key_expr, payload = item
        if kind != "sample":
            reference_state.set_alive(key_expr.rsplit("/", 1)[1], kind == "alive", received_s)
            continue
        try:
            message = decode_for_key(key_expr, payload)
        except WireError as exc:
            bad_kinds.append(type(exc).__name__)
            continue
        assert reference_state.apply(message, received_s)
        reference_recorder.record(message, payload, received_ns)

    # Nothing lost: every valid message recorded, byte for byte, in arrival order.
    assert fast_recorder.recorded == reference_recorder.recorded
    assert len(fast_recorder.recorded) == 60 * 3 * 3
    assert fast.counters.recorded == len(fast_recorder.recorded)
    assert fast.counters.bad == len(bad_kinds) == 60 * 3
    assert sorted(fast.counters.bad_by_kind.elements()) == sorted(bad_kinds)

    now_s = 103.5
    statuses = fast.state.snapshot(now_s)
    assert statuses == reference_state.snapshot(now_s)
    thresholds = AlarmThresholds(min_separation_m=0.5)
    alarms = swarm_alarms(statuses, now_s, thresholds)
    assert alarms == swarm_alarms(reference_state.snapshot(now_s), now_s, thresholds)
    assert any(alarms.values())  # the traffic raises alarms, so the comparison says something
    summary = IngestSummary(messages_received=fast.counters.received)
    shown = render_swarm(statuses, alarms, now_s, summary, max_lines=40, width=160)
    expected = render_swarm(
        reference_state.snapshot(now_s), alarms, now_s, summary, max_lines=40, width=160
    )
    assert shown.plain == expected.plain  # type: ignore[union-attr]
