"""The lockstep simulator: every agent runs the same core, all at once, one step at a time.

Each step, at t = k·dt:
  1. the sensing graph gives each agent its neighbours at the current positions;
  2. each agent senses its own reading and its neighbours' offsets (sim_hil.sensing);
  3. the core (onboard.core.ActivePerception, the code the robots run) returns setpoints,
     or, with controller.strategy naming a baseline, that baseline (sim_hil.baselines) does,
     from the same readings and offsets;
  4. the safety filter (onboard.safety, the robots' own) keeps them apart and inside the
     fence, from each agent's position and every other agent within reach (the poses a robot
     tracks, whatever its sensing graph) whose altitude band overlaps its own;
  5. the vehicle models move under those setpoints for dt.
Deterministic for a given scenario and seed: no clocks, one seeded Generator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from numpy.typing import NDArray

from onboard.core import ActivePerception, TickOutput
from onboard.safety import MAX_CONSTRAINTS, SafetyFilter, SafetyOutput
from sim_hil import threaded
from sim_hil.baselines import Baseline, BaselineOutput, make_baseline
from sim_hil.fields import ScalarField, make_field
from sim_hil.graphs import SensingGraph, make_graph, near_others
from sim_hil.metrics import MetricsAccumulator, MissionMetrics
from sim_hil.scenario import (
    BlimpVehicle,
    IntegratorVehicle,
    RandomPlacement,
    Scenario,
    UnicycleVehicle,
    VehicleConfig,
)
from sim_hil.sensing import SimulatedSensing
from sim_hil.vehicles import (
    BlimpVehicles,
    IntegratorVehicles,
    MixedVehicles,
    UnicycleVehicles,
    VehicleModel,
)

FloatArray = NDArray[np.float64]

TRAJECTORY_COLUMNS = ("t", "agent", "x", "y", "z", "qx", "qy", "nx", "ny", "ux", "uy")


def random_positions(placement: RandomPlacement, rng: np.random.Generator) -> FloatArray:
    """Uniform in a disc, by rejection so that agents keep min_separation_m apart.

    Sequential: each agent is drawn until it fits among those placed. A tight packing can
    leave no room for the last ones; then the placement starts over (up to 200 times), which
    keeps every draw that used to succeed the same. The placed agents are kept in a grid of
    cells min_separation_m wide, so a draw is tested against those nearby only (a swarm of
    10,000 took minutes when every draw was tested against every placed agent); the test and
    the draws are those of every pair, so a seed places the same swarm."""
    centre = np.asarray(placement.center_m, dtype=np.float64)
    separation = placement.min_separation_m
    for attempt in range(201):
        points: list[FloatArray] = []
        cells: dict[tuple[int, int], list[FloatArray]] = {}
        for _ in range(1000 * placement.count if attempt == 0 else 100 * placement.count):
            radius = placement.radius_m * math.sqrt(rng.random())
            angle = 2.0 * math.pi * rng.random()
            p = centre + radius * np.array([math.cos(angle), math.sin(angle)])
            if separation > 0.0:
                cx, cy = math.floor(p[0] / separation), math.floor(p[1] / separation)
                # Two rings of cells: a point farther out is more than one cell away in x or
                # y, beyond any rounding of the cell it was put in.
                near = (
                    q
                    for gx in range(cx - 2, cx + 3)
                    for gy in range(cy - 2, cy + 3)
                    for q in cells.get((gx, gy), ())
                )
                if not all(math.dist(p, q) >= separation for q in near):
                    continue
                cells.setdefault((cx, cy), []).append(p)
            points.append(p)
            if len(points) == placement.count:
                return np.array(points)
    raise ValueError(
        f"swarm.random: could not place {placement.count} agents {placement.min_separation_m} m "
        f"apart in a disc of radius {placement.radius_m} m"
    )


def initial_positions(scenario: Scenario, rng: np.random.Generator) -> FloatArray:
    if scenario.swarm.positions_m is not None:
        return np.array(scenario.swarm.positions_m, dtype=np.float64)
    assert scenario.swarm.random is not None
    return random_positions(scenario.swarm.random, rng)


def initial_yaw_rad(scenario: Scenario) -> float:
    if scenario.swarm.initial_yaw_rad is not None:
        return scenario.swarm.initial_yaw_rad
    hx, hy = scenario.swarm.initial_heading
    return math.atan2(hy, hx)


def make_vehicles(scenario: Scenario, positions_m: FloatArray) -> VehicleModel:
    """The scenario's vehicle model for every robot; with ``robots:`` giving some their own,
    one model per distinct vehicle config, each moving its robots (MixedVehicles)."""
    yaw = np.full(len(positions_m), initial_yaw_rad(scenario))
    if scenario.robots is None:
        return vehicle_model(scenario.vehicle, positions_m, yaw)
    groups: dict[VehicleConfig, list[int]] = {}
    for i in range(len(positions_m)):
        groups.setdefault(scenario.vehicle_of(i), []).append(i)
    if len(groups) == 1:
        return vehicle_model(next(iter(groups)), positions_m, yaw)
    return MixedVehicles(
        [
            (vehicle_model(config, positions_m[members], yaw[members]), np.array(members))
            for config, members in groups.items()
        ]
    )


def vehicle_model(v: VehicleConfig, positions_m: FloatArray, yaw: FloatArray) -> VehicleModel:
    """One model for robots at ``positions_m`` with yaw ``yaw``."""
    if isinstance(v, IntegratorVehicle):
        return IntegratorVehicles(positions_m, yaw)
    if isinstance(v, BlimpVehicle):
        return BlimpVehicles(positions_m, v.time_constant_s, v.max_speed_mps, v.max_accel_mps2, yaw)
    assert isinstance(v, UnicycleVehicle)
    return UnicycleVehicles(
        positions_m, yaw, v.projection_distance_m, v.max_speed_mps, v.max_turn_rate_rps
    )


# Beyond this distance from the origin a run has escaped for good (z = |r|^2 escapes in finite
# time once an agent's n points outward); stop before positions overflow.
DIVERGENCE_LIMIT_M = 1e6


@njit(cache=True)
def _first_escaped(positions_m: FloatArray, limit_m: float) -> int:
    """The first agent with a coordinate not within ±limit_m (NaN included), or −1."""
    for i in range(positions_m.shape[0]):
        if not (abs(positions_m[i, 0]) < limit_m and abs(positions_m[i, 1]) < limit_m):
            return i
    return -1


class DivergenceError(Exception):
    """An agent's position became non-finite or left every plausible arena."""

    def __init__(self, step: int, agent: int) -> None:
        self.step, self.agent = step, agent
        super().__init__(f"agent {agent} diverged at step {step}")


