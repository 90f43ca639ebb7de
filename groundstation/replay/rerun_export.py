"""A recorded run in rerun, drawn as the live ground station draws it: to an .rrd file, or
served to browsers as the live web view is (``swarm replay --web``).

The records are sampled at ``period_s`` of log time through the live view's own state,
frame builder and news tracker (groundstation.replay.sampling, groundstation.rerun_view,
groundstation.event_log), so the replay and the live view show the same entities and log
the same alarms; the "time" timeline is seconds from the first record.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.alarms import AlarmThresholds
from groundstation.event_log import NewsTracker
from groundstation.replay.recording import ReplayRecord
from groundstation.replay.sampling import sample_swarm
from groundstation.rerun_view import SwarmRerunView, frame_from_statuses, rerun_recording
from groundstation.web_view import WebViewOptions
from onboard.arena import Arena


@dataclass(frozen=True)
class Room:
    """What the view draws and alarms on besides the robots, where the run's scenario says."""

    fence: Arena | None = None
    source_m: tuple[float, float] | None = None
    thresholds: AlarmThresholds = field(default_factory=AlarmThresholds)


def log_run(
    view: SwarmRerunView, records: Iterable[ReplayRecord], room: Room, period_s: float = 0.1
) -> int:
    """Every sample of the run, with the alarms raised and cleared; returns the frames."""
    view.log_room(room.fence, room.source_m)
    news = NewsTracker(room.thresholds)
    for time_s, statuses in sample_swarm(records, period_s):
        view.log_frame(frame_from_statuses(time_s, statuses))
        news.update(statuses, time_s).log_to(view, time_s)
    return view.frames_logged


def export_rrd(
    path: Path, records: Iterable[ReplayRecord], period_s: float = 0.1, room: Room | None = None
) -> int:
    """Write the .rrd; returns the number of frames logged."""
    with rerun_recording("swarm-replay", path, spawn_viewer=False) as output:
        return log_run(SwarmRerunView(output.recording), records, room or Room(), period_s)


def serve_web(
    records: Iterable[ReplayRecord],
    options: WebViewOptions,
    stop: threading.Event,
    on_url: Callable[[str, int], None],
    *,
    room: Room | None = None,
    period_s: float = 0.1,
) -> int:
    """Serve the run to browsers until ``stop`` is set; ``on_url`` hears the page's URL and
    the number of frames once the whole run is in (a browser that opens it then gets all)."""
    with rerun_recording("swarm-replay", None, spawn_viewer=False, web=options) as output:
        frames = log_run(SwarmRerunView(output.recording), records, room or Room(), period_s)
        output.recording.flush()
        assert output.web_url is not None
        on_url(output.web_url, frames)
        stop.wait()
    return frames
