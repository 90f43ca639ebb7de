"""Ingest: every message the swarm publishes is decoded, folded into the state and recorded.

Zenoh delivers samples on its own threads. The subscriber callback does the least it can
(stamp the receipt time, put the key and payload bytes on an unbounded queue) so Zenoh's
threads are never held up by decoding or disk writes and nothing is dropped on the way in;
one ingest thread empties the queue in batches, decodes each payload with the wire types of
drivers.zenoh_link (validation included), updates the SwarmState and hands the payload, as
received, to the recorder. Recording the received bytes rather than a re-encoding keeps the
file exactly what was on the wire, and costs no second json.dumps.

Decoding is drivers.zenoh_link's WireDecoder: decode_for_key's verdict on every payload,
the same message or the same refusal and reason, at a fraction of its cost (each key parsed
once, the JSON parsed and checked in one pass by pydantic-core). The ingest is then mostly
the MCAP writer's time (benchmarks/gcs_ingest.py gives the figures).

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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Protocol

from drivers.mcap_log.errors import McapLogError
from drivers.zenoh_link.errors import WireError
from drivers.zenoh_link.keys import parse_liveliness_key
from drivers.zenoh_link.messages import WireDecoder, WireMessage
from groundstation.swarm_state import SwarmState

_LOG = logging.getLogger(__name__)

# How many messages the ingest thread takes off the queue per wake-up: enough to amortise
# the queue's locking, few enough that a batch's phases (process_batch) work in the
# processor's caches (512 was measurably slower than 64) and the view stays current.
BATCH_SIZE = 64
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
        self._decoder = WireDecoder()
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
            batch = [self._queue.get()]
            while len(batch) < BATCH_SIZE:
                try:
                    batch.append(self._queue.get_nowait())
                except queue.Empty:
                    break
            depth = self._queue.qsize() + len(batch)
            self.counters.max_queue_depth = max(self.counters.max_queue_depth, depth)
            stopping = None in batch  # stop(): what was queued before it is processed, then out
            if stopping:
                batch = batch[: batch.index(None)]
            self.process_batch([item for item in batch if item is not None])
            if stopping:
                return

    def process(self, item: _Item) -> None:
        """Handle one queued item (public so a test can drive the ingest without a thread)."""
        self.process_batch((item,))

    def process_batch(self, items: Sequence[_Item]) -> None:
        """Handle queued items in arrival order, as the ingest thread does with each batch.

        A run of samples is handled in phases: all decoded, then all folded into the state,
        then all recorded, each in arrival order. It is the same work as one sample after
        another, but each phase's code and data stay in the processor's caches, a sixth less
        time per message (benchmarks/gcs_ingest.py). A liveliness change ends the run, so it
        keeps its place among the samples.
        """
        samples: list[_Item] = []
        for item in items:
            if item[0] == "sample":
                samples.append(item)
                continue
            self._process_samples(samples)
            samples = []
            try:
                self._process_liveliness(item[3], item[0] == "alive", item[1])
            except Exception as exc:
                self._ingest_failed(item, exc)
        self._process_samples(samples)

    def _process_samples(self, samples: Sequence[_Item]) -> None:
        counters, decode = self.counters, self._decoder.decode
        decoded: list[tuple[WireMessage, _Item]] = []
        for item in samples:
            counters.received += 1
            try:
                decoded.append((decode(item[3], item[4]), item))
            except WireError as exc:
                self._count_bad(type(exc).__name__, str(exc))
            except Exception as exc:
                self._ingest_failed(item, exc)
        kept: list[tuple[WireMessage, _Item]] = []
        for message, item in decoded:
            try:
                if self.state.apply(message, item[1]):
                    kept.append((message, item))
                else:
                    counters.ignored += 1  # an id outside the roster or past the cap
            except Exception as exc:
                self._ingest_failed(item, exc)
        if self._recorder is None:
            return
        for message, item in kept:
            try:
                self._recorder.record(message, item[4], item[2])
            except (McapLogError, OSError) as exc:
                # A failing recording (disk full, closed file) is reported; monitoring goes on.
                counters.record_failures += 1
                counters.last_record_failure = f"{type(exc).__name__}: {exc}"
            except Exception as exc:
                self._ingest_failed(item, exc)
            else:
                counters.recorded += 1

    def _ingest_failed(self, item: _Item, exc: Exception) -> None:
        # A bug on one message must not end the ingest: every later message would be lost
        # silently. Count it, say so, carry on.
        _LOG.error("ingest failed on %s", item[3], exc_info=exc)
        self._count_bad("IngestError", f"{item[3]}: {type(exc).__name__}: {exc}")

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
