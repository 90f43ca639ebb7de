"""Vehicle models the simulator (and the SITL MAVLink vehicle) move with.

Each model advances N vehicles at once under 2-D velocity setpoints u [m/s] given in the
swarm's shared frame, and exposes the point the agent senses at (``positions_m``) and its
actual velocity (``velocities_mps``). All are deterministic given their inputs.

- ``IntegratorVehicles``: the paper's single integrator, dr/dt = u (eq:velocity).
- ``BlimpVehicles``: a first-order velocity response, dv/dt = (sat(u) − v)/T, with a speed
  limit and an acceleration limit; the blimp's autopilot holds altitude and yaw follows the
  track. This is what a velocity-controlled blimp (or an ArduPilot vehicle in GUIDED
  velocity control) looks like from the agent.
- ``UnicycleVehicles``: a differential-drive ground robot (Robotarium GRITSBot) driven by
  the near-identity single-integrator-to-unicycle map: the controlled point is a distance
  ℓ ahead of the wheel axle, p = x + ℓ [cos θ, sin θ], and

      v = [cos θ, sin θ] · u,     ω = [−sin θ, cos θ] · u / ℓ,

  which makes ṗ = u exactly while neither limit is hit. v and ω are then saturated at the
  robot's limits and the pose integrated exactly along the arc over dt.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class VehicleModel(Protocol):
    """What the simulator needs of a batch of vehicles."""

    @property
    def positions_m(self) -> FloatArray:
        """(N, 2) the sensed point of each vehicle, shared frame."""
        ...

    @property
    def velocities_mps(self) -> FloatArray:
        """(N, 2) actual velocity of the sensed point."""
        ...

    @property
    def headings_rad(self) -> FloatArray:
        """(N,) yaw: angle of the body x axis from the frame's x axis."""
        ...

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        """Advance by dt [s] under setpoints (N, 2) held constant over the step."""
        ...


