"""Sensing graphs: which agents each agent sees (its neighbour set N_i).

A graph gives, for the current positions, a padded neighbour table: ``index`` (N, K) of
neighbour ids and ``valid`` (N, K) saying which slots are real. That is the shape the core
takes (offsets r_j − r_i per slot). Static graphs (complete, line, ring, an edge list) build
the table once; dynamic ones (k nearest, within a range) rebuild it every step from the
positions, as the paper's dynamic graph does ("the 3 closest agents at each instant").

The k-nearest graph is directed, as in the paper: i choosing j does not make j choose i.
It is exact: each agent gets its k closest other agents, nearest first, ties between equal
distances going to the lower agent id (so a run never depends on search order). The search
is a compiled uniform-grid (cell list) search, about O(N k) per step, two to three times
faster here than building and querying scipy's cKDTree every step (which, at N = 100 and
1000, cost more than the rest of the simulator step).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from sim_hil.scenario import (
    CompleteGraph,
    EdgeListGraph,
    GraphConfig,
    LineGraph,
    NearestGraph,
    RangeGraph,
    RingGraph,
)

FloatArray = NDArray[np.float64]


class NeighbourTable(NamedTuple):
    # Not ``index``: a NamedTuple field must not shadow tuple.index.
    ids: NDArray[np.intp]  # (N, K) neighbour ids; padding slots hold the agent's own id
    valid: NDArray[np.bool_]  # (N, K)


class SensingGraph(Protocol):
    def neighbours(self, positions_m: FloatArray) -> NeighbourTable: ...


def table_from_lists(lists: list[list[int]]) -> NeighbourTable:
    """Pad per-agent neighbour lists into a table; padding points at the agent itself."""
    count = len(lists)
    width = max(1, max((len(n) for n in lists), default=0))
    index = np.repeat(np.arange(count)[:, None], width, axis=1)
    valid = np.zeros((count, width), dtype=bool)
    for i, ids in enumerate(lists):
        index[i, : len(ids)] = ids
        valid[i, : len(ids)] = True
    return NeighbourTable(index, valid)


class StaticGraph:
    def __init__(self, lists: list[list[int]]) -> None:
        self._table = table_from_lists(lists)

    def neighbours(self, positions_m: FloatArray) -> NeighbourTable:
        return self._table


class NearestNeighbours:
    """Each agent's k closest other agents, recomputed from positions (see the module doc)."""

    def __init__(self, count: int, k: int) -> None:
        if not 1 <= k < count:
            raise ValueError(f"k = {k} nearest needs 1 <= k < {count} agents")
        self.k = k
        self._valid = np.ones((count, k), dtype=bool)
        # Last step's answer, the search's first guess (see _k_nearest_each_agent).
        self._previous = np.empty((0, k), dtype=np.intp)
        # (positions, index, guess) -> finite: one thread, or threaded (sim_hil.threaded).
        self.search: Callable[[FloatArray, NDArray[np.intp], NDArray[np.intp]], bool] = (
            _k_nearest_each_agent
        )

    def neighbours(self, positions_m: FloatArray) -> NeighbourTable:
        positions_m = np.asarray(positions_m, dtype=np.float64)
        index = np.empty((len(positions_m), self.k), dtype=np.intp)
        if not self.search(positions_m, index, self._previous):
            raise ValueError("k-nearest graph: agent positions must be finite")
        self._previous = index
        return NeighbourTable(index, self._valid)


# Grid cells are sized for about this many agents each: fewer means more empty cells to
# visit, more means more distances to compute.
_AGENTS_PER_CELL = 2.0


@njit(cache=True, error_model="numpy")
def _k_nearest_each_agent(
    positions_m: FloatArray, index: NDArray[np.intp], guess: NDArray[np.intp]
) -> bool:
    """Fill index (N, k): row i the k agents closest to agent i, nearest first, ties to the
    lower id. False, index unfilled, if a position is not finite.

    guess: (N, k) k distinct other agents per row to start from (last step's answer), or
    (0, k) for none (see _k_nearest_of)."""
    if not _all_finite(positions_m):
        return False
    _k_nearest_of(positions_m, index, guess, 0, positions_m.shape[0])
    return True


@njit(cache=True, error_model="numpy")
def _all_finite(positions_m: FloatArray) -> bool:
    for i in range(positions_m.shape[0]):
        if not (math.isfinite(positions_m[i, 0]) and math.isfinite(positions_m[i, 1])):
            return False
    return True


