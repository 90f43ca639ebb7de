"""The agent's loop and safety decisions, driven tick by tick with an explicit clock.

The parts around the agent are small in-memory stand-ins (the agent under test is real; the
drivers have their own tests against real SITL vehicles and Zenoh peers).
"""

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

from onboard.agent import Agent, AutopilotStatus, TickRecord
from onboard.blackbox import config_record, tick_record
from onboard.core import CoreParams
from onboard.interfaces import (
    LightReading,
    LightSensor,
    NeighbourOffset,
    Pose2D,
    RelativePositionSource,
)
from onboard.reexecute import reexecute
from onboard.safety import SafetyFilter

PARAMS = CoreParams(k1=1.0, filter=None, max_speed_mps=1.0)


@dataclass
class StepClock:
    now: float = 0.0
    sleeps: list[float] = field(default_factory=list)

    def monotonic(self) -> float:
        return self.now

    def sleep_until(self, deadline_s: float) -> None:
        self.sleeps.append(deadline_s)
        self.now = max(self.now, deadline_s)


@dataclass
class Lamp:
    values: list[float]
    i: int = 0

    def read(self) -> LightReading:
        v = self.values[self.i % len(self.values)]
        self.i += 1
        return LightReading(v, "ok" if v > 0 else "dark", 0.0)

    def close(self) -> None: ...


@dataclass
class Pose:
    pose: Pose2D | None = field(default_factory=lambda: Pose2D(0.0, 0.0, 0.0, 0.0, 0.0))

    def latest_pose(self) -> Pose2D | None:
        return self.pose


@dataclass
class Neighbours:
    offsets: list[NeighbourOffset] = field(
        default_factory=lambda: [
            NeighbourOffset("b", 1.0, 0.0, 0.0),
            NeighbourOffset("c", -1.0, 0.2, 0.0),
        ]
    )

    def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
        return list(self.offsets)


@dataclass
class Autopilot:
    link: str = "connected"
    controlled: bool = False
    sent: list[tuple[str, float, float]] = field(default_factory=list)

    def status(self) -> AutopilotStatus:
        return AutopilotStatus(self.link, 0.1, "GUIDED", True, self.controlled)

    def take_control(self) -> None:
        self.controlled = True

    def release_control(self) -> None:
        self.controlled = False

    def send_velocity(self, vn: float, ve: float) -> None:
        self.sent.append(("v", vn, ve))

    def hold(self) -> None:
        self.sent.append(("hold", 0.0, 0.0))


@dataclass
class Outputs:
    ticks: list[TickRecord] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    poses: int = 0

    def pose(self, pose: Pose2D, now_s: float) -> None:
        self.poses += 1

    def tick(self, record: TickRecord) -> None:
        self.ticks.append(record)

    def event(self, severity: str, code: str, text: str, now_s: float) -> None:
        self.events.append(code)


@dataclass
class Rig:
    """The stand-ins around the agent under test, typed: a test reads them as they are."""

    light: LightSensor = field(default_factory=lambda: Lamp([2.0, 2.1, 1.9]))
    own_pose: Pose = field(default_factory=Pose)
    neighbours: RelativePositionSource = field(default_factory=Neighbours)
    autopilot: Autopilot = field(default_factory=Autopilot)
    clock: StepClock = field(default_factory=StepClock)
    outputs: Outputs = field(default_factory=Outputs)


def make_agent(
    params: CoreParams = PARAMS, *, safety: SafetyFilter | None = None, **parts: Any
) -> tuple[Agent, Rig]:
    """A real Agent on the stand-ins; ``parts`` replace Rig's (by field name)."""
    rig = Rig(**parts)
    agent = Agent(
        robot_id="a",
        params=params,
        initial_heading=(0.0, 1.0),
        control_hz=10.0,
        light=rig.light,
        own_pose=rig.own_pose,
        neighbours=rig.neighbours,
        autopilot=rig.autopilot,
        clock=rig.clock,
        outputs=rig.outputs,
        safety=safety,
    )
    return agent, rig


def test_streams_the_core_setpoint_when_all_is_well() -> None:
    agent, p = make_agent()
    assert agent.tick(0.0).sent == "hold:starting"  # takes control, starts the mission
    record = agent.tick(0.1)
    assert record.sent == "velocity"
    ap = p.autopilot
    assert ap.sent[-1][0] == "v"
    assert math.hypot(*record.setpoint_sent) > 0
    np.testing.assert_allclose(record.setpoint_sent, record.output.setpoint[0])


def test_holds_when_the_autopilot_link_is_lost_and_sends_nothing() -> None:
    agent, p = make_agent(autopilot=Autopilot(link="lost", controlled=False))
    record = agent.tick(0.0)
    assert record.sent == "hold:autopilot_lost"
    assert p.autopilot.sent == []


def test_holds_without_own_pose_or_neighbours() -> None:
    agent, _ = make_agent(own_pose=Pose(None))
    assert agent.tick(0.0).sent == "hold:no_own_pose"
    agent, p = make_agent(neighbours=Neighbours([]))
    assert agent.tick(0.0).sent == "hold:no_neighbours"
    assert p.autopilot.sent[-1] == ("hold", 0.0, 0.0)


