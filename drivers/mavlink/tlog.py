"""The link's MAVLink traffic as a telemetry log (.tlog), both directions, as MAVProxy writes it.

A .tlog is what MAVProxy (``--logfile``), Mission Planner and QGroundControl record and what
pymavlink reads (``mavutil.mavlink_connection("x.tlog")``, mavlogdump.py, MAVExplorer): a
sequence of records with no header and nothing between them, each

    timestamp   8 bytes, big-endian unsigned: microseconds since the Unix epoch
    packet      one MAVLink frame exactly as on the wire (v1 or v2, its signature included)

so a file can be cut or joined at any record boundary. MAVProxy puts a link number in the
timestamp's two low bits (its link module: 0..2 the link a packet came in on, 3 a packet
it sent; pymavlink hands them back as ``message._link``). This log does the same: 0 for a
packet received from the autopilot, 3 for one sent to it. A timestamp is therefore exact
to 4 us; one that would fall behind the previous record's (the other direction, in the
same 4 us) moves on by one step, so the times in a file never decrease.

Times are the wall clock read when the log opens plus the monotonic clock since: a clock
step during a flight (NTP catching up, a GPS time fix) can neither make the log go back
nor open a gap in it. The black box's MCAP uses the wall clock of each write, so the two
agree to within the clock's drift since the agent started.

What is recorded (drivers.mavlink.link_io): every frame the parser decoded from the
vehicle's link, and every frame handed to the transport. Like MAVProxy, bytes that do not
decode (BAD_DATA, which includes frames refused for their signature) are not recorded:
they are counted in the link's health instead; UDP datagrams from another address than
the vehicle's are dropped before they are parsed, and so are not in the log either.

Bounded loss, the black box's policy (drivers.mcap_log.writer): records collect in memory
and a flusher thread writes them out (write and flush: into the OS page cache, which
outlives the process) once the oldest is ``max_age_s`` old, looking every
``flush_period_s``. After a SIGKILL the file holds every record older than ``max_age_s +
flush_period_s`` (0.6 s with the defaults, which are the black box's), possibly followed by
a torn last record, which readers skip. ``fsync`` also survives a power cut, at the cost
of a disk sync per flush. The link's own thread only appends to memory: a slow disk
cannot delay the heartbeat or the setpoint stream.

Nothing raises into the link. A stream that fails (disk full, EFBIG, an I/O error) stops
the log there: the first failure is kept (``failure``, with how many packets reached the
file), logged once, and every later packet is counted as lost (``lost``). So is a packet
that would grow the memory buffer past ``max_pending_bytes`` (a disk that stalls for
seconds): the robot's memory stays bounded.
"""

from __future__ import annotations

import logging
import os
import re
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Final, Protocol, Self

TLOG_SUFFIX: Final = ".tlog"
LINK_RECEIVED: Final = 0
"""The timestamp's low bits for a packet received from the autopilot (MAVProxy's link 0)."""
LINK_SENT: Final = 3
"""The timestamp's low bits for a packet sent to the autopilot (MAVProxy's 'sent' link)."""
_LINK_MASK: Final = 0b11
_STAMP: Final = struct.Struct(">Q")
_STEM_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_LOG = logging.getLogger(__name__)


def tlog_stamp(unix_time_us: int, link: int) -> int:
    """The 64-bit record timestamp: microseconds with the link number in the two low bits."""
    return (unix_time_us & ~_LINK_MASK) | (link & _LINK_MASK)


def encode_record(stamp: int, frame: bytes) -> bytes:
    """One .tlog record: the big-endian timestamp, then the frame."""
    return _STAMP.pack(stamp) + frame


class TlogStream(Protocol):
    """Where a TlogWriter writes: a binary file, TlogFiles, a BytesIO in tests."""

    def write(self, data: bytes, /) -> int: ...

    def flush(self) -> None: ...

    def fileno(self) -> int: ...


class TlogWriteError(Exception):
    """The log's stream refused a write: the log ends there and takes nothing more.

    ``packets_written`` reached the stream before the failure; ``packets_lost`` were in the
    failing write (some may have reached the file all the same).
    """

    def __init__(self, reason: str, *, packets_written: int, packets_lost: int) -> None:
        self.reason = reason
        self.packets_written = packets_written
        self.packets_lost = packets_lost
        super().__init__(
            f"the MAVLink log stopped: {reason} ({packets_written} packets "
            f"written, {packets_lost} lost with the failing write)"
        )


