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
- diverged_at_s: when an agent escaped to infinity (the run then fails), else None.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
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

    def to_json(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in asdict(self).items()}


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
