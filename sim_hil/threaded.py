"""The lockstep simulator's per-agent work on every core, for swarms of hundreds.

A lockstep step runs the same per-agent loops for every agent: the k-nearest search, the
sensed offsets, the core tick (onboard.core.per_agent.tick_each) and the safety filter
(onboard.safety.compiled.safe_velocity_each). For a swarm of THREADED_MIN_AGENTS or more,
``use_threads`` gives the simulation threaded versions of these loops:
- the agents are cut into one contiguous block per numba thread (``prange``);
- each block runs the serial loop itself on its own rows.

Each agent's arithmetic is the serial loop's, compiled the same way (IEEE, no fastmath), and
its results land in its own rows. So a run is bit-identical for any number of threads, and
the robots' path (one agent, the serial loops) is untouched. The random draws stay serial,
in their fixed order.

- **Threads.** numba's knob sets the count: NUMBA_NUM_THREADS (default: one per core), so
  ``NUMBA_NUM_THREADS=1`` runs a large swarm on one thread.
- **Small swarms.** A smaller swarm keeps the serial loops. Their kernels take a few
  microseconds, too little for a thread to gain, and a thread that waits for a busy core
  holds up the whole step.
- **Compiling.** The threaded kernels compile on first use, for about 15 s, so they are
  their own unit of ``swarm warmup`` ("threaded"), compiled when a large swarm is run or on
  request, never on a small swarm's first run.
- **The cache.** numba checks a cached function against its own source file only: one that
  calls another file's compiled code would keep that code's old version after the file is
  edited (numba issue 6845). So the kernels are closures over a digest of the files whose
  loops they call; numba keys a cached closure on its cells, and an edit there compiles
  them afresh.
"""

from __future__ import annotations

import hashlib
from functools import partial
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from onboard.core import per_agent
from onboard.safety import compiled
from sim_hil import graphs, sensing

if TYPE_CHECKING:
    from sim_hil.lockstep import LockstepSimulation

FloatArray = NDArray[np.float64]

THREADED_MIN_AGENTS = 256


def block_count(count: int) -> int:
    """Blocks to cut ``count`` agents into: one per numba thread, or one for a small swarm."""
    return 1 if count < THREADED_MIN_AGENTS else max(1, numba.get_num_threads())


def use_threads(sim: LockstepSimulation, blocks: int | None = None) -> bool:
    """Give a large swarm's simulation the threaded loops; False (nothing changed) for a
    small swarm or a single thread. ``blocks``: this many whatever the swarm (tests, warm-up)."""
    blocks = block_count(sim.count) if blocks is None else blocks
    if blocks == 1:
        return False
    sim.core.tick_kernel = partial(_tick_blocks, blocks=blocks)
    for safety in [sim.safety, *(group for group, _ in sim.safety_groups)]:
        if safety is not None:
            safety.velocity_kernel = partial(_safe_blocks, blocks=blocks)
    if isinstance(sim.graph, graphs.NearestNeighbours):
        sim.graph.search = partial(_k_nearest_blocks, blocks=blocks)
    sim.sensing.offset_kernel = _sense_offsets
    return True


def _source_digest(*modules: ModuleType) -> str:
    """sha256 over the source files of ``modules``: the kernels' cache key (module doc)."""
    digest = hashlib.sha256()
    for module in modules:
        assert module.__file__ is not None
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()