@njit(cache=True, error_model="numpy")
def _k_nearest_of(  # noqa: PLR0912
    positions_m: FloatArray,
    index: NDArray[np.intp],
    guess: NDArray[np.intp],
    first: int,
    end: int,
) -> None:
    """Rows first..end-1 of the k-nearest table (finite positions).

    The agents are binned into a grid here, by every caller alike (a threaded one bins once
    per block: the same grid, since it depends on the positions alone).

    Neighbours change little from step to step, so the guess makes the k-th distance nearly
    final from the start and most candidates fail one comparison; the answer does not depend
    on it. Then, for each agent, the grid's cells are visited in square rings around its own
    cell, until every cell not yet visited is farther away than the k-th closest agent
    found, or none is left. The scan over candidates is kept whole on purpose: split into
    helpers called per candidate, it ran at half the speed. Each row depends on the
    positions alone, so rows computed apart (sim_hil.threaded) are the same rows.
    """
    count, k = index.shape
    x, y = positions_m[:, 0], positions_m[:, 1]
    grid = _bin_agents(x, y)
    x_min, y_min, cell, nx, ny = grid.x_min, grid.y_min, grid.cell, grid.nx, grid.ny
    start, members, cell_x, cell_y = grid.start, grid.members, grid.cell_x, grid.cell_y
    # Rounding in the binning is far below this, so the stopping test stays exact.
    slack = 1e-6 * cell + 1e-15 * max(abs(x_min), abs(y_min), abs(x.max()), abs(y.max()))
    best_sq = np.empty(k)  # the sorted list so far: best_j[s] at squared distance best_sq[s]
    best_j = np.empty(k, dtype=np.intp)
    for i in range(first, end):
        cx, cy = cell_x[i], cell_y[i]
        found, ring = 0, 0
        if guess.shape[0] == count:
            for j in guess[i]:
                dx, dy = x[j] - x[i], y[j] - y[i]
                found = _insert(best_sq, best_j, found, dx * dx + dy * dy, j)
        while True:
            for gy in range(max(cy - ring, 0), min(cy + ring, ny - 1) + 1):
                for gx in range(max(cx - ring, 0), min(cx + ring, nx - 1) + 1):
                    if max(abs(gx - cx), abs(gy - cy)) < ring:
                        continue  # inside the square: visited in an earlier ring
                    c = gy * nx + gx
                    for m in range(start[c], start[c + 1]):
                        j = members[m]
                        dx, dy = x[j] - x[i], y[j] - y[i]
                        d_sq = dx * dx + dy * dy
                        if j == i or (
                            found == k and not _precedes(d_sq, j, best_sq[k - 1], best_j[k - 1])
                        ):
                            continue  # once the list is full, most candidates stop here
                        listed = False  # already there from the guess?
                        for s in range(found):
                            listed |= best_j[s] == j
                        if not listed:
                            found = _insert(best_sq, best_j, found, d_sq, j)
            # Distance from agent i to the nearest cell outside the visited square.
            margin = math.inf
            if cx - ring > 0:
                margin = min(margin, x[i] - (x_min + (cx - ring) * cell))
            if cx + ring < nx - 1:
                margin = min(margin, x_min + (cx + ring + 1) * cell - x[i])
            if cy - ring > 0:
                margin = min(margin, y[i] - (y_min + (cy - ring) * cell))
            if cy + ring < ny - 1:
                margin = min(margin, y_min + (cy + ring + 1) * cell - y[i])
            if margin == math.inf:
                break  # every cell visited
            margin -= slack
            if found == k and margin > 0.0 and best_sq[k - 1] < margin * margin:
                break
            ring += 1
        index[i, :] = best_j


@njit(cache=True, error_model="numpy")
def _insert(best_sq: FloatArray, best_j: NDArray[np.intp], found: int, d_sq: float, j: int) -> int:
    """Insert (d_sq, j) into the sorted list of ``found`` entries; when it is full, the
    farthest drops out. Returns the new number of entries."""
    k = best_sq.shape[0]
    slot = found if found < k else k - 1
    while slot > 0 and _precedes(d_sq, j, best_sq[slot - 1], best_j[slot - 1]):
        best_sq[slot], best_j[slot] = best_sq[slot - 1], best_j[slot - 1]
        slot -= 1
    best_sq[slot], best_j[slot] = d_sq, j
    return min(found + 1, k)


