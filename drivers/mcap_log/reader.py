"""The tolerant MCAP reader: indexed when the file is intact, streaming when it is not.

A recording that ended cleanly has a summary (schemas, channels, chunk index) at its end,
and the indexed reader uses it to give the messages in log-time order. A recording whose
writer was killed, or a file cut short by a copy, has no summary: the indexed reader fails
on it (docs/recordings.md, "Loss on a kill"), so this reader falls back to reading records
from the start (mcap's NonSeekingReader), keeping every complete chunk, and stops at the
damage.

Whatever happens, every readable message is yielded first; then, if the file was damaged,
a LogReadError subclass says how (NotMcapError, TruncatedLogError, CorruptLogError) and how
many messages were recovered. ``read_log`` collects both into a RecoveredLog, for callers
that want the data and a message to show rather than an exception.
"""

from __future__ import annotations

import heapq
import io
import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Final, Literal

from mcap.exceptions import EndOfFile
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from drivers.mcap_log.errors import CorruptLogError, LogReadError, NotMcapError, TruncatedLogError

MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
# Our chunks are small; a record claiming more than this is garbage, not data to allocate.
RECORD_SIZE_LIMIT_BYTES: Final = 256 * 1024 * 1024
ReadMode = Literal["indexed", "streaming"]


@dataclass(frozen=True)
class LoggedMessage:
    """One message read from a log, with the channel it was on."""

    channel_topic: str
    robot_id: str | None
    topic: str
    schema_name: str | None
    message_encoding: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    @property
    def log_time_s(self) -> float:
        return self.log_time_ns / 1e9

    def json(self) -> Any:
        """The payload parsed as JSON (ValueError if it is not)."""
        return json.loads(self.data)


@dataclass
class RecoveredLog:
    """Everything readable in one log, how it was read, and what was wrong with it, if anything."""

    source: str
    messages: list[LoggedMessage] = field(default_factory=list)
    mode: ReadMode | None = None
    problem: LogReadError | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.problem is None

    def raise_for_problem(self) -> None:
        if self.problem is not None:
            raise self.problem


def _logged(schema: Schema | None, channel: Channel, message: Message) -> LoggedMessage:
    robot_id = channel.metadata.get("robot_id")
    topic = channel.metadata.get("topic")
    if robot_id is None or topic is None:
        # A foreign file or another tool's: derive what we can from "/<robot>/<topic>".
        parts = channel.topic.strip("/").split("/")
        robot_id = parts[0] if len(parts) == 2 else None
        topic = parts[-1] if len(parts) == 2 else channel.topic
    return LoggedMessage(
        channel_topic=channel.topic,
        robot_id=robot_id,
        topic=topic,
        schema_name=schema.name if schema is not None else None,
        message_encoding=channel.message_encoding,
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        sequence=message.sequence,
        data=bytes(message.data),
    )


class McapLogReader:
    """Reads one MCAP stream (seekable) tolerantly; ``mode`` says how, once started."""

    def __init__(self, stream: IO[bytes], *, source: str = "<stream>") -> None:
        self._stream = stream
        self.source = source
        self.mode: ReadMode | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        """Metadata records by name, filled in as the file is read."""

    def messages(self) -> Iterator[LoggedMessage]:
        """Every readable message; then LogReadError if the file was not read to its end."""
        self._stream.seek(0)
        magic = self._stream.read(len(MCAP_MAGIC))
        if magic != MCAP_MAGIC:
            shown = "an empty file" if not magic else f"magic {magic!r}"
            raise NotMcapError(self.source, f"not an MCAP file ({shown})", recovered=0)
        if self._summary_intact():
            self.mode = "indexed"
            yield from self._indexed()
        else:
            self.mode = "streaming"
            yield from self._streaming()

    def _summary_intact(self) -> bool:
        self._stream.seek(0)
        try:
            reader = SeekingReader(
                self._stream, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT_BYTES
            )
            summary = reader.get_summary()
        except Exception:  # any failure reading the footer means "no usable index"
            return False
        return summary is not None and bool(summary.chunk_indexes)

    def _indexed(self) -> Iterator[LoggedMessage]:
        self._stream.seek(0)
        reader = SeekingReader(
            self._stream, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT_BYTES
        )
        recovered = 0
        try:
            for record in reader.iter_metadata():
                self.metadata[record.name] = dict(record.metadata)
            for schema, channel, message in reader.iter_messages(log_time_order=True):
                yield _logged(schema, channel, message)
                recovered += 1
        except Exception as exc:  # the mcap library raises many types on damage
            raise CorruptLogError(self.source, f"damaged chunk: {exc}", recovered) from exc

    def _streaming(self) -> Iterator[LoggedMessage]:
        # Records one by one (not NonSeekingReader.iter_messages), to keep Metadata records
        # too: the black box stores the agent's config there, which re-execution needs.
        self._stream.seek(0)
        records = StreamReader(
            self._stream, validate_crcs=True, record_size_limit=RECORD_SIZE_LIMIT_BYTES
        ).records
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        recovered = 0
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise CorruptLogError(
                            self.source,
                            f"message on unknown channel {record.channel_id}",
                            recovered,
                        )
                    yield _logged(schemas.get(channel.schema_id), channel, record)
                    recovered += 1
        except LogReadError:
            raise
        except EndOfFile as exc:
            raise TruncatedLogError(
                self.source, "the file ends inside a record (writer killed?)", recovered
            ) from exc
        except Exception as exc:  # any other failure is a damaged record...
            if self._at_end():  # ...unless it was a short read: a record cut by the end
                raise TruncatedLogError(
                    self.source, f"the file ends inside a record ({exc})", recovered
                ) from exc
            raise CorruptLogError(self.source, f"damaged record: {exc}", recovered) from exc
        # A file that ends cleanly after its records but has no summary is complete.

    def _at_end(self) -> bool:
        """True when reading has consumed the whole stream (a failure there is a cut)."""
        try:
            position = self._stream.tell()
            return position >= self._stream.seek(0, io.SEEK_END)
        except (OSError, ValueError):
            return False


def read_log(source: Path | str | IO[bytes]) -> RecoveredLog:
    """Read a whole log; never raises for a damaged file (see ``RecoveredLog.problem``).

    An unreadable path (missing, a directory) still raises OSError: that is the caller's
    mistake, not a property of the file.
    """
    if isinstance(source, str | Path):
        with Path(source).open("rb") as stream:
            return _read_stream(stream, str(source))
    return _read_stream(source, getattr(source, "name", "<stream>"))


def _read_stream(stream: IO[bytes], name: str) -> RecoveredLog:
    if not stream.seekable():
        stream = io.BytesIO(stream.read())
    reader = McapLogReader(stream, source=name)
    result = RecoveredLog(source=name)
    try:
        for message in reader.messages():
            result.messages.append(message)
    except LogReadError as problem:
        result.problem = problem
    result.mode = reader.mode
    result.metadata = reader.metadata
    return result


def merge_by_log_time(logs: Iterable[RecoveredLog]) -> Iterator[LoggedMessage]:
    """The messages of several logs (e.g. the ground station's and the black boxes') in one
    log-time order; within a log, equal times keep their recorded order."""
    ordered = [sorted(log.messages, key=lambda m: m.log_time_ns) for log in logs]
    return heapq.merge(*ordered, key=lambda m: m.log_time_ns)
