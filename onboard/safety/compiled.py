"""The safety filter's arithmetic, compiled: one agent's safe velocity, and the same for N.

onboard.safety.filter documents the method (docs/safety.md derives it); this module holds
the numba code behind it, for the reason onboard.core.per_agent gives: one source file per
set of compiled functions keeps numba's on-disk cache exact.

The filter solves, for one agent,

    minimise |u − u_nom|²  subject to  a_k · u ≤ b_k  (k = 1..m, |a_k| = 1)

exactly: the minimiser of a strictly convex quadratic over a 2-D polygon is u_nom itself,
the projection of u_nom onto one constraint line, or a vertex where two lines cross, so the
feasible candidate of least cost among those 1 + m + m(m − 1)/2 points is the optimum.
With m ≤ MAX_CONSTRAINTS that is a few thousand multiply-adds, no iteration, no tolerance
to tune and the same answer on every machine.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Reasons in SafetyOutput.flags (bit mask per agent); onboard.safety.filter documents them.
SEPARATION_ACTIVE = 1
FENCE_ACTIVE = 2
FENCE_BREACH = 4
TOO_CLOSE = 8
INFEASIBLE = 16

# Breach actions.
BREACH_HOLD, BREACH_RETURN = 0, 1

# The most constraints one agent's problem keeps (the most binding ones): bounds the cost
# per tick whatever the number of neighbours or fence edges.
MAX_CONSTRAINTS = 32
# A constraint counts as met within this (m/s): rounding in the candidates' arithmetic.
_FEASIBLE_TOL = 1e-9
# Two robots nearer than this have no direction between them to push along.
_COINCIDENT_M = 1e-6


@njit(cache=True, error_model="numpy")
def _max_violation(ux: float, uy: float, a: FloatArray, b: FloatArray, m: int) -> float:
    worst = -math.inf
    for k in range(m):
        v = a[k, 0] * ux + a[k, 1] * uy - b[k]
        worst = max(worst, v)
    return worst


# Slots of the search state of solve_qp_2d: the best feasible point and its cost, and the
# point of least worst violation (the fallback), with its worst violation and its cost.
_BX, _BY, _BCOST, _LX, _LY, _LWORST, _LCOST = range(7)


@njit(cache=True, error_model="numpy")
def _consider(  # noqa: PLR0917
    x: float,
    y: float,
    u0x: float,
    u0y: float,
    a: FloatArray,
    b: FloatArray,
    m: int,
    state: FloatArray,
) -> None:
    """Keep candidate (x, y) in ``state`` if it is the best feasible or least violating."""
    cost = (x - u0x) ** 2 + (y - u0y) ** 2
    if cost >= state[_BCOST]:
        return  # a feasible point at least as near is known: this one cannot be the answer
    worst = _max_violation(x, y, a, b, m)
    if worst <= _FEASIBLE_TOL:
        state[_BX], state[_BY], state[_BCOST] = x, y, cost
    elif worst < state[_LWORST] or (worst == state[_LWORST] and cost < state[_LCOST]):
        state[_LX], state[_LY], state[_LWORST], state[_LCOST] = x, y, worst, cost


@njit(cache=True, error_model="numpy", inline="always")
def solve_qp_2d(
    u0x: float, u0y: float, a: FloatArray, b: FloatArray, m: int
) -> tuple[float, float, bool]:
    """(u_x, u_y, feasible): the point of {a_k·u ≤ b_k, k < m} nearest to u0 (rows of a unit).

    When the constraints have no common point, the candidate (a projection, a vertex or the
    origin) with the least worst violation is returned and feasible is False.
    """
    if m == 0 or _max_violation(u0x, u0y, a, b, m) <= _FEASIBLE_TOL:
        return u0x, u0y, True
    state = np.array([0.0, 0.0, math.inf, 0.0, 0.0, math.inf, math.inf])
    _consider(0.0, 0.0, u0x, u0y, a, b, m, state)
    for k in range(m):
        excess = a[k, 0] * u0x + a[k, 1] * u0y - b[k]
        if excess > 0.0:  # only a line u0 is on the wrong side of can be where it stops
            _consider(u0x - excess * a[k, 0], u0y - excess * a[k, 1], u0x, u0y, a, b, m, state)
    for k in range(m):
        for j in range(k + 1, m):
            det = a[k, 0] * a[j, 1] - a[k, 1] * a[j, 0]
            if abs(det) >= 1e-12:  # parallel lines meet nowhere (or everywhere)
                _consider(
                    (b[k] * a[j, 1] - a[k, 1] * b[j]) / det,
                    (a[k, 0] * b[j] - b[k] * a[j, 0]) / det,
                    u0x,
                    u0y,
                    a,
                    b,
                    m,
                    state,
                )
    if state[_BCOST] < math.inf:
        return state[_BX], state[_BY], True
    return state[_LX], state[_LY], False


@njit(cache=True, error_model="numpy", inline="always")
def _inside_polygon(px: float, py: float, edges: FloatArray) -> bool:
    """Even-odd rule along +east, as onboard.arena.point_in_polygon (edges: (E, 4) x0 y0 x1 y1)."""
    inside = False
    for e in range(edges.shape[0]):
        x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
        if (x0 > px) != (x1 > px):
            y_cross = y0 + (px - x0) * (y1 - y0) / (x1 - x0)
            if py < y_cross:
                inside = not inside
    return inside


@njit(cache=True, error_model="numpy", inline="always")
def _nearest_on_edge(px: float, py: float, edges: FloatArray, e: int) -> tuple[float, float]:
    x0, y0, x1, y1 = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
    dx, dy = x1 - x0, y1 - y0
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else ((px - x0) * dx + (py - y0) * dy) / length2
    t = min(1.0, max(0.0, t))
    return x0 + t * dx, y0 + t * dy


@njit(cache=True, error_model="numpy", inline="always")
def _keep(  # noqa: PLR0917
    a: FloatArray,
    b: FloatArray,
    kind: NDArray[np.int64],
    m: int,
    ax: float,
    ay: float,
    bk: float,
    which: int,
) -> int:
    """Add a constraint, keeping the MAX_CONSTRAINTS with the smallest b (the most binding)."""
    if m < MAX_CONSTRAINTS:
        a[m, 0], a[m, 1], b[m], kind[m] = ax, ay, bk, which
        return m + 1
    loosest = 0
    for k in range(1, m):
        if b[k] > b[loosest]:
            loosest = k
    if bk < b[loosest]:
        a[loosest, 0], a[loosest, 1], b[loosest], kind[loosest] = ax, ay, bk, which
    return m


@njit(cache=True, error_model="numpy")
def bands_apart(low_i: float, high_i: float, low_j: float, high_j: float) -> bool:
    """Whether two altitude bands [low, high] are known not to overlap (one robot is wholly
    above the other). A NaN (unknown band) makes both comparisons false: overlapping, which
    keeps the separation; touching bands overlap too."""
    return high_i < low_j or high_j < low_i


@njit(cache=True, error_model="numpy", inline="always")
def _separation_constraints(  # noqa: PLR0917
    offsets: FloatArray,
    others_v: FloatArray,
    valid: BoolArray,
    i: int,
    min_separation_m: float,
    rate: float,
    bound: float,
    a: FloatArray,
    b: FloatArray,
    kind: NDArray[np.int64],
    vx: float,
    vy: float,
    response_time_s: float,
    too_close_m: float,
    band: FloatArray,
    others_band: FloatArray,
) -> tuple[int, int, float]:
    """One constraint per neighbour j (docs/safety.md, separation):

        h_ij = |r_ij| − d − T max(0, r̂_ij·(v_i − v_j))      (T: the response time)
        r̂_ij·u_i ≤ r̂_ij·(v_i + v_j)/2 + (γ/2) h_ij           (v_j known: reciprocal)
        r̂_ij·u_i ≤ (γ/2) h_ij                                 (v_j unknown: j assumed still)

    A neighbour whose altitude band (others_band[i, k]) does not overlap this robot's
    (band[i]) passes over or under it: no constraint, not too close, not the nearest.
    A neighbour nearer than too_close_m (the hard limit; the separation kept is larger by a
    buffer) is flagged TOO_CLOSE. Returns (constraints kept, flags, nearest distance)."""
    m, flags, nearest = 0, 0, math.inf
    own_known = math.isfinite(vx) and math.isfinite(vy)
    for k in range(offsets.shape[1]):
        if not valid[i, k]:
            continue
        if bands_apart(band[i, 0], band[i, 1], others_band[i, k, 0], others_band[i, k, 1]):
            continue
        ox, oy = offsets[i, k, 0], offsets[i, k, 1]
        dist = math.hypot(ox, oy)
        if not math.isfinite(dist):
            continue
        nearest = min(nearest, dist)
        if math.isnan(min_separation_m):
            continue
        if dist < too_close_m:
            flags |= TOO_CLOSE
        if dist < _COINCIDENT_M:
            continue
        rx, ry = ox / dist, oy / dist
        wx, wy = others_v[i, k, 0], others_v[i, k, 1]
        known = own_known and math.isfinite(wx) and math.isfinite(wy)
        own_closing = rx * vx + ry * vy if own_known else 0.0
        closing = own_closing - (rx * wx + ry * wy) if known else own_closing
        h = dist - min_separation_m - response_time_s * max(0.0, closing)
        shared = 0.5 * (own_closing + rx * wx + ry * wy) if known else 0.0
        bk = shared + 0.5 * rate * h
        if bk < bound:  # else it cannot bind at this speed
            m = _keep(a, b, kind, m, rx, ry, bk, SEPARATION_ACTIVE)
    return m, flags, nearest


@njit(cache=True, error_model="numpy", inline="always")
def _fence_constraints(  # noqa: PLR0917
    px: float,
    py: float,
    edges: FloatArray,
    margin_m: float,
    rate: float,
    bound: float,
    a: FloatArray,
    b: FloatArray,
    kind: NDArray[np.int64],
    m: int,
    drift_x: float,
    drift_y: float,
) -> tuple[int, float, float, float]:
    """h_e = |c_e − r| − margin − T max(0, ĉ_e·v) for each edge e (c_e its point nearest to
    r): ĉ_e·u ≤ γ h_e.

    Returns (constraints kept, signed clearance: negative outside, nearest fence point)."""
    inside = _inside_polygon(px, py, edges)
    clearance, near_x, near_y = math.inf, px, py
    for e in range(edges.shape[0]):
        cx, cy = _nearest_on_edge(px, py, edges, e)
        dist = math.hypot(cx - px, cy - py)
        if dist < clearance:
            clearance, near_x, near_y = dist, cx, cy
        if not inside or dist < _COINCIDENT_M:
            continue
        nx, ny = (cx - px) / dist, (cy - py) / dist
        bk = rate * (dist - margin_m - max(0.0, nx * drift_x + ny * drift_y))
        if bk < bound:
            m = _keep(a, b, kind, m, nx, ny, bk, FENCE_ACTIVE)
    return m, clearance if inside else -clearance, near_x, near_y


@njit(cache=True, error_model="numpy")
def safe_velocity_of(  # noqa: PLR0917
    u0x: float,
    u0y: float,
    px: float,
    py: float,
    vx: float,
    vy: float,
    offsets: FloatArray,
    others_v: FloatArray,
    valid: BoolArray,
    i: int,
    edges: FloatArray,
    min_separation_m: float,
    fence_margin_m: float,
    barrier_rate_hz: float,
    speed_bound_mps: float,
    breach_action: int,
    return_speed_mps: float,
    response_time_s: float,
    too_close_m: float,
    band: FloatArray,
    others_band: FloatArray,
) -> tuple[float, float, int, float, float]:
    """(u_x, u_y, flags, nearest neighbour [m], fence clearance [m]) for agent i.

    (vx, vy): the robot's measured velocity (NaN: unknown); offsets[i]: (K, 2) neighbour
    offsets r_j − r_i, others_v[i]: (K, 2) their velocities (NaN: unknown), valid[i] the
    real slots; band[i]: the robot's altitude band [low, high], others_band[i]: (K, 2) the
    neighbours' (NaN: unknown, kept apart as if overlapping); edges: (E, 4) fence edges
    (none: no fence); min_separation_m NaN: no separation constraint; speed_bound_mps: the
    fastest the agent may go (a constraint that cannot bind below it is left out);
    response_time_s: the vehicle's velocity time constant
    T (each barrier is shortened by what the robot still coasts towards it, T times its
    closing speed). Distances are inf where there is nothing to measure.
    """
    a, b, kind = _scratch()
    return _safe_velocity(
        u0x,
        u0y,
        px,
        py,
        vx,
        vy,
        offsets,
        others_v,
        valid,
        i,
        edges,
        min_separation_m,
        fence_margin_m,
        barrier_rate_hz,
        speed_bound_mps,
        breach_action,
        return_speed_mps,
        response_time_s,
        too_close_m,
        band,
        others_band,
        a,
        b,
        kind,
    )


@njit(cache=True, error_model="numpy")
def _scratch() -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """The constraint rows (a, b, kind) of one solve; reused across agents of a step, since
    an allocation costs more than a fence-only solve."""
    return (
        np.empty((MAX_CONSTRAINTS, 2)),
        np.empty(MAX_CONSTRAINTS),
        np.empty(MAX_CONSTRAINTS, dtype=np.int64),
    )


@njit(cache=True, error_model="numpy", inline="always")
def _safe_velocity(  # noqa: PLR0917
    u0x: float,
    u0y: float,
    px: float,
    py: float,
    vx: float,
    vy: float,
    offsets: FloatArray,
    others_v: FloatArray,
    valid: BoolArray,
    i: int,
    edges: FloatArray,
    min_separation_m: float,
    fence_margin_m: float,
    barrier_rate_hz: float,
    speed_bound_mps: float,
    breach_action: int,
    return_speed_mps: float,
    response_time_s: float,
    too_close_m: float,
    band: FloatArray,
    others_band: FloatArray,
    a: FloatArray,
    b: FloatArray,
    kind: NDArray[np.int64],
) -> tuple[float, float, int, float, float]:
    """safe_velocity_of with the scratch rows given (overwritten)."""
    drift_x, drift_y = response_time_s * vx, response_time_s * vy
    if not (math.isfinite(drift_x) and math.isfinite(drift_y)):
        drift_x = drift_y = 0.0  # no usable velocity: the fence as for an integrator
    m, flags, nearest = _separation_constraints(
        offsets,
        others_v,
        valid,
        i,
        min_separation_m,
        barrier_rate_hz,
        speed_bound_mps,
        a,
        b,
        kind,
        vx,
        vy,
        response_time_s,
        too_close_m,
        band,
        others_band,
    )
    clearance = math.inf
    if edges.shape[0] > 0:
        m, clearance, near_x, near_y = _fence_constraints(
            px,
            py,
            edges,
            fence_margin_m,
            barrier_rate_hz,
            speed_bound_mps,
            a,
            b,
            kind,
            m,
            drift_x,
            drift_y,
        )
        if clearance < 0.0:  # outside the fence: the breach action, not the strategy
            flags |= FENCE_BREACH
            if breach_action == BREACH_RETURN and -clearance >= _COINCIDENT_M:
                scale = return_speed_mps / -clearance
                return (near_x - px) * scale, (near_y - py) * scale, flags, nearest, clearance
            return 0.0, 0.0, flags, nearest, clearance
    ux, uy, feasible = solve_qp_2d(u0x, u0y, a, b, m)
    if not feasible:
        flags |= INFEASIBLE
    if ux != u0x or uy != u0y:
        for k in range(m):
            if a[k, 0] * ux + a[k, 1] * uy >= b[k] - 1e-9:
                flags |= kind[k]  # this constraint is tight: it shaped the setpoint
    speed = math.hypot(ux, uy)
    if speed > speed_bound_mps:
        ux, uy = ux * speed_bound_mps / speed, uy * speed_bound_mps / speed
    return ux, uy, flags, nearest, clearance


@njit(cache=True, error_model="numpy")
def safe_velocity_each(  # noqa: PLR0917
    u_nominal: FloatArray,
    positions_m: FloatArray,
    velocities_mps: FloatArray,
    offsets: FloatArray,
    others_v: FloatArray,
    valid: BoolArray,
    edges: FloatArray,
    min_separation_m: float,
    fence_margin_m: float,
    barrier_rate_hz: float,
    max_speed_mps: float,
    breach_action: int,
    return_speed_mps: float,
    response_time_s: float,
    too_close_m: float,
    bands: FloatArray,
    others_bands: FloatArray,
) -> tuple[FloatArray, NDArray[np.uint8], FloatArray, FloatArray]:
    """safe_velocity_of for every agent: (N, 2) setpoints, (N,) flags, nearest, clearance.

    bands: (N, 2) each agent's altitude band, others_bands: (N, K, 2) its neighbours' (NaN:
    unknown).

    max_speed_mps NaN: no speed limit of its own; then each agent's bound is its nominal
    speed (with 0 feasible the filter never speeds an agent up, see docs/safety.md).
    """
    count = u_nominal.shape[0]
    out = np.empty((count, 2))
    flags = np.zeros(count, dtype=np.uint8)
    nearest = np.empty(count)
    clearance = np.empty(count)
    a, b, kind = _scratch()
    for i in range(count):
        u0x, u0y = u_nominal[i, 0], u_nominal[i, 1]
        bound = math.hypot(u0x, u0y)
        if not math.isnan(max_speed_mps):
            bound = max(bound, max_speed_mps)
        ux, uy, f, near, clear = _safe_velocity(
            u0x,
            u0y,
            positions_m[i, 0],
            positions_m[i, 1],
            velocities_mps[i, 0],
            velocities_mps[i, 1],
            offsets,
            others_v,
            valid,
            i,
            edges,
            min_separation_m,
            fence_margin_m,
            barrier_rate_hz,
            bound,
            breach_action,
            return_speed_mps,
            response_time_s,
            too_close_m,
            bands,
            others_bands,
            a,
            b,
            kind,
        )
        out[i, 0], out[i, 1], flags[i], nearest[i], clearance[i] = ux, uy, f, near, clear
    return out, flags, nearest, clearance


@njit(cache=True, error_model="numpy")
def near_offsets(
    positions_m: FloatArray, range_m: float, capacity: int
) -> tuple[FloatArray, BoolArray, NDArray[np.int64]]:
    """Each agent's nearest others within range_m, at most ``capacity``: (N, capacity, 2)
    offsets r_j − r_i, (N, capacity) valid slots and (N, capacity) their indices j, nearest
    first (the simulator's stand-in for every pose an agent tracks, whatever its graph)."""
    count = positions_m.shape[0]
    offsets = np.zeros((count, capacity, 2))
    valid = np.zeros((count, capacity), dtype=np.bool_)
    ids = np.zeros((count, capacity), dtype=np.int64)
    dist2 = np.empty(capacity)
    limit2 = range_m * range_m
    for i in range(count):
        kept = 0
        for j in range(count):
            if j == i:
                continue
            ox = positions_m[j, 0] - positions_m[i, 0]
            oy = positions_m[j, 1] - positions_m[i, 1]
            d2 = ox * ox + oy * oy
            if not d2 <= limit2:
                continue
            if kept == capacity and d2 >= dist2[kept - 1]:
                continue
            slot = kept if kept < capacity else capacity - 1
            while slot > 0 and dist2[slot - 1] > d2:  # insertion: nearest first
                dist2[slot], ids[i, slot] = dist2[slot - 1], ids[i, slot - 1]
                offsets[i, slot, 0], offsets[i, slot, 1] = (
                    offsets[i, slot - 1, 0],
                    offsets[i, slot - 1, 1],
                )
                slot -= 1
            dist2[slot], offsets[i, slot, 0], offsets[i, slot, 1] = d2, ox, oy
            ids[i, slot] = j
            kept = min(kept + 1, capacity)
        for k in range(kept):
            valid[i, k] = True
    return offsets, valid, ids
