"""Recorded runs read back: several MCAP files, merged by time, whatever state they are in.

Files come from the ground station (gcs_0000.mcap, ...) and from the robots' black boxes.
Each is read with drivers.mcap_log's tolerant reader (indexed when intact, streaming after
a kill), and every message is decoded with the wire types, exactly as the live ingest
decodes. What cannot be used is counted and explained per file, never fatal:

- a file that is not MCAP (a foreign or empty file): reported, nothing read from it;
- a truncated file (a killed writer) or a damaged one: everything before the damage used;
- messages on channels that are not ours, or that do not decode as our wire messages (a
  foreign MCAP with other topics, another version): skipped and counted.

A black box's own channels (``/<robot>/tick``, ``/<robot>/config``: schemas named
``swarm_seek.*`` that are not wire topics) are kept aside, in time order, as
``Recordings.blackbox``: they are what re-execution of an agent consumes.

A message present in two files (the ground station's recording and the robot's black box
both hold the robot's telemetry) is kept once: same robot, topic and seq, in the same run.

Records are merged by log time (each recorder's wall clock), so several machines' files
interleave correctly as far as their clocks agree (NTP on the field network).
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from drivers.mcap_log.reader import LoggedMessage, RecoveredLog, read_log
from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.keys import TOPICS, Topic
from drivers.zenoh_link.messages import MESSAGE_TYPES, WireMessage

# Every schema this project writes is named swarm_seek.<Name> (wire messages, black box).
OUR_SCHEMA_PREFIX = "swarm_seek."


@dataclass(frozen=True)
class ReplayRecord:
    """One decoded message of a recording, with the bytes as recorded."""

    log_time_ns: int
    robot_id: str
    topic: Topic
    message: WireMessage
    payload: bytes


@dataclass(frozen=True)
class FileReport:
    """What could be read from one file, and what was wrong with it, for the operator."""

    path: str
    mode: str | None
    messages_read: int
    messages_used: int
    foreign_messages: int
    undecodable_messages: int
    problem: str | None
    first_undecodable: str | None = None

    @property
    def complete(self) -> bool:
        return (
            self.problem is None and not self.foreign_messages and not (self.undecodable_messages)
        )


@dataclass
class Recordings:
    """The merged records of several files and a report per file."""

    records: list[ReplayRecord] = field(default_factory=list)
    files: list[FileReport] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    # Our own channels that are not wire messages (a black box's per-step ``tick`` and its
    # ``config``), in log-time order: the input of re-execution (issue 4, point 11).
    blackbox: list[LoggedMessage] = field(default_factory=list)

    @property
    def robots(self) -> list[str]:
        return sorted({r.robot_id for r in self.records})


def decode_logged(message: LoggedMessage) -> ReplayRecord | str | None:
    """A ReplayRecord; None for a channel that is not ours; an error text if it will not decode."""
    if message.robot_id is None or message.topic not in TOPICS:
        return None
    if message.message_encoding != "json":
        return None
    topic: Topic = message.topic
    try:
        decoded = MESSAGE_TYPES[topic].decode(message.data)
    except WireError as exc:
        return f"{message.channel_topic}: {exc}"
    if decoded.robot_id != message.robot_id:
        return f"{message.channel_topic}: payload robot_id {decoded.robot_id!r}"
    return ReplayRecord(message.log_time_ns, decoded.robot_id, topic, decoded, message.data)


def is_blackbox_channel(message: LoggedMessage) -> bool:
    """One of our channels that is not a wire topic: a black box's tick or config record."""
    return (
        message.robot_id is not None
        and message.topic not in TOPICS
        and (message.schema_name or "").startswith(OUR_SCHEMA_PREFIX)
    )


def _decode_log(
    log: RecoveredLog,
) -> tuple[list[ReplayRecord], list[LoggedMessage], FileReport]:
    records: list[ReplayRecord] = []
    blackbox: list[LoggedMessage] = []
    foreign = undecodable = 0
    first_bad: str | None = None
    for logged in log.messages:
        if is_blackbox_channel(logged):
            blackbox.append(logged)
            continue
        outcome = decode_logged(logged)
        if outcome is None:
            foreign += 1
        elif isinstance(outcome, str):
            undecodable += 1
            first_bad = first_bad or outcome
        else:
            records.append(outcome)
    report = FileReport(
        path=log.source,
        mode=log.mode,
        messages_read=len(log.messages),
        messages_used=len(records) + len(blackbox),
        foreign_messages=foreign,
        undecodable_messages=undecodable,
        problem=str(log.problem) if log.problem is not None else None,
        first_undecodable=first_bad,
    )
    return records, blackbox, report


def load_recordings(paths: Iterable[Path]) -> Recordings:
    """Read, decode and merge every file; problems go into the file reports."""
    result = Recordings()
    per_file: list[list[ReplayRecord]] = []
    for path in paths:
        try:
            log = read_log(path)
        except OSError as exc:
            result.files.append(
                FileReport(str(path), None, 0, 0, 0, 0, f"cannot open: {exc.strerror or exc}")
            )
            continue
        records, blackbox, report = _decode_log(log)
        result.files.append(report)
        result.blackbox.extend(blackbox)
        for name, values in log.metadata.items():
            # The same record name in several files (every part of a rotated recording
            # repeats it) is shown once; differing contents are kept apart by file.
            if result.metadata.setdefault(name, values) != values:
                result.metadata[f"{name} [{Path(log.source).name}]"] = values
        per_file.append(sorted(records, key=_log_time))
    result.blackbox.sort(key=lambda m: m.log_time_ns)
    seen: set[tuple[str, str, int, float]] = set()
    for record in heapq.merge(*per_file, key=_log_time):
        # seq restarts with the agent; its monotonic timestamp tells two runs apart.
        identity = (record.robot_id, record.topic, record.message.seq, record.message.timestamp_s)
        if identity in seen:
            continue
        seen.add(identity)
        result.records.append(record)
    return result


def _log_time(record: ReplayRecord) -> int:
    return record.log_time_ns


def describe(report: FileReport) -> str:
    """One line per file: how it was read and what was wrong."""
    text = f"{report.path}: {report.messages_used} messages used"
    if report.mode:
        text += f" ({report.mode} read)"
    if report.foreign_messages:
        text += f", {report.foreign_messages} on channels that are not ours (skipped)"
    if report.undecodable_messages:
        text += (
            f", {report.undecodable_messages} that do not decode (first: "
            f"{report.first_undecodable})"
        )
    if report.problem:
        text += f"; PROBLEM: {report.problem}"
    return text
