"""The trajectory plot of a recorded run, drawn exactly as the simulator draws its runs.

The recording is sampled on a common time grid (groundstation.replay.sampling) so every
robot has a position at every instant, holding a robot's first known position before it
appeared and its last one after it went silent (a robot without any pose is left out). The
arrays then go to sim_hil.plot.trajectory_figure, the simulator's own figure: trajectories,
start and end markers, n̂ arrows at the start and the end, the sensing graph at the end,
and the source when the recording's metadata names it (``source_m``: "[north, east]").
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import numpy.typing as npt

from groundstation.replay.recording import ReplayRecord
from groundstation.replay.sampling import sample_swarm
from groundstation.robot_status import RobotStatus, Vector2, natural_sort_key

FloatArray = npt.NDArray[np.float64]


class NothingToPlotError(ValueError):
    """The recording holds no pose at all, so there is no trajectory to draw."""


def trajectory_arrays(
    records: Iterable[ReplayRecord], period_s: float = 0.1
) -> tuple[tuple[str, ...], FloatArray, FloatArray, list[tuple[int, int]]]:
    """(robot ids, positions (T, N, 2), n̂ (T, N, 2), edges at the end) on a common grid.

    One pass; per sample only the positions and n̂ are kept, so memory grows with the run's
    length times the swarm's size, not with the number of messages.
    """
    per_sample: list[dict[str, tuple[Vector2 | None, Vector2 | None]]] = []
    last: list[RobotStatus] = []
    for _, statuses in sample_swarm(records, period_s, trails=False):
        per_sample.append({s.robot_id: (s.position_m, s.n_hat) for s in statuses})
        last = statuses
    ids = sorted(
        {r for sample in per_sample for r, (position, _) in sample.items() if position},
        key=natural_sort_key,
    )
    if not ids:
        raise NothingToPlotError("the recording holds no pose to plot")
    index = {robot_id: i for i, robot_id in enumerate(ids)}
    positions = np.full((len(per_sample), len(ids), 2), math.nan)
    n_hat = np.full_like(positions, math.nan)
    for k, sample in enumerate(per_sample):
        for robot_id, (position, n) in sample.items():
            i = index.get(robot_id)
            if i is None:
                continue
            if position is not None:
                positions[k, i] = position
            if n is not None:
                n_hat[k, i] = n
    return tuple(ids), _hold(positions), _hold(n_hat), _edges(last, index)


def _hold(values: FloatArray) -> FloatArray:
    """Fill NaN rows per robot with the previous value, and the leading ones with the first."""
    filled = values.copy()
    for i in range(values.shape[1]):
        known = np.isfinite(values[:, i]).all(axis=1)
        if not known.any():
            continue  # never known: stays NaN
        last_known = np.maximum.accumulate(np.where(known, np.arange(known.shape[0]), -1))
        first = int(np.argmax(known))
        last_known[last_known < 0] = first
        filled[:, i] = values[last_known, i]
    return filled


def _edges(statuses: list[RobotStatus], index: Mapping[str, int]) -> list[tuple[int, int]]:
    edges = set()
    for status in statuses:
        i = index.get(status.robot_id)
        for neighbour in status.neighbour_ids:
            j = index.get(neighbour)
            if i is not None and j is not None and i != j:
                edges.add((min(i, j), max(i, j)))
    return sorted(edges)


def source_from_metadata(metadata: Mapping[str, Mapping[str, str]]) -> FloatArray | None:
    """The source position if a metadata record names it as ``source_m``."""
    for record in metadata.values():
        raw = record.get("source_m")
        if raw is None:
            continue
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            continue
        if (
            isinstance(value, list)
            and len(value) == 2
            and all(isinstance(v, int | float) for v in value)
        ):
            return np.asarray(value, dtype=np.float64)
    return None


def plot_recording(
    path: Path,
    records: Iterable[ReplayRecord],
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    title: str = "",
) -> tuple[str, ...]:
    """Write the PNG; returns the robots drawn. NothingToPlotError without any pose."""
    from sim_hil.plot import save_figure, trajectory_figure

    ids, positions, n_hat, edges = trajectory_arrays(records)
    # quiver leaves NaN arrows out: a robot that never had a body frame just has none.
    has_n = bool(np.isfinite(n_hat[[0, -1]]).any())
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(path, trajectory_figure(
        positions,
        n_hat=n_hat if has_n else None,
        source_m=source_from_metadata(metadata or {}),
        edges=edges,
        title=title,
    ))
    return ids
