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
- ``MixedVehicles``: a mixed swarm, each group of robots moved by its own model of the above.

Each step is a compiled loop over the vehicles (numba), as in onboard.core: with numpy a
step was some twenty array operations of about a microsecond each, whatever N. A step
returns new state arrays rather than writing into the old ones, so a caller holding
``positions_m`` from before the step keeps the positions from before the step.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numba import njit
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
        self._p, self._v, self._yaw = _integrator_step(
            self._p, self._yaw, np.asarray(setpoints_mps, dtype=np.float64), float(dt)
        )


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
        self._p, self._v, self._yaw = _blimp_step(
            self._p,
            self._v,
            self._yaw,
            np.asarray(setpoints_mps, dtype=np.float64),
            dt=float(dt),
            response=1.0 - math.exp(-dt / self.time_constant_s),
            max_speed_mps=float(self.max_speed_mps),
            max_dv_mps=float(self.max_accel_mps2 * dt),
        )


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
        self._sensed = sensed
        self._v_point = np.zeros_like(sensed)

    @property
    def positions_m(self) -> FloatArray:
        return self._sensed

    @property
    def velocities_mps(self) -> FloatArray:
        return self._v_point

    @property
    def headings_rad(self) -> FloatArray:
        return self._yaw

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        self._axle, self._yaw, self._sensed, self._v_point = _unicycle_step(
            self._axle,
            self._yaw,
            self._sensed,
            np.asarray(setpoints_mps, dtype=np.float64),
            dt=float(dt),
            projection_m=float(self.projection_distance_m),
            max_speed_mps=float(self.max_speed_mps),
            max_turn_rate_rps=float(self.max_turn_rate_rps),
        )