def _kernels(digest: str) -> tuple[Any, Any, Any, Any]:
    """The threaded core tick, safety filter, k-nearest search and sensed offsets, keyed on
    ``digest``."""

    @njit(cache=True, parallel=True, error_model="numpy")
    def tick_blocks(  # noqa: PLR0917
        reading: FloatArray,
        offsets_m: FloatArray,
        valid: NDArray[np.bool_],
        q_hat: FloatArray,
        first_step: bool,
        unit_heading: FloatArray,
        state: per_agent.FilterState,
        filter_const: per_agent.FilterConstants,
        const: per_agent.TickConstants,
        blocks: int,
    ) -> per_agent.TickArrays:
        """per_agent.tick_each over each block of agents, into one set of arrays."""
        _ = digest  # in the closure: the cache key
        x, p, initialized, since_sample_s, rejections = state
        agents = valid.shape[0]
        setpoint, q_new, n_new = np.empty((agents, 2)), np.empty((agents, 2)), np.empty((agents, 2))
        z_measured, z_estimate = np.empty(agents), np.empty(agents)
        lambda_q, lambda_n = np.empty(agents), np.empty(agents)
        neighbours = np.empty(agents, dtype=np.int64)
        flags = np.empty(agents, dtype=np.uint8)
        for b in prange(blocks):
            lo, hi = b * agents // blocks, (b + 1) * agents // blocks
            # A (0, 2) stand-in (no heading, no previous q̂) stays empty when sliced.
            part = per_agent.tick_each(
                reading[lo:hi],
                offsets_m[lo:hi],
                valid[lo:hi],
                q_hat[lo:hi],
                first_step,
                unit_heading[lo:hi],
                (x[lo:hi], p[lo:hi], initialized[lo:hi], since_sample_s[lo:hi], rejections[lo:hi]),
                filter_const,
                const,
            )
            setpoint[lo:hi], z_measured[lo:hi], z_estimate[lo:hi] = part[0], part[1], part[2]
            q_new[lo:hi], n_new[lo:hi] = part[3], part[4]
            lambda_q[lo:hi], lambda_n[lo:hi] = part[5], part[6]
            neighbours[lo:hi], flags[lo:hi] = part[7], part[8]
        return setpoint, z_measured, z_estimate, q_new, n_new, lambda_q, lambda_n, neighbours, flags

    @njit(cache=True, parallel=True, error_model="numpy")
    def safe_blocks(  # noqa: PLR0917
        u_nominal: FloatArray,
        positions_m: FloatArray,
        velocities_mps: FloatArray,
        offsets: FloatArray,
        others_v: FloatArray,
        valid: NDArray[np.bool_],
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
        blocks: int,
    ) -> tuple[FloatArray, NDArray[np.uint8], FloatArray, FloatArray]:
        """compiled.safe_velocity_each over each block of agents, into one set of arrays."""
        _ = digest  # in the closure: the cache key
        count = u_nominal.shape[0]
        out = np.empty((count, 2))
        flags = np.empty(count, dtype=np.uint8)
        nearest, clearance = np.empty(count), np.empty(count)
        for b in prange(blocks):
            lo, hi = b * count // blocks, (b + 1) * count // blocks
            part = compiled.safe_velocity_each(
                u_nominal[lo:hi],
                positions_m[lo:hi],
                velocities_mps[lo:hi],
                offsets[lo:hi],
                others_v[lo:hi],
                valid[lo:hi],
                edges,
                min_separation_m,
                fence_margin_m,
                barrier_rate_hz,
                max_speed_mps,
                breach_action,
                return_speed_mps,
                response_time_s,
                too_close_m,
                bands[lo:hi],
                others_bands[lo:hi],
            )
            out[lo:hi], flags[lo:hi], nearest[lo:hi], clearance[lo:hi] = part
        return out, flags, nearest, clearance

    @njit(cache=True, parallel=True, error_model="numpy")
    def k_nearest_blocks(
        positions_m: FloatArray, index: NDArray[np.intp], guess: NDArray[np.intp], blocks: int
    ) -> bool:
        """graphs._k_nearest_each_agent with its rows cut into blocks."""
        _ = digest  # in the closure: the cache key
        if not graphs._all_finite(positions_m):
            return False
        count = positions_m.shape[0]
        for b in prange(blocks):
            lo, hi = b * count // blocks, (b + 1) * count // blocks
            graphs._k_nearest_of(positions_m, index, guess, lo, hi)
        return True

    @njit(cache=True, parallel=True, error_model="numpy")
    def sense_offsets(
        positions_m: FloatArray, index: NDArray[np.intp], noise: FloatArray, sigma_m: float
    ) -> FloatArray:
        """sensing._sense_each_offset with its agents spread over the threads."""
        _ = digest  # in the closure: the cache key
        offsets = np.empty((index.shape[0], index.shape[1], 2))
        for i in prange(index.shape[0]):
            sensing.sense_offsets_of(positions_m, index, noise, sigma_m, offsets, i)
        return offsets

    return tick_blocks, safe_blocks, k_nearest_blocks, sense_offsets


_tick_blocks, _safe_blocks, _k_nearest_blocks, _sense_offsets = _kernels(
    _source_digest(per_agent, compiled, graphs, sensing)
)