@dataclass
class Trajectory:
    """Recorded states, (T, N, ...) arrays; row k is the state at times_s[k]."""

    times_s: FloatArray
    positions_m: FloatArray
    z: FloatArray  # true field value the strategy uses, at the agent
    q_hat: FloatArray
    n_hat: FloatArray
    setpoints_mps: FloatArray

    def to_csv(self) -> str:
        """trajectory.csv text; fixed formatting so equal runs give identical bytes."""
        steps, count = self.z.shape
        t = np.repeat(self.times_s, count)
        agent = np.tile(np.arange(count), steps)
        cols = [
            self.positions_m[..., 0],
            self.positions_m[..., 1],
            self.z,
            self.q_hat[..., 0],
            self.q_hat[..., 1],
            self.n_hat[..., 0],
            self.n_hat[..., 1],
            self.setpoints_mps[..., 0],
            self.setpoints_mps[..., 1],
        ]
        table = np.column_stack([c.reshape(-1) for c in cols])
        lines = [",".join(TRAJECTORY_COLUMNS)]
        lines.extend(
            f"{ti:.6f},{ai}," + ",".join(f"{v:.9g}" for v in row)
            for ti, ai, row in zip(t, agent, table, strict=True)
        )
        return "\n".join(lines) + "\n"


@dataclass
class SimulationResult:
    scenario: Scenario
    field: ScalarField
    trajectory: Trajectory
    metrics: MissionMetrics
    final_edges: list[tuple[int, int]]