def _as_positions(positions_m: FloatArray) -> FloatArray:
    p = np.array(positions_m, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or not np.all(np.isfinite(p)):
        raise ValueError("vehicle positions must be a finite (N, 2) array")
    return p


def _headings(count: int, headings_rad: FloatArray | float | None) -> FloatArray:
    if headings_rad is None:
        return np.zeros(count)
    return np.broadcast_to(np.asarray(headings_rad, dtype=np.float64), (count,)).copy()


class IntegratorVehicles:
    """dr/dt = u (eq:velocity): perfect tracking, the paper's model."""

    def __init__(self, positions_m: FloatArray, headings_rad: FloatArray | None = None) -> None:
        self._p = _as_positions(positions_m)
        self._v = np.zeros_like(self._p)
        self._yaw = _headings(len(self._p), headings_rad)

    @property
    def positions_m(self) -> FloatArray:
        return self._p

    @property
    def velocities_mps(self) -> FloatArray:
        return self._v

    @property
    def headings_rad(self) -> FloatArray:
        return self._yaw

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        self._v = np.array(setpoints_mps, dtype=np.float64)
        self._p = self._p + dt * self._v
        moving = np.hypot(self._v[:, 0], self._v[:, 1]) > 1e-9
        self._yaw = np.where(moving, np.arctan2(self._v[:, 1], self._v[:, 0]), self._yaw)


class BlimpVehicles:
    """First-order velocity response with speed and acceleration limits.

    time_constant_s: T of dv/dt = (sat(u) − v)/T; max_speed_mps bounds |u| and |v|;
    max_accel_mps2 bounds |dv/dt|. The response is integrated exactly for the linear part
    (v approaches the target by a factor 1 − e^{−dt/T} per step), then the velocity change is
    limited to max_accel · dt, and the position advanced with the mean velocity of the step.
    """

    def __init__(
        self,
        positions_m: FloatArray,
        time_constant_s: float = 1.5,
        max_speed_mps: float = 0.3,
        max_accel_mps2: float = 0.2,
        headings_rad: FloatArray | None = None,
    ) -> None:
        if time_constant_s <= 0 or max_speed_mps <= 0 or max_accel_mps2 <= 0:
            raise ValueError("blimp time constant, speed and acceleration limits must be > 0")
        self._p = _as_positions(positions_m)
        self._v = np.zeros_like(self._p)
        self._yaw = _headings(len(self._p), headings_rad)
        self.time_constant_s = time_constant_s
        self.max_speed_mps = max_speed_mps
        self.max_accel_mps2 = max_accel_mps2

    @property
    def positions_m(self) -> FloatArray:
        return self._p

    @property
    def velocities_mps(self) -> FloatArray:
        return self._v

    @property
    def headings_rad(self) -> FloatArray:
        return self._yaw

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        target = _clamp_norm(np.asarray(setpoints_mps, dtype=np.float64), self.max_speed_mps)
        dv = (target - self._v) * (1.0 - math.exp(-dt / self.time_constant_s))
        dv = _clamp_norm(dv, self.max_accel_mps2 * dt)
        v_new = self._v + dv
        self._p = self._p + 0.5 * dt * (self._v + v_new)
        self._v = v_new
        moving = np.hypot(v_new[:, 0], v_new[:, 1]) > 1e-3
        self._yaw = np.where(moving, np.arctan2(v_new[:, 1], v_new[:, 0]), self._yaw)


class UnicycleVehicles:
    """Differential-drive robots under the near-identity SI-to-unicycle map.

    projection_distance_m: ℓ, how far ahead of the axle the controlled (and sensed) point
    is; max_speed_mps and max_turn_rate_rps saturate v and ω.
    """

    def __init__(
        self,
        positions_m: FloatArray,
        headings_rad: FloatArray | float | None = None,
        projection_distance_m: float = 0.05,
        max_speed_mps: float = 0.2,
        max_turn_rate_rps: float = 3.6,
    ) -> None:
        if projection_distance_m <= 0 or max_speed_mps <= 0 or max_turn_rate_rps <= 0:
            raise ValueError("unicycle projection distance, speed and turn rate must be > 0")
        sensed = _as_positions(positions_m)
        self._yaw = _headings(len(sensed), headings_rad)
        self.projection_distance_m = projection_distance_m
        self.max_speed_mps = max_speed_mps
        self.max_turn_rate_rps = max_turn_rate_rps
        # Start with the sensed point where the scenario puts the robot.
        self._axle = sensed - projection_distance_m * np.stack(
            (np.cos(self._yaw), np.sin(self._yaw)), axis=-1
        )
        self._v_point = np.zeros_like(sensed)

    @property
    def positions_m(self) -> FloatArray:
        heading = np.stack((np.cos(self._yaw), np.sin(self._yaw)), axis=-1)
        return self._axle + self.projection_distance_m * heading

    @property
    def velocities_mps(self) -> FloatArray:
        return self._v_point

    @property
    def headings_rad(self) -> FloatArray:
        return self._yaw

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        u = np.asarray(setpoints_mps, dtype=np.float64)
        before = self.positions_m
        c, s = np.cos(self._yaw), np.sin(self._yaw)
        v = np.clip(c * u[:, 0] + s * u[:, 1], -self.max_speed_mps, self.max_speed_mps)
        w = np.clip(
            (-s * u[:, 0] + c * u[:, 1]) / self.projection_distance_m,
            -self.max_turn_rate_rps,
            self.max_turn_rate_rps,
        )
        # Exact arc: Δx = v/ω (sin(θ+ωdt) − sin θ), Δy = v/ω (cos θ − cos(θ+ωdt)).
        yaw_new = self._yaw + w * dt
        straight = np.abs(w * dt) < 1e-9
        w_safe = np.where(straight, 1.0, w)
        dx = np.where(straight, v * dt * c, v / w_safe * (np.sin(yaw_new) - s))
        dy = np.where(straight, v * dt * s, v / w_safe * (c - np.cos(yaw_new)))
        self._axle = self._axle + np.stack((dx, dy), axis=-1)
        self._yaw = np.arctan2(np.sin(yaw_new), np.cos(yaw_new))
        self._v_point = (self.positions_m - before) / dt


def _clamp_norm(v: FloatArray, limit: float) -> FloatArray:
    norm = np.hypot(v[:, 0], v[:, 1])
    over = norm > limit
    scale = np.where(over, limit / np.where(over, norm, 1.0), 1.0)
    return v * scale[:, None]