@njit(cache=True, error_model="numpy")
def _precedes(d_sq: float, j: int, other_d_sq: float, other_j: int) -> bool:
    """The order of the neighbour list: nearer first, and the lower id on a tie."""
    return d_sq < other_d_sq or (d_sq == other_d_sq and j < other_j)


class _Grid(NamedTuple):
    """Agents binned into square cells of side ``cell``: cell (cx, cy), numbered
    c = cy·nx + cx, spans (x_min, y_min) + [cx, cx + 1)·cell × [cy, cy + 1)·cell and holds
    the agents members[start[c]:start[c + 1]]; cell_x, cell_y are each agent's cell."""

    x_min: float
    y_min: float
    cell: float
    nx: int
    ny: int
    cell_x: NDArray[np.intp]
    cell_y: NDArray[np.intp]
    start: NDArray[np.intp]
    members: NDArray[np.intp]


@njit(cache=True, error_model="numpy")
def _bin_agents(x: FloatArray, y: FloatArray, min_cell: float = 0.0) -> _Grid:
    """A grid of about _AGENTS_PER_CELL agents per cell over the swarm's bounding box, with
    cells at least min_cell wide (a range search with cells as wide as its range needs to
    visit only the 3 x 3 cells around an agent's own)."""
    count = x.shape[0]
    x_min, x_max, y_min, y_max = x.min(), x.max(), y.min(), y.max()
    width, height = x_max - x_min, y_max - y_min
    cell = math.sqrt(width * height * _AGENTS_PER_CELL / count)
    # A swarm along a line has no area: then size the cells along its length.
    cell = max(cell, max(width, height) * _AGENTS_PER_CELL / count, min_cell)
    if cell == 0.0:  # every agent at one point
        cell = 1.0
    nx = min(int(width / cell) + 1, count)
    ny = min(int(height / cell) + 1, count)
    cell_x = np.empty(count, dtype=np.intp)
    cell_y = np.empty(count, dtype=np.intp)
    start = np.zeros(nx * ny + 1, dtype=np.intp)
    for i in range(count):
        cell_x[i] = min(int((x[i] - x_min) / cell), nx - 1)
        cell_y[i] = min(int((y[i] - y_min) / cell), ny - 1)
        start[cell_y[i] * nx + cell_x[i] + 1] += 1
    for c in range(nx * ny):  # counting sort: cumulative counts are the cells' starts
        start[c + 1] += start[c]
    members = np.empty(count, dtype=np.intp)
    filled = start[:-1].copy()
    for i in range(count):  # in id order, so each cell lists its agents by id
        c = cell_y[i] * nx + cell_x[i]
        members[filled[c]] = i
        filled[c] += 1
    return _Grid(x_min, y_min, cell, nx, ny, cell_x, cell_y, start, members)


