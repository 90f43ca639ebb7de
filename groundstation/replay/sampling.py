"""A recorded run seen as the live ground station saw it: the swarm sampled at a fixed period.

Replaying records (in time order) through the very SwarmState the live ground station
uses, and snapshotting it every ``period_s`` of log time, gives the plot, the rerun export
and any later analysis the same view of the swarm that the operator had, with the same
rules (the z shown is the filtered one, trails are the received poses, and so on). Times
are seconds from the first record.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from groundstation.replay.recording import ReplayRecord
from groundstation.robot_status import RobotStatus
from groundstation.swarm_state import SwarmState

NS_PER_S = 1e9


def sample_swarm(
    records: Iterable[ReplayRecord], period_s: float
) -> Iterator[tuple[float, list[RobotStatus]]]:
    """(time from the first record [s], every robot's status then), every ``period_s``.

    The last sample is taken at the last record's time, so the end of the run is included.
    """
    if period_s <= 0:
        raise ValueError("period_s must be > 0")
    state = SwarmState()
    origin_ns: int | None = None
    next_s = 0.0
    time_s = 0.0
    for record in records:
        if origin_ns is None:
            origin_ns = record.log_time_ns
        time_s = (record.log_time_ns - origin_ns) / NS_PER_S
        while time_s > next_s:
            yield next_s, state.snapshot(next_s)
            next_s += period_s
        state.apply(record.message, time_s)
    if origin_ns is not None:
        yield time_s, state.snapshot(time_s)
