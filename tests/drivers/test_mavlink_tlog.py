"""The .tlog of a MAVLink link: MAVProxy's format, read back by pymavlink, with bounded loss.

Unit tests drive the writer with hand-set clocks and a BytesIO; the link tests run the real
driver against the SITL vehicle on 127.0.0.1 (in this process, free port) and read the file
back with ``mavutil.mavlink_connection``, as any ground software would.
"""

from __future__ import annotations

import errno
import io
import struct
import time
from pathlib import Path

import pytest
from sitl_motion import model_options, moving

from drivers.mavlink import wire
from drivers.mavlink.driver import MavlinkDriver
from drivers.mavlink.errors import HeartbeatTimeoutError
from drivers.mavlink.profiles import PROFILES, VelocityCommand
from drivers.mavlink.tlog import (
    LINK_RECEIVED,
    LINK_SENT,
    TlogFiles,
    TlogWriter,
    robot_of_tlog,
    summarise_tlog,
    tlog_parts,
)

WALL_S = 1_800_000_000.0
KEY_HEX = "42" * 32


class Clock:
    """A monotonic clock the test moves by hand."""

    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def frames(count: int) -> list[bytes]:
    """Alternating HEARTBEAT and COMMAND_LONG frames, as a MAVLink 2 codec packs them."""
    codec, sink = wire.new_codec(255, 191)
    packed: list[bytes] = []
    sink.write_frame = packed.append
    for k in range(count):
        if k % 2:
            codec.command_long_send(1, 1, 511, 0, 33.0, 1e5, 0, 0, 0, 0, 0)
        else:
            codec.heartbeat_send(18, 8, 0, 0, 4)
    return packed


def writer(stream: io.BytesIO | TlogFiles, clock: Clock, **options: object) -> TlogWriter:
    tlog = TlogWriter(
        stream, flush_period_s=None, wall_time_s=lambda: WALL_S, monotonic=clock, **options
    )  # type: ignore[arg-type]
    tlog.open()
    return tlog


def read_back(path: Path) -> list[tuple[str, int, float]]:
    """(type, link, timestamp) of every message, read by pymavlink's own .tlog reader."""
    log = wire.mavutil().mavlink_connection(str(path))
    try:
        out = []
        while (message := log.recv_match()) is not None:
            out.append((message.get_type(), message._link, message._timestamp))
        return out
    finally:
        log.close()


def test_each_record_is_a_big_endian_microsecond_stamp_with_the_link_then_the_frame() -> None:
    clock, stream = Clock(), io.BytesIO()
    heartbeat, command = frames(2)
    tlog = writer(stream, clock)
    clock.now_s += 0.25
    tlog.received(heartbeat)
    clock.now_s += 0.001
    tlog.sent(command)
    tlog.close()
    data = stream.getvalue()
    assert len(data) == 8 + len(heartbeat) + 8 + len(command)
    (first,) = struct.unpack(">Q", data[:8])
    (second,) = struct.unpack(">Q", data[8 + len(heartbeat) : 16 + len(heartbeat)])
    wall_us = round(WALL_S * 1e6)
    # MAVProxy's link numbers in the two low bits: 0 came in, 3 went out.
    assert first == ((wall_us + 250_000) & ~3) | LINK_RECEIVED
    assert second == ((wall_us + 251_000) & ~3) | LINK_SENT
    assert data[8 : 8 + len(heartbeat)] == heartbeat
    assert data[16 + len(heartbeat) :] == command