def test_waits_for_the_start_trigger_before_taking_control() -> None:
    armed = threading.Event()
    agent, p = make_agent()
    agent.take_control_when = lambda _status: armed.is_set()
    assert agent.tick(0.0).sent == "hold:autopilot_not_in_control"
    armed.set()
    assert agent.tick(0.1).sent == "hold:starting"  # inputs from before the mode change
    assert "control_taken" in p.outputs.events
    record = agent.tick(0.2)
    assert record.sent == "velocity"
    assert record.core_started


def test_the_mission_core_starts_at_the_go_from_the_initial_heading() -> None:
    # Before the go the loop runs, and the body frame follows the swarm's axis: here the
    # standing swarm's line turns by half a turn while the robots wait, so the warm-started
    # q̂ ends up the other way round. The mission must start from the operator's initial
    # heading all the same (n̂ along it), as the simulator does at t = 0, and only once.
    class Turning(Neighbours):
        def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
            angle = math.pi * min(now_s / 10.0, 1.0)
            c, s = math.cos(angle), math.sin(angle)
            return [NeighbourOffset("b", c, s, 0.0), NeighbourOffset("c", -c, -s, 0.0)]

    go = threading.Event()
    agent, _ = make_agent(light=Lamp([2.0]), neighbours=Turning())
    agent.take_control_when = lambda _status: go.is_set()
    before = agent.tick(0.0).output.n_hat[0]
    waited = [agent.tick(0.05 * k) for k in range(1, 220)][-1].output.n_hat[0]
    assert before @ (0.0, 1.0) > 0.9
    assert waited @ (0.0, 1.0) < -0.9  # the warm start followed the turn
    go.set()
    assert agent.tick(11.0).sent == "hold:starting"
    first = agent.tick(11.05)
    assert first.core_started
    assert first.output.n_hat[0] @ (0.0, 1.0) > 0.9  # fresh: n̂ along the initial heading
    assert [agent.tick(11.1 + 0.05 * k).core_started for k in range(3)] == [False] * 3


def test_run_keeps_the_rate_and_counts_overruns() -> None:
    clock = StepClock()
    agent, p = make_agent(clock=clock)
    original = agent.tick

    def slow_tick(now_s: float) -> TickRecord:
        record = original(now_s)
        if len(p.outputs.ticks) == 5:
            clock.now += 0.35  # the tick at 0.4 s ends at 0.75 s: 0.5 and 0.6 never start
        return record

    agent.tick = slow_tick  # type: ignore[method-assign]
    stats = agent.run(threading.Event(), duration_s=2.0)
    assert stats.overruns == 2  # missed periods are counted, and skipped, not run late
    assert 17 <= stats.ticks <= 19  # 20 periods in 2 s, two of them lost


