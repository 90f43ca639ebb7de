"""A plain control tick as the agent records it, for tests of what the recorder does with it."""

from __future__ import annotations

import numpy as np

from onboard.agent import AutopilotStatus, TickRecord
from onboard.core.tick import TickOutput
from onboard.interfaces import LightReading


def plain_tick(t_s: float) -> TickRecord:
    """One robot at t_s: a good reading, no neighbours, a zero setpoint sent, in control."""
    output = TickOutput(
        setpoint=np.zeros((1, 2)),
        z_measured=np.ones(1),
        z_estimate=np.ones(1),
        q_hat=np.array([[1.0, 0.0]]),
        n_hat=np.array([[0.0, 1.0]]),
        lambda_q=np.ones(1),
        lambda_n=np.ones(1),
        neighbour_count=np.zeros(1, dtype=np.int64),
        flags=np.zeros(1, dtype=np.uint8),
    )
    return TickRecord(
        t_s=t_s,
        dt_s=0.05,
        reading=LightReading(100.0, "ok", t_s),
        own_pose=None,
        neighbours=(),
        output=output,
        sent="velocity",
        setpoint_sent=(0.0, 0.0),
        autopilot=AutopilotStatus("connected", 0.1, "GUIDED", True, True),
        loop_rate_hz=20.0,
        deadline_overruns=0,
    )
