"""The exceptions of the MCAP log boundary, each carrying what the caller needs to report it.

    McapLogError
    ├── LogWriteError       the writer was misused or its stream failed (closed, bad channel)
    │   └── StreamFailedError  the stream refused a write (disk full, EFBIG, EIO): the log
    │                          stopped there, and every later write is refused with this
    └── LogReadError        a file could not be read completely; ``recovered`` messages were
        ├── NotMcapError    not an MCAP file at all (foreign file, wrong magic)
        ├── TruncatedLogError  the file ends mid-record (a killed writer, a partial copy)
        └── CorruptLogError    a record is damaged (bad CRC, bad length, undecodable chunk)

A LogReadError is raised only after everything readable has been yielded, so a damaged
file still gives its intact part (docs/design.md: one failure is reported, not fatal).
"""

from __future__ import annotations


class McapLogError(Exception):
    """Base of the MCAP log's errors."""


class LogWriteError(McapLogError):
    """The writer cannot take this message: closed, unknown channel, or the stream failed."""


class StreamFailedError(LogWriteError):
    """The log's stream refused a write: the log ends at the failure and takes nothing more.

    ``kept_at_least`` messages are in chunks the stream had taken before the failing write (a
    reader recovers them); ``lost_at_most`` were accepted since, in the chunk being written
    when the stream failed (part or all of it may still have reached the file). Every write
    after the failure is refused, so the file stays a readable prefix of the session.
    """

    def __init__(self, reason: str, *, kept_at_least: int, lost_at_most: int) -> None:
        self.reason = reason
        self.kept_at_least = kept_at_least
        self.lost_at_most = lost_at_most
        super().__init__(
            f"the log stopped: {reason} (at least {kept_at_least} messages kept, "
            f"at most {lost_at_most} lost with the chunk being written)"
        )


class LogReadError(McapLogError):
    """``source`` could not be read to its end; ``recovered`` complete messages were read."""

    def __init__(self, source: str, reason: str, recovered: int) -> None:
        self.source = source
        self.reason = reason
        self.recovered = recovered
        super().__init__(f"{source}: {reason} ({recovered} complete messages recovered)")


class NotMcapError(LogReadError):
    """The file is not MCAP (its magic bytes are wrong): a foreign or empty file."""


class TruncatedLogError(LogReadError):
    """The file ends inside a record, as after a SIGKILL or a partial copy."""


class CorruptLogError(LogReadError):
    """A record in the file is damaged: a CRC mismatch, an impossible length, bad data."""
