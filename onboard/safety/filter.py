"""The safety filter: between the core's velocity and the autopilot, keep robots apart and in.

The core's setpoint u_nom is what the strategy wants; the filter returns the velocity
nearest to it that keeps every pair of robots at least ``min_separation_m`` apart and every
robot ``fence_margin_m`` inside the fence polygon, with control barrier functions
(docs/safety.md):

    separation, per neighbour j (offset r_ij = r_j − r_i, d = min_separation_m):
        h_ij = |r_ij| − d,   r̂_ij · u_i ≤ (γ/2) h_ij        (each robot takes half of ḣ ≥ −γ h)
    fence, per edge e (c_e the point of e nearest to the robot, m = fence_margin_m):
        h_e = |c_e − r_i| − m,   ĉ_e · u_i ≤ γ h_e          (ĉ_e the unit vector towards c_e)

    u_i = argmin |u − u_nom|² subject to all of them      (solved exactly, onboard.safety.compiled)

Geometry only: the robot's own position and its neighbours' offsets, never a field value.
Far from walls and neighbours no constraint binds and u_i = u_nom exactly, so a mission that
never comes close is bit-identical with the filter on or off. Near them the filter slows the
approach (the approach speed is at most γ times the remaining gap, so the gap shrinks at
most exponentially and is never crossed by a single integrator) and deflects along the wall
or around the neighbour.

Altitude bands: each robot occupies a band of heights [low, high] (a blimp above, a ground
robot below). A neighbour whose band does not overlap the robot's passes over or under it,
so it gets no separation constraint (and is not the nearest, nor too close); a neighbour of
unknown band is kept apart as if it overlapped. Separation is otherwise horizontal.

Documented behaviours, each flagged in SafetyOutput.flags:
- separation_active / fence_active: a constraint shaped the setpoint;
- too_close: a neighbour is nearer than the hard limit (too_close_m, the configured
  min_separation_m; d is that plus a buffer); the constraint pushes away from anyone
  nearer than d;
- fence_breach: the robot is outside the fence polygon: the breach action is taken instead
  of the strategy's setpoint: ``hold`` (zero velocity) or ``return`` (towards the nearest
  point of the fence at return_speed_mps);
- infeasible: the constraints conflict (boxed in); the velocity of least worst violation.
With no constraint active the speed is never raised; a robot pushed away from a neighbour it
is already too close to may be, up to max_speed_mps.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from onboard.safety import compiled
from onboard.safety.params import BREACH_ACTIONS, SafetyParams

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Point = tuple[float, float]
SafetyArrays = tuple[FloatArray, NDArray[np.uint8], FloatArray, FloatArray]
"""What the compiled loop returns: setpoints, flags, nearest neighbour, fence clearance."""

SEPARATION_ACTIVE = compiled.SEPARATION_ACTIVE
FENCE_ACTIVE = compiled.FENCE_ACTIVE
FENCE_BREACH = compiled.FENCE_BREACH
TOO_CLOSE = compiled.TOO_CLOSE
INFEASIBLE = compiled.INFEASIBLE
MAX_CONSTRAINTS = compiled.MAX_CONSTRAINTS

SAFETY_FLAG_NAMES = {
    SEPARATION_ACTIVE: "separation_active",
    FENCE_ACTIVE: "fence_active",
    FENCE_BREACH: "fence_breach",
    TOO_CLOSE: "too_close",
    INFEASIBLE: "infeasible",
}
_BREACH_CODES = {"hold": compiled.BREACH_HOLD, "return": compiled.BREACH_RETURN}
assert set(_BREACH_CODES) == set(BREACH_ACTIONS)


def safety_flag_names(flags: int) -> list[str]:
    """The names of the bits set in one agent's safety flags."""
    return [name for bit, name in SAFETY_FLAG_NAMES.items() if flags & bit]


@dataclass
class SafetyOutput:
    """The filter's decision per agent (leading axis N)."""

    setpoint: FloatArray  # (N, 2) the safe velocity
    flags: NDArray[np.uint8]  # (N,) bit mask, see SAFETY_FLAG_NAMES
    nearest_neighbour_m: FloatArray  # (N,) in an overlapping altitude band; inf: none
    fence_clearance_m: FloatArray  # (N,) to the fence polygon; negative outside; inf: no fence

    @property
    def acted(self) -> BoolArray:
        """Agents whose setpoint the filter changed or replaced."""
        mask = SEPARATION_ACTIVE | FENCE_ACTIVE | FENCE_BREACH | INFEASIBLE
        return (self.flags & mask) != 0


