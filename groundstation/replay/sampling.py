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
    records: Iterable[ReplayRecord], period_s: float, trails: bool = True
) -> Iterator[tuple[float, list[RobotStatus]]]:
    """(time from the first record [s], every robot's status then), every ``period_s``.

    The last sample is taken at the last record's time, so the end of the run is included.
    ``trails=False`` leaves the statuses' trails empty (much cheaper, for the plot).
    """
    if period_s <= 0:
        raise ValueError("period_s must be > 0")
    # Integer nanoseconds: a float grid drifts (49 * 0.1 < 4.9) and would take a sample
    # just before the records it is labelled with.
    period_ns = round(period_s * NS_PER_S)
    state = SwarmState()
    origin_ns: int | None = None
    samples = 0
    offset_ns = 0
    for record in records:
        if origin_ns is None:
            origin_ns = record.log_time_ns
        offset_ns = record.log_time_ns - origin_ns
        while offset_ns > samples * period_ns:
            sample_s = samples * period_ns / NS_PER_S
            yield sample_s, state.snapshot(sample_s, trails)
            samples += 1
        state.apply(record.message, offset_ns / NS_PER_S)
    if origin_ns is not None:
        # The end of the run, unless the grid's last sample already was at that time.
        end_s = offset_ns / NS_PER_S
        yield end_s, state.snapshot(end_s, trails)
