"""Mission metrics and pass/fail criteria, from a time series of swarm states.

The same accumulator serves the lockstep simulator (fed every step) and ``swarm sitl``
(fed from the poses recorded in MCAP), so both modes report the same keys computed the same
way:

- success: the scenario's criteria hold;
- time_to_goal_s: first time the swarm centre (mean of all agent positions) is within the
  goal radius of the source, or None (source seeking only);
- final_center_distance, min_center_distance: swarm centre to source [m];
- level_curve_mae: mean |z_i − z^d| over all agents and the second half of the run
  (level curve tracking only, else None), with z the true field value at the agent;
- max_speed: the largest agent speed seen [m/s];
- steps: how many states were fed;
- diverged_at_s: when an agent escaped to infinity (the run then fails), else None;
- recording_complete, recording_problems: whether the recording the metrics were computed
  from (``swarm sitl``: the ground station's MCAP) holds the whole run, and if not why; a
  run whose recording lost data cannot be judged a success, whatever its criteria say
  (None for ``swarm sim``, which records nothing);
- verdict: "success", "criteria_failed" or "recording_incomplete", in metrics.json.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sim_hil.scenario import CriteriaConfig, LevelCurveCriteria, SourceSeekingCriteria

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class MissionMetrics:
    success: bool
    time_to_goal_s: float | None
    final_center_distance: float
    min_center_distance: float
    level_curve_mae: float | None
    max_speed: float
    steps: int
    duration_s: float
    diverged_at_s: float | None = None
    recording_complete: bool | None = None
    recording_problems: tuple[str, ...] = ()

    @property
    def verdict(self) -> str:
        if self.recording_complete is False:
            return "recording_incomplete"
        return "success" if self.success else "criteria_failed"

    def with_recording(self, problems: Iterable[str]) -> MissionMetrics:
        """These metrics judged with their recording: any problem means no success."""
        problems = tuple(problems)
        return replace(self, success=self.success and not problems,
                       recording_complete=not problems, recording_problems=problems)

    def to_json(self) -> dict[str, Any]:
        document = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in asdict(self).items()}
        document["recording_problems"] = list(self.recording_problems)
        document["verdict"] = self.verdict
        return document


class MetricsAccumulator:
    """Feed states in time order with ``add``; ``result`` evaluates the criteria."""

    def __init__(self, criteria: CriteriaConfig, source_m: FloatArray, z_desired: float) -> None:
        self.criteria = criteria
        self.source_m = np.asarray(source_m, dtype=np.float64)
        self.z_desired = z_desired
        self.steps = 0
        self.t_first: float | None = None
        self.t_last = 0.0
        self.time_to_goal_s: float | None = None
        self.min_center_distance = math.inf
        self.final_center_distance = math.inf
        self.max_speed = 0.0
        self.diverged_at_s: float | None = None
        self.diverged_agent: int | None = None
        self._times: list[float] = []
        self._level_errors: list[float] = []

    def add(self, t_s: float, positions_m: FloatArray, z_true: FloatArray,
            speeds_mps: FloatArray) -> None:
        """One swarm state at time t: positions (N, 2), true z (N,), speeds (N,)."""
        centre = positions_m.mean(axis=0)
        distance = float(math.hypot(*(centre - self.source_m)))
        if self.t_first is None:
            self.t_first = t_s
        self.t_last = t_s
        self.steps += 1
        self.final_center_distance = distance
        self.min_center_distance = min(self.min_center_distance, distance)
        if speeds_mps.size:
            self.max_speed = max(self.max_speed, float(speeds_mps.max()))
        if (
            isinstance(self.criteria, SourceSeekingCriteria)
            and self.time_to_goal_s is None
            and distance <= self.criteria.goal_radius_m
        ):
            self.time_to_goal_s = t_s - self.t_first
        if isinstance(self.criteria, LevelCurveCriteria):
            self._times.append(t_s)
            self._level_errors.append(float(np.abs(z_true - self.z_desired).mean()))

    def mark_diverged(self, t_s: float, agent: int) -> None:
        self.diverged_at_s, self.diverged_agent = t_s, agent

    def level_curve_mae(self) -> float | None:
        if not isinstance(self.criteria, LevelCurveCriteria) or not self._times:
            return None
        times = np.asarray(self._times)
        half = times[0] + 0.5 * (times[-1] - times[0])
        return float(np.asarray(self._level_errors)[times >= half].mean())

    def success_now(self) -> bool:
        c = self.criteria
        if self.diverged_at_s is not None:
            return False
        if isinstance(c, SourceSeekingCriteria):
            if self.time_to_goal_s is None:
                return False
            if c.max_time_to_goal_s is not None and self.time_to_goal_s > c.max_time_to_goal_s:
                return False
            return c.max_final_distance_m is None or (
                self.final_center_distance <= c.max_final_distance_m
            )
        mae = self.level_curve_mae()
        return mae is not None and mae <= c.max_level_curve_mae

    def result(self) -> MissionMetrics:
        return MissionMetrics(
            success=self.success_now(),
            time_to_goal_s=self.time_to_goal_s,
            final_center_distance=self.final_center_distance,
            min_center_distance=self.min_center_distance,
            level_curve_mae=self.level_curve_mae(),
            max_speed=self.max_speed,
            steps=self.steps,
            duration_s=self.t_last - (self.t_first or 0.0),
            diverged_at_s=self.diverged_at_s,
        )
