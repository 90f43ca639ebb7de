"""Export of a recorded run to a rerun .rrd file, drawn as the live ground station draws it.

The records are sampled at ``period_s`` of log time through the live view's own state and
frame builder (groundstation.replay.sampling, groundstation.rerun_view), so the exported
file and the live view show the same entities; the "time" timeline is seconds from the
first record.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from groundstation.replay.recording import ReplayRecord
from groundstation.replay.sampling import sample_swarm
from groundstation.rerun_view import SwarmRerunView, frame_from_statuses, rerun_recording


def export_rrd(path: Path, records: Iterable[ReplayRecord], period_s: float = 0.1) -> int:
    """Write the .rrd; returns the number of frames logged."""
    with rerun_recording("swarm-replay", path, spawn_viewer=False) as recording:
        view = SwarmRerunView(recording)
        for time_s, statuses in sample_swarm(records, period_s):
            view.log_frame(frame_from_statuses(time_s, statuses))
        return view.frames_logged
