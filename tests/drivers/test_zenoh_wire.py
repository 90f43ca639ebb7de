"""The wire formats: key expressions, JSON round trips, JSON Schemas, and every bad input."""

from __future__ import annotations

import json
import math

import jsonschema
import pytest

from drivers.zenoh_link import keys
from drivers.zenoh_link.errors import (
    FieldError,
    IdentityMismatchError,
    KeyExprError,
    MalformedMessageError,
    SchemaVersionError,
    WireError,
)
from drivers.zenoh_link.messages import (
    MAX_PAYLOAD_BYTES,
    MESSAGE_TYPES,
    EventMessage,
    PoseMessage,
    TelemetryMessage,
    WireMessage,
    decode_for_key,
)
from onboard.interfaces import Pose2D

HEADER = {"robot_id": "b1", "seq": 7, "timestamp_s": 12.5, "wall_time_s": 1.8e9}


def pose(**overrides: object) -> PoseMessage:
    values = {
        **HEADER,
        "frame_id": "local_ned",
        "north_m": 1.5,
        "east_m": -2.0,
        "vn_mps": 0.1,
        "ve_mps": 0.0,
    }
    values.update(overrides)
    return PoseMessage(**values)  # type: ignore[arg-type]


def telemetry() -> TelemetryMessage:
    return TelemetryMessage(
        **HEADER,  # type: ignore[arg-type]
        z_measured=0.02,
        z_filtered=0.021,
        z_filter_variance=1e-6,
        q=(0.6, 0.8),
        n=(-0.8, 0.6),
        lambda_q=2.0,
        lambda_n=0.5,
        setpoint_vn_mps=-0.016,
        setpoint_ve_mps=0.012,
        neighbour_ids=("b2", "b3"),
        flags=("formation",),
        loop_rate_hz=49.8,
        deadline_overruns=3,
        autopilot_mode="VELOCITY",
        armed=True,
        autopilot_link_state="ok",
        autopilot_link_age_s=0.2,
        battery_voltage_v=11.1,
        battery_remaining_pct=80.0,
    )


def event() -> EventMessage:
    return EventMessage(**HEADER, severity="warning", code="sensor_dark", text="no light: 0 lux")  # type: ignore[arg-type]


ALL_MESSAGES = [pose(), telemetry(), TelemetryMessage(**HEADER), event()]  # type: ignore[arg-type]


# -- key expressions ----------------------------------------------------------------------


def test_keys_follow_the_documented_scheme() -> None:
    assert keys.pose_key("lab", "b1") == "swarm/lab/b1/pose"
    assert keys.telemetry_key("lab", "b1") == "swarm/lab/b1/telemetry"
    assert keys.event_key("lab", "b1") == "swarm/lab/b1/event"
    assert keys.liveliness_key("lab", "b1") == "swarm/lab/alive/b1"
    assert keys.all_poses_key("lab") == "swarm/lab/*/pose"
    assert keys.all_topics_key("lab") == "swarm/lab/*/*"
    assert keys.all_topics_key("lab", "event") == "swarm/lab/*/event"
    assert keys.all_liveliness_key("lab") == "swarm/lab/alive/*"


def test_keys_parse_back_to_their_ids() -> None:
    assert keys.parse_topic_key("swarm/lab/b-1_x/telemetry") == keys.TopicKey(
        "lab", "b-1_x", "telemetry"
    )
    assert str(keys.parse_topic_key("swarm/lab/b1/pose")) == "swarm/lab/b1/pose"
    assert keys.parse_liveliness_key("swarm/lab/alive/b1") == keys.LivelinessKey("lab", "b1")


@pytest.mark.parametrize(
    "bad_id", ["", "a/b", "*", "b*", "$x", "a?", "a#", "-lead", "x" * 65, "alive", "pose", "é", 3]
)
def test_ids_that_could_break_the_key_space_are_refused(bad_id: object) -> None:
    with pytest.raises(KeyExprError):
        keys.validate_id(bad_id)
    with pytest.raises(KeyExprError):
        keys.pose_key("lab", bad_id)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "bad_key",
    [
        "swarm/lab/b1",
        "swarm/lab/b1/pose/extra",
        "other/lab/b1/pose",
        "swarm/lab/b1/setpoint",
        "swarm/lab/*/pose",
        "swarm/l*b/b1/pose",
        "swarm/lab/alive/pose",
    ],
)
def test_keys_that_are_not_topic_keys_are_refused(bad_key: str) -> None:
    with pytest.raises(KeyExprError) as caught:
        keys.parse_topic_key(bad_key)
    assert bad_key in str(caught.value) or "expected" in str(caught.value)


