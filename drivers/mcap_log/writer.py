"""The MCAP log writer: JSON messages, one channel per (robot, topic), bounded loss on a kill.

Both the robots' black box and the ground station's recording use it. Each channel is
``/<robot_id>/<topic>`` with message encoding ``json`` and a ``jsonschema`` schema (the wire
messages' own, see drivers.zenoh_link.messages), so the files open in Foxglove. Log time is
the recorder's UNIX time of receipt, publish time the sender's; both in nanoseconds, the
MCAP convention.

Bounded loss. The mcap writer keeps messages in memory until a chunk fills (1 MiB by
default): a killed writer at 1000 msg/s had written nothing at all (measured here), and at
1 msg/s a chunk takes hours to fill. Chunks are therefore closed on size *and* on time:
``Writer.flush()`` (mcap >= 1.6, hence the pin) finishes the chunk in progress and
flushes the stream, and this wrapper calls it when the oldest message in the open chunk
is ``max_chunk_age_s`` old -- checked on every write, and by a flusher thread for when
writes stop. After a SIGKILL the file holds every chunk closed so far, which the
streaming reader recovers (reader.py):
the loss is bounded by ``max_chunk_age_s`` plus the flusher's period, at any message rate.
Measured with the defaults (0.5 s, 0.1 s; tests/drivers/test_mcap_kill.py, run with -s):
at 1000 msg/s the newest recovered message was 0.3 s older than the SIGKILL; at 1 msg/s
a message written 0.7 s before the kill was recovered. Compression is per chunk, so small
chunks cost some ratio, not rate (benchmarks/mcap_write.py).
``fsync`` additionally survives a power cut (the OS page cache survives only a process
kill), at the cost of a disk sync per chunk.

A clean ``close()`` (or leaving the ``with``) writes the summary and index, so the file is
then readable by the indexed reader as well.

A failing stream (disk full, the file size limit's EFBIG, an I/O error) stops the log where
it failed. The mcap writer's state after a failed write is undefined (its record buffer is
already consumed, its chunk not yet reset), so writing on would append duplicates or a
summary that points into a torn chunk; instead the first failure is kept as a
StreamFailedError (``failure``: what, how many messages reached the file, how many were
lost with the chunk in progress), every later write raises it, and ``close()`` leaves the
file as it is: a prefix of the session that the streaming reader recovers up to the tear.
The writer takes any binary stream (tests hand it a BytesIO); opening files is rotation.py's
job.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import IO, TYPE_CHECKING, Final, Literal, Self

from mcap.writer import CompressionType, Writer

from drivers.mcap_log.errors import LogWriteError, StreamFailedError

if TYPE_CHECKING:
    from drivers.zenoh_link.messages import WireMessage

Compression = Literal["zstd", "lz4", "none"]
MESSAGE_ENCODING: Final = "json"
SCHEMA_ENCODING: Final = "jsonschema"
PROFILE: Final = ""  # no ROS profile: plain JSON
LIBRARY: Final = "swarm-seek drivers.mcap_log"
_NS_PER_S: Final = 1_000_000_000
# The same token rule as the Zenoh ids (drivers.zenoh_link.keys), so "/<robot>/<topic>" parses.
_NAME_RE: Final = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
_UINT32: Final = 2**32
_LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ChannelSchema:
    """A channel's JSON Schema: its name and its UTF-8 JSON text."""

    name: str
    json_schema: bytes

    @classmethod
    def of(cls, message_type: type[WireMessage]) -> ChannelSchema:
        return cls(message_type.SCHEMA_NAME, message_type.json_schema_bytes())


def channel_topic(robot_id: str, topic: str) -> str:
    """The MCAP topic of one robot's topic, e.g. ``/b1/pose``."""
    return f"/{robot_id}/{topic}"


def seconds_to_ns(time_s: float) -> int:
    return round(time_s * _NS_PER_S)


