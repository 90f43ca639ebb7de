"""MCAP write rate: the raw mcap writer beside drivers.mcap_log, in messages per second.

    python benchmarks/mcap_write.py [--messages N] [--repeats R]

Every case writes the same telemetry payload (about 600 B of JSON) on 100 channels
(100 robots) into a BytesIO, and prints the best of R runs:

- raw mcap Writer, payload pre-encoded (the ceiling);
- McapLogWriter.write, payload pre-encoded (the wrapper's cost: lock, channel lookup, age);
- McapLogWriter.write_message, building (and so validating) each message, or prebuilt;
- a recorder's path: decode and validate a received payload, then log its bytes;
- McapLogWriter.write into a real file with fsync per chunk (power-cut safety's cost);
- RotatingMcapLog.write into files of 8 MiB.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from mcap.writer import CompressionType, Writer

from drivers.mcap_log.rotation import RotatingMcapLog
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from drivers.zenoh_link.messages import TelemetryMessage

ROBOTS = [f"r{index:03d}" for index in range(100)]


def telemetry(robot_id: str, seq: int) -> TelemetryMessage:
    return TelemetryMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=seq * 0.02,
        wall_time_s=1.8e9 + seq * 0.02,
        z_measured=0.51,
        z_filtered=0.5,
        z_filter_variance=1e-4,
        q=(0.6, 0.8),
        n=(-0.8, 0.6),
        lambda_q=2.0,
        lambda_n=0.4,
        setpoint_vn_mps=0.1,
        setpoint_ve_mps=-0.05,
        neighbour_ids=("r001", "r002", "r003"),
        loop_rate_hz=50.0,
        autopilot_mode="GUIDED",
        armed=True,
        autopilot_link_state="ok",
        autopilot_link_age_s=0.1,
    )


PAYLOAD = telemetry("r000", 0).encode()
SCHEMA = ChannelSchema.of(TelemetryMessage)


def raw_mcap(count: int) -> None:
    writer = Writer(io.BytesIO(), compression=CompressionType.ZSTD)
    writer.start()
    schema_id = writer.register_schema(SCHEMA.name, "jsonschema", SCHEMA.json_schema)
    channels = [writer.register_channel(f"/{r}/telemetry", "json", schema_id) for r in ROBOTS]
    for index in range(count):
        writer.add_message(channels[index % 100], index, PAYLOAD, index, index)
    writer.finish()


def wrapper_pre_encoded(count: int) -> None:
    with McapLogWriter(io.BytesIO()) as writer:
        for index in range(count):
            writer.write(
                ROBOTS[index % 100],
                "telemetry",
                SCHEMA,
                PAYLOAD,
                log_time_ns=index,
                publish_time_ns=index,
                sequence=index,
            )


def wrapper_messages(count: int) -> None:
    with McapLogWriter(io.BytesIO()) as writer:
        for index in range(count):
            writer.write_message(telemetry(ROBOTS[index % 100], index), log_time_s=index * 1e-3)


def wrapper_prebuilt_messages(count: int) -> None:
    messages = [telemetry(robot_id, 0) for robot_id in ROBOTS]
    with McapLogWriter(io.BytesIO()) as writer:
        for index in range(count):
            writer.write_message(messages[index % 100], log_time_s=index * 1e-3)


def recorder_decode_then_write(count: int) -> None:
    """What a recorder does per received sample: validate it, then log the bytes as received."""
    payloads = [(f"swarm/lab/{r}/telemetry", telemetry(r, 0).encode()) for r in ROBOTS]
    with McapLogWriter(io.BytesIO()) as writer:
        for index in range(count):
            key_expr, payload = payloads[index % 100]
            message = TelemetryMessage.decode(payload, key_expr)
            writer.write(
                message.robot_id,
                "telemetry",
                SCHEMA,
                payload,
                log_time_ns=index,
                publish_time_ns=index,
                sequence=message.seq,
            )


def wrapper_file_fsync(count: int) -> None:
    with (
        tempfile.TemporaryDirectory() as directory,
        (Path(directory) / "f.mcap").open("wb") as stream,
        McapLogWriter(stream, fsync=True) as writer,
    ):
        for index in range(count):
            writer.write(
                ROBOTS[index % 100],
                "telemetry",
                SCHEMA,
                PAYLOAD,
                log_time_ns=index,
                publish_time_ns=index,
            )


def rotating(count: int) -> None:
    with (
        tempfile.TemporaryDirectory() as directory,
        RotatingMcapLog(directory, "bench", max_file_bytes=8 << 20) as log,
    ):
        for index in range(count):
            log.write(
                ROBOTS[index % 100],
                "telemetry",
                SCHEMA,
                PAYLOAD,
                log_time_ns=index,
                publish_time_ns=index,
            )


def best_rate(case: Callable[[int], None], count: int, repeats: int) -> float:
    best_s = float("inf")
    for _ in range(repeats):
        start_s = time.perf_counter()
        case(count)
        best_s = min(best_s, time.perf_counter() - start_s)
    return count / best_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{args.messages} messages of {len(PAYLOAD)} B on 100 channels, best of {args.repeats}")
    cases = [
        ("raw mcap Writer, pre-encoded", raw_mcap),
        ("McapLogWriter.write, pre-encoded", wrapper_pre_encoded),
        ("McapLogWriter.write_message, message built each time", wrapper_messages),
        ("McapLogWriter.write_message, prebuilt (encode+write)", wrapper_prebuilt_messages),
        ("TelemetryMessage.decode + McapLogWriter.write", recorder_decode_then_write),
        ("McapLogWriter.write to a file, fsync per chunk", wrapper_file_fsync),
        ("RotatingMcapLog.write, 8 MiB files", rotating),
    ]
    raw_rate = 0.0
    for name, case in cases:
        rate = best_rate(case, args.messages, args.repeats)
        raw_rate = raw_rate or rate
        print(f"  {name:<52} {rate:>10,.0f} msg/s  ({rate / raw_rate:5.1%} of raw)")


if __name__ == "__main__":
    main()