def test_liveliness_parse_refuses_topic_keys() -> None:
    with pytest.raises(KeyExprError):
        keys.parse_liveliness_key("swarm/lab/b1/pose")
    with pytest.raises(KeyExprError):
        keys.parse_liveliness_key("swarm/lab/alive/b*")


def test_an_unknown_topic_is_refused_when_building_keys() -> None:
    with pytest.raises(KeyExprError):
        keys.topic_key("lab", "b1", "setpoint")  # type: ignore[arg-type]
    with pytest.raises(KeyExprError):
        keys.all_topics_key("lab", "raw")  # type: ignore[arg-type]


# -- round trips and schemas ------------------------------------------------------------


@pytest.mark.parametrize("message", ALL_MESSAGES, ids=lambda m: type(m).__name__)
def test_messages_round_trip_through_json(message: WireMessage) -> None:
    payload = message.encode()
    decoded = type(message).decode(payload, keys.topic_key("lab", "b1", message.TOPIC))
    assert decoded == message
    assert decode_for_key(keys.topic_key("lab", "b1", message.TOPIC), payload) == message
    assert json.loads(payload)["schema_version"] == 1


@pytest.mark.parametrize("message", ALL_MESSAGES, ids=lambda m: type(m).__name__)
def test_encoded_messages_validate_against_their_json_schema(message: WireMessage) -> None:
    schema = type(message).json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.Draft202012Validator(schema).validate(json.loads(message.encode()))
    assert json.loads(type(message).json_schema_bytes()) == schema


@pytest.mark.parametrize("message_type", list(MESSAGE_TYPES.values()))
def test_the_schema_refuses_what_the_decoder_refuses(message_type: type[WireMessage]) -> None:
    validator = jsonschema.Draft202012Validator(message_type.json_schema())
    bad = {"schema_version": 1, **HEADER, "seq": -1}
    assert not validator.is_valid(bad)
    assert not validator.is_valid({**bad, "seq": 1, "surprise": 1})


def test_pose_converts_to_and_from_the_agent_interface() -> None:
    own = Pose2D(north_m=1.0, east_m=2.0, vn_mps=0.5, ve_mps=-0.5, timestamp_s=3.0)
    message = PoseMessage.from_pose2d(own, robot_id="b1", seq=0, wall_time_s=1.0, frame_id="f")
    assert message.to_pose2d() == own


def test_integer_json_numbers_become_floats_and_lists_tuples() -> None:
    document = json.loads(telemetry().encode())
    document.update({"z_measured": 1, "q": [1, 0]})
    decoded = TelemetryMessage.decode(json.dumps(document))
    assert isinstance(decoded.z_measured, float)
    assert decoded.q == (1.0, 0.0)


def test_nullable_telemetry_fields_may_be_absent() -> None:
    document = {"schema_version": 1, **HEADER, "neighbour_ids": [], "flags": []}
    document.update(loop_rate_hz=0, deadline_overruns=0, autopilot_link_state="lost")
    decoded = TelemetryMessage.decode(json.dumps(document))
    assert decoded.z_measured is None
    assert decoded.autopilot_link_state == "lost"


# -- bad input ----------------------------------------------------------------------------