class TlogWriter:
    """Records MAVLink frames into a binary stream in the .tlog format; thread-safe.

    ``received``/``sent`` are what the link calls (drivers.mavlink.link_io.TrafficLog).
    ``flush_period_s`` None: no flusher thread, the owner calls ``flush_if_due`` (tests).
    The stream is the owner's: closing the writer writes what is pending, not closes it.
    """

    def __init__(
        self,
        stream: TlogStream,
        *,
        max_age_s: float = 0.5,
        flush_period_s: float | None = 0.1,
        fsync: bool = False,
        max_pending_bytes: int = 4 * 1024 * 1024,
        wall_time_s: Callable[[], float] = time.time,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if max_age_s <= 0:
            raise ValueError(f"max_age_s must be > 0, got {max_age_s}")
        if flush_period_s is not None and flush_period_s <= 0:
            raise ValueError(f"flush_period_s must be > 0 or None, got {flush_period_s}")
        if max_pending_bytes < 64 * 1024:
            raise ValueError("max_pending_bytes must be at least 64 KiB")
        self._stream = stream
        self._max_age_s = max_age_s
        self._flush_period_s = flush_period_s
        self._fsync = fsync
        self._max_pending_bytes = max_pending_bytes
        self._wall_time_s = wall_time_s
        self._monotonic = monotonic
        self._lock = threading.Lock()  # the pending buffer and the counters
        self._write_lock = threading.Lock()  # one write to the stream at a time, in order
        self._pending = bytearray()
        self._pending_packets = 0
        self._pending_since_s: float | None = None
        self._anchor: tuple[int, float] | None = None  # (wall clock us, monotonic s) at open
        self._last_stamp = -1
        self._packets = 0
        self._written = 0
        self._lost = 0
        self._overflowed = 0
        self._failure: TlogWriteError | None = None
        self._closed = False
        self._stop_flusher = threading.Event()
        self._flusher: threading.Thread | None = None

    # -- lifecycle -------------------------------------------------------------------------

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def open(self) -> None:
        """Read the clocks the timestamps count from and start the flusher thread."""
        with self._lock:
            if self._anchor is not None or self._closed:
                raise RuntimeError("a TlogWriter is opened once")
            self._anchor = (round(self._wall_time_s() * 1e6), self._monotonic())
        if self._flush_period_s is not None:
            self._flusher = threading.Thread(
                target=self._flush_periodically, name="tlog-flusher", daemon=True
            )
            self._flusher.start()

    def close(self) -> None:
        """Write what is pending and take nothing more. Idempotent; never raises."""
        self._stop_flusher.set()
        if self._flusher is not None:
            self._flusher.join()
            self._flusher = None
        with self._lock:
            self._closed = True  # first: a packet arriving now is counted lost, not stranded
        self._write_pending()

    # -- what the link calls ---------------------------------------------------------------

    def received(self, frame: bytes) -> None:
        """A frame decoded from the autopilot's link."""
        self._record(LINK_RECEIVED, frame)

    def sent(self, frame: bytes) -> None:
        """A frame handed to the transport."""
        self._record(LINK_SENT, frame)

    # -- state -----------------------------------------------------------------------------

    @property
    def packets(self) -> int:
        """Packets accepted (written, or pending the next flush)."""
        return self._packets

    @property
    def packets_written(self) -> int:
        """Packets the stream has taken (a SIGKILL now loses only the others)."""
        return self._written

    @property
    def lost(self) -> int:
        """Packets not recorded: after a failure, before open or after close, or over
        ``max_pending_bytes``."""
        return self._lost

    @property
    def failure(self) -> TlogWriteError | None:
        """Why the log stopped early, or None while the stream takes everything."""
        return self._failure

    def flush(self) -> None:
        """Write everything pending now (and sync it, with fsync)."""
        self._write_pending()

    def flush_if_due(self) -> bool:
        """Write what is pending if the oldest of it is max_age_s old; True if it did."""
        with self._lock:
            since_s = self._pending_since_s
            if since_s is None or self._monotonic() - since_s < self._max_age_s:
                return False
        self._write_pending()
        return True

    # -- internals -------------------------------------------------------------------------

    def _record(self, link: int, frame: bytes) -> None:
        if not frame:
            return  # a lone timestamp would shift every later record for a reader
        with self._lock:
            if self._anchor is None or self._closed or self._failure is not None:
                self._lost += 1
                return
            if len(self._pending) + _STAMP.size + len(frame) > self._max_pending_bytes:
                self._lost += 1
                self._overflowed += 1
                if self._overflowed == 1 or self._overflowed % 1000 == 0:  # said, not flooded
                    _LOG.error(
                        "MAVLink log %s: the disk is not keeping up, %d packets lost",
                        _stream_name(self._stream),
                        self._overflowed,
                    )
                return
            # Read under the lock: records of both directions go in in the order of their times.
            now_s = self._monotonic()
            wall_us, monotonic_s = self._anchor
            stamp = tlog_stamp(wall_us + int((now_s - monotonic_s) * 1e6), link)
            if stamp < self._last_stamp:
                stamp = tlog_stamp((self._last_stamp & ~_LINK_MASK) + _LINK_MASK + 1, link)
            self._last_stamp = stamp
            self._pending += _STAMP.pack(stamp)
            self._pending += frame
            self._pending_packets += 1
            self._packets += 1
            if self._pending_since_s is None:
                self._pending_since_s = now_s

    def _write_pending(self) -> None:
        with self._write_lock:
            with self._lock:
                if not self._pending or self._failure is not None:
                    return
                data, count = bytes(self._pending), self._pending_packets
                self._pending.clear()
                self._pending_packets = 0
                self._pending_since_s = None
            try:
                self._stream.write(data)
                self._stream.flush()
                if self._fsync:
                    os.fsync(self._stream.fileno())
            except (OSError, ValueError) as exc:  # ValueError: the stream was closed
                with self._lock:
                    self._failure = TlogWriteError(
                        f"{type(exc).__name__}: {exc}",
                        packets_written=self._written,
                        packets_lost=count,
                    )
                    self._lost += count
                _LOG.error("MAVLink log %s: %s", _stream_name(self._stream), self._failure)
                return
            with self._lock:
                self._written += count

    def _flush_periodically(self) -> None:
        assert self._flush_period_s is not None
        while not self._stop_flusher.wait(self._flush_period_s):
            self.flush_if_due()


def _stream_name(stream: object) -> str:
    return str(getattr(stream, "name", "<stream>"))


def numbered_tlog_path(directory: Path, stem: str, index: int) -> Path:
    return directory / f"{stem}_{index:04d}{TLOG_SUFFIX}"


class TlogFiles:
    """A log's numbered files, ``<directory>/<stem>_0000.tlog``, ``_0001``, ... as one stream.

    ``open()`` creates the next number after the highest existing file (a restarted agent
    never overwrites an earlier run). Once the file being written reaches
    ``max_file_bytes`` the next write goes to the next number; the writer hands over whole
    records only, so every file is a .tlog on its own. With ``fsync``, a finished file is
    synced before it is closed.
    """

    def __init__(
        self, directory: Path | str, stem: str, *, max_file_bytes: int, fsync: bool = False
    ) -> None:
        if not _STEM_RE.fullmatch(stem):
            raise ValueError(f"stem {stem!r} must be a plain file name (letters, digits, _.-)")
        if max_file_bytes < 64 * 1024:
            raise ValueError("max_file_bytes must be at least 64 KiB")
        self._directory = Path(directory)
        self._stem = stem
        self._max_file_bytes = max_file_bytes
        self._fsync = fsync
        self._file: IO[bytes] | None = None
        self._index = 0
        self.paths: list[Path] = []

    @property
    def name(self) -> str:
        return str(self.paths[-1]) if self.paths else str(self._directory / self._stem)

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def open(self) -> None:
        """Create the first file (OSError names it if the directory is not writable)."""
        self._directory.mkdir(parents=True, exist_ok=True)
        existing = tlog_parts(self._directory, self._stem)
        self._index = _part_number(existing[-1]) + 1 if existing else 0
        self._open_next()

    def write(self, data: bytes) -> int:
        if self._file is None:
            raise ValueError("the .tlog files are not open")
        if self._file.tell() >= self._max_file_bytes:
            self._close_current()
            self._open_next()
            assert self._file is not None
        return self._file.write(data)

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def fileno(self) -> int:
        if self._file is None:
            raise ValueError("the .tlog files are not open")
        return self._file.fileno()

    def close(self) -> None:
        self._close_current()

    def _open_next(self) -> None:
        path = numbered_tlog_path(self._directory, self._stem, self._index)
        # "xb": never overwrite a file, even one that appeared since open().
        self._file = path.open("xb")
        self.paths.append(path)
        self._index += 1

    def _close_current(self) -> None:
        file, self._file = self._file, None
        if file is None:
            return
        try:
            file.flush()
            if self._fsync:
                os.fsync(file.fileno())
        finally:
            file.close()


def _part_number(path: Path) -> int:
    return int(path.stem.rsplit("_", 1)[1])


def tlog_parts(directory: Path, stem: str) -> list[Path]:
    """The numbered files of ``stem`` in ``directory``, in order."""
    pattern = re.compile(rf"^{re.escape(stem)}_(\d{{4,}}){re.escape(TLOG_SUFFIX)}$")
    found = [p for p in directory.glob(f"{stem}_*{TLOG_SUFFIX}") if pattern.match(p.name)]
    return sorted(found, key=_part_number)


# -- reading back, with pymavlink -----------------------------------------------------------

TLOG_PREFIX: Final = "mavlink-"
"""The agent's logs are ``mavlink-<robot_id>_NNNN.tlog``, beside ``blackbox-<robot_id>_*``."""


def tlog_stem(robot_id: str) -> str:
    return f"{TLOG_PREFIX}{robot_id}"


def robot_of_tlog(path: Path) -> str | None:
    """The robot id in an agent's .tlog file name, None for any other name."""
    match = re.fullmatch(
        rf"{re.escape(TLOG_PREFIX)}(.+)_\d{{4,}}{re.escape(TLOG_SUFFIX)}", path.name
    )
    return match.group(1) if match else None


@dataclass(frozen=True)
class TlogSummary:
    """What one .tlog holds, read with pymavlink as any ground software would read it."""

    path: str
    received: int
    """Packets from the vehicle (links 0..2)."""
    sent: int
    """Packets to the vehicle (link 3)."""
    first_time_s: float | None
    last_time_s: float | None
    message_counts: Mapping[str, int] = field(default_factory=dict)
    problem: str | None = None
    """Why part of the file could not be read: undecodable bytes, a torn last record."""

    @property
    def packets(self) -> int:
        return self.received + self.sent

    @property
    def duration_s(self) -> float:
        if self.first_time_s is None or self.last_time_s is None:
            return 0.0
        return self.last_time_s - self.first_time_s

    @property
    def complete(self) -> bool:
        return self.problem is None


def summarise_tlog(path: Path | str) -> TlogSummary:
    """Count a .tlog's packets by direction and type, and its time span; never raises.

    A file pymavlink cannot use at all, undecodable bytes and a torn last record (a killed
    writer) are reported in ``problem``, with everything decodable counted.
    """
    from drivers.mavlink.wire import mavutil

    path = Path(path)
    try:
        size = path.stat().st_size
        log = mavutil().mavlink_connection(str(path))
    except OSError as exc:
        return TlogSummary(
            str(path), 0, 0, None, None, problem=f"cannot open: {exc.strerror or exc}"
        )
    counts: Counter[str] = Counter()
    received = sent = 0
    decoded_bytes = bad_bytes = 0
    first_s = last_s = None
    try:
        while (message := log.recv_match()) is not None:
            if message.get_type() == "BAD_DATA":
                bad_bytes += len(message.data)
                continue
            decoded_bytes += _STAMP.size + len(message.get_msgbuf())
            counts[message.get_type()] += 1
            if message._link == LINK_SENT:
                sent += 1
            else:
                received += 1
            stamp_s = float(message._timestamp)
            first_s = stamp_s if first_s is None else first_s
            last_s = stamp_s
    finally:
        log.close()
    problem = None
    rest = size - decoded_bytes
    if bad_bytes or rest > _STAMP.size + 280:  # 280: the longest MAVLink 2 frame
        problem = f"{rest} of {size} bytes do not decode as .tlog records"
    elif rest > 0:
        problem = f"the last {rest} bytes are a torn record (a killed writer?): skipped"
    if not counts and size and problem is None:
        problem = "no MAVLink packet in it"
    return TlogSummary(str(path), received, sent, first_s, last_s, dict(counts), problem)