class LockstepSimulation:
    """A scenario's agents, graph, field and vehicles, advanced with ``step``."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.rng = np.random.default_rng(scenario.seed)
        self.field = make_field(scenario.field)
        positions = initial_positions(scenario, self.rng)
        self.count = len(positions)
        self.graph: SensingGraph = make_graph(scenario.graph, self.count)
        self.vehicles = make_vehicles(scenario, positions)
        self.sensing = SimulatedSensing(scenario.sensing, self.rng)
        self.core = ActivePerception(
            self.count, scenario.controller.core_params(), np.array(scenario.swarm.initial_heading)
        )
        self.baseline: Baseline | None = make_baseline(
            scenario, self.field, self.count, initial_yaw_rad(scenario)
        )
        self.dt = scenario.run.dt_s
        self.step_index = 0
        params = scenario.safety_params()
        self.safety = SafetyFilter(params) if params is not None else None
        # Robots of a mixed swarm brake by their own vehicle's response time: one filter per
        # distinct one (a swarm of one kind has one, the call of every earlier version).
        self.safety_groups: list[tuple[SafetyFilter, NDArray[np.int64]]] = []
        if self.safety is not None:
            groups: dict[float, list[int]] = {}
            for i in range(self.count):
                groups.setdefault(scenario.safety_response_time_s(i), []).append(i)
            self.safety_groups = [
                (
                    SafetyFilter(replace(self.safety.params, response_time_s=response_s)),
                    np.array(members),
                )
                for response_s, members in groups.items()
            ]
        self.altitude_bands_m = np.array(scenario.altitude_bands_m(), dtype=np.float64)
        self.last_safety: SafetyOutput | None = None
        # A swarm of hundreds runs its per-agent loops on every core, to the same bits.
        self.threaded = threaded.use_threads(self)
        # A fence-only filter's neighbour slots: none (offsets, valid, ids).
        self._no_others = (
            np.zeros((self.count, 0, 2)),
            np.zeros((self.count, 0), dtype=bool),
            np.zeros((self.count, 0), dtype=np.int64),
        )

    def step(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """One lockstep step; returns (positions before, q̂, n̂, setpoints) of this step."""
        positions = self.vehicles.positions_m
        table = self.graph.neighbours(positions)
        offsets = self.sensing.offsets(positions, table)
        readings = self.sensing.readings(self.field.reading(positions))
        out: TickOutput | BaselineOutput = (
            self.core.step(readings, offsets, table.valid, self.dt)
            if self.baseline is None
            else self.baseline.step(positions, readings, offsets, table, self.dt)
        )
        setpoint = out.setpoint
        if self.safety is not None:
            self.last_safety = self.safe_setpoints(setpoint, positions)
            setpoint = self.last_safety.setpoint
        self.vehicles.step(setpoint, self.dt)
        self.step_index += 1
        after = self.vehicles.positions_m
        escaped = _first_escaped(after, DIVERGENCE_LIMIT_M)
        if escaped >= 0:
            raise DivergenceError(self.step_index, escaped)
        return positions, out.q_hat, out.n_hat, setpoint

    def safe_setpoints(self, setpoint: FloatArray, positions: FloatArray) -> SafetyOutput:
        """The safety filter of every robot on this step's setpoints (each its own band and
        response time), against every other robot within reach."""
        assert self.safety is not None
        params = self.safety.params
        velocities = self.vehicles.velocities_mps
        bands = self.altitude_bands_m
        if params.min_separation_m is None:  # a fence only: no neighbour search (O(N^2))
            # No neighbour slots: the same empty arrays every step, nothing to gather.
            others, valid, ids = self._no_others
            others_velocities = others_bands = others
        else:
            fastest = float(np.hypot(setpoint[:, 0], setpoint[:, 1]).max(initial=0.0))
            if params.max_speed_mps is not None:
                fastest = max(fastest, params.max_speed_mps)
            reach = params.search_range_m(fastest if math.isfinite(fastest) else 0.0)
            # A grid search, the same answer as onboard.safety.near_offsets's every pair.
            others, valid, ids = near_others(positions, reach, MAX_CONSTRAINTS)
            others_velocities, others_bands = velocities[ids], bands[ids]
        if len(self.safety_groups) == 1:
            return self.safety.apply(
                setpoint,
                positions,
                others,
                valid,
                velocities_mps=velocities,
                others_velocities_mps=others_velocities,
                altitude_bands_m=bands,
                others_altitude_bands_m=others_bands,
            )
        out = SafetyOutput(
            np.empty_like(setpoint),
            np.zeros(self.count, dtype=np.uint8),
            np.empty(self.count),
            np.empty(self.count),
        )
        for safety, i in self.safety_groups:
            part = safety.apply(
                setpoint[i],
                positions[i],
                others[i],
                valid[i],
                velocities_mps=velocities[i],
                others_velocities_mps=velocities[ids[i]],
                altitude_bands_m=bands[i],
                others_altitude_bands_m=bands[ids[i]],
            )
            out.setpoint[i], out.flags[i] = part.setpoint, part.flags
            out.nearest_neighbour_m[i], out.fence_clearance_m[i] = (
                part.nearest_neighbour_m,
                part.fence_clearance_m,
            )
        return out

    def edges(self) -> list[tuple[int, int]]:
        table = self.graph.neighbours(self.vehicles.positions_m)
        pairs = {
            (min(i, int(j)), max(i, int(j)))
            for i in range(self.count)
            for j, ok in zip(table.ids[i], table.valid[i], strict=True)
            if ok
        }
        return sorted(pairs)


def run_lockstep(
    scenario: Scenario,
    record_every: int = 1,
    on_progress: Callable[[int, int], None] | None = None,
) -> SimulationResult:
    """Run a scenario to its duration (or to its goal with run.stop_at_goal)."""
    if record_every < 1:
        raise ValueError("record_every must be at least 1")
    sim = LockstepSimulation(scenario)
    steps = scenario.run.steps
    n, dt = sim.count, sim.dt
    rows = (steps - 1) // record_every + 2  # thinned steps plus the final state
    times = np.zeros(rows)
    pos = np.zeros((rows, n, 2))
    z_rec = np.zeros((rows, n))
    q_rec = np.zeros((rows, n, 2))
    n_rec = np.zeros((rows, n, 2))
    u_rec = np.zeros((rows, n, 2))
    metrics = MetricsAccumulator.for_scenario(scenario, sim.field.source_m)
    start = sim.vehicles.positions_m
    metrics.add(0.0, start, sim.field.z(start), np.zeros(n))
    row = 0
    q_hat = n_hat = np.zeros((n, 2))
    for k in range(steps):
        try:
            positions, q_hat, n_hat, u = sim.step()
        except DivergenceError as exc:
            metrics.mark_diverged(exc.step * dt, exc.agent)
            break
        if k % record_every == 0:
            times[row] = k * dt
            pos[row], z_rec[row], q_rec[row], n_rec[row], u_rec[row] = (
                positions,
                sim.field.z(positions),
                q_hat,
                n_hat,
                u,
            )
            row += 1
        after = sim.vehicles.positions_m
        velocity = sim.vehicles.velocities_mps
        speeds = np.hypot(velocity[:, 0], velocity[:, 1])
        metrics.add((k + 1) * dt, after, sim.field.z(after), speeds)
        if on_progress is not None and (k % 100 == 0 or k == steps - 1):
            on_progress(k + 1, steps)
        if scenario.run.stop_at_goal and metrics.success_now():
            break
    # The final state, with the frame of the last step and no setpoint yet.
    final = np.clip(
        np.nan_to_num(sim.vehicles.positions_m), -DIVERGENCE_LIMIT_M, DIVERGENCE_LIMIT_M
    )
    times[row], pos[row], z_rec[row] = sim.step_index * dt, final, sim.field.z(final)
    q_rec[row], n_rec[row] = q_hat, n_hat
    row += 1
    trajectory = Trajectory(
        times[:row], pos[:row], z_rec[:row], q_rec[:row], n_rec[:row], u_rec[:row]
    )
    return SimulationResult(scenario, sim.field, trajectory, metrics.result(), sim.edges())
