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
- steps: how many steps the run took: the intervals between the states fed, one fewer than
  samples (a lockstep run of duration_s/dt_s steps has that many plus its initial state;
  ``swarm sim`` prints the same number); samples: how many states were fed, the initial one
  included;
- diverged_at_s: when an agent escaped to infinity (the run then fails), else None;
- recording_complete, recording_problems: whether the recording the metrics were computed
  from (``swarm sitl``: the ground station's MCAP) holds the whole run, and if not why; a
  run whose recording lost data cannot be judged a success, whatever its criteria say
  (None for ``swarm sim``, which records nothing);
- interrupted: the run was stopped by a signal (Ctrl-C) before it ended: no success,
  whatever the criteria said of the part that ran;
- verdict: "success", "criteria_failed", "recording_incomplete" or "interrupted", in
  metrics.json;
- min_separation_m: the smallest horizontal distance between two robots' centres over all
  pairs and all states (None with one robot); separation_violations: states x pairs closer
  than the scenario's safety.min_separation_m (0 when none is set). Both count only pairs
  whose altitude bands overlap: a blimp passing over a ground robot is not a close approach
  (the filter keeps no separation there either; docs/safety.md);
- fence_violations: states x robots outside the arena polygon (its margin is for pose
  plausibility, not the fence); time_outside_fence_s: how long any robot was outside.
  Criteria may bound both (max_separation_violations, max_fence_violations).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from onboard.arena import Arena
from sim_hil.scenario import (
    CriteriaConfig,
    LevelCurveCriteria,
    Scenario,
    SourceSeekingCriteria,
)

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
    samples: int | None = None  # None: not counted (metrics made by hand); else steps + 1
    diverged_at_s: float | None = None
    min_separation_m: float | None = None
    separation_violations: int = 0
    fence_violations: int = 0
    time_outside_fence_s: float = 0.0
    recording_complete: bool | None = None
    recording_problems: tuple[str, ...] = ()
    interrupted: bool = False

    @property
    def verdict(self) -> str:
        if self.interrupted:
            return "interrupted"
        if self.recording_complete is False:
            return "recording_incomplete"
        return "success" if self.success else "criteria_failed"

    def with_recording(self, problems: Iterable[str]) -> MissionMetrics:
        """These metrics judged with their recording: any problem means no success."""
        problems = tuple(problems)
        return replace(
            self,
            success=self.success and not problems,
            recording_complete=not problems,
            recording_problems=problems,
        )

    def interrupted_run(self) -> MissionMetrics:
        """These metrics of a run stopped before its end: no success, the verdict says why."""
        return replace(self, success=False, interrupted=True)

    def to_json(self) -> dict[str, Any]:
        """metrics.json's document: floats to JSON_DIGITS significant digits (non-finite:
        null)."""
        document = {
            k: (_json_float(v) if isinstance(v, float) else v) for k, v in asdict(self).items()
        }
        document["recording_problems"] = list(self.recording_problems)
        document["verdict"] = self.verdict
        return document


JSON_DIGITS = 12
"""Significant digits of a float in metrics.json. A float64 holds about 16; the last few of
a metric are rounding noise (506 steps of 0.01 s are 5.0600000000000005 s), which 12 drop
while keeping a relative precision of 1e-12: below a nanosecond on a time, a nanometre on a
distance, at any scale (unlike rounding to decimal places, which would turn a small MAE or
separation into 0). Rounding to the step's resolution would need dt, and sitl's times are
not on a grid."""


def _json_float(value: float) -> float | None:
    return float(f"{value:.{JSON_DIGITS}g}") if math.isfinite(value) else None


class MetricsAccumulator:
    """Feed states in time order with ``add``; ``result`` evaluates the criteria."""

    def __init__(
        self,
        criteria: CriteriaConfig,
        source_m: FloatArray,
        z_desired: float,
        *,
        fence: Arena | None = None,
        min_separation_m: float | None = None,
        altitude_bands_m: FloatArray | None = None,
    ) -> None:
        """altitude_bands_m: (N, 2) each robot's [low, high]; only pairs whose bands overlap
        count for separation (None: every pair)."""
        self.criteria = criteria
        self.altitude_bands_m = (
            None if altitude_bands_m is None else np.asarray(altitude_bands_m, dtype=np.float64)
        )
        self._pairs: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None
        self._pairs_count = 0
        self.fence = fence
        self.min_separation_limit_m = min_separation_m
        self.min_separation_m: float | None = None
        self.separation_violations = 0
        self.fence_violations = 0
        self.time_outside_fence_s = 0.0
        self._outside_since: float | None = None
        self.source_m = np.asarray(source_m, dtype=np.float64)
        self.z_desired = z_desired
        self.samples = 0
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

    def add(
        self, t_s: float, positions_m: FloatArray, z_true: FloatArray, speeds_mps: FloatArray
    ) -> None:
        """One swarm state at time t: positions (N, 2), true z (N,), speeds (N,)."""
        centre = positions_m.mean(axis=0)
        distance = float(math.hypot(*(centre - self.source_m)))
        if self.t_first is None:
            self.t_first = t_s
        self._add_safety(t_s, positions_m)
        self.t_last = t_s
        self.samples += 1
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

    @classmethod
    def for_scenario(cls, scenario: Scenario, source_m: FloatArray) -> MetricsAccumulator:
        """The scenario's criteria, with its fence (arena) and minimum separation."""
        return cls(
            scenario.criteria,
            source_m,
            scenario.controller.z_desired,
            fence=scenario.fence().arena(),
            min_separation_m=scenario.safety.min_separation_m,
            altitude_bands_m=np.array(scenario.altitude_bands_m()),
        )

    def _separation_pairs(self, count: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        if self._pairs is None or self._pairs_count != count:
            if self.altitude_bands_m is not None and len(self.altitude_bands_m) != count:
                raise ValueError(
                    f"altitude bands of {len(self.altitude_bands_m)} robots, a state of {count}"
                )
            self._pairs, self._pairs_count = overlapping_pairs(count, self.altitude_bands_m), count
        return self._pairs

    def _add_safety(self, t_s: float, positions_m: FloatArray) -> None:
        """Pairwise separation (of robots in overlapping bands) and the fence, at this state."""
        count = len(positions_m)
        if count >= 2:
            gaps = positions_m[:, None, :] - positions_m[None, :, :]
            rows, cols = self._separation_pairs(count)
            distances = np.hypot(gaps[..., 0], gaps[..., 1])[rows, cols]
            if np.isfinite(distances).any():
                closest = float(np.nanmin(distances))
                if self.min_separation_m is None or closest < self.min_separation_m:
                    self.min_separation_m = closest
            if self.min_separation_limit_m is not None:
                self.separation_violations += int((distances < self.min_separation_limit_m).sum())
        if self.fence is not None:
            outside = int((~self.fence.inside_polygon(positions_m)).sum())
            self.fence_violations += outside
            if self._outside_since is not None:
                self.time_outside_fence_s += t_s - self.t_last
            self._outside_since = t_s if outside else None

    def mark_diverged(self, t_s: float, agent: int) -> None:
        self.diverged_at_s, self.diverged_agent = t_s, agent

    def level_curve_mae(self) -> float | None:
        if not isinstance(self.criteria, LevelCurveCriteria) or not self._times:
            return None
        times = np.asarray(self._times)
        half = times[0] + 0.5 * (times[-1] - times[0])
        return float(np.asarray(self._level_errors)[times >= half].mean())

    def safety_holds(self) -> bool:
        """The criteria's bounds on separation and fence violations, if any, hold."""
        c = self.criteria
        separation_ok = (
            c.max_separation_violations is None
            or self.separation_violations <= c.max_separation_violations
        )
        fence_ok = c.max_fence_violations is None or self.fence_violations <= (
            c.max_fence_violations
        )
        return separation_ok and fence_ok

    def success_now(self) -> bool:
        c = self.criteria
        if self.diverged_at_s is not None or not self.safety_holds():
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
            # A step is an advance from one state to the next: the initial state is a
            # sample but no step, so a 1000-step run feeds 1001 states (steps = samples - 1).
            steps=max(self.samples - 1, 0),
            samples=self.samples,
            duration_s=self.t_last - (self.t_first or 0.0),
            diverged_at_s=self.diverged_at_s,
            min_separation_m=self.min_separation_m,
            separation_violations=self.separation_violations,
            fence_violations=self.fence_violations,
            time_outside_fence_s=self.time_outside_fence_s,
        )


def closest_approach(
    positions_m: FloatArray,
    altitude_bands_m: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray] | None:
    """The two positions of the closest pair of robots over (T, N, 2) states, for the plot
    (of the pairs whose altitude bands, (N, 2), overlap; None: every pair)."""
    states, count = positions_m.shape[:2]
    if count < 2 or states == 0:
        return None
    rows, cols = overlapping_pairs(count, altitude_bands_m)
    if len(rows) == 0:
        return None
    gaps = positions_m[:, rows, :] - positions_m[:, cols, :]
    distances = np.hypot(gaps[..., 0], gaps[..., 1])
    if not np.isfinite(distances).any():
        return None
    t, k = np.unravel_index(int(np.nanargmin(distances)), distances.shape)
    return positions_m[t, rows[k]], positions_m[t, cols[k]]


def overlapping_pairs(
    count: int,
    altitude_bands_m: FloatArray | None,
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """(rows, cols) of the pairs i < j of ``count`` robots whose altitude bands (N, 2) overlap
    (touching counts; None: every pair), the pairs that can collide."""
    rows, cols = np.triu_indices(count, k=1)
    if altitude_bands_m is None:
        return rows, cols
    low, high = altitude_bands_m[:, 0], altitude_bands_m[:, 1]
    apart = (high[rows] < low[cols]) | (high[cols] < low[rows])
    return rows[~apart], cols[~apart]