class McapLogWriter:
    """Writes JSON messages into an MCAP stream; thread-safe; closes chunks on size and time.

    ``chunk_size_bytes`` bounds a chunk's uncompressed size, ``max_chunk_age_s`` its age;
    ``flush_period_s`` is how often the flusher thread looks (None: no thread, the owner
    calls ``flush_if_due`` itself). ``monotonic`` times chunk ages.
    """

    def __init__(
        self,
        stream: IO[bytes],
        *,
        chunk_size_bytes: int = 256 * 1024,
        max_chunk_age_s: float = 0.5,
        flush_period_s: float | None = 0.1,
        compression: Compression = "zstd",
        fsync: bool = False,
        metadata: dict[str, str] | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if chunk_size_bytes <= 0 or max_chunk_age_s <= 0:
            raise ValueError("chunk_size_bytes and max_chunk_age_s must be > 0")
        if flush_period_s is not None and flush_period_s <= 0:
            raise ValueError("flush_period_s must be > 0 or None")
        self._stream = stream
        self._chunk_size_bytes = chunk_size_bytes
        self._max_chunk_age_s = max_chunk_age_s
        self._flush_period_s = flush_period_s
        self._compression = compression
        self._fsync = fsync
        self._metadata = dict(metadata or {})
        self._monotonic = monotonic
        self._lock = threading.Lock()
        self._writer: Writer | None = None
        self._counted: _CountedStream | None = None
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[tuple[str, str], int] = {}
        self._chunk_opened_s: float | None = None
        self._message_count = 0
        self._durable_count = 0  # messages in chunks the stream has taken
        self._failure: StreamFailedError | None = None
        self._stop_flusher = threading.Event()
        self._flusher: threading.Thread | None = None
        self._closed = False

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
        """Write the MCAP header and start the flusher thread."""
        with self._lock:
            if self._writer is not None or self._closed:
                raise LogWriteError("an McapLogWriter is opened once")
            compression = {
                "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE,
            }[self._compression]
            self._counted = _CountedStream(self._stream)
            writer = Writer(
                self._counted,  # type: ignore[arg-type]  # a write/tell/flush stream is all it uses
                chunk_size=self._chunk_size_bytes,
                compression=compression,
                enable_data_crcs=False,
            )
            writer.start(profile=PROFILE, library=LIBRARY)
            if self._metadata:
                writer.add_metadata("swarm_seek", self._metadata)
            self._writer = writer
            self._flush_locked()
        if self._flush_period_s is not None:
            self._flusher = threading.Thread(
                target=self._flush_periodically, name="mcap-flusher", daemon=True
            )
            self._flusher.start()

    def close(self) -> None:
        """Finish the file: last chunk, summary, index, footer. Idempotent.

        A log whose stream already failed is left as it is (see ``failure``): the failure
        was raised to the write that met it, and finishing would write into the tear.
        StreamFailedError if finishing itself fails.
        """
        self._stop_flusher.set()
        if self._flusher is not None:
            self._flusher.join()
            self._flusher = None
        with self._lock:
            if self._writer is None or self._closed or self._failure is not None:
                self._closed = True
                return
            self._closed = True
            try:
                self._writer.finish()
                self._stream.flush()
                self._sync_locked()
            except (OSError, ValueError) as exc:
                raise self._fail_locked("could not finish the MCAP file", exc) from exc
            self._durable_count = self._message_count

    @property
    def message_count(self) -> int:
        """Messages accepted (some may be lost if the stream fails: see ``failure``)."""
        return self._message_count

    @property
    def failure(self) -> StreamFailedError | None:
        """Why the log stopped early, or None while (and if) the stream took everything."""
        return self._failure

    def bytes_written(self) -> int:
        """Bytes handed to the stream so far (the file size, for rotation).

        Counted, not asked of the stream: rotation asks after every message, and a file's
        tell() is a system call. Without the lock: a flush under way may be counted in part.
        """
        if self._counted is None:
            with self._lock:
                return self._stream.tell()
        return self._counted.position

    # -- writing ---------------------------------------------------------------------------

    def write(
        self,
        robot_id: str,
        topic: str,
        schema: ChannelSchema,
        payload: bytes,
        *,
        log_time_ns: int,
        publish_time_ns: int,
        sequence: int = 0,
    ) -> None:
        """Append one JSON payload on channel ``/<robot_id>/<topic>``.

        The channel (and its schema) are registered on first use. ``sequence`` is stored
        modulo 2^32 (MCAP's field is 32 bits; the full number is in the JSON).
        """
        with self._lock:
            writer = self._require_open_locked()
            try:
                channel_id = self._channel_ids.get((robot_id, topic))
                if channel_id is None:
                    channel_id = self._register_locked(writer, robot_id, topic, schema)
                writer.add_message(
                    channel_id=channel_id,
                    log_time=log_time_ns,
                    data=payload,
                    publish_time=publish_time_ns,
                    sequence=sequence % _UINT32,
                )
            except (OSError, ValueError) as exc:
                # The message went into the chunk before the chunk (full) failed to go out.
                raise self._fail_locked(
                    "could not write to the MCAP stream", exc, in_flight=1
                ) from exc
            self._message_count += 1
            now_s = self._monotonic()
            if self._chunk_opened_s is None:
                self._chunk_opened_s = now_s
            elif now_s - self._chunk_opened_s >= self._max_chunk_age_s:
                self._flush_locked()

    def write_message(
        self, message: WireMessage, *, log_time_s: float, topic: str | None = None
    ) -> None:
        """Append a wire message: its robot, its topic, its schema, its own timestamps."""
        self.write(
            message.robot_id,
            topic or message.TOPIC,
            ChannelSchema.of(type(message)),
            message.encode(),
            log_time_ns=seconds_to_ns(log_time_s),
            publish_time_ns=seconds_to_ns(message.wall_time_s),
            sequence=message.seq,
        )

    def write_metadata(self, name: str, values: dict[str, str]) -> None:
        """A named string map in the file (e.g. the agent's config, for re-execution).

        It goes out with the next flush, like the messages around it.
        """
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in values.items()):
            raise LogWriteError(f"metadata {name!r}: keys and values must be strings")
        with self._lock:
            writer = self._require_open_locked()
            try:
                writer.add_metadata(name, dict(values))
            except (OSError, ValueError) as exc:
                raise self._fail_locked(f"could not write metadata {name!r}", exc) from exc

    def flush(self) -> None:
        """Close the chunk in progress and push everything to the stream (and disk if fsync)."""
        with self._lock:
            self._require_open_locked()
            self._flush_locked()

    def flush_if_due(self) -> bool:
        """Close the open chunk if its oldest message is max_chunk_age_s old; True if it did."""
        with self._lock:
            if (
                self._writer is None
                or self._closed
                or self._failure is not None
                or self._chunk_opened_s is None
            ):
                return False
            if self._monotonic() - self._chunk_opened_s < self._max_chunk_age_s:
                return False
            self._flush_locked()
            return True

    # -- internals -------------------------------------------------------------------------

    def _require_open_locked(self) -> Writer:
        if self._failure is not None:
            raise self._failure
        if self._writer is None or self._closed:
            raise LogWriteError("the MCAP log is not open (use it inside its `with`)")
        return self._writer

    def _register_locked(
        self, writer: Writer, robot_id: str, topic: str, schema: ChannelSchema
    ) -> int:
        for what, name in (("robot_id", robot_id), ("topic", topic)):
            if not _NAME_RE.fullmatch(name):
                raise LogWriteError(f"{what} {name!r} is not a channel name ({_NAME_RE.pattern})")
        schema_id = self._schema_ids.get(schema.name)
        if schema_id is None:
            schema_id = writer.register_schema(
                name=schema.name, encoding=SCHEMA_ENCODING, data=schema.json_schema
            )
            self._schema_ids[schema.name] = schema_id
        channel_id: int = writer.register_channel(
            topic=channel_topic(robot_id, topic),
            message_encoding=MESSAGE_ENCODING,
            schema_id=schema_id,
            metadata={"robot_id": robot_id, "topic": topic},
        )
        self._channel_ids[(robot_id, topic)] = channel_id
        return channel_id

    def _flush_locked(self) -> None:
        if self._writer is None or self._failure is not None:
            return
        try:
            self._writer.flush()
            self._sync_locked()
        except (OSError, ValueError) as exc:
            raise self._fail_locked("could not flush the MCAP stream", exc) from exc
        self._chunk_opened_s = None
        self._durable_count = self._message_count

    def _fail_locked(self, what: str, exc: Exception, in_flight: int = 0) -> StreamFailedError:
        """Keep the first stream failure; the log takes nothing more after it.

        ``in_flight``: messages of the failing call, not counted as accepted, that may be in
        the torn chunk all the same.
        """
        if self._failure is None:
            self._failure = StreamFailedError(
                f"{what}: {type(exc).__name__}: {exc}",
                kept_at_least=self._durable_count,
                lost_at_most=self._message_count - self._durable_count + in_flight,
            )
            _LOG.error("MCAP log %s: %s", getattr(self._stream, "name", "<stream>"), self._failure)
        return self._failure

    def _sync_locked(self) -> None:
        if not self._fsync:
            return
        try:
            descriptor = self._stream.fileno()
        except (OSError, ValueError, AttributeError):
            return  # a stream without a file descriptor (BytesIO) has nothing to sync
        self._stream.flush()
        os.fsync(descriptor)

    def _flush_periodically(self) -> None:
        assert self._flush_period_s is not None
        while not self._stop_flusher.wait(self._flush_period_s):
            try:
                self.flush_if_due()
            except LogWriteError:
                return  # the stream failed: the next write() reports it to the owner


class _CountedStream:
    """The output stream as the mcap Writer sees it, counting the bytes it is handed."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream
        self.position = stream.tell()

    def write(self, data: bytes) -> int:
        written = self._stream.write(data)
        self.position += len(data)
        return written

    def tell(self) -> int:
        return self._stream.tell()

    def flush(self) -> None:
        self._stream.flush()