def test_pymavlink_reads_the_file_with_directions_and_times(tmp_path: Path) -> None:
    clock, stream = Clock(), io.BytesIO()
    tlog = writer(stream, clock)
    for k, frame in enumerate(frames(6)):
        clock.now_s += 0.1
        (tlog.sent if k % 2 else tlog.received)(frame)
    tlog.close()
    path = tmp_path / "mavlink-b1_0000.tlog"
    path.write_bytes(stream.getvalue())
    read = read_back(path)
    assert [(kind, link) for kind, link, _ in read] == [("HEARTBEAT", 0), ("COMMAND_LONG", 3)] * 3
    times = [t for _, _, t in read]
    assert times == pytest.approx([WALL_S + 0.1 * (k + 1) for k in range(6)], abs=1e-5)
    summary = summarise_tlog(path)
    assert (summary.received, summary.sent, summary.problem) == (3, 3, None)
    assert summary.duration_s == pytest.approx(0.5, abs=1e-5)
    assert summary.message_counts == {"HEARTBEAT": 3, "COMMAND_LONG": 3}
    assert robot_of_tlog(path) == "b1"


def test_times_never_decrease_even_within_one_link_step() -> None:
    clock, stream = Clock(), io.BytesIO()
    tlog = writer(stream, clock)
    heartbeat, command = frames(2)
    tlog.sent(command)  # ...3
    tlog.received(heartbeat)  # the same microsecond: ...0 would go back, so the next step
    tlog.close()
    data = stream.getvalue()
    (first,) = struct.unpack(">Q", data[:8])
    (second,) = struct.unpack(">Q", data[8 + len(command) : 16 + len(command)])
    assert first & 3 == LINK_SENT
    assert second & 3 == LINK_RECEIVED
    assert second > first
    assert second - first < 8  # moved on by one 4 us step, not more


def test_records_wait_in_memory_until_the_oldest_is_max_age_old() -> None:
    clock, stream = Clock(), io.BytesIO()
    tlog = writer(stream, clock, max_age_s=0.5)
    heartbeat, command = frames(2)
    tlog.received(heartbeat)
    clock.now_s += 0.25  # binary fractions: the sums below are exact
    tlog.sent(command)
    clock.now_s += 0.125
    assert not tlog.flush_if_due()
    assert stream.getvalue() == b""
    assert (tlog.packets, tlog.packets_written) == (2, 0)
    clock.now_s += 0.125  # the first record is 0.5 s old
    assert tlog.flush_if_due()
    assert len(stream.getvalue()) == 16 + len(heartbeat) + len(command)
    assert tlog.packets_written == 2
    assert not tlog.flush_if_due()  # nothing pending


def test_the_flusher_thread_writes_when_traffic_stops() -> None:
    stream = io.BytesIO()
    (heartbeat,) = frames(1)
    with TlogWriter(stream, max_age_s=0.05, flush_period_s=0.01) as tlog:
        tlog.received(heartbeat)
        deadline_s = time.monotonic() + 5.0
        while tlog.packets_written == 0 and time.monotonic() < deadline_s:
            time.sleep(0.01)
        # Written by the flusher, while still open: what a SIGKILL now would leave.
        assert len(stream.getvalue()) == 8 + len(heartbeat)


class FullDisk(io.BytesIO):
    def write(self, data: object) -> int:  # type: ignore[override]
        raise OSError(errno.ENOSPC, "No space left on device")


def test_a_failing_disk_stops_the_log_and_never_raises_into_the_link() -> None:
    clock = Clock()
    tlog = writer(FullDisk(), clock)  # type: ignore[arg-type]
    heartbeat, command = frames(2)
    tlog.received(heartbeat)
    tlog.flush()  # raises nothing
    assert tlog.failure is not None
    assert "No space left on device" in str(tlog.failure)
    assert (tlog.failure.packets_written, tlog.failure.packets_lost) == (0, 1)
    tlog.sent(command)  # after the failure: counted, not raised
    tlog.close()
    assert tlog.lost == 2


