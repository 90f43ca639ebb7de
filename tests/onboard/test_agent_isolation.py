"""Geometry only, proven at the agent: a flood of other robots' telemetry changes no setpoint.

The strategy is communication-free: an agent may use its neighbours' positions and nothing
else (docs/algorithm.md). Here a real Agent, with a real NeighbourTracker in a real Zenoh session,
flies the same scripted mission twice against a second Zenoh peer (127.0.0.1, free port,
multicast and gossip scouting off) that publishes the neighbours' poses. In the second run the
peer also floods the neighbours' monitoring keys with telemetry and events carrying random
field values (z, filter, body frame, setpoints), plus undecodable payloads. Every input that
may legitimately reach the agent is fixed: the tick times, the light readings, the own pose,
the neighbours' poses (each tick waits until the tracker holds that tick's poses) and their
receive times (the tracker's clock is the scripted one). So the setpoints must be equal bit
for bit. Before each tick the test also waits until a witness subscriber in the agent's own
session has counted every flood message sent so far: the flood really arrived.

The control run floods a pose key instead (a spoofed robot with a liveliness token): its
setpoints differ, which shows that the comparison sees an input when one leaks in.

Poses go out with congestion control DROP (a pose is a latest value: a late one is useless),
so on a loaded machine Zenoh may drop one. The test then resends the same pose (a new seq, the
same position and timestamp), as the live 20 Hz stream would replace it; what it waits for is
the pose of that tick, not a particular message.
"""

from __future__ import annotations

import math
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from dataclasses import dataclass, field
from functools import partial
from typing import Literal

import numpy as np
import pytest
import zenoh
from waiting import holds_within, wait_for

from drivers.zenoh_link import keys
from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.neighbours import NeighbourTracker
from drivers.zenoh_link.publish import (
    MONITORING_DELIVERY,
    MonitoringPublisher,
    PosePublisher,
    Presence,
    declare_publisher,
)
from drivers.zenoh_link.session import open_session
from onboard.agent import Agent, AutopilotStatus, TickRecord
from onboard.core import CoreParams, FilterParams
from onboard.interfaces import LightReading, Pose2D

pytestmark = pytest.mark.timeout(120)

SWARM = "iso"
FRAME = "swarm"
OWN_ID = "r1"
NEIGHBOUR_IDS = ("r2", "r3")
SPOOF_ID = "r9"
TICKS = 60
CONTROL_HZ = 20.0
T0_S = 100.0
FLOOD_TELEMETRY_PER_TICK = 50  # per neighbour
FLOOD_EVENTS_PER_TICK = 2
FLOOD_GARBAGE_PER_TICK = 1
PARAMS = CoreParams(
    k1=2.0,
    epsilon=0.05,
    measurement="inverse_intensity",
    filter=FilterParams(),
    max_speed_mps=0.5,
    speed_limit_profile="tanh",
    formation_gain=0.3,
    formation_spacing_m=0.8,
    formation_axes=("q", "n"),
)

Flood = Literal["none", "monitoring", "spoofed_pose"]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_until(condition: Callable[[], bool], what: str, timeout_s: float = 10.0) -> None:
    wait_for(condition, timeout_s, what, poll_s=0.001)


RESEND_AFTER_S = 0.5
RESENDS_AT_MOST = 20


def deliver(publish: Callable[[], object], arrived: Callable[[], bool], what: str) -> int:
    """Publish until ``arrived`` holds, resending a pose the congested link dropped.

    Returns how many resends it took (0 almost always).
    """
    for resends in range(RESENDS_AT_MOST + 1):
        publish()
        if holds_within(arrived, RESEND_AFTER_S, poll_s=0.001):
            return resends
    pytest.fail(f"not after {RESENDS_AT_MOST} resends: {what}")


def tick_time_s(k: int) -> float:
    return T0_S + k / CONTROL_HZ


def own_pose_at(k: int) -> Pose2D:
    return Pose2D(0.02 * k, 0.01 * k, 0.4, 0.2, tick_time_s(k))


def neighbour_pose_at(robot_id: str, k: int) -> Pose2D:
    if robot_id == "r2":
        return Pose2D(1.0 + 0.015 * k, 0.3 - 0.01 * k, 0.3, -0.2, tick_time_s(k))
    return Pose2D(-0.4 + 0.01 * k, 1.2 + 0.02 * k, 0.2, 0.4, tick_time_s(k))


