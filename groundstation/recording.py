"""The ground station's MCAP recording: every valid message, as received, one channel each.

A thin adapter from the ingest's ``MessageRecorder`` to drivers.mcap_log's rotating writer:
channels ``/<robot_id>/<topic>`` with the wire message's JSON Schema (Foxglove opens the
files), log time = the ground station's wall clock at receipt, publish time = the sender's
wall clock, MCAP sequence = the message's seq. Files are ``<out>/gcs_0000.mcap``,
``gcs_0001.mcap``, ... rotating at ``max_file_bytes``; a restarted ground station continues
the numbering in the same directory instead of overwriting.

Bounded loss is the writer's: chunks close on size and on age (``max_chunk_age_s``, checked
by its flusher thread too), so a SIGKILL loses at most about that much, at any message rate.

A recording that lost data says so. When a write fails (disk full, a file size limit, an I/O
error) the log stops at that point (drivers.mcap_log: what reached the file stays readable)
and ``failure`` says why; on the way out the recording writes its own summary,
``<out>/recording.json`` (complete or not, the files, the messages accepted, the failure),
which ``swarm sitl`` reads for its verdict. A disk too full even for that summary still
leaves the truncated MCAP file and the ground station's exit code and log to tell.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from drivers.mcap_log.errors import StreamFailedError
from drivers.mcap_log.rotation import RotatingMcapLog
from drivers.mcap_log.writer import ChannelSchema, seconds_to_ns
from drivers.zenoh_link.messages import MESSAGE_TYPES, WireMessage

RECORDING_STEM = "gcs"
SUMMARY_NAME = "recording.json"
_LOG = logging.getLogger(__name__)
DEFAULT_MAX_FILE_BYTES = 512 * 1024 * 1024
# 0.3 s of chunk age plus the flusher's 0.1 s period keeps a SIGKILL's loss inside the one
# second the issue allows with room for a loaded CPU (the ingest queue and the flusher
# thread run late when the machine is busy; 0.5 s lost messages at a load of 7 on 2 cores).
DEFAULT_MAX_CHUNK_AGE_S = 0.3
# 100 robots at 50 Hz fill 256 KiB in about 0.2 s; smaller chunks would only cost overhead.
DEFAULT_CHUNK_SIZE_BYTES = 256 * 1024


class GcsRecording:
    """Records wire messages into a RotatingMcapLog it is given (see ``open``)."""

    def __init__(self, log: RotatingMcapLog) -> None:
        self._log = log
        self.summary_path: Path | None = None
        """Where the summary was written on exit (None before, or if it could not be)."""
        # One schema object per message type: re-serialising the schema per message would
        # cost as much as the message itself.
        self._schemas = {
            message_type: ChannelSchema.of(message_type) for message_type in MESSAGE_TYPES.values()
        }

    @classmethod
    @contextmanager
    def open(
        cls,
        out_dir: Path,
        *,
        max_file_bytes: int = DEFAULT_MAX_FILE_BYTES,
        max_chunk_age_s: float = DEFAULT_MAX_CHUNK_AGE_S,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        swarm_id: str | None = None,
    ) -> Iterator[GcsRecording]:
        """The recording in ``out_dir``, finished (index and summary written) on exit."""
        metadata = {
            "recorder": "swarm gcs",
            "host": socket.gethostname(),
            "started_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        if swarm_id is not None:
            metadata["swarm_id"] = swarm_id
        log = RotatingMcapLog(
            out_dir,
            RECORDING_STEM,
            max_file_bytes=max_file_bytes,
            max_chunk_age_s=max_chunk_age_s,
            chunk_size_bytes=chunk_size_bytes,
            metadata=metadata,
        )
        recording = cls(log)
        try:
            with log:
                yield recording
        except StreamFailedError:
            pass  # finishing the last file failed: kept as ``failure``, reported below
        finally:
            recording.summary_path = recording._write_summary(out_dir / SUMMARY_NAME)

    @property
    def failure(self) -> StreamFailedError | None:
        """Why the recording stopped early (it is incomplete), or None."""
        return self._log.failure

    def summary(self) -> dict[str, object]:
        """The recording's own account: complete or not, its files, what was lost and why."""
        failure, failed_path = self._log.failure, self._log.failed_path
        return {
            "complete": failure is None,
            "files": [path.name for path in self._log.paths],
            "messages_accepted": self._log.message_count,
            "failure": None
            if failure is None
            else {
                "file": None if failed_path is None else failed_path.name,
                "reason": failure.reason,
                "messages_kept_at_least": failure.kept_at_least,
                "messages_lost_at_most": failure.lost_at_most,
            },
        }

    def _write_summary(self, path: Path) -> Path | None:
        try:
            path.write_text(json.dumps(self.summary(), indent=2) + "\n")
        except OSError as exc:  # the disk that stopped the recording may refuse this too
            _LOG.error("cannot write the recording summary %s: %s", path, exc)
            return None
        return path

    @property
    def path(self) -> Path | None:
        """The file being written now."""
        return self._log.current_path

    @property
    def paths(self) -> list[Path]:
        """Every file of this session so far, in order."""
        return list(self._log.paths)

    def record(self, message: WireMessage, payload: bytes, log_time_ns: int) -> None:
        self._log.write(
            message.robot_id,
            message.TOPIC,
            self._schemas[type(message)],
            payload,
            log_time_ns=log_time_ns,
            publish_time_ns=seconds_to_ns(message.wall_time_s),
            sequence=message.seq,
        )