@njit(cache=True, error_model="numpy")
def _within_range_each(
    positions_m: FloatArray, radius_m: float
) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Every other agent within radius_m of each agent, by id, padded with the agent's own
    id: (N, K) ids and valid, K the most any agent has (at least 1).

    A grid with cells at least radius_m wide, so only the 3 x 3 cells around an agent's own
    can hold a neighbour: O(N · agents per 9 cells), where testing every pair was O(N²) in
    time and memory. Distances are computed as r_j − r_i, squared and summed, exactly as the
    pairwise test did, so the neighbour sets are the same to the last bit."""
    count = positions_m.shape[0]
    x, y = positions_m[:, 0], positions_m[:, 1]
    limit_sq = radius_m * radius_m
    grid = _bin_agents(x, y, radius_m)
    nx, ny, start, members = grid.nx, grid.ny, grid.start, grid.members
    found = np.zeros(count, dtype=np.intp)
    ids = np.empty((0, 0), dtype=np.intp)
    for fill in range(2):  # count, then fill: the table's width is the largest count
        if fill:
            ids = np.empty((count, max(1, found.max())), dtype=np.intp)
            for i in range(count):
                ids[i, :] = i
            found[:] = 0
        for i in range(count):
            cx, cy = grid.cell_x[i], grid.cell_y[i]
            for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
                for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
                    c = gy * nx + gx
                    for m in range(start[c], start[c + 1]):
                        j = members[m]
                        dx, dy = x[j] - x[i], y[j] - y[i]
                        if j != i and dx * dx + dy * dy <= limit_sq:
                            if fill:
                                ids[i, found[i]] = j
                            found[i] += 1
    valid = np.zeros(ids.shape, dtype=np.bool_)
    for i in range(count):
        row = ids[i, : found[i]]
        row.sort()  # by id, as the pairwise table listed them: sums keep their order
        valid[i, : found[i]] = True
    return ids, valid


class RangeLimited:
    """Every other agent within radius_m (see _within_range_each)."""

    def __init__(self, count: int, radius_m: float) -> None:
        self.radius_m = float(radius_m)
        self.count = count

    def neighbours(self, positions_m: FloatArray) -> NeighbourTable:
        positions_m = np.ascontiguousarray(positions_m, dtype=np.float64)
        if not np.isfinite(positions_m).all():
            raise ValueError("range graph: agent positions must be finite")
        ids, valid = _within_range_each(positions_m, self.radius_m)
        return NeighbourTable(ids, valid)


@njit(cache=True, error_model="numpy")
def near_others(
    positions_m: FloatArray, range_m: float, capacity: int
) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.int64]]:
    """Each agent's nearest others within range_m, at most ``capacity``, nearest first and
    the lower id on a tie: (N, capacity, 2) offsets r_j − r_i, (N, capacity) valid slots and
    (N, capacity) ids. The same answer as onboard.safety.near_offsets (every pair tested),
    from a grid of cells at least range_m wide: what the lockstep simulator's safety filter
    is given, as the poses each robot tracks."""
    count = positions_m.shape[0]
    offsets = np.zeros((count, capacity, 2))
    valid = np.zeros((count, capacity), dtype=np.bool_)
    ids = np.zeros((count, capacity), dtype=np.int64)
    if count == 0 or capacity == 0:
        return offsets, valid, ids
    x, y = positions_m[:, 0], positions_m[:, 1]
    limit_sq = range_m * range_m
    grid = _bin_agents(x, y, range_m)
    nx, ny, start, members = grid.nx, grid.ny, grid.start, grid.members
    best_sq = np.empty(capacity)
    best_j = np.empty(capacity, dtype=np.intp)
    for i in range(count):
        cx, cy = grid.cell_x[i], grid.cell_y[i]
        found = 0
        for gy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
            for gx in range(max(cx - 1, 0), min(cx + 1, nx - 1) + 1):
                c = gy * nx + gx
                for m in range(start[c], start[c + 1]):
                    j = members[m]
                    dx, dy = x[j] - x[i], y[j] - y[i]
                    d_sq = dx * dx + dy * dy
                    if j == i or not d_sq <= limit_sq:
                        continue
                    if found == capacity and not _precedes(
                        d_sq, j, best_sq[capacity - 1], best_j[capacity - 1]
                    ):
                        continue
                    found = _insert(best_sq, best_j, found, d_sq, j)
        for s in range(found):
            j = best_j[s]
            offsets[i, s, 0], offsets[i, s, 1] = x[j] - x[i], y[j] - y[i]
            valid[i, s], ids[i, s] = True, j
    return offsets, valid, ids


def make_graph(config: GraphConfig, count: int) -> SensingGraph:
    """The sensing graph a scenario's ``graph:`` section describes, for ``count`` agents."""
    if isinstance(config, CompleteGraph):
        return StaticGraph([[j for j in range(count) if j != i] for i in range(count)])
    if isinstance(config, LineGraph):
        return StaticGraph([[j for j in (i - 1, i + 1) if 0 <= j < count] for i in range(count)])
    if isinstance(config, RingGraph):
        # Below 3 agents a ring is the complete graph.
        return StaticGraph([sorted({(i - 1) % count, (i + 1) % count} - {i}) for i in range(count)])
    if isinstance(config, EdgeListGraph):
        lists: list[set[int]] = [set() for _ in range(count)]
        for i, j in config.edges:
            lists[i].add(j)
            lists[j].add(i)
        return StaticGraph([sorted(s) for s in lists])
    if isinstance(config, NearestGraph):
        return NearestNeighbours(count, config.k)
    assert isinstance(config, RangeGraph)
    return RangeLimited(count, config.radius_m)
