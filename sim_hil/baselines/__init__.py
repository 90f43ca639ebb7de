"""The baselines the paper's strategy is compared against, for the lockstep simulator only.

The paper's introduction names the families its strategy avoids: gradient estimation from
shared field measurements, and extremum seeking. ``controller.strategy`` selects one
(onboard.config.ControllerConfig; parameters under ``controller.baseline``); the default,
active_perception, is the strategy itself (onboard.core). Equations, parameters and
references: each module's docstring and docs/baselines.md.

- oracle_gradient (gradient.OracleGradient): descends the true gradient; an upper bound.
- cooperative_gradient (gradient.CooperativeGradient): least-squares gradient from the
  robot's and its neighbours' measured z (Ogren et al. 2004, Brinon-Arranz et al. 2015).
- extremum_seeking (extremum_seeking.ExtremumSeeking): one nonholonomic robot on its own
  measurement (Cochran and Krstic 2009).

The first two need field data no robot has on its own, the third is not implemented
onboard: the agent refuses all three (onboard.agent_config). Each sees the same readings
and offsets as the strategy, from the same noise draws, and is held to its speed limit,
termination, safety filter and vehicle models (base), so metrics compare like with like.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from sim_hil.baselines.base import BaselineOutput, FloatArray
from sim_hil.baselines.extremum_seeking import ExtremumSeeking
from sim_hil.baselines.gradient import CooperativeGradient, OracleGradient
from sim_hil.fields import ScalarField
from sim_hil.graphs import NeighbourTable
from sim_hil.scenario import Scenario

__all__ = ["Baseline", "BaselineOutput", "make_baseline"]


class Baseline(Protocol):
    def step(
        self,
        positions_m: FloatArray,
        readings: FloatArray,
        offsets_m: FloatArray,
        table: NeighbourTable,
        dt: float,
    ) -> BaselineOutput:
        """One control step of every robot: true positions (N, 2) (the oracle's only),
        sensed readings (N,) and offsets (N, K, 2) with the table they fill."""
        ...


def make_baseline(
    scenario: Scenario, field: ScalarField, count: int, initial_yaw_rad: float
) -> Baseline | None:
    """The scenario's baseline, or None for active_perception (the strategy itself)."""
    controller = scenario.controller
    heading = np.asarray(scenario.swarm.initial_heading, dtype=np.float64)
    if controller.strategy == "oracle_gradient":
        return OracleGradient(count, controller, field, heading)
    if controller.strategy == "cooperative_gradient":
        return CooperativeGradient(count, controller, heading)
    if controller.strategy == "extremum_seeking":
        return ExtremumSeeking(count, controller, heading, initial_yaw_rad)
    return None
