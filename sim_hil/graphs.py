"""Sensing graphs: which agents each agent sees (its neighbour set N_i).

A graph gives, for the current positions, a padded neighbour table: ``index`` (N, K) of
neighbour ids and ``valid`` (N, K) saying which slots are real. That is the shape the core
takes (offsets r_j − r_i per slot). Static graphs (complete, line, ring, an edge list) build
the table once; dynamic ones (k nearest, within a range) rebuild it every step from the
positions, as the paper's dynamic graph does ("the 3 closest agents at each instant").

The k-nearest graph is directed, as in the paper: i choosing j does not make j choose i.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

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
    index: NDArray[np.intp]  # (N, K) neighbour ids; padding slots hold the agent's own id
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
    """Each agent's k closest other agents, recomputed from positions (a k-d tree)."""

    def __init__(self, count: int, k: int) -> None:
        if not 1 <= k < count:
            raise ValueError(f"k = {k} nearest needs 1 <= k < {count} agents")
        self.k = k
        self._rows = np.arange(count)[:, None]
        self._valid = np.ones((count, k), dtype=bool)

    def neighbours(self, positions_m: FloatArray) -> NeighbourTable:
        _, idx = cKDTree(positions_m).query(positions_m, k=self.k + 1)
        keep = idx != self._rows
        # Coincident agents can push an agent's own id out of its k+1 nearest: drop the farthest.
        keep[keep.all(axis=1), -1] = False
        return NeighbourTable(idx[keep].reshape(-1, self.k), self._valid)


class RangeLimited:
    """Every other agent within radius_m."""

    def __init__(self, count: int, radius_m: float) -> None:
        self.radius_sq = radius_m**2
        others = [[j for j in range(count) if j != i] for i in range(count)]
        self._index = table_from_lists(others).index if count > 1 else np.zeros((1, 1), np.intp)
        self._real = count > 1

    def neighbours(self, positions_m: FloatArray) -> NeighbourTable:
        d = positions_m[self._index] - positions_m[:, None, :]
        within = np.einsum("nki,nki->nk", d, d) <= self.radius_sq
        return NeighbourTable(self._index, within & self._real)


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
