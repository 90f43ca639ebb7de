"""The trajectory plot of a recorded run, drawn exactly as the simulator draws its runs.

The recording is sampled on a common time grid (groundstation.replay.sampling) so every
robot has a position at every instant, holding a robot's first known position before it
appeared and its last one after it went silent (a robot without any pose is left out). The
arrays then go to sim_hil.plot.trajectory_figure, the simulator's own figure: trajectories,
start and end markers, n̂ arrows at the start and the end, the sensing graph at the end,
and the source when the recording's metadata names it (``source_m``: "[north, east]").

With the run's scenario (``swarm sitl`` writes ``scenario.yaml`` beside its recordings, and
``swarm replay --scenario`` names one), the figure is the one ``swarm sitl`` draws: the field
and its source, the room's fence, the closest pair, the robots' ids and the time series (z
at each robot, the swarm centre's distance to the source, the closest pair against the
separation limit).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from groundstation.replay.recording import ReplayRecord

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from sim_hil.scenario import Scenario
from groundstation.replay.sampling import sample_swarm
from groundstation.robot_status import RobotStatus, Vector2, natural_sort_key

FloatArray = npt.NDArray[np.float64]


class NothingToPlotError(ValueError):
    """The recording holds no pose at all, so there is no trajectory to draw."""


def trajectory_arrays(
    records: Iterable[ReplayRecord], period_s: float = 0.1
) -> tuple[tuple[str, ...], FloatArray, FloatArray, list[tuple[int, int]]]:
    """(robot ids, positions (T, N, 2), n̂ (T, N, 2), edges at the end) on a common grid."""
    ids, _, positions, n_hat, edges = sampled_trajectory(records, period_s)
    return ids, positions, n_hat, edges


def sampled_trajectory(
    records: Iterable[ReplayRecord], period_s: float = 0.1
) -> tuple[tuple[str, ...], FloatArray, FloatArray, FloatArray, list[tuple[int, int]]]:
    """(robot ids, times (T,) [s], positions (T, N, 2), n̂ (T, N, 2), edges at the end).

    One pass; per sample only the positions and n̂ are kept, so memory grows with the run's
    length times the swarm's size, not with the number of messages.
    """
    per_sample: list[dict[str, tuple[Vector2 | None, Vector2 | None]]] = []
    times: list[float] = []
    last: list[RobotStatus] = []
    for t, statuses in sample_swarm(records, period_s, trails=False):
        per_sample.append({s.robot_id: (s.position_m, s.n_hat) for s in statuses})
        times.append(t)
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
    return (
        tuple(ids),
        np.asarray(times, dtype=np.float64),
        _hold(positions),
        _hold(n_hat),
        _edges(last, index),
    )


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
    scenario: Scenario | None = None,
) -> tuple[str, ...]:
    """Write the PNG of recording_figure; returns the robots drawn."""
    from sim_hil.plot import save_figure

    ids, figure = recording_figure(records, metadata, title, scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_figure(path, figure)
    return ids


def recording_figure(
    records: Iterable[ReplayRecord],
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    title: str = "",
    scenario: Scenario | None = None,
) -> tuple[tuple[str, ...], Figure]:
    """(robots drawn, the figure). NothingToPlotError without any pose.

    scenario: the run's, for the field, source, fence and separation limit (see the module
    doc); without it the source comes from the metadata and the field is not drawn."""
    from sim_hil.plot import trajectory_figure

    ids, times, positions, n_hat, edges = sampled_trajectory(records)
    # quiver leaves NaN arrows out: a robot that never had a body frame just has none.
    has_n = bool(np.isfinite(n_hat[[0, -1]]).any())
    if scenario is None:
        return ids, trajectory_figure(
            positions,
            n_hat=n_hat if has_n else None,
            source_m=source_from_metadata(metadata or {}),
            edges=edges,
            title=title,
            robot_ids=ids,
        )
    return ids, _scenario_figure(
        scenario, ids, times, positions, n_hat if has_n else None, edges, title
    )


def _scenario_figure(  # noqa: PLR0917
    scenario: Scenario,
    ids: tuple[str, ...],
    times: FloatArray,
    positions: FloatArray,
    n_hat: FloatArray | None,
    edges: list[tuple[int, int]],
    title: str,
) -> Figure:
    """The figure swarm sitl draws (sim_hil.sitl.runner.write_outputs), from the replay."""
    from sim_hil.fields import make_field
    from sim_hil.metrics import closest_approach
    from sim_hil.plot import trajectory_figure
    from sim_hil.scenario import LevelCurveCriteria

    field = make_field(scenario.field)
    bands = _bands_of(scenario, ids)
    level = isinstance(scenario.criteria, LevelCurveCriteria)
    return trajectory_figure(
        positions,
        n_hat=n_hat,
        source_m=field.source_m,
        field_z=field.z,
        edges=edges,
        title=f"{title}: {scenario.name}, {scenario.description}".rstrip(", "),
        z_desired=scenario.controller.z_desired if level else None,
        fence=scenario.arena.arena() if scenario.arena is not None else None,
        closest_approach=closest_approach(positions, bands),
        robot_ids=ids,
        times_s=times - times[0] if len(times) else times,
        min_separation_m=scenario.safety.min_separation_m,
        altitude_bands_m=bands,
    )


def _bands_of(scenario: Scenario, ids: tuple[str, ...]) -> FloatArray | None:
    """The altitude bands of the robots drawn (r1 is the scenario's robot 0), or None when
    the recording's robots are not the scenario's r1..rN."""
    bands = scenario.altitude_bands_m()
    index = []
    for robot_id in ids:
        if not (robot_id.startswith("r") and robot_id[1:].isdigit()):
            return None
        k = int(robot_id[1:]) - 1
        if not 0 <= k < len(bands):
            return None
        index.append(k)
    return np.array([bands[k] for k in index], dtype=np.float64)