def lux_at(k: int) -> float:
    return 150.0 + 40.0 * math.sin(0.3 * k) + 2.0 * k


@dataclass
class ScriptedWorld:
    """The inputs that may reach the agent, set by the test before each tick."""

    k: int = 0

    @property
    def now_s(self) -> float:
        return tick_time_s(self.k)

    def latest_pose(self) -> Pose2D | None:  # OwnPoseSource
        return own_pose_at(self.k)

    def read(self) -> LightReading:  # LightSensor
        return LightReading(lux_at(self.k), "ok", self.now_s)

    def close(self) -> None: ...

    def monotonic(self) -> float:  # Clock; also the tracker's receive clock
        return self.now_s - 0.01  # poses are received 10 ms before the tick that uses them

    def sleep_until(self, deadline_s: float) -> None:
        raise AssertionError("the test drives Agent.tick itself")


@dataclass
class RecordingAutopilot:
    """A SetpointSink in control from the start; records every command in order."""

    commands: list[tuple[str, float, float]] = field(default_factory=list)

    def status(self) -> AutopilotStatus:
        return AutopilotStatus("connected", 0.0, "GUIDED", True, True)

    def take_control(self) -> None: ...

    def release_control(self) -> None: ...

    def send_velocity(self, vn_mps: float, ve_mps: float) -> None:
        self.commands.append(("velocity", vn_mps, ve_mps))

    def hold(self) -> None:
        self.commands.append(("hold", 0.0, 0.0))


@dataclass
class KeptRecords:
    ticks: list[TickRecord] = field(default_factory=list)

    def pose(self, pose: Pose2D, now_s: float) -> None: ...

    def tick(self, record: TickRecord) -> None:
        self.ticks.append(record)

    def event(self, severity: str, code: str, text: str, now_s: float) -> None: ...


class Witness:
    """Counts, in the agent's own session, every flood message that arrived."""

    def __init__(self) -> None:
        self.count = 0
        self.spoof_timestamps: set[float] = set()
        self._lock = threading.Lock()

    def on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if f"/{SPOOF_ID}/" in key:
            # A resent spoof is the same pose again: count each tick's pose once.
            pose = PoseMessage.decode(sample.payload.to_bytes(), key)
            with self._lock:
                if pose.timestamp_s not in self.spoof_timestamps:
                    self.spoof_timestamps.add(pose.timestamp_s)
                    self.count += 1
        elif not key.endswith("/pose"):
            with self._lock:
                self.count += 1

    def has_seen(self, count: int) -> bool:
        with self._lock:
            return self.count >= count

    def has_seen_spoof(self, timestamp_s: float) -> bool:
        with self._lock:
            return timestamp_s in self.spoof_timestamps


class PoseLog:
    """The tracker's observer: which (robot, seq) it has decoded and kept."""

    def __init__(self) -> None:
        self.kept: set[tuple[str, float]] = set()
        self.decoded = 0
        self._lock = threading.Lock()

    def on_pose(self, message: PoseMessage, received_s: float, kept: bool) -> None:
        with self._lock:
            self.decoded += 1
            if kept:
                self.kept.add((message.robot_id, message.timestamp_s))

    def holds(self, robot_id: str, timestamp_s: float) -> bool:
        with self._lock:
            return (robot_id, timestamp_s) in self.kept


@dataclass
class Mission:
    commands: list[tuple[str, float, float]]
    ticks: list[TickRecord]
    flood_sent: int
    flood_seen: int
    poses_decoded: int
    refusals: dict[str, int]
    pose_resends: int


