"""A log whose stream fails (disk full, the file size limit) stops there and says so.

The file must stay a readable prefix of the session (everything that reached it before the
failure is recovered), every later write must be refused with the same error, and closing
must neither raise again nor write into the tear.
"""

from __future__ import annotations

import errno
import io
from pathlib import Path

import pytest

from drivers.mcap_log.errors import StreamFailedError, TruncatedLogError
from drivers.mcap_log.reader import read_log
from drivers.mcap_log.rotation import RotatingMcapLog
from drivers.mcap_log.writer import McapLogWriter
from drivers.zenoh_link.messages import PoseMessage


def pose(seq: int) -> PoseMessage:
    return PoseMessage(
        robot_id="b1",
        seq=seq,
        timestamp_s=seq * 0.1,
        wall_time_s=1.8e9 + seq * 0.1,
        frame_id="local_ned",
        north_m=float(seq),
        east_m=0.0,
        vn_mps=0.0,
        ve_mps=0.0,
    )


class SizeLimitedStream(io.BytesIO):
    """A file under RLIMIT_FSIZE (or on a disk that fills): a write crossing ``limit`` stores
    what fits and then fails with EFBIG, as Python's buffered file does after a short write."""

    def __init__(self, limit_bytes: int) -> None:
        super().__init__()
        self.limit_bytes = limit_bytes
        self.refused_writes = 0

    def write(self, data: object) -> int:
        chunk = bytes(data)  # type: ignore[call-overload]
        room = self.limit_bytes - self.tell()
        if len(chunk) <= room:
            return super().write(chunk)
        if room > 0:
            super().write(chunk[:room])
        self.refused_writes += 1
        raise OSError(errno.EFBIG, "File too large")


def write_until_refused(writer: McapLogWriter, count: int) -> tuple[int, StreamFailedError]:
    """Write ``count`` poses, flushing every 5 (a chunk each); returns the failing seq."""
    for seq in range(count):
        try:
            writer.write_message(pose(seq), log_time_s=1.8e9 + seq * 0.1)
            if seq % 5 == 4:
                writer.flush()
        except StreamFailedError as exc:
            return seq, exc
    raise AssertionError("the stream never refused a write")


def test_a_full_stream_stops_the_log_and_keeps_a_readable_prefix() -> None:
    # Room for the header and the pose schema (about 4 kB since the pose carries an altitude
    # band) and a few chunks after it.
    stream = SizeLimitedStream(limit_bytes=8000)
    writer = McapLogWriter(stream, flush_period_s=None, compression="none")
    writer.open()
    _, failure = write_until_refused(writer, 500)

    assert "File too large" in failure.reason
    assert writer.failure is failure
    assert failure.kept_at_least > 0
    with pytest.raises(StreamFailedError) as later:
        writer.write_message(pose(999), log_time_s=1.8e9 + 99.9)
    assert later.value is failure  # the same error, the stream untouched
    refused = stream.refused_writes
    writer.close()  # leaves the tear alone: no summary written past it, nothing raised
    assert stream.refused_writes == refused

    log = read_log(io.BytesIO(stream.getvalue()))
    assert isinstance(log.problem, TruncatedLogError)
    assert [m.json()["seq"] for m in log.messages] == list(range(failure.kept_at_least))


def test_a_stream_failing_at_close_is_a_stream_failure_too() -> None:
    stream = SizeLimitedStream(limit_bytes=10_000)
    writer = McapLogWriter(stream, flush_period_s=None, compression="none")
    writer.open()
    writer.write_message(pose(0), log_time_s=1.8e9)
    writer.flush()
    stream.limit_bytes = stream.tell() + 10  # the disk fills before the summary
    writer.write_message(pose(1), log_time_s=1.8e9 + 0.1)
    with pytest.raises(StreamFailedError) as failed:
        writer.close()
    assert failed.value.kept_at_least == 1
    assert failed.value.lost_at_most == 1
    assert writer.failure is failed.value
    writer.close()  # idempotent


def test_the_flusher_thread_meeting_the_failure_leaves_it_for_the_owner() -> None:
    stream = SizeLimitedStream(limit_bytes=2000)
    now = [0.0]
    writer = McapLogWriter(
        stream,
        flush_period_s=None,
        max_chunk_age_s=0.5,
        compression="none",
        monotonic=lambda: now[0],
    )
    writer.open()
    for seq in range(40):
        writer.write_message(pose(seq), log_time_s=1.8e9 + seq)
    now[0] = 1.0
    with pytest.raises(StreamFailedError):
        writer.flush_if_due()  # what the flusher thread calls (it stops on the error)
    assert writer.failure is not None
    assert writer.flush_if_due() is False
    writer.close()


def test_a_rotating_log_stops_at_the_failed_file_and_names_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    opened: list[SizeLimitedStream] = []

    def open_limited(self: Path, mode: str = "r", *args: object, **kwargs: object) -> io.BytesIO:
        assert mode == "xb"
        stream = SizeLimitedStream(limit_bytes=3000)
        stream.name = str(self)  # type: ignore[attr-defined]
        opened.append(stream)
        return stream

    monkeypatch.setattr(Path, "open", open_limited)
    with RotatingMcapLog(
        tmp_path, "gcs", max_file_bytes=64 * 1024, flush_period_s=None, compression="none"
    ) as log:
        for seq in range(500):
            try:
                log.write_message(pose(seq), log_time_s=1.8e9 + seq)
                log.flush()
            except StreamFailedError:
                break
        assert log.failure is not None
        assert log.failed_path == tmp_path / "gcs_0000.mcap"
        with pytest.raises(StreamFailedError):
            log.write_message(pose(1000), log_time_s=1.8e9)
    assert len(opened) == 1  # no rotation past a failure: a gap must not be hidden
