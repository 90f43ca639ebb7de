"""The onboard agent: the core wired to a light sensor, neighbour offsets and an autopilot.

Every control period, on a monotonic clock:

    read the light sensor → read the neighbours' offsets → core tick (filter 1/I, PCA body
    frame, control law, speed limit) → safety checks → safety filter (separation from every
    tracked robot, the fence) → send the setpoint (or hold) → publish own pose → telemetry
    and the black box.

The agent sees only the Protocols of onboard.interfaces, so it cannot tell a BH1750 from a
simulated sensor or a flight controller from a SITL vehicle. Inter-agent traffic is geometry
only: the neighbour source gives offsets from the other robots' poses; the field reading, the
filter and the body frame go to monitoring and the black box and are never read back.

Safety, documented and logged:
- the setpoint goes out only while the autopilot link is connected and this agent has
  control; otherwise the vehicle is held (and its own setpoint timeout stops it if the link
  is gone);
- no own pose (no position from the autopilot) → hold: there are no offsets to act on;
- the core's holds (no neighbours, no valid z, goal reached) → hold, unless the safety
  filter must move the robot away from a robot nearer than its separation or off the
  fence's margin;
- the safety filter (onboard.safety, docs/safety.md) turns the core's setpoint into the
  nearest one that keeps every tracked robot (not only the sensing graph's N_i) at its
  separation and the robot inside the fence; outside the fence it takes the breach action
  (``hold:fence_breach``, or a return towards the fence). Its flags go to telemetry and the
  black box, and a change of its alarming ones (fence_breach, too_close, infeasible) is an
  event. The core's own setpoint is logged unchanged: re-execution checks the core;
- the speed limit is the core's; the MAVLink driver clamps again at its own limit;
- the robot's altitude band (its safety filter's ``altitude_band_m``) goes out with every
  pose it publishes, so that the others keep no separation from a robot that passes over or
  under them; a neighbour's band comes with its pose (unknown: kept apart).
The mission starts at the first go (start trigger): the agent takes control, holds for that
step (its inputs predate the blocking mode change) and runs a fresh core from the initial
heading from the next step on, as the simulator starts at t = 0; the black box marks that
step (``core_started``) so re-execution restarts there too.
Deadline overruns are counted and reported, never absorbed: a late tick runs at once and
the schedule skips the periods it missed.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from onboard.core import ActivePerception, CoreParams, TickOutput, flag_names
from onboard.interfaces import (
    Clock,
    LightReading,
    LightSensor,
    NeighbourOffset,
    OwnPoseSource,
    Pose2D,
    RelativePositionSource,
    RobotOffsetSource,
    SetpointSink,
)
from onboard.safety import SafetyFilter, safety_flag_names

log = logging.getLogger("onboard.agent")


@dataclass(frozen=True)
class AutopilotStatus:
    """What the agent needs to know about its flight controller before it commands it."""

    link_state: str  # "connected", "connecting", "lost", ...
    link_age_s: float | None
    mode: str | None
    armed: bool | None
    in_control: bool

    @property
    def commandable(self) -> bool:
        return self.link_state == "connected" and self.in_control


class Autopilot(SetpointSink, Protocol):
    def status(self) -> AutopilotStatus: ...

    def take_control(self) -> None: ...

    def release_control(self) -> None: ...


class AgentOutputs(Protocol):
    """Where the agent's records go: pose exchange, monitoring, black box."""

    def pose(self, pose: Pose2D, now_s: float) -> None: ...

    def tick(self, record: TickRecord) -> None: ...

    def event(self, severity: str, code: str, text: str, now_s: float) -> None: ...


@dataclass(frozen=True)
class TickRecord:
    """One control step: its inputs exactly as the core saw them, and what it decided."""

    t_s: float
    dt_s: float
    reading: LightReading
    own_pose: Pose2D | None
    neighbours: tuple[NeighbourOffset, ...]
    output: TickOutput
    sent: str  # "velocity" or "hold:<reason>"
    setpoint_sent: tuple[float, float]
    autopilot: AutopilotStatus
    loop_rate_hz: float
    deadline_overruns: int
    core_started: bool = False  # the mission's fresh core began with this step (see Agent)
    safety: SafetyRecord | None = None  # the safety filter's view of this step, if it ran
    safety_filter: bool = False  # this agent has a safety filter (telemetry says when not)