def _pose_document(**changes: object) -> dict[str, object]:
    document = json.loads(pose().encode())
    document.update(changes)
    return document


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"north_m": "1.0"}, "north_m"),
        ({"north_m": True}, "north_m"),
        ({"north_m": None}, "north_m"),
        ({"north_m": 1e300}, "north_m"),
        ({"vn_mps": -5e3}, "vn_mps"),
        ({"seq": -1}, "seq"),
        ({"seq": 1.5}, "seq"),
        ({"seq": 2**64}, "seq"),
        ({"timestamp_s": -0.1}, "timestamp_s"),
        ({"robot_id": "b/1"}, "robot_id"),
        ({"frame_id": ""}, "frame_id"),
        ({"extra_field": 1}, "extra_field"),
    ],
)
def test_bad_pose_fields_raise_field_error_naming_the_field(
    change: dict[str, object], field: str
) -> None:
    with pytest.raises(FieldError) as caught:
        PoseMessage.decode(json.dumps(_pose_document(**change)), "swarm/lab/b1/pose")
    assert caught.value.field == field
    assert caught.value.key_expr == "swarm/lab/b1/pose"
    assert "swarm/lab/b1/pose" in str(caught.value)


def test_a_missing_field_is_named() -> None:
    document = _pose_document()
    del document["east_m"]
    with pytest.raises(FieldError) as caught:
        PoseMessage.decode(json.dumps(document))
    assert caught.value.field == "east_m"


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"q": [1.0]}, "q"),
        ({"q": [2.0, 0.0]}, "q"),
        ({"q": "north"}, "q"),
        ({"neighbour_ids": "b2"}, "neighbour_ids"),
        ({"neighbour_ids": ["b*"]}, "neighbour_ids"),
        ({"armed": 1}, "armed"),
        ({"autopilot_link_state": "great"}, "autopilot_link_state"),
        ({"battery_remaining_pct": 101}, "battery_remaining_pct"),
        ({"z_filter_variance": -1.0}, "z_filter_variance"),
        ({"autopilot_mode": "M" * 65}, "autopilot_mode"),
    ],
)
def test_bad_telemetry_fields_raise_field_error(change: dict[str, object], field: str) -> None:
    document = json.loads(telemetry().encode())
    document.update(change)
    with pytest.raises(FieldError) as caught:
        TelemetryMessage.decode(json.dumps(document))
    assert caught.value.field == field


def test_bad_event_severity_is_refused() -> None:
    document = json.loads(event().encode())
    document["severity"] = "panic"
    with pytest.raises(FieldError) as caught:
        EventMessage.decode(json.dumps(document))
    assert caught.value.field == "severity"


@pytest.mark.parametrize(
    "payload",
    [
        b"\xff\xfe",
        b"",
        b"{not json",
        b"[1, 2]",
        b'"pose"',
        b'{"schema_version": 1, "north_m": NaN}',
        b'{"schema_version": 1, "north_m": Infinity}',
        b"[" * 100_000,
        b" " * (MAX_PAYLOAD_BYTES + 1),
    ],
)
def test_malformed_payloads_raise_malformed_message_error(payload: bytes) -> None:
    with pytest.raises(MalformedMessageError) as caught:
        PoseMessage.decode(payload, "swarm/lab/b1/pose")
    assert caught.value.key_expr == "swarm/lab/b1/pose"


@pytest.mark.parametrize("version", [None, 0, 2, "1", True])
def test_other_schema_versions_are_refused(version: object) -> None:
    with pytest.raises(SchemaVersionError) as caught:
        PoseMessage.decode(json.dumps(_pose_document(schema_version=version)))
    assert caught.value.found == version


def test_a_robot_cannot_publish_as_another() -> None:
    with pytest.raises(IdentityMismatchError) as caught:
        PoseMessage.decode(pose().encode(), "swarm/lab/b2/pose")
    assert (caught.value.key_robot_id, caught.value.payload_robot_id) == ("b2", "b1")


def test_a_payload_on_the_wrong_topic_is_refused() -> None:
    with pytest.raises(WireError):
        PoseMessage.decode(pose().encode(), "swarm/lab/b1/telemetry")
    with pytest.raises(WireError):
        decode_for_key("swarm/lab/b1/telemetry", pose().encode())


def test_decoding_on_a_bad_key_raises_key_error() -> None:
    with pytest.raises(KeyExprError):
        decode_for_key("swarm/lab/b1/raw", pose().encode())


def test_construction_refuses_nan_so_nothing_invalid_is_ever_published() -> None:
    with pytest.raises(FieldError) as caught:
        pose(north_m=math.nan)
    assert caught.value.field == "north_m"
    with pytest.raises(FieldError):
        TelemetryMessage(**HEADER, z_measured=math.inf)  # type: ignore[arg-type]