def test_memory_stays_bounded_when_the_disk_does_not_keep_up() -> None:
    clock = Clock()
    tlog = writer(io.BytesIO(), clock, max_pending_bytes=64 * 1024)
    (heartbeat,) = frames(1)
    for _ in range(64 * 1024 // len(heartbeat) + 100):
        tlog.received(heartbeat)
    assert tlog.lost > 0
    assert tlog.packets + tlog.lost == 64 * 1024 // len(heartbeat) + 100
    assert tlog.failure is None


def test_files_are_numbered_after_the_last_run_and_rotate_at_whole_records(
    tmp_path: Path,
) -> None:
    (tmp_path / "mavlink-b1_0003.tlog").write_bytes(b"")  # an earlier run: never overwritten
    clock = Clock()
    files = TlogFiles(tmp_path, "mavlink-b1", max_file_bytes=64 * 1024)
    files.open()
    tlog = writer(files, clock)
    batch = frames(200)
    for _ in range(20):  # ~ 200 kB in flushes of ~ 10 kB
        for frame in batch:
            clock.now_s += 0.001
            tlog.received(frame)
        tlog.flush()
    tlog.close()
    files.close()
    parts = tlog_parts(tmp_path, "mavlink-b1")
    assert [p.name for p in parts][:3] == [
        "mavlink-b1_0003.tlog",
        "mavlink-b1_0004.tlog",
        "mavlink-b1_0005.tlog",
    ]
    assert files.paths == parts[1:]
    assert len(files.paths) >= 3
    assert parts[0].read_bytes() == b""
    total = 0
    for part in files.paths:
        summary = summarise_tlog(part)
        assert summary.problem is None, part  # each part stands alone
        total += summary.received
    assert total == 20 * 200


def test_a_torn_last_record_and_garbage_are_reported_with_the_rest_counted(
    tmp_path: Path,
) -> None:
    clock, stream = Clock(), io.BytesIO()
    tlog = writer(stream, clock)
    for frame in frames(4):
        tlog.received(frame)
    tlog.close()
    data = stream.getvalue()
    torn = tmp_path / "torn.tlog"
    torn.write_bytes(data[:-5])  # a writer killed in the middle of its last record
    summary = summarise_tlog(torn)
    assert summary.received == 3
    assert summary.problem is not None
    assert "torn record" in summary.problem
    foreign = tmp_path / "foreign.tlog"
    foreign.write_bytes(bytes(range(256)) * 4)
    assert summarise_tlog(foreign).packets == 0
    assert "do not decode" in (summarise_tlog(foreign).problem or "")
    missing = summarise_tlog(tmp_path / "missing.tlog")
    assert (missing.packets, missing.problem) == (0, "cannot open: No such file or directory")


def test_bad_arguments_are_refused_with_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="max_age_s"):
        TlogWriter(io.BytesIO(), max_age_s=0)
    with pytest.raises(ValueError, match="flush_period_s"):
        TlogWriter(io.BytesIO(), flush_period_s=-1)
    with pytest.raises(ValueError, match="stem"):
        TlogFiles(tmp_path, "../escape", max_file_bytes=1 << 20)
    with pytest.raises(ValueError, match="max_file_bytes"):
        TlogFiles(tmp_path, "mavlink-b1", max_file_bytes=10)


# -- the real link, against the SITL vehicle ------------------------------------------------


def record_a_session(tmp_path: Path, vehicle, config) -> tuple[Path, MavlinkDriver, float, float]:
    """Open the driver with a .tlog, take control, fly, hand back; (path, driver, t0, t1)."""
    files = TlogFiles(tmp_path, "mavlink-r1", max_file_bytes=1 << 20)
    started_s = time.time()
    with files, TlogWriter(files) as tlog:
        driver = MavlinkDriver(config, traffic_log=tlog)
        try:
            driver.open()
            driver.take_control()
            deadline_s = time.monotonic() + 20.0
            condition = moving(driver, vehicle)
            while not condition() and time.monotonic() < deadline_s:
                time.sleep(0.02)
            driver.release_control()
        finally:
            driver.close()
    return files.paths[0], driver, started_s, time.time()


