"""Size-based rotation: a long session as numbered MCAP files, each complete on its own.

    <directory>/<stem>_0000.mcap, <stem>_0001.mcap, ...

When the file being written reaches ``max_file_bytes`` (checked after each write, so a
file exceeds it by at most one chunk), it is finished (summary and index written, so it
reads indexed) and the next number is opened; each file registers the channels it uses, so
any one file opens alone in Foxglove. Numbers continue after the highest existing file, so
a restarted recorder never overwrites an earlier part of the session.

Files are opened on ``__enter__`` and at rotation, never in the constructor.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, Self

from drivers.mcap_log.errors import LogWriteError
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter, seconds_to_ns

if TYPE_CHECKING:
    from drivers.zenoh_link.messages import WireMessage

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
        self.paths: list[Path] = []

    @property
    def current_path(self) -> Path | None:
        return self.paths[-1] if self.paths else None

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
            writer.write(
                robot_id,
                topic,
                schema,
                payload,
                log_time_ns=log_time_ns,
                publish_time_ns=publish_time_ns,
                sequence=sequence,
            )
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
            self._require_writer_locked().write_metadata(name, values)
            self._metadata[name] = dict(values)

    def flush(self) -> None:
        with self._lock:
            self._require_writer_locked().flush()

    def _require_writer_locked(self) -> McapLogWriter:
        if self._writer is None:
            raise LogWriteError("the rotating MCAP log is not open (use it inside its `with`)")
        return self._writer

    def _open_next_locked(self) -> None:
        path = numbered_path(self._directory, self._stem, self._index)
        try:
            # "xb": never overwrite a file, even one that appeared since __enter__.
            stream = path.open("xb")
        except OSError as exc:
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
        writer, stream = self._writer, self._file
        self._writer, self._file = None, None
        try:
            if writer is not None:
                writer.close()
        finally:
            if stream is not None:
                stream.close()
