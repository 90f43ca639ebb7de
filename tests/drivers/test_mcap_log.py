"""The MCAP log: round trips through mcap's own readers, chunk closing on time, rotation,
and the tolerant reader on truncated, corrupt and foreign files."""

from __future__ import annotations

import io
import json
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import NonSeekingReader, SeekingReader

from drivers.mcap_log.errors import CorruptLogError, LogWriteError, NotMcapError, TruncatedLogError
from drivers.mcap_log.reader import merge_by_log_time, read_log
from drivers.mcap_log.rotation import RotatingMcapLog, existing_parts
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from drivers.zenoh_link.messages import EventMessage, PoseMessage, TelemetryMessage, WireMessage


def pose(robot_id: str, seq: int) -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=seq * 0.1,
        wall_time_s=1.8e9 + seq * 0.1,
        frame_id="local_ned",
        north_m=float(seq),
        east_m=-float(seq),
        vn_mps=0.5,
        ve_mps=0.0,
    )


def messages_of_two_robots(count: int) -> list[WireMessage]:
    sent: list[WireMessage] = []
    for seq in range(count):
        for robot_id in ("b1", "b2"):
            sent.append(pose(robot_id, seq))
            sent.append(
                TelemetryMessage(
                    robot_id=robot_id,
                    seq=seq,
                    timestamp_s=seq * 0.1,
                    wall_time_s=1.8e9 + seq * 0.1,
                    z_measured=0.5,
                    neighbour_ids=("b2" if robot_id == "b1" else "b1",),
                )
            )
    sent.append(
        EventMessage(
            robot_id="b1",
            seq=0,
            timestamp_s=9.0,
            wall_time_s=1.8e9 + 9,
            severity="info",
            code="done",
            text="finished",
        )
    )
    return sent


def write_log(messages: list[WireMessage], stream: io.BytesIO, **options: object) -> None:
    with McapLogWriter(stream, **options) as writer:  # type: ignore[arg-type]
        for index, message in enumerate(messages):
            writer.write_message(message, log_time_s=1.8e9 + index * 0.01)


def test_a_clean_log_reads_back_through_mcaps_indexed_reader() -> None:
    sent = messages_of_two_robots(50)
    stream = io.BytesIO()
    write_log(sent, stream)
    stream.seek(0)
    reader = SeekingReader(stream, validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None
    topics = sorted(channel.topic for channel in summary.channels.values())
    assert topics == ["/b1/event", "/b1/pose", "/b1/telemetry", "/b2/pose", "/b2/telemetry"]
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}
    got = [
        (channel.topic, json.loads(message.data))
        for _, channel, message in reader.iter_messages(log_time_order=True)
    ]
    assert got == [(f"/{m.robot_id}/{m.TOPIC}", m.to_json_dict()) for m in sent]


def test_a_clean_log_reads_back_through_mcaps_streaming_reader() -> None:
    sent = messages_of_two_robots(20)
    stream = io.BytesIO()
    write_log(sent, stream, compression="lz4")
    stream.seek(0)
    got = [
        json.loads(message.data)
        for _, _, message in NonSeekingReader(stream, validate_crcs=True).iter_messages(
            log_time_order=False
        )
    ]
    assert got == [m.to_json_dict() for m in sent]


def test_each_channel_schema_validates_its_messages() -> None:
    stream = io.BytesIO()
    write_log(messages_of_two_robots(5), stream)
    stream.seek(0)
    for schema, _, message in SeekingReader(stream).iter_messages():
        assert schema is not None
        jsonschema.Draft202012Validator(json.loads(schema.data)).validate(json.loads(message.data))


def test_log_and_publish_times_and_sequence_are_recorded() -> None:
    stream = io.BytesIO()
    with McapLogWriter(stream) as writer:
        writer.write_message(pose("b1", 7), log_time_s=1.9e9)
    log = read_log(io.BytesIO(stream.getvalue()))
    (message,) = log.messages
    assert (message.log_time_ns, message.publish_time_ns) == (
        1_900_000_000_000_000_000,
        1_800_000_000_700_000_000,
    )
    assert (message.sequence, message.robot_id, message.topic) == (7, "b1", "pose")
    assert message.schema_name == "swarm_seek.Pose"
    assert PoseMessage.decode(message.data) == pose("b1", 7)


def test_our_reader_uses_the_index_when_the_file_is_intact() -> None:
    sent = messages_of_two_robots(30)
    stream = io.BytesIO()
    write_log(sent, stream)
    log = read_log(io.BytesIO(stream.getvalue()))
    assert (log.mode, log.complete, len(log.messages)) == ("indexed", True, len(sent))


