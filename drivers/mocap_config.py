"""The motion-capture driver's config (drivers.mocap), owned here as every driver owns its
own; the agent's config (onboard.agent_config) takes it as one kind of ``neighbours:``."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from drivers.zenoh_link.policy import AllVisible, NeighbourPolicy
from onboard.config import StrictModel


class MotionCapture(StrictModel):
    """Neighbours' positions straight from a motion-capture system (``motioncapture`` package).

    Each robot is a rigid body named by its robot id; this robot's own body gives r_i.
    """

    kind: Literal["motion_capture"] = "motion_capture"
    system: Literal["vicon", "optitrack", "qualisys", "vrpn", "mock"]
    hostname: str | None = None
    options: dict[str, str] = Field(default_factory=dict)
    max_pose_age_s: float = Field(0.5, gt=0)
    neighbours: NeighbourPolicy = Field(default_factory=AllVisible)
    frame: Literal["enu", "ned"] = Field(
        "enu", description="axes of the mocap world frame; converted to north/east"
    )