@pytest.fixture(scope="module")
def peers() -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """The agent's session and the rest of the swarm's, on loopback with scouting off."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    agent_config = ZenohConfig(
        swarm_id=SWARM, session=PeerSession(listen=(endpoint,), gossip=False, multicast=False)
    )
    swarm_config = ZenohConfig(
        swarm_id=SWARM, session=PeerSession(connect=(endpoint,), gossip=False, multicast=False)
    )
    with open_session(agent_config) as agent_session, open_session(swarm_config) as swarm:
        wait_until(lambda: bool(list(swarm.info.peers_zid())), "the peers connect")
        yield agent_session, swarm


def random_telemetry(
    monitoring: MonitoringPublisher, rng: np.random.Generator, now_s: float
) -> None:
    angle = rng.uniform(0.0, 2.0 * math.pi)
    monitoring.telemetry(
        timestamp_s=now_s,
        z_measured=float(rng.lognormal(-4.0, 2.0)),
        z_filtered=float(rng.normal(0.0, 1e3)),
        z_filter_variance=float(rng.exponential(1.0)),
        q=(math.cos(angle), math.sin(angle)),
        n=(-math.sin(angle), math.cos(angle)),
        lambda_q=float(rng.normal()),
        lambda_n=float(rng.normal()),
        setpoint_vn_mps=float(rng.normal(0.0, 5.0)),
        setpoint_ve_mps=float(rng.normal(0.0, 5.0)),
        neighbour_ids=(OWN_ID,),
        flags=("holding",) if rng.random() < 0.5 else (),
        loop_rate_hz=float(rng.uniform(0.0, 100.0)),
        deadline_overruns=int(rng.integers(0, 99)),
    )


def fly(peers: tuple[zenoh.Session, zenoh.Session], flood: Flood, seed: int = 4) -> Mission:
    """The scripted mission once, with the given flood; returns what the agent did."""
    agent_session, swarm = peers
    world = ScriptedWorld()
    poses = PoseLog()
    witness = Witness()
    autopilot = RecordingAutopilot()
    records = KeptRecords()
    rng = np.random.default_rng(seed)
    flood_sent = 0
    pose_resends = 0
    with ExitStack() as stack:
        tracker = stack.enter_context(
            NeighbourTracker(
                agent_session,
                swarm_id=SWARM,
                own_robot_id=OWN_ID,
                own_pose=world,
                frame_id=FRAME,
                max_pose_age_s=1.0,
                require_liveliness=True,
                monotonic=world.monotonic,
                on_pose=poses.on_pose,
            )
        )
        witness_sub = agent_session.declare_subscriber(
            keys.all_topics_key(SWARM), witness.on_sample
        )
        stack.callback(witness_sub.undeclare)
        publishers = {
            rid: stack.enter_context(
                PosePublisher(
                    swarm, swarm_id=SWARM, robot_id=rid, frame_id=FRAME, rate_hz=CONTROL_HZ
                )
            )
            for rid in NEIGHBOUR_IDS
        }
        for rid in NEIGHBOUR_IDS:
            stack.enter_context(Presence(swarm, swarm_id=SWARM, robot_id=rid))
        monitoring = {
            rid: stack.enter_context(
                MonitoringPublisher(swarm, swarm_id=SWARM, robot_id=rid, queue_size=10_000)
            )
            for rid in NEIGHBOUR_IDS
        }
        garbage = {
            rid: declare_publisher(swarm, keys.telemetry_key(SWARM, rid), MONITORING_DELIVERY)
            for rid in NEIGHBOUR_IDS
        }
        for publisher in garbage.values():
            stack.callback(publisher.undeclare)
        spoof: PosePublisher | None = None
        expected_alive = set(NEIGHBOUR_IDS)
        if flood == "spoofed_pose":
            spoof = stack.enter_context(
                PosePublisher(
                    swarm, swarm_id=SWARM, robot_id=SPOOF_ID, frame_id=FRAME, rate_hz=CONTROL_HZ
                )
            )
            stack.enter_context(Presence(swarm, swarm_id=SWARM, robot_id=SPOOF_ID))
            expected_alive.add(SPOOF_ID)
        wait_until(lambda: tracker.book.alive_ids() >= expected_alive, "liveliness tokens seen")

        agent = Agent(
            robot_id=OWN_ID,
            params=PARAMS,
            initial_heading=(1.0, 0.0),
            control_hz=CONTROL_HZ,
            light=world,
            own_pose=world,
            neighbours=tracker,
            autopilot=autopilot,
            clock=world,
            outputs=records,
        )
        for k in range(TICKS):
            world.k = k
            if flood == "monitoring":
                for rid in NEIGHBOUR_IDS:
                    for _ in range(FLOOD_TELEMETRY_PER_TICK):
                        random_telemetry(monitoring[rid], rng, world.now_s)
                    for _ in range(FLOOD_EVENTS_PER_TICK):
                        monitoring[rid].event(
                            timestamp_s=world.now_s,
                            severity="warning",
                            code="z_spike",
                            text=f"z={rng.normal():.6g}",
                        )
                    for _ in range(FLOOD_GARBAGE_PER_TICK):
                        garbage[rid].put(bytes(rng.integers(0, 256, 64, dtype=np.uint8)))
                    flood_sent += (
                        FLOOD_TELEMETRY_PER_TICK + FLOOD_EVENTS_PER_TICK + FLOOD_GARBAGE_PER_TICK
                    )
            elif spoof is not None:
                north_m, east_m = (float(v) for v in rng.normal(0.0, 2.0, 2))
                pose_resends += deliver(
                    partial(spoof.publish, Pose2D(north_m, east_m, 0.0, 0.0, world.now_s)),
                    partial(witness.has_seen_spoof, world.now_s),
                    f"tick {k}: the spoof",
                )
                flood_sent += 1
            for rid in NEIGHBOUR_IDS:
                pose = neighbour_pose_at(rid, k)
                pose_resends += deliver(
                    partial(publishers[rid].publish, pose),
                    partial(poses.holds, rid, pose.timestamp_s),
                    f"tick {k}: the tracker holds {rid}'s pose",
                )
            wait_until(partial(witness.has_seen, flood_sent), f"tick {k}: the flood arrived")
            agent.tick(world.now_s)
        flood_seen = witness.count
        refusals = dict(tracker.book.refusals)
    return Mission(
        autopilot.commands,
        records.ticks,
        flood_sent,
        flood_seen,
        poses.decoded,
        refusals,
        pose_resends,
    )


@pytest.fixture(scope="module")
def quiet(peers: tuple[zenoh.Session, zenoh.Session]) -> Mission:
    return fly(peers, "none")


def test_the_scripted_mission_moves_the_agent(quiet: Mission) -> None:
    """The comparison is worth something only if the setpoints depend on the inputs."""
    velocities = [c for c in quiet.commands if c[0] == "velocity"]
    assert len(quiet.commands) == TICKS
    assert len(velocities) >= TICKS // 2
    assert len({(vn, ve) for _, vn, ve in velocities}) == len(velocities)  # all differ
    assert all(len(t.neighbours) == len(NEIGHBOUR_IDS) for t in quiet.ticks)
    assert quiet.flood_sent == quiet.flood_seen == 0


def test_flood_of_telemetry_with_random_field_values_leaves_setpoints_identical(
    peers: tuple[zenoh.Session, zenoh.Session], quiet: Mission
) -> None:
    flooded = fly(peers, "monitoring")
    per_tick = len(NEIGHBOUR_IDS) * (
        FLOOD_TELEMETRY_PER_TICK + FLOOD_EVENTS_PER_TICK + FLOOD_GARBAGE_PER_TICK
    )
    assert flooded.flood_sent == TICKS * per_tick
    assert flooded.flood_seen == flooded.flood_sent  # all of it reached the agent's session
    assert flooded.commands == quiet.commands  # exact: floats compared with ==
    assert [t.neighbours for t in flooded.ticks] == [t.neighbours for t in quiet.ticks]
    assert [t.output.z_estimate.tolist() for t in flooded.ticks] == [
        t.output.z_estimate.tolist() for t in quiet.ticks
    ]
    # Nothing but the neighbours' poses reached the tracker: no refusal, no extra decode
    # (a resent pose may be decoded twice when the first copy was late rather than lost).
    for mission in (quiet, flooded):
        sent = TICKS * len(NEIGHBOUR_IDS) + mission.pose_resends
        assert TICKS * len(NEIGHBOUR_IDS) <= mission.poses_decoded <= sent
    assert flooded.refusals == quiet.refusals == {}


def test_control_a_spoofed_pose_does_change_the_setpoints(
    peers: tuple[zenoh.Session, zenoh.Session], quiet: Mission
) -> None:
    """The harness is able to fail: input that does reach the agent shows up in its commands."""
    spoofed = fly(peers, "spoofed_pose")
    assert spoofed.flood_seen == spoofed.flood_sent == TICKS
    assert spoofed.commands != quiet.commands
    assert any(SPOOF_ID in {n.robot_id for n in t.neighbours} for t in spoofed.ticks)
