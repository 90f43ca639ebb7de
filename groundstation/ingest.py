"""Ingest: every message the swarm publishes is decoded, folded into the state and recorded.

Zenoh delivers samples on its own threads. The subscriber callback does the least it can
(stamp the receipt time, put the key and payload bytes on an unbounded queue) so Zenoh's
threads are never held up by decoding or disk writes and nothing is dropped on the way in;
one ingest thread empties the queue in batches, decodes each payload with the wire types of
drivers.zenoh_link (validation included), updates the SwarmState and hands the payload, as
received, to the recorder. Recording the received bytes rather than a re-encoding keeps the
file exactly what was on the wire, and costs no second json.dumps.

A payload that does not decode is counted by error type and its description kept for the
operator; it is never recorded on a typed channel (it would not match the channel's JSON
Schema) and never stops the ingest. A failing recorder (disk full) is counted and reported
the same way: monitoring goes on.

The recorder is any object with ``record`` (the Protocol below, which the MCAP writer of
drivers.mcap_log satisfies through groundstation.recording); tests pass their own.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol

from drivers.mcap_log.errors import McapLogError
from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.keys import parse_liveliness_key
from drivers.zenoh_link.messages import WireMessage, decode_for_key
from groundstation.swarm_state import SwarmState

_LOG = logging.getLogger(__name__)

# How many messages the ingest thread takes off the queue per wake-up: large enough to
# amortise the queue's locking at 5000 msg/s, small enough that the view stays current.
BATCH_SIZE = 512
LAST_BAD_KEPT = 20


class MessageRecorder(Protocol):
    """Where the ingest puts every valid message (the MCAP recording in the ground station)."""

    def record(self, message: WireMessage, payload: bytes, log_time_ns: int) -> None:
        """Store ``payload`` (the bytes received, which decoded to ``message``)."""
        ...


@dataclass
class IngestCounters:
    """What the ingest has done so far; read by the views, written only by the ingest thread."""

    received: int = 0
    recorded: int = 0
    bad: int = 0
    bad_by_kind: Counter[str] = field(default_factory=Counter)
    last_bad: deque[str] = field(default_factory=lambda: deque(maxlen=LAST_BAD_KEPT))
    record_failures: int = 0
    last_record_failure: str | None = None
    liveliness_changes: int = 0
    max_queue_depth: int = 0
    ignored: int = 0
    """Valid messages of robot ids the station does not keep (swarm_state.SwarmState)."""


# A queued item: (kind, receipt monotonic s, receipt wall ns, key expression, payload).
# kind is "sample", "alive" or "gone" (liveliness put / delete).
_Item = tuple[str, float, int, str, bytes]


class SwarmIngest:
    """Decodes, folds and records queued samples on one thread of its own (a context manager).

    ``monotonic`` and ``wall_time_ns`` are the clocks receipt times are read from (the
    ground station's own), passed in so tests can control them.
    """

    def __init__(
        self,
        state: SwarmState,
        recorder: MessageRecorder | None,
        monotonic: Callable[[], float] = time.monotonic,
        wall_time_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.state = state
        self.counters = IngestCounters()
        self._recorder = recorder
        self._monotonic = monotonic
        self._wall_time_ns = wall_time_ns
        self._queue: queue.SimpleQueue[_Item | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None

    # ---------------------------------------------------------------- producers (any thread)
    def submit_sample(self, key_expr: str, payload: bytes) -> None:
        """Queue one received sample; called from Zenoh's callback, so it must be quick."""
        self._queue.put(("sample", self._monotonic(), self._wall_time_ns(), key_expr, payload))

    def submit_liveliness(self, key_expr: str, alive: bool) -> None:
        """Queue a liveliness token appearing (True) or going away (False)."""
        kind = "alive" if alive else "gone"
        self._queue.put((kind, self._monotonic(), self._wall_time_ns(), key_expr, b""))

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    # ---------------------------------------------------------------- the ingest thread
    def __enter__(self) -> SwarmIngest:
        self._thread = threading.Thread(target=self._run, name="gcs-ingest", daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop()

    def stop(self, timeout_s: float = 10.0) -> None:
        """Process everything queued so far, then end the thread."""
        if self._thread is None:
            return
        self._queue.put(None)
        self._thread.join(timeout_s)
        self._thread = None

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            batch = [item]
            while len(batch) < BATCH_SIZE:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            depth = self._queue.qsize() + len(batch)
            self.counters.max_queue_depth = max(self.counters.max_queue_depth, depth)
            for queued in batch:
                if queued is None:
                    return
                try:
                    self.process(queued)
                except Exception as exc:
                    # A bug on one message must not end the ingest: every later message
                    # would be lost silently. Count it, say so, carry on.
                    _LOG.exception("ingest failed on %s", queued[3])
                    self._count_bad("IngestError", f"{queued[3]}: {type(exc).__name__}: {exc}")

    def process(self, item: _Item) -> None:
        """Handle one queued item (public so a test can drive the ingest without a thread)."""
        kind, received_s, received_ns, key_expr, payload = item
        if kind != "sample":
            self._process_liveliness(key_expr, kind == "alive", received_s)
            return
        self.counters.received += 1
        try:
            message = decode_for_key(key_expr, payload)
        except WireError as exc:
            self._count_bad(type(exc).__name__, str(exc))
            return
        if not self.state.apply(message, received_s):
            self.counters.ignored += 1  # an id outside the roster or past the cap: not kept
            return
        if self._recorder is None:
            return
        try:
            self._recorder.record(message, payload, received_ns)
        except (McapLogError, OSError) as exc:
            # A failing recording (disk full, closed file) is reported; monitoring goes on.
            self.counters.record_failures += 1
            self.counters.last_record_failure = f"{type(exc).__name__}: {exc}"
        else:
            self.counters.recorded += 1

    def _process_liveliness(self, key_expr: str, alive: bool, received_s: float) -> None:
        try:
            key = parse_liveliness_key(key_expr)
        except WireError as exc:
            self._count_bad(type(exc).__name__, str(exc))
            return
        self.counters.liveliness_changes += 1
        self.state.set_alive(key.robot_id, alive, received_s)

    def _count_bad(self, kind: str, description: str) -> None:
        self.counters.bad += 1
        self.counters.bad_by_kind[kind] += 1
        self.counters.last_bad.append(description)