@dataclass(frozen=True)
class SafetyRecord:
    """What the safety filter saw and did in one step."""

    flags: tuple[str, ...]  # onboard.safety.SAFETY_FLAG_NAMES in force
    nearest_robot_m: float | None  # the nearest tracked robot, centre to centre
    fence_clearance_m: float | None  # to the fence polygon; negative outside
    robots_considered: int

    @property
    def alarming(self) -> frozenset[str]:
        return frozenset(self.flags) & ALARMING_SAFETY_FLAGS


# Safety flags that are an event when they start or stop (the others act every few ticks).
ALARMING_SAFETY_FLAGS = frozenset({"fence_breach", "too_close", "infeasible"})


@dataclass
class LoopStats:
    ticks: int = 0
    overruns: int = 0
    started_s: float | None = None
    last_tick_s: float | None = None
    rate_hz: float = 0.0
    holds: dict[str, int] = field(default_factory=dict)


def core_inputs(
    reading: LightReading, neighbours: list[NeighbourOffset], *, repeated: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (1,)/(1, K, 2)/(1, K) arrays the core takes, from one tick's sensed values.

    repeated: the sensor returned the sample it already gave (same timestamp: it has not
    finished a new conversion). A filter must not fuse it twice, so it goes in as missing.
    """
    value = reading.lux if reading.usable and not repeated else math.nan
    offsets = np.array([[(n.north_m, n.east_m) for n in neighbours]], dtype=np.float64)
    offsets = offsets.reshape(1, len(neighbours), 2)
    return np.array([value]), offsets, np.ones((1, len(neighbours)), dtype=bool)


class Agent:
    """One robot's control loop. Construct with its parts; ``run`` until stopped."""

    def __init__(
        self,
        *,
        robot_id: str,
        params: CoreParams,
        initial_heading: tuple[float, float],
        control_hz: float,
        light: LightSensor,
        own_pose: OwnPoseSource,
        neighbours: RelativePositionSource,
        autopilot: Autopilot,
        clock: Clock,
        outputs: AgentOutputs,
        take_control_when: Callable[[AutopilotStatus], bool] = lambda _s: True,
        safety: SafetyFilter | None = None,
        robots: RobotOffsetSource | None = None,
        altitude_band_m: tuple[float, float] | None = None,
    ) -> None:
        """safety: the filter between the core and the autopilot (None: none, said in the
        log by the wiring); robots: every tracked robot for its separation (default: the
        neighbours the core senses, which may be fewer); altitude_band_m: the band the robot
        flies in, published with its poses (default: its safety filter's)."""
        self.robot_id = robot_id
        self.period_s = 1.0 / control_hz
        self.params = params
        self.initial_heading = np.array(initial_heading, dtype=np.float64)
        self.core = ActivePerception(1, params, self.initial_heading)
        self.light = light
        self.own_pose = own_pose
        self.neighbours = neighbours
        self.autopilot = autopilot
        self.clock = clock
        self.outputs = outputs
        self.take_control_when = take_control_when
        self.stats = LoopStats()
        self._last_sent: str | None = None
        self._filtered = params.filter is not None
        self._last_sample_s: float | None = None
        self._restart_schedule = False
        self._mission_started = False
        self._start_core_next_tick = False
        self.safety = safety
        self.robots = robots
        self._safety_alarms: frozenset[str] = frozenset()
        if altitude_band_m is None and safety is not None:
            altitude_band_m = safety.params.altitude_band_m
        self.altitude_band_m = altitude_band_m
        """The band published with the own pose (None: not said, the others keep apart)."""

    def run(self, stop: threading.Event, duration_s: float | None = None) -> LoopStats:
        """Tick at the control rate until ``stop`` is set (or ``duration_s`` has passed)."""
        start = self.clock.monotonic()
        self.stats.started_s = start
        deadline = start
        while not stop.is_set():
            now = self.clock.monotonic()
            if duration_s is not None and now - start >= duration_s:
                break
            if now < deadline:
                self.clock.sleep_until(deadline)
                now = self.clock.monotonic()
            late_periods = int((now - deadline) // self.period_s)
            if late_periods >= 1:
                # The tick is a whole period late (or more): count it, run now, skip ahead.
                self.stats.overruns += late_periods
                deadline += late_periods * self.period_s
            self.tick(now)
            deadline += self.period_s
            if self._restart_schedule:
                # Taking control blocks while the autopilot changes mode (about 1-2 s). No
                # setpoint was due then (the agent was not in control yet), so that is not a
                # missed deadline: the schedule starts again from now.
                self._restart_schedule = False
                deadline = self.clock.monotonic() + self.period_s
        return self.stats

    def tick(self, now_s: float) -> TickRecord:
        """One control step at time ``now_s`` (monotonic seconds)."""
        stats = self.stats
        dt = self.period_s if stats.last_tick_s is None else now_s - stats.last_tick_s
        dt = min(max(dt, 1e-4), 10.0 * self.period_s)  # a stalled process must not jump τ
        if stats.last_tick_s is not None:
            instant = 1.0 / max(now_s - stats.last_tick_s, 1e-6)
            stats.rate_hz = instant if stats.ticks < 2 else 0.9 * stats.rate_hz + 0.1 * instant
        stats.last_tick_s = now_s
        stats.ticks += 1
        core_started = self._start_core_next_tick
        if core_started:
            # The mission starts at the first go, as the simulator's does at t = 0: a fresh
            # core from the initial heading. Before the go the loop ran (estimates in the
            # telemetry), but the body frame would have turned towards the axis of the
            # swarm standing still, a start no operator chose and no robot shares.
            self._start_core_next_tick = False
            self.core = ActivePerception(1, self.params, self.initial_heading)
            self._last_sample_s = None
            dt = self.period_s

        reading = self.light.read()
        repeated = self._filtered and reading.timestamp_s == self._last_sample_s
        self._last_sample_s = reading.timestamp_s
        pose = self.own_pose.latest_pose()
        neighbours = self.neighbours.neighbour_offsets(now_s)
        out = self.core.step(*core_inputs(reading, neighbours, repeated=repeated), dt)
        status = self.autopilot.status()

        starting = False
        if (
            not status.in_control
            and status.link_state == "connected"
            and self.take_control_when(status)
        ):
            self._take_control(now_s)
            status = self.autopilot.status()
            if status.in_control and not self._mission_started:
                # This step's inputs are from before the (blocking) mode change and its
                # output from the pre-mission core: hold once, start fresh next step.
                self._mission_started = starting = self._start_core_next_tick = True
        sent, setpoint = self._decide(out, pose, status)
        safety = None
        if self.safety is not None and pose is not None and status.commandable:
            sent, setpoint, safety = self._filter(sent, setpoint, pose, neighbours, now_s)
        if starting and sent == "velocity":
            sent, setpoint = "hold:starting", (0.0, 0.0)
        if sent == "velocity":
            self.autopilot.send_velocity(*setpoint)
        elif status.link_state == "connected" and status.in_control:
            self.autopilot.hold()
        if sent != self._last_sent:
            self.outputs.event("info", "command", f"{self.robot_id}: {sent}", now_s)
            self._last_sent = sent
        if sent != "velocity":
            stats.holds[sent] = stats.holds.get(sent, 0) + 1
        if pose is not None:
            self.outputs.pose(
                pose
                if self.altitude_band_m is None
                else replace(pose, altitude_band_m=self.altitude_band_m),
                now_s,
            )
        record = TickRecord(
            t_s=now_s,
            dt_s=dt,
            reading=reading,
            own_pose=pose,
            neighbours=tuple(neighbours),
            output=out,
            sent=sent,
            setpoint_sent=setpoint,
            autopilot=status,
            loop_rate_hz=stats.rate_hz,
            deadline_overruns=stats.overruns,
            core_started=core_started,
            safety=safety,
            safety_filter=self.safety is not None,
        )
        self.outputs.tick(record)
        return record

    def _filter(
        self,
        sent: str,
        setpoint: tuple[float, float],
        pose: Pose2D,
        neighbours: list[NeighbourOffset],
        now_s: float,
    ) -> tuple[str, tuple[float, float], SafetyRecord]:
        """The safety filter on this step's decision (a core hold is a zero setpoint)."""
        assert self.safety is not None
        robots = neighbours if self.robots is None else self.robots.all_offsets(now_s)
        offsets = np.array([[(r.north_m, r.east_m) for r in robots]], dtype=np.float64).reshape(
            1, len(robots), 2
        )
        velocities = np.array([[(r.vn_mps, r.ve_mps) for r in robots]], dtype=np.float64).reshape(
            1, len(robots), 2
        )
        bands = np.array(
            [[r.altitude_band_m or (math.nan, math.nan) for r in robots]], dtype=np.float64
        ).reshape(1, len(robots), 2)
        out = self.safety.apply(
            np.array([setpoint], dtype=np.float64),
            np.array([[pose.north_m, pose.east_m]]),
            offsets,
            np.ones((1, len(robots)), dtype=bool),
            velocities_mps=np.array([[pose.vn_mps, pose.ve_mps]]),
            others_velocities_mps=velocities,
            others_altitude_bands_m=bands,
        )
        flags = tuple(safety_flag_names(int(out.flags[0])))
        nearest, clearance = float(out.nearest_neighbour_m[0]), float(out.fence_clearance_m[0])
        record = SafetyRecord(
            flags,
            nearest if math.isfinite(nearest) else None,
            clearance if math.isfinite(clearance) else None,
            len(robots),
        )
        safe = (float(out.setpoint[0, 0]), float(out.setpoint[0, 1]))
        if "fence_breach" in flags:
            sent = "velocity" if safe != (0.0, 0.0) else "hold:fence_breach"
        elif sent == "velocity" or safe != (0.0, 0.0):
            sent = "velocity"  # a core hold that must still move out of the way moves
        if record.alarming != self._safety_alarms:
            started = sorted(record.alarming - self._safety_alarms)
            ended = sorted(self._safety_alarms - record.alarming)
            self._safety_alarms = record.alarming
            text = (
                f"{self.robot_id}: safety {' '.join(started) or '-'} started, "
                f"{' '.join(ended) or '-'} ended; nearest robot "
                f"{'-' if record.nearest_robot_m is None else f'{nearest:.2f} m'}, fence "
                f"{'-' if record.fence_clearance_m is None else f'{clearance:.2f} m'}"
            )
            self.outputs.event(
                "warning" if started else "info",
                "fence_breach" if "fence_breach" in started else "safety",
                text,
                now_s,
            )
        return sent, safe if sent == "velocity" else (0.0, 0.0), record

    def _decide(
        self, out: TickOutput, pose: Pose2D | None, status: AutopilotStatus
    ) -> tuple[str, tuple[float, float]]:
        if not status.commandable:
            why = "not_in_control" if status.link_state == "connected" else status.link_state
            return f"hold:autopilot_{why}", (0.0, 0.0)
        if pose is None:
            return "hold:no_own_pose", (0.0, 0.0)
        if out.holding[0]:
            reasons = [
                n
                for n in flag_names(int(out.flags[0]))
                if n in ("no_neighbours", "no_estimate", "goal_reached")
            ]
            return "hold:" + "+".join(reasons), (0.0, 0.0)
        return "velocity", (float(out.setpoint[0, 0]), float(out.setpoint[0, 1]))

    def _take_control(self, now_s: float) -> None:
        self._restart_schedule = True
        try:
            self.autopilot.take_control()
            self.outputs.event("info", "control_taken", f"{self.robot_id} took control", now_s)
        except Exception as exc:  # a refusal is reported, the loop goes on holding
            self.outputs.event("error", "take_control_failed", str(exc), now_s)
            log.error("take control failed: %s", exc)

    def shutdown(self) -> None:
        """Hand the vehicle back: hold, then release control (the profile's hold mode)."""
        now = self.clock.monotonic()
        try:
            status = self.autopilot.status()
            if status.in_control:
                self.autopilot.hold()
                self.autopilot.release_control()
                self.outputs.event("info", "control_released", f"{self.robot_id} released", now)
        except Exception as exc:
            self.outputs.event("error", "release_failed", str(exc), now)
            log.error("release control failed: %s", exc)
