"""Size-based rotation: a long session as numbered MCAP files, each complete on its own.

    <directory>/<stem>_0000.mcap, <stem>_0001.mcap, ...

When the file being written reaches ``max_file_bytes`` (checked after each write, so a
file exceeds it by at most one chunk), it is finished (summary and index written, so it
reads indexed) and the next number is opened; each file registers the channels it uses, so
any one file opens alone in Foxglove. Numbers continue after the highest existing file, so
a restarted recorder never overwrites an earlier part of the session.

Files are opened on ``__enter__`` and at rotation, never in the constructor.

A failing file (disk full, a file size limit) ends the session's log there: no rotation
is attempted past it (a next file on a full disk would fail too, and one that worked would
hide the gap), every later write raises the same StreamFailedError, and ``failure`` says
which file stopped and why, so the owner can report the recording as incomplete.
"""

from __future__ import annotations

import logging
import re
import threading
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, Self

from drivers.mcap_log.errors import LogWriteError, StreamFailedError
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter, seconds_to_ns

if TYPE_CHECKING:
    from drivers.zenoh_link.messages import WireMessage

_LOG = logging.getLogger(__name__)
_STEM_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def numbered_path(directory: Path, stem: str, index: int) -> Path:
    return directory / f"{stem}_{index:04d}.mcap"


def existing_parts(directory: Path, stem: str) -> list[Path]:
    """The numbered files of ``stem`` in ``directory``, in order."""
    pattern = re.compile(rf"^{re.escape(stem)}_(\d{{4,}})\.mcap$")
    found = [
        (int(m.group(1)), p)
        for p in directory.glob(f"{stem}_*.mcap")
        if (m := pattern.match(p.name))
    ]
    return [path for _, path in sorted(found)]


class RotatingMcapLog:
    """An McapLogWriter over numbered files, rotating at ``max_file_bytes``.

    ``writer_options`` are passed to each file's McapLogWriter (chunk size, chunk age,
    compression, fsync, metadata).
    """

    def __init__(
        self, directory: Path | str, stem: str, *, max_file_bytes: int, **writer_options: Any
    ) -> None:
        if not _STEM_RE.fullmatch(stem):
            raise ValueError(f"stem {stem!r} must be a plain file name (letters, digits, _.-)")
        if max_file_bytes < 64 * 1024:
            raise ValueError("max_file_bytes must be at least 64 KiB")
        self._directory = Path(directory)
        self._stem = stem
        self._max_file_bytes = max_file_bytes
        self._writer_options = writer_options
        self._lock = threading.Lock()
        self._file: IO[bytes] | None = None
        self._writer: McapLogWriter | None = None
        self._index = 0
        self._metadata: dict[str, dict[str, str]] = {}
        self._failure: StreamFailedError | None = None
        self._failed_path: Path | None = None
        self._finished_messages = 0  # messages in files already closed
        self.paths: list[Path] = []

    @property
    def current_path(self) -> Path | None:
        return self.paths[-1] if self.paths else None

    @property
    def failure(self) -> StreamFailedError | None:
        """Why the log stopped early (see ``failed_path``), or None."""
        with self._lock:
            self._note_failure_locked()
            return self._failure

    @property
    def failed_path(self) -> Path | None:
        """The file the failure ended, or None."""
        with self._lock:
            self._note_failure_locked()
            return self._failed_path

    @property
    def message_count(self) -> int:
        """Messages accepted over every file of the session."""
        with self._lock:
            current = self._writer.message_count if self._writer is not None else 0
            return self._finished_messages + current

    def __enter__(self) -> Self:
        self._directory.mkdir(parents=True, exist_ok=True)
        parts = existing_parts(self._directory, self._stem)
        self._index = int(parts[-1].stem.rsplit("_", 1)[1]) + 1 if parts else 0
        with self._lock:
            self._open_next_locked()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        with self._lock:
            self._close_current_locked()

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
        """As McapLogWriter.write, rotating to the next file when this one is full."""
        with self._lock:
            writer = self._require_writer_locked()
            try:
                writer.write(
                    robot_id,
                    topic,
                    schema,
                    payload,
                    log_time_ns=log_time_ns,
                    publish_time_ns=publish_time_ns,
                    sequence=sequence,
                )
            except StreamFailedError:
                self._note_failure_locked()
                raise
            if writer.bytes_written() >= self._max_file_bytes:
                self._close_current_locked()
                self._open_next_locked()

    def write_message(
        self, message: WireMessage, *, log_time_s: float, topic: str | None = None
    ) -> None:
        """As McapLogWriter.write_message, with rotation."""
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
        """As McapLogWriter.write_metadata; repeated in every later file, so each stands alone."""
        with self._lock:
            try:
                self._require_writer_locked().write_metadata(name, values)
            except StreamFailedError:
                self._note_failure_locked()
                raise
            self._metadata[name] = dict(values)

    def flush(self) -> None:
        with self._lock:
            try:
                self._require_writer_locked().flush()
            except StreamFailedError:
                self._note_failure_locked()
                raise

    def _note_failure_locked(self) -> None:
        """Take over the current writer's failure (its flusher thread may have met it)."""
        if self._failure is None and self._writer is not None and self._writer.failure:
            self._failure, self._failed_path = self._writer.failure, self.current_path

    def _require_writer_locked(self) -> McapLogWriter:
        self._note_failure_locked()
        if self._failure is not None:
            raise self._failure
        if self._writer is None:
            raise LogWriteError("the rotating MCAP log is not open (use it inside its `with`)")
        return self._writer

    def _open_next_locked(self) -> None:
        path = numbered_path(self._directory, self._stem, self._index)
        try:
            # "xb": never overwrite a file, even one that appeared since __enter__.
            stream = path.open("xb")
        except OSError as exc:
            if self.paths:  # a rotation: the session's log stops at the previous file
                self._failure = StreamFailedError(
                    f"cannot create {path}: {exc}", kept_at_least=0, lost_at_most=0
                )
                self._failed_path = path
                raise self._failure from exc
            raise LogWriteError(f"cannot create {path}: {exc}") from exc
        writer = McapLogWriter(stream, **self._writer_options)
        try:
            writer.open()
        except BaseException:
            stream.close()
            raise
        self._file, self._writer = stream, writer
        for name, values in self._metadata.items():
            writer.write_metadata(name, values)
        self.paths.append(path)
        self._index += 1

    def _close_current_locked(self) -> None:
        self._note_failure_locked()
        writer, stream = self._writer, self._file
        self._writer, self._file = None, None
        try:
            if writer is not None:
                self._finished_messages += writer.message_count
                try:
                    writer.close()
                except StreamFailedError:
                    self._failure, self._failed_path = writer.failure, self.current_path
                    raise
        finally:
            if stream is not None:
                try:
                    stream.close()
                except OSError as exc:
                    # The buffer's last bytes did not reach the file either; the failure
                    # that stopped the log already says so.
                    if self._failure is None:
                        raise LogWriteError(f"cannot close {self.current_path}: {exc}") from exc
                    _LOG.debug("closing the failed %s: %s", self.current_path, exc)