class Clock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def test_a_chunk_closes_on_age_even_when_far_from_full() -> None:
    clock = Clock()
    stream = io.BytesIO()
    with McapLogWriter(stream, flush_period_s=None, max_chunk_age_s=0.5, monotonic=clock) as writer:
        size_after_header = len(stream.getvalue())
        writer.write_message(pose("b1", 0), log_time_s=1.0)
        clock.now_s = 0.4
        assert not writer.flush_if_due()
        assert len(stream.getvalue()) == size_after_header  # still in the open chunk
        clock.now_s = 0.5
        assert writer.flush_if_due()
        streamed = read_log(io.BytesIO(stream.getvalue()))
        assert streamed.mode == "streaming"
        assert [m.sequence for m in streamed.messages] == [0]
        assert isinstance(streamed.problem, TruncatedLogError)  # no summary yet: still open


def test_a_chunk_closes_on_size() -> None:
    stream = io.BytesIO()
    with McapLogWriter(stream, flush_period_s=None, chunk_size_bytes=4096, max_chunk_age_s=60) as w:
        for seq in range(100):
            w.write_message(pose("b1", seq), log_time_s=float(seq))
        recovered = read_log(io.BytesIO(stream.getvalue()))
        assert len(recovered.messages) > 50


def test_writing_outside_the_with_is_an_error() -> None:
    writer = McapLogWriter(io.BytesIO())
    with pytest.raises(LogWriteError):
        writer.write_message(pose("b1", 0), log_time_s=0.0)
    with writer:
        pass
    with pytest.raises(LogWriteError):
        writer.write_message(pose("b1", 0), log_time_s=0.0)
    writer.close()  # idempotent


@pytest.mark.parametrize(("robot_id", "topic"), [("b/1", "pose"), ("b1", ""), ("", "pose")])
def test_channel_names_that_would_not_parse_back_are_refused(robot_id: str, topic: str) -> None:
    schema = ChannelSchema("x", b"{}")
    with McapLogWriter(io.BytesIO()) as writer, pytest.raises(LogWriteError):
        writer.write(robot_id, topic, schema, b"{}", log_time_ns=0, publish_time_ns=0)


def test_any_binary_payload_and_schema_can_be_logged() -> None:
    stream = io.BytesIO()
    schema = ChannelSchema("swarm_seek.Light", b'{"type": "object"}')
    with McapLogWriter(stream) as writer:
        writer.write("b1", "light", schema, b'{"lux": 12.5}', log_time_ns=5, publish_time_ns=4)
    (message,) = read_log(io.BytesIO(stream.getvalue())).messages
    assert (message.channel_topic, message.json()) == ("/b1/light", {"lux": 12.5})


# -- damaged and foreign files -------------------------------------------------------------


@pytest.fixture
def clean_log_bytes() -> bytes:
    stream = io.BytesIO()
    write_log(messages_of_two_robots(200), stream, chunk_size_bytes=8192)
    return stream.getvalue()


def test_a_truncated_file_yields_every_complete_chunk_and_says_truncated(
    clean_log_bytes: bytes,
) -> None:
    cut = clean_log_bytes[: len(clean_log_bytes) // 2]
    log = read_log(io.BytesIO(cut))
    assert log.mode == "streaming"
    assert isinstance(log.problem, TruncatedLogError)
    assert 0 < len(log.messages) == log.problem.recovered < 801
    sequences = [m.sequence for m in log.messages if m.channel_topic == "/b1/pose"]
    assert sequences == list(range(len(sequences)))  # a prefix, nothing invented
    with pytest.raises(TruncatedLogError):
        log.raise_for_problem()


def test_a_file_cut_after_the_header_is_truncated_with_nothing_recovered(
    clean_log_bytes: bytes,
) -> None:
    log = read_log(io.BytesIO(clean_log_bytes[:30]))
    assert isinstance(log.problem, TruncatedLogError)
    assert log.messages == []


def test_a_corrupted_chunk_is_reported_and_the_chunks_before_it_kept(
    clean_log_bytes: bytes,
) -> None:
    damaged = bytearray(clean_log_bytes)
    middle = len(damaged) // 2
    damaged[middle : middle + 64] = bytes(64)
    log = read_log(io.BytesIO(bytes(damaged)))
    assert isinstance(log.problem, CorruptLogError | TruncatedLogError)
    assert 0 < len(log.messages) < 801


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"hello world, this is not mcap",
        bytes(range(256)) * 10,
        b"\x89PNG\r\n\x1a\n" + b"x" * 100,
    ],
)
def test_a_foreign_file_is_named_as_such(content: bytes, tmp_path: Path) -> None:
    path = tmp_path / "foreign.mcap"
    path.write_bytes(content)
    log = read_log(path)
    assert isinstance(log.problem, NotMcapError)
    assert log.messages == []
    assert str(path) in str(log.problem)