@njit(cache=True, error_model="numpy")
def _integrator_step(
    p: FloatArray, yaw: FloatArray, u: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(positions, velocities, yaw) after dt of dr/dt = u; yaw follows the motion."""
    p_new, v_new, yaw_new = np.empty_like(p), u.copy(), yaw.copy()
    for i in range(p.shape[0]):
        p_new[i, 0] = p[i, 0] + dt * u[i, 0]
        p_new[i, 1] = p[i, 1] + dt * u[i, 1]
        if u[i, 0] * u[i, 0] + u[i, 1] * u[i, 1] > 1e-18:  # |u| > 1e-9
            yaw_new[i] = math.atan2(u[i, 1], u[i, 0])
    return p_new, v_new, yaw_new


@njit(cache=True, error_model="numpy")
def _blimp_step(
    p: FloatArray,
    v: FloatArray,
    yaw: FloatArray,
    u: FloatArray,
    *,
    dt: float,
    response: float,
    max_speed_mps: float,
    max_dv_mps: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(positions, velocities, yaw) after dt; response = 1 − e^{−dt/T}, max_dv = a_max·dt."""
    p_new, v_new, yaw_new = np.empty_like(p), np.empty_like(v), yaw.copy()
    for i in range(p.shape[0]):
        tx, ty = _clamp_norm(u[i, 0], u[i, 1], max_speed_mps)
        dvx, dvy = _clamp_norm((tx - v[i, 0]) * response, (ty - v[i, 1]) * response, max_dv_mps)
        vx, vy = v[i, 0] + dvx, v[i, 1] + dvy
        p_new[i, 0] = p[i, 0] + 0.5 * dt * (v[i, 0] + vx)  # the step's mean velocity
        p_new[i, 1] = p[i, 1] + 0.5 * dt * (v[i, 1] + vy)
        v_new[i, 0], v_new[i, 1] = vx, vy
        if vx * vx + vy * vy > 1e-6:  # |v| > 1e-3
            yaw_new[i] = math.atan2(vy, vx)
    return p_new, v_new, yaw_new


@njit(cache=True, error_model="numpy")
def _unicycle_step(
    axle: FloatArray,
    yaw: FloatArray,
    sensed: FloatArray,
    u: FloatArray,
    *,
    dt: float,
    projection_m: float,
    max_speed_mps: float,
    max_turn_rate_rps: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(axle positions, yaw, sensed points, sensed-point velocities) after dt."""
    axle_new, yaw_new = np.empty_like(axle), np.empty_like(yaw)
    sensed_new, v_point = np.empty_like(sensed), np.empty_like(sensed)
    for i in range(axle.shape[0]):
        c, s = math.cos(yaw[i]), math.sin(yaw[i])
        # The near-identity map, then the robot's limits.
        v = min(max(c * u[i, 0] + s * u[i, 1], -max_speed_mps), max_speed_mps)
        w = min(
            max((-s * u[i, 0] + c * u[i, 1]) / projection_m, -max_turn_rate_rps), max_turn_rate_rps
        )
        # Exact arc: Δx = v/ω (sin(θ+ωdt) − sin θ), Δy = v/ω (cos θ − cos(θ+ωdt)).
        turned = yaw[i] + w * dt
        if abs(w * dt) < 1e-9:
            dx, dy = v * dt * c, v * dt * s
        else:
            dx, dy = v / w * (math.sin(turned) - s), v / w * (c - math.cos(turned))
        axle_new[i, 0], axle_new[i, 1] = axle[i, 0] + dx, axle[i, 1] + dy
        yaw_new[i] = math.atan2(math.sin(turned), math.cos(turned))
        sensed_new[i, 0] = axle_new[i, 0] + projection_m * math.cos(yaw_new[i])
        sensed_new[i, 1] = axle_new[i, 1] + projection_m * math.sin(yaw_new[i])
        v_point[i, 0] = (sensed_new[i, 0] - sensed[i, 0]) / dt
        v_point[i, 1] = (sensed_new[i, 1] - sensed[i, 1]) / dt
    return axle_new, yaw_new, sensed_new, v_point


@njit(cache=True, error_model="numpy")
def _clamp_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    """(x, y) shortened to length ``limit`` if longer, direction kept."""
    if x * x + y * y > limit * limit:  # the square first: most calls end here
        norm = math.hypot(x, y)
        return x * (limit / norm), y * (limit / norm)
    return x, y


class MixedVehicles:
    """A mixed swarm (blimps with ground robots): each group of robots moves with its own
    model, and the swarm is seen as one batch in the robots' order.

    groups: (model, indices) pairs, the indices of the robots each model moves (together
    every robot once). A step hands each model its robots' setpoints, in a fixed order, so
    the whole is as deterministic as its parts.
    """

    def __init__(self, groups: list[tuple[VehicleModel, NDArray[np.int64]]]) -> None:
        indices = [np.asarray(i, dtype=np.int64) for _, i in groups]
        count = sum(len(i) for i in indices)
        if count == 0 or not np.array_equal(np.sort(np.concatenate(indices)), np.arange(count)):
            raise ValueError("mixed vehicles: the groups must hold every robot 0..N-1 once")
        for (model, _), i in zip(groups, indices, strict=True):
            if model.positions_m.shape != (len(i), 2):
                raise ValueError(
                    f"mixed vehicles: a model of {model.positions_m.shape[0]} "
                    f"vehicles for {len(i)} robots"
                )
        self.groups = [(model, i) for (model, _), i in zip(groups, indices, strict=True)]
        self.count = count

    def _gather(self, part: str, width: int) -> FloatArray:
        whole = np.empty((self.count, width)) if width else np.empty(self.count)
        for model, i in self.groups:
            whole[i] = getattr(model, part)
        return whole

    @property
    def positions_m(self) -> FloatArray:
        return self._gather("positions_m", 2)

    @property
    def velocities_mps(self) -> FloatArray:
        return self._gather("velocities_mps", 2)

    @property
    def headings_rad(self) -> FloatArray:
        return self._gather("headings_rad", 0)

    def step(self, setpoints_mps: FloatArray, dt: float) -> None:
        u = np.asarray(setpoints_mps, dtype=np.float64)
        for model, i in self.groups:
            model.step(np.ascontiguousarray(u[i]), dt)
