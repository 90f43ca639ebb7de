"""Re-execution: feed an agent's logged inputs through the core and compare its setpoints.

The core is deterministic and the black box (onboard.blackbox) holds its exact inputs, so a
fresh ActivePerception with the logged parameters, fed the logged reading, neighbour offsets
and dt of each step (and started afresh at the step the agent started its mission core,
``core_started``), must return the logged setpoints bit for bit. A deviation means the
code, the parameters or the log differ from what flew: this is how a team debugs a flight.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from onboard.agent import core_inputs
from onboard.blackbox import core_params_from_json
from onboard.core import ActivePerception
from onboard.interfaces import LightReading, NeighbourOffset

# A logged dt beyond this is not the agent's (onboard.agent clamps it to 10 control periods):
# refused, not fed to the filter, whose Q grows as dt**4.
MAX_LOGGED_DT_S = 3600.0


class ReexecutionError(Exception):
    """The records cannot be re-executed (no config record, or malformed ticks)."""


@dataclass(frozen=True)
class Reexecution:
    robot_id: str
    ticks: int
    max_setpoint_deviation_mps: float
    first_deviation_t_s: float | None

    @property
    def exact(self) -> bool:
        return self.max_setpoint_deviation_mps == 0.0


def reexecute(
    robot_id: str, config: dict[str, Any], ticks: Iterable[dict[str, Any]]
) -> Reexecution:
    """Run the core over one robot's tick records (in log order) against its config record."""
    try:
        params = core_params_from_json(config["core_params"])
        heading = np.array(config["initial_heading"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ReexecutionError(f"{robot_id}: config record unusable: {exc}") from exc
    core = ActivePerception(1, params, heading)
    worst, first, count = 0.0, None, 0
    last_sample_s: float | None = None
    for tick in ticks:
        try:
            raw = tick["reading"]
            lux = math.nan if raw["lux"] is None else float(raw["lux"])
            reading = LightReading(lux, raw["status"], float(raw["timestamp_s"]))
            neighbours = [
                NeighbourOffset(
                    n["robot_id"], float(n["north_m"]), float(n["east_m"]), float(n["age_s"])
                )
                for n in tick["neighbours"]
            ]
            logged = [float(tick["core"]["setpoint"][0]), float(tick["core"]["setpoint"][1])]
            dt = float(tick["dt_s"])
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise ReexecutionError(f"{robot_id}: tick {count} malformed: {exc}") from exc
        # A NaN deviation would vanish in max() and pass as exact: refuse it instead.
        if not all(math.isfinite(v) for v in (*logged, dt)):
            raise ReexecutionError(f"{robot_id}: tick {count} has a non-finite setpoint or dt")
        if not 0.0 < dt <= MAX_LOGGED_DT_S:
            raise ReexecutionError(
                f"{robot_id}: tick {count} has dt = {dt:g} s, which no agent "
                f"logs (it keeps dt within [1e-4 s, 10 control periods])"
            )
        if tick.get("core_started"):  # the agent's mission start (onboard.agent.Agent.tick)
            core = ActivePerception(1, params, heading)
            last_sample_s = None
        # The agent's rule (onboard.agent.core_inputs): a repeated sample is not fused twice.
        repeated = params.filter is not None and reading.timestamp_s == last_sample_s
        last_sample_s = reading.timestamp_s
        out = core.step(*core_inputs(reading, neighbours, repeated=repeated), dt)
        deviation = math.hypot(out.setpoint[0, 0] - logged[0], out.setpoint[0, 1] - logged[1])
        worst = max(worst, deviation)
        if deviation > 0.0 and first is None:
            first = float(tick["t_s"])
        count += 1
    return Reexecution(robot_id, count, worst, first)
