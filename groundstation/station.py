"""The ground station's run loop: listen, ingest, show, alarm, until asked to stop.

``GroundStation.run`` wires the parts together for one session, each a context manager
closed in reverse order on the way out, whatever the reason (SIGTERM, Ctrl-C, a duration
reached, an error): the Zenoh subscriptions go first so nothing new arrives, the ingest
then drains its queue into the recording, and the recording closes last, so a clean stop
loses nothing and leaves a complete, indexed MCAP file.

The views run on the main thread at ``view_rate_hz``, sampling snapshots of the swarm; they
never touch the ingest path, so a slow terminal cannot make the ingest drop anything.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TextIO

from groundstation.alarms import AlarmThresholds, swarm_alarms
from groundstation.event_log import NewsTracker
from groundstation.ingest import MessageRecorder, SwarmIngest
from groundstation.listener import SwarmListener
from groundstation.rerun_view import SwarmRerunView, frame_from_statuses
from groundstation.swarm_state import SwarmState
from groundstation.terminal_view import IngestSummary, render_swarm, summary_line

if TYPE_CHECKING:
    import zenoh
    from rich.console import Console

    from groundstation.foxglove_view import FoxgloveView


@dataclass(frozen=True)
class StationSettings:
    swarm_id: str
    view_rate_hz: float = 4.0
    rerun_rate_hz: float = 5.0
    status_every_s: float = 5.0
    duration_s: float | None = None
    thresholds: AlarmThresholds = field(default_factory=AlarmThresholds)
    open_network: bool = False
    """Shown on every status line: the swarm network is not authenticated."""
    roster: tuple[str, ...] | None = None
    """The swarm's robot ids (a secured network's): any other id is ignored and counted."""


class GroundStation:
    """One listening session. ``stop`` may be called from a signal handler or another thread."""

    def __init__(
        self,
        settings: StationSettings,
        session: zenoh.Session,
        recorder: MessageRecorder | None,
        *,
        recording_name: str | None = None,
        console: Console | None = None,
        rerun_view: SwarmRerunView | None = None,
        foxglove_view: FoxgloveView | None = None,
        status_stream: TextIO | None = None,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        self.settings = settings
        self.state = SwarmState(roster=settings.roster)
        self.ingest = SwarmIngest(self.state, recorder, monotonic=monotonic)
        self._session = session
        self._recording_name = recording_name
        self._console = console
        self._rerun_view = rerun_view
        self._foxglove_view = foxglove_view
        self._news = NewsTracker(settings.thresholds)  # what the views' logs have said
        self._status_stream = status_stream
        self._monotonic = monotonic
        self._stop = threading.Event()
        self._rate_window: tuple[float, int] = (monotonic(), 0)
        self._rate_hz = 0.0
        self.ready = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def run(self) -> None:
        """Listen until ``stop`` or the duration; returns after everything is drained."""
        started_s = self._monotonic()
        with contextlib.ExitStack() as stack:
            stack.enter_context(self.ingest)
            stack.enter_context(SwarmListener(self._session, self.settings.swarm_id, self.ingest))
            self._say(
                f"gcs: listening to swarm {self.settings.swarm_id!r}, "
                f"recording {self._recording_name or 'nothing'}"
            )
            self.ready.set()
            live = self._start_live(stack)
            next_view_s = next_rerun_s = next_status_s = started_s
            loss_reported = False
            while not self._stop.is_set():
                now_s = self._monotonic()
                if not loss_reported and self.ingest.counters.record_failures:
                    # At once, not at the next status line: the operator may free the disk.
                    loss_reported = True
                    self._say(
                        "gcs: RECORDING STOPPED, messages are no longer recorded: "
                        f"{self.ingest.counters.last_record_failure} (monitoring goes on)"
                    )
                if self.settings.duration_s is not None and (
                    now_s - started_s >= self.settings.duration_s
                ):
                    break
                if now_s >= next_view_s:
                    self._update_rate(now_s)
                    if live is not None:
                        live.update(self.render(now_s), refresh=True)
                    next_view_s = now_s + 1.0 / self.settings.view_rate_hz
                scene = self._rerun_view is not None or self._foxglove_view is not None
                if scene and now_s >= next_rerun_s:
                    self._log_scene(now_s - started_s, now_s)
                    next_rerun_s = now_s + 1.0 / self.settings.rerun_rate_hz
                if live is None and now_s >= next_status_s:
                    self._say(self.status_text(now_s))
                    next_status_s = now_s + self.settings.status_every_s
                wake_s = min(next_view_s, next_rerun_s if scene else next_view_s)
                self._stop.wait(max(0.0, wake_s - self._monotonic()))
        # Leaving the stack undeclared the subscriptions and drained the ingest queue.
        self._say(self.status_text(self._monotonic()))

    def _start_live(self, stack: contextlib.ExitStack) -> Any:
        if self._console is None:
            return None
        from rich.live import Live

        return stack.enter_context(
            # No auto refresh: rich's refresh thread would render again between updates,
            # taking the GIL from the ingest for nothing; the loop refreshes on update.
            Live(
                self.render(self._monotonic()),
                console=self._console,
                auto_refresh=False,
                transient=False,
                screen=False,
            )
        )

    def _log_scene(self, elapsed_s: float, now_s: float) -> None:
        """One frame, and the alarms and warnings new since the last one, to the rerun and
        Foxglove views; a failing view is switched off, never allowed to stop recording."""
        statuses = self.state.snapshot(now_s)
        frame = frame_from_statuses(elapsed_s, statuses)
        news = self._news.update(statuses, now_s)
        if self._rerun_view is not None:
            try:
                self._rerun_view.log_frame(frame)
                news.log_to(self._rerun_view, elapsed_s)
            except Exception as exc:
                self._say(f"gcs: rerun view stopped ({type(exc).__name__}: {exc}); still recording")
                self._rerun_view = None
        if self._foxglove_view is not None:
            try:
                self._foxglove_view.log_frame(frame)
                news.log_to(self._foxglove_view, elapsed_s)
            except Exception as exc:
                self._say(
                    f"gcs: foxglove view stopped ({type(exc).__name__}: {exc}); still recording"
                )
                self._foxglove_view = None

    def _update_rate(self, now_s: float) -> None:
        window_start_s, count_then = self._rate_window
        if now_s - window_start_s >= 1.0:
            received = self.ingest.counters.received
            self._rate_hz = (received - count_then) / (now_s - window_start_s)
            self._rate_window = (now_s, received)

    def ingest_summary(self) -> IngestSummary:
        counters = self.ingest.counters
        return IngestSummary(
            messages_received=counters.received,
            messages_recorded=counters.recorded,
            bad_messages=counters.bad,
            message_rate_hz=self._rate_hz,
            queue_depth=self.ingest.queue_depth,
            recording=self._recording_name,
            last_bad=counters.last_bad[-1] if counters.last_bad else None,
            last_record_failure=counters.last_record_failure,
            open_network=self.settings.open_network,
        )

    def render(self, now_s: float) -> Any:
        # No trails: the table does not draw them, and copying them is most of a snapshot.
        statuses = self.state.snapshot(now_s, trails=False)
        alarms = swarm_alarms(statuses, now_s, self.settings.thresholds)
        size = self._console.size if self._console is not None else None
        return render_swarm(
            statuses,
            alarms,
            now_s,
            self.ingest_summary(),
            max_lines=size.height if size else None,
            width=size.width if size else None,
        )

    def status_text(self, now_s: float) -> str:
        statuses = self.state.snapshot(now_s, trails=False)
        alarms = swarm_alarms(statuses, now_s, self.settings.thresholds)
        line = summary_line(statuses, alarms, self.ingest_summary()).plain
        raised = [f"{a.robot_id} {a.kind}" for robot in alarms.values() for a in robot]
        counters = self.ingest.counters
        if counters.bad:
            line += f" | last bad: {counters.last_bad[-1]}"
        if counters.record_failures:
            line += f" | {counters.record_failures} NOT RECORDED: {counters.last_record_failure}"
        if self.state.ignored_ids:
            line += f" | {self.state.ignored_ids} messages of unknown robot ids ignored"
        return line + (" | alarms: " + ", ".join(raised) if raised else "")

    def _say(self, text: str) -> None:
        if self._status_stream is not None:
            print(text, file=self._status_stream, flush=True)