def test_garbage_after_a_valid_magic_is_corrupt_not_a_crash() -> None:
    garbage = b"\x89MCAP0\r\n" + bytes([0x01]) + (2**62).to_bytes(8, "little") + b"x" * 100
    log = read_log(io.BytesIO(garbage))
    assert isinstance(log.problem, CorruptLogError)


# -- rotation and merging ------------------------------------------------------------------


def test_rotation_splits_into_numbered_files_each_complete(tmp_path: Path) -> None:
    sent = messages_of_two_robots(400)
    with RotatingMcapLog(tmp_path, "gcs", max_file_bytes=64 * 1024, compression="none") as log:
        for index, message in enumerate(sent):
            log.write_message(message, log_time_s=1.8e9 + index * 0.01)
    parts = existing_parts(tmp_path, "gcs")
    assert parts == log.paths
    assert len(parts) >= 3
    assert [p.name for p in parts[:2]] == ["gcs_0000.mcap", "gcs_0001.mcap"]
    read = [read_log(part) for part in parts]
    assert all(part.mode == "indexed" and part.complete for part in read)
    assert sum(len(part.messages) for part in read) == len(sent)
    merged = [json.loads(m.data) for m in merge_by_log_time(reversed(read))]
    assert merged == [m.to_json_dict() for m in sent]


def test_a_restarted_recorder_continues_the_numbering(tmp_path: Path) -> None:
    for _ in range(2):
        with RotatingMcapLog(tmp_path, "bb", max_file_bytes=1 << 20) as log:
            log.write_message(pose("b1", 0), log_time_s=1.0)
    assert [p.name for p in existing_parts(tmp_path, "bb")] == ["bb_0000.mcap", "bb_0001.mcap"]


def test_merge_orders_several_logs_by_log_time() -> None:
    first, second = io.BytesIO(), io.BytesIO()
    with McapLogWriter(first) as a, McapLogWriter(second) as b:
        for seq in range(5):
            a.write_message(pose("b1", seq), log_time_s=2.0 * seq)
            b.write_message(pose("b2", seq), log_time_s=2.0 * seq + 1.0)
    logs = [read_log(io.BytesIO(s.getvalue())) for s in (first, second)]
    assert [m.log_time_s for m in merge_by_log_time(logs)] == [float(t) for t in range(10)]


def test_another_tools_valid_mcap_is_read_with_its_own_encodings() -> None:
    from mcap.writer import Writer

    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    schema_id = writer.register_schema("sensor_msgs/Image", "ros2msg", b"uint8[] data")
    camera = writer.register_channel("/camera/image", "cdr", schema_id)
    writer.add_message(camera, log_time=10, data=b"\x00\x01", publish_time=9)
    writer.finish()
    log = read_log(io.BytesIO(stream.getvalue()))
    assert log.complete
    (message,) = log.messages
    assert (message.message_encoding, message.schema_name) == ("cdr", "sensor_msgs/Image")
    assert message.data == b"\x00\x01"


def test_metadata_is_read_back_indexed_and_from_a_truncated_file() -> None:
    stream = io.BytesIO()
    config = {"robot_id": "b1", "config_yaml": "controller: {mission: {kind: source_seeking}}"}
    with McapLogWriter(stream, flush_period_s=None) as writer:
        writer.write_metadata("agent_config", config)
        for seq in range(50):
            writer.write_message(pose("b1", seq), log_time_s=float(seq))
        writer.flush()
        truncated = stream.getvalue()
    assert read_log(io.BytesIO(stream.getvalue())).metadata == {"agent_config": config}
    streamed = read_log(io.BytesIO(truncated))
    assert streamed.mode == "streaming"
    assert (streamed.metadata, len(streamed.messages)) == ({"agent_config": config}, 50)
    with McapLogWriter(io.BytesIO()) as writer, pytest.raises(LogWriteError):
        writer.write_metadata("bad", {"n": 1})  # type: ignore[dict-item]


def test_rotation_repeats_metadata_in_every_file(tmp_path: Path) -> None:
    with RotatingMcapLog(tmp_path, "bb", max_file_bytes=64 * 1024, compression="none") as log:
        log.write_metadata("agent_config", {"robot_id": "b1"})
        for index, message in enumerate(messages_of_two_robots(300)):
            log.write_message(message, log_time_s=float(index))
    parts = [read_log(path) for path in log.paths]
    assert len(parts) >= 2
    assert all(part.metadata == {"agent_config": {"robot_id": "b1"}} for part in parts)