class SafetyFilter:
    """The filter for N agents (N = 1 onboard). Stateless: each call stands alone.

    ``velocity_kernel`` is the compiled loop over agents (compiled.safe_velocity_each); the
    lockstep simulator gives a swarm of hundreds a threaded one with the same per-agent
    arithmetic (sim_hil.threaded)."""

    def __init__(self, params: SafetyParams) -> None:
        self.params = params
        self.velocity_kernel: Callable[..., SafetyArrays] = compiled.safe_velocity_each
        fence = params.fence or ()
        self.edges = np.array(
            [(*fence[k], *fence[(k + 1) % len(fence)]) for k in range(len(fence))],
            dtype=np.float64,
        ).reshape(-1, 4)
        self._min_separation = (
            math.nan if params.min_separation_m is None else float(params.min_separation_m)
        )
        self._too_close = (
            self._min_separation if params.too_close_m is None else float(params.too_close_m)
        )
        self._max_speed = math.nan if params.max_speed_mps is None else float(params.max_speed_mps)
        self._band = (
            (math.nan, math.nan)
            if params.altitude_band_m is None
            else tuple(float(h) for h in params.altitude_band_m)
        )

    def apply(
        self,
        u_nominal: FloatArray,
        positions_m: FloatArray,
        offsets_m: FloatArray,
        valid: BoolArray,
        *,
        velocities_mps: FloatArray | None = None,
        others_velocities_mps: FloatArray | None = None,
        altitude_bands_m: FloatArray | None = None,
        others_altitude_bands_m: FloatArray | None = None,
    ) -> SafetyOutput:
        """Safe velocities for (N, 2) nominal setpoints at (N, 2) positions in the fence's
        frame, with (N, K, 2) neighbour offsets r_j − r_i and (N, K) valid slots.

        velocities_mps: (N, 2) the robots' measured velocities, others_velocities_mps:
        (N, K, 2) the neighbours' (from their poses), for the reciprocal separation and
        params.response_time_s (None or NaN: unknown; see docs/safety.md).
        altitude_bands_m: (N, 2) each robot's [low, high] (None: params.altitude_band_m for
        all), others_altitude_bands_m: (N, K, 2) the neighbours' (None or NaN: unknown,
        kept apart); neighbours in a band that does not overlap are not kept apart."""
        u = np.ascontiguousarray(u_nominal, dtype=np.float64).reshape(-1, 2)
        count = u.shape[0]
        offsets = np.ascontiguousarray(offsets_m, dtype=np.float64).reshape(count, -1, 2)
        velocities = (
            np.full((count, 2), np.nan)
            if velocities_mps is None
            else np.ascontiguousarray(velocities_mps, dtype=np.float64).reshape(count, 2)
        )
        others = (
            np.full(offsets.shape, np.nan)
            if others_velocities_mps is None
            else np.ascontiguousarray(others_velocities_mps, dtype=np.float64).reshape(
                offsets.shape
            )
        )
        bands = (
            np.tile(np.array(self._band), (count, 1))
            if altitude_bands_m is None
            else np.ascontiguousarray(altitude_bands_m, dtype=np.float64).reshape(count, 2)
        )
        others_bands = (
            np.full(offsets.shape, np.nan)
            if others_altitude_bands_m is None
            else np.ascontiguousarray(others_altitude_bands_m, dtype=np.float64).reshape(
                offsets.shape
            )
        )
        out = self.velocity_kernel(
            u,
            np.ascontiguousarray(positions_m, dtype=np.float64).reshape(count, 2),
            velocities,
            offsets,
            others,
            np.ascontiguousarray(valid, dtype=np.bool_).reshape(count, offsets.shape[1]),
            self.edges,
            self._min_separation,
            float(self.params.fence_margin_m),
            float(self.params.barrier_rate_hz),
            self._max_speed,
            _BREACH_CODES[self.params.breach_action],
            float(self.params.return_speed_mps),
            float(self.params.response_time_s),
            self._too_close,
            bands,
            others_bands,
        )
        return SafetyOutput(*out)


def near_offsets(
    positions_m: FloatArray, range_m: float, capacity: int = MAX_CONSTRAINTS
) -> tuple[FloatArray, BoolArray, NDArray[np.int64]]:
    """Every agent's nearest others within range_m (at most ``capacity``), as the simulator's
    stand-in for all the poses a robot tracks: (N, capacity, 2) offsets, (N, capacity) valid
    slots and (N, capacity) the others' indices."""
    return compiled.near_offsets(
        np.ascontiguousarray(positions_m, dtype=np.float64), float(range_m), int(capacity)
    )