@pytest.mark.slow
@pytest.mark.parametrize("signed", [False, True], ids=["unsigned", "signed"])
@pytest.mark.parametrize("profile", ["ardupilot_rover", "ardupilot_blimp"])
def test_the_link_records_both_directions_readable_by_pymavlink(
    profile, signed, sitl, make_config, tmp_path
):
    signing = {"signing_key_hex": KEY_HEX} if signed else {}
    vehicle = sitl(profile, **signing, **model_options(profile))
    config = make_config(vehicle, arm=True, **({"signing": {"key_hex": KEY_HEX}} if signed else {}))
    path, driver, started_s, ended_s = record_a_session(tmp_path, vehicle, config)

    log = wire.mavutil().mavlink_connection(str(path))
    received: dict[str, int] = {}
    sent: dict[str, int] = {}
    times: list[float] = []
    signatures: set[bool] = set()
    # A codec holding the key checks each recorded signature: the bytes are the wire's.
    checker, _ = wire.new_codec(254, 1)
    if signed:
        checker.signing.secret_key = bytes.fromhex(KEY_HEX)
    while (message := log.recv_match()) is not None:
        assert message.get_type() != "BAD_DATA", message
        into = sent if message._link == LINK_SENT else received
        into[message.get_type()] = into.get(message.get_type(), 0) + 1
        times.append(message._timestamp)
        # From the frame's own flags: pymavlink marks get_signed() only when it checked a key.
        signatures.add(bool(message.get_msgbuf()[2] & wire.MAVLINK_IFLAG_SIGNED))
        (checked,) = checker.parse_buffer(bytes(message.get_msgbuf()))
        assert checked.get_type() == message.get_type(), checked
        assert checked.get_signed() == signed
        if message._link == LINK_SENT:
            assert (message.get_srcSystem(), message.get_srcComponent()) == (
                config.system_id,
                config.component_id,
            )
        else:
            assert message._link == LINK_RECEIVED
            assert message.get_srcSystem() == vehicle.config.system_id
    log.close()

    # Ours: heartbeat, the commands of take_control and release_control, the setpoints.
    setpoint = (
        "RC_CHANNELS_OVERRIDE"
        if PROFILES[profile].velocity_command is VelocityCommand.RC_CHANNELS_OVERRIDE
        else "SET_POSITION_TARGET_LOCAL_NED"
    )
    assert {"HEARTBEAT", "COMMAND_LONG", setpoint} <= set(sent)
    if setpoint == "SET_POSITION_TARGET_LOCAL_NED":
        # Every setpoint the driver streamed went through the log (a healthy UDP link).
        assert sent[setpoint] == driver.health().sent_setpoints
    # The vehicle's: heartbeat, its answers, its telemetry.
    assert {"HEARTBEAT", "COMMAND_ACK", "LOCAL_POSITION_NED"} <= set(received)
    assert signatures == {signed}  # frames as on the wire, signatures included
    assert times == sorted(times)
    assert started_s <= times[0]
    assert times[-1] <= ended_s + 0.01  # the monotonic clock's drift from the wall's: tiny
    assert summarise_tlog(path).problem is None


@pytest.mark.slow
def test_frames_refused_for_their_signature_are_not_logged(sitl, make_config, tmp_path):
    # As MAVProxy: what does not decode (here, every frame of a vehicle signing with another
    # key) is counted by the link, not written; what we sent is.
    vehicle = sitl("ardupilot_rover", signing_key_hex="17" * 32)
    config = make_config(vehicle, signing={"key_hex": KEY_HEX}, timeouts={"heartbeat_wait_s": 1.5})
    files = TlogFiles(tmp_path, "mavlink-r1", max_file_bytes=1 << 20)
    with files, TlogWriter(files) as tlog:
        driver = MavlinkDriver(config, traffic_log=tlog)
        with pytest.raises(HeartbeatTimeoutError):
            driver.open()
    summary = summarise_tlog(files.paths[0])
    assert summary.problem is None
    assert summary.received == 0
    assert summary.sent >= 1
    assert set(summary.message_counts) == {"HEARTBEAT"}