def test_a_repeated_sample_is_not_fused_twice() -> None:
    from onboard.core import FilterParams

    class Slow(Lamp):
        def read(self) -> LightReading:  # one new conversion every other tick
            reading = super().read()
            return LightReading(reading.lux, reading.status, float(self.i // 2))

    agent, _ = make_agent(CoreParams(k1=1.0, filter=FilterParams()), light=Slow([2.0]))
    fused = [bool(agent.tick(0.1 * k).output.flags[0] & 16) for k in range(6)]
    assert fused == [False, False, True, False, True, False]  # SAMPLE_MISSING on repeats


def test_black_box_records_reexecute_exactly() -> None:
    agent, p = make_agent(light=Lamp([2.0, 0.0, 2.1, math.nan, 1.9]))
    for k in range(20):
        agent.tick(0.1 * k + 0.01 * (k % 3))  # jittery periods: dt is logged
    config = config_record("a", PARAMS, (0.0, 1.0), 10.0)
    ticks = [tick_record("a", r) for r in p.outputs.ticks]
    result = reexecute("a", config, ticks)
    assert result.ticks == 20
    assert result.exact, result
    # A doctored log is caught: a neighbour moved by 0.3 m turns the frame and the setpoint.
    ticks[7]["neighbours"][0]["north_m"] += 0.3
    doctored = reexecute("a", config, ticks)
    assert doctored.max_setpoint_deviation_mps > 1e-3
    assert doctored.first_deviation_t_s == ticks[7]["t_s"]


def test_taking_control_is_not_counted_as_missed_deadlines() -> None:
    clock = StepClock()

    class SlowTakeover(Autopilot):
        def take_control(self) -> None:
            clock.now += 1.5  # the mode change and its ACK take 1.5 s
            self.controlled = True

    agent, _ = make_agent(clock=clock, autopilot=SlowTakeover())
    stats = agent.run(threading.Event(), duration_s=3.0)
    assert stats.overruns == 0
    assert 14 <= stats.ticks <= 17  # 1.5 s of the 3 s at 10 Hz, after the take-over


# --- the safety filter between the core and the autopilot ----------------------------------

ROOM = ((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0))


@dataclass
class Robots:
    """Every tracked robot (the safety filter's view), more than the core's neighbours."""

    offsets: list[NeighbourOffset]

    def all_offsets(self, now_s: float) -> list[NeighbourOffset]:
        return list(self.offsets)


def safe_agent(**parts: Any) -> tuple[Agent, Rig]:
    from onboard.safety import SafetyParams

    safety = SafetyFilter(
        SafetyParams(
            min_separation_m=0.5,
            fence=ROOM,
            fence_margin_m=0.3,
            barrier_rate_hz=2.0,
            max_speed_mps=1.0,
        )
    )
    return make_agent(safety=safety, **parts)


def test_the_safety_filter_keeps_clear_of_a_robot_outside_the_sensing_graph() -> None:
    # The core senses b and c (1 m away); d, tracked but not a neighbour of the core's, is
    # 0.55 m away along the core's setpoint: the filter slows the approach to it.
    agent, p = safe_agent()
    agent.tick(0.0)
    free = agent.tick(0.1)
    direction = np.array(free.setpoint_sent) / math.hypot(*free.setpoint_sent)
    blocker = NeighbourOffset("d", 0.55 * direction[0], 0.55 * direction[1], 0.0)
    agent.robots = Robots([*Neighbours().offsets, blocker])
    record = agent.tick(0.2)
    assert record.safety is not None
    assert "separation_active" in record.safety.flags
    assert record.safety.robots_considered == 3
    assert record.safety.nearest_robot_m == pytest.approx(0.55)
    closing = float(np.dot(record.setpoint_sent, direction))
    assert closing <= 0.5 * 2.0 * (0.55 - 0.5) + 1e-9
    sent = p.autopilot.sent[-1]
    assert sent[0] == "v"
    assert (sent[1], sent[2]) == record.setpoint_sent


def test_a_holding_core_still_moves_out_of_the_way_of_a_robot_too_close() -> None:
    agent, p = safe_agent(neighbours=Neighbours([]))  # no neighbours: the core holds
    agent.robots = Robots([NeighbourOffset("d", 0.3, 0.0, 0.0)])
    agent.tick(0.0)
    record = agent.tick(0.1)
    assert record.output.holding[0]
    assert record.sent == "velocity"
    assert record.setpoint_sent[0] < 0
    assert "safety" in p.outputs.events  # too_close began


def test_outside_the_fence_the_agent_holds_and_says_so() -> None:
    agent, p = safe_agent(own_pose=Pose(Pose2D(2.4, 0.0, 0.0, 0.0, 0.0)))
    agent.tick(0.0)
    record = agent.tick(0.1)
    assert record.sent == "hold:fence_breach"
    assert record.safety is not None
    assert record.safety.fence_clearance_m == pytest.approx(-0.4)
    assert p.autopilot.sent[-1] == ("hold", 0.0, 0.0)
    assert "fence_breach" in p.outputs.events
    # Back inside: the event says it ended, the mission goes on.
    p.own_pose.pose = Pose2D(0.0, 0.0, 0.0, 0.0, 0.0)
    events = len(p.outputs.events)
    assert agent.tick(0.2).sent == "velocity"
    assert "safety" in p.outputs.events[events:]
    record = agent.tick(0.3)
    assert tick_record("a", record)["safety"]["flags"] == []


def test_telemetry_says_when_a_robot_flies_without_a_safety_filter() -> None:
    from onboard.wiring import _telemetry_flags

    plain, _ = make_agent()
    plain.tick(0.0)
    assert "safety_filter_off" in _telemetry_flags(plain.tick(0.1))
    safe, _ = safe_agent()
    safe.tick(0.0)
    assert "safety_filter_off" not in _telemetry_flags(safe.tick(0.1))


@dataclass
class PublishedPoses(Outputs):
    published: list[Pose2D] = field(default_factory=list)

    def pose(self, pose: Pose2D, now_s: float) -> None:
        self.published.append(pose)


def test_the_agent_says_its_band_and_passes_under_a_robot_in_a_band_apart() -> None:
    """A ground robot (band [0, 0.5] m) publishes its band with its pose; a blimp above it
    (band [0.8, 2.5] m) in the way of its setpoint is no obstacle, a ground robot is."""
    from onboard.safety import SafetyFilter, SafetyParams

    outputs = PublishedPoses()
    safety = SafetyFilter(
        SafetyParams(
            min_separation_m=0.5,
            fence=ROOM,
            fence_margin_m=0.3,
            barrier_rate_hz=2.0,
            max_speed_mps=1.0,
            altitude_band_m=(0.0, 0.5),
        )
    )
    agent, _ = make_agent(safety=safety, outputs=outputs)
    agent.tick(0.0)
    free = agent.tick(0.1)
    assert outputs.published[-1].altitude_band_m == (0.0, 0.5)
    direction = np.array(free.setpoint_sent) / math.hypot(*free.setpoint_sent)
    for band, blocks in (((0.8, 2.5), False), ((0.0, 0.5), True), (None, True)):
        other = NeighbourOffset(
            "d", 0.55 * direction[0], 0.55 * direction[1], 0.0, altitude_band_m=band
        )
        agent.robots = Robots([*Neighbours().offsets, other])
        record = agent.tick(0.2)
        assert record.safety is not None
        assert ("separation_active" in record.safety.flags) == blocks, band
