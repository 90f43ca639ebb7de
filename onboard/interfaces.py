"""What the onboard agent needs from the world, as small Protocols the agent owns.

drivers/ implements them for hardware (light sensors on I2C, the flight controller over
MAVLink, Zenoh for neighbour poses); sim_hil/ implements them for simulation. The agent
takes them as constructor arguments and cannot tell which it has.

Frames and units: positions and velocities are 2-D in the swarm's shared horizontal frame,
x = north, y = east (local NED from a common origin, as with motion capture indoors or GPS
converted to a configured origin outdoors), in metres and metres per second. Heights enter
only as altitude bands, [low, high] metres above the floor a robot's body occupies: robots
whose bands do not overlap pass over one another (onboard.safety).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

LightStatus = Literal["ok", "saturated", "dark", "error"]


@dataclass(frozen=True)
class LightReading:
    """One light-sensor sample.

    lux: the intensity, NaN when there is no usable value. A saturated or dark reading is
    reported as such, never as a plausible lux (the filter must treat it as missing).
    """

    lux: float
    status: LightStatus
    timestamp_s: float

    @property
    def usable(self) -> bool:
        return self.status == "ok" and math.isfinite(self.lux) and self.lux > 0.0


class LightSensor(Protocol):
    def read(self) -> LightReading:
        """Take (or return the latest) sample; never raises for a bad sample."""
        ...

    def close(self) -> None: ...


AltitudeBand = tuple[float, float]


@dataclass(frozen=True)
class Pose2D:
    """A vehicle's position and velocity in the shared frame at a time on the sender's clock,
    and, in a pose a robot publishes, the altitude band it flies in (None: not said)."""

    north_m: float
    east_m: float
    vn_mps: float
    ve_mps: float
    timestamp_s: float
    altitude_band_m: AltitudeBand | None = None


class OwnPoseSource(Protocol):
    def latest_pose(self) -> Pose2D | None:
        """The vehicle's latest pose in the shared frame, None until one is known."""
        ...


@dataclass(frozen=True)
class NeighbourOffset:
    """A neighbour's position relative to this agent, r_j − r_i, in the shared frame, and
    its own velocity there and its altitude band when its pose says (NaN, None: unknown;
    the core never reads them, the safety filter does: geometry, not field data)."""

    robot_id: str
    north_m: float
    east_m: float
    age_s: float
    vn_mps: float = math.nan
    ve_mps: float = math.nan
    altitude_band_m: AltitudeBand | None = None


class RelativePositionSource(Protocol):
    def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """Offsets of the neighbours currently visible, stale ones already dropped."""
        ...


class RobotOffsetSource(Protocol):
    def all_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """Every other robot currently tracked, whatever the sensing policy selects: what
        the safety filter keeps clear of (a robot outside N_i can still be in the way)."""
        ...


class SetpointSink(Protocol):
    """The flight controller as the agent sees it: a velocity setpoint and a hold."""

    def send_velocity(self, vn_mps: float, ve_mps: float) -> None:
        """Command a horizontal velocity in the shared (local NED) frame; altitude is held."""
        ...

    def hold(self) -> None:
        """Stop moving: zero velocity, or the autopilot's own hold/loiter."""
        ...


class Clock(Protocol):
    def monotonic(self) -> float:
        """Seconds on a monotonic clock."""
        ...

    def sleep_until(self, deadline_s: float) -> None: ...
