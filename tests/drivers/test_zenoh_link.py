"""Pose exchange over real Zenoh sessions on 127.0.0.1: discovery, liveliness, staleness,
and the geometry-only rule (telemetry never reaches the neighbour tracker)."""

from __future__ import annotations

import json
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack

import pytest
import zenoh
from waiting import wait_for

from drivers.zenoh_link import keys
from drivers.zenoh_link.config import EmbeddedSession, PeerSession, ZenohConfig
from drivers.zenoh_link.messages import PoseMessage, TelemetryMessage
from drivers.zenoh_link.neighbours import NeighbourTracker
from drivers.zenoh_link.policy import KNearest
from drivers.zenoh_link.publish import MonitoringPublisher, PosePublisher, Presence
from drivers.zenoh_link.session import open_session
from onboard.interfaces import Pose2D

pytestmark = pytest.mark.timeout(60)
SWARM = "t"
FRAME = "local_ned"
Sessions = tuple[zenoh.Session, zenoh.Session]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def wait_until(condition: Callable[[], bool], timeout_s: float = 10.0) -> None:
    """Poll until ``condition`` holds; fail the test after the scaled ``timeout_s``."""
    wait_for(condition, timeout_s, "the condition")


class FixedPose:
    """An OwnPoseSource that reports a pose the test sets."""

    def __init__(self, pose: Pose2D | None) -> None:
        self.pose = pose

    def latest_pose(self) -> Pose2D | None:
        return self.pose


@pytest.fixture(params=["embedded", "peers-scouting-off"])
def two_sessions(request: pytest.FixtureRequest) -> Iterator[tuple[zenoh.Session, zenoh.Session]]:
    """Two peers on 127.0.0.1 and free ports, in the two ways the transport is deployed.

    embedded: the first holds the rendezvous port, the second joins it (gossip on).
    peers-scouting-off: explicit listen/connect endpoints, multicast and gossip both off.
    """
    port = free_port()
    if request.param == "embedded":
        first_config = second_config = ZenohConfig(
            swarm_id=SWARM, session=EmbeddedSession(rendezvous_port=port)
        )
    else:
        endpoint = f"tcp/127.0.0.1:{port}"
        first_config = ZenohConfig(
            swarm_id=SWARM, session=PeerSession(listen=(endpoint,), gossip=False)
        )
        second_config = ZenohConfig(
            swarm_id=SWARM, session=PeerSession(connect=(endpoint,), gossip=False)
        )
    with open_session(first_config) as first, open_session(second_config) as second:
        yield first, second


def tracker_for(
    session: zenoh.Session, robot_id: str = "b2", max_pose_age_s: float = 5.0, **kwargs: object
) -> NeighbourTracker:
    return NeighbourTracker(
        session,
        swarm_id=SWARM,
        own_robot_id=robot_id,
        own_pose=FixedPose(Pose2D(1.0, 1.0, 0.0, 0.0, 0.0)),
        frame_id=FRAME,
        max_pose_age_s=max_pose_age_s,
        **kwargs,  # type: ignore[arg-type]
    )


def publisher_for(session: zenoh.Session, robot_id: str = "b1") -> PosePublisher:
    return PosePublisher(session, swarm_id=SWARM, robot_id=robot_id, frame_id=FRAME, rate_hz=50)


def test_a_neighbour_pose_arrives_as_an_offset_from_the_own_pose(two_sessions: Sessions) -> None:
    first, second = two_sessions
    with (
        tracker_for(second) as tracker,
        Presence(first, swarm_id=SWARM, robot_id="b1"),
        publisher_for(first) as publisher,
    ):

        def arrived() -> bool:
            publisher.publish(Pose2D(4.0, -2.0, 0.1, 0.0, time.monotonic()))
            return bool(tracker.neighbour_offsets(time.monotonic()))

        wait_until(arrived)
        (offset,) = tracker.neighbour_offsets(time.monotonic())
        assert (offset.robot_id, offset.north_m, offset.east_m) == ("b1", 3.0, -3.0)
        assert 0.0 <= offset.age_s < 1.0


def test_every_received_pose_reaches_the_observer_with_its_fate(two_sessions: Sessions) -> None:
    first, second = two_sessions
    seen: list[tuple[int, bool]] = []

    def observe(message: PoseMessage, received_s: float, kept: bool) -> None:
        seen.append((message.seq, kept))
        raise RuntimeError("a failing black box must not stop the tracker")

    with (
        tracker_for(second, on_pose=observe) as tracker,
        Presence(first, swarm_id=SWARM, robot_id="b1"),
        publisher_for(first) as publisher,
    ):

        def arrived() -> bool:
            publisher.publish(Pose2D(0.0, 0.0, 0.0, 0.0, 0.0))
            return bool(tracker.neighbour_offsets(time.monotonic()))

        wait_until(arrived)
        replayed = PoseMessage.from_pose2d(
            Pose2D(9.0, 9.0, 0.0, 0.0, 0.0), robot_id="b1", seq=0, wall_time_s=0.0, frame_id=FRAME
        )
        publisher.publish(Pose2D(0.0, 0.0, 0.0, 0.0, 0.0))  # seq >= 1: the held one is newer
        wait_until(
            lambda: first.put(keys.pose_key(SWARM, "b1"), replayed.encode()) or (0, False) in seen
        )
        assert any(kept for _, kept in seen)
        assert tracker.neighbour_offsets(time.monotonic())[0].north_m == -1.0


def test_a_neighbour_leaves_at_once_when_its_liveliness_token_goes(two_sessions: Sessions) -> None:
    first, second = two_sessions
    # Poses stay fresh for a minute, so only the token's loss can remove the robot.
    with tracker_for(second, max_pose_age_s=60.0) as tracker, publisher_for(first) as publisher:
        presence = Presence(first, swarm_id=SWARM, robot_id="b1").__enter__()
        try:

            def visible() -> bool:
                publisher.publish(Pose2D(0.0, 0.0, 0.0, 0.0, time.monotonic()))
                return [o.robot_id for o in tracker.neighbour_offsets(time.monotonic())] == ["b1"]

            wait_until(visible)
        finally:
            presence.__exit__(None, None, None)
        # The pose held is fresh, yet the robot must go when the token does. The deadline only
        # allows for the undeclaration's propagation on a loaded machine; staleness would take
        # 60 s.
        wait_until(lambda: "b1" not in tracker.book.alive_ids(), timeout_s=10.0)
        assert tracker.neighbour_offsets(time.monotonic()) == []


def test_a_late_tracker_learns_existing_tokens(two_sessions: Sessions) -> None:
    first, second = two_sessions
    with Presence(first, swarm_id=SWARM, robot_id="b1"):
        # Wait until the token is visible to the other session before subscribing late.
        wait_until(
            lambda: bool(list(second.liveliness().get(keys.all_liveliness_key(SWARM), timeout=1.0)))
        )
        with tracker_for(second) as tracker:
            wait_until(lambda: "b1" in tracker.book.alive_ids())


def test_a_stale_pose_is_dropped_by_receive_time(two_sessions: Sessions) -> None:
    first, second = two_sessions
    kept_at: dict[int, float] = {}  # seq -> receive time, of the poses the tracker kept

    def observe(message: PoseMessage, received_s: float, kept: bool) -> None:
        if kept:
            kept_at[message.seq] = received_s

    with (
        tracker_for(second, max_pose_age_s=0.2, on_pose=observe) as tracker,
        Presence(first, swarm_id=SWARM, robot_id="b1"),
        publisher_for(first) as publisher,
    ):
        sent: list[tuple[int, float]] = []  # (seq, monotonic time published)

        def last_one_held() -> bool:
            # One pose at a time, until the last one sent has been kept: the link delivers in
            # order, so no older pose can replace it afterwards, and its receive time is the
            # held pose's. Another is sent only if one is lost (DROP) or still in flight.
            if "b1" in tracker.book.alive_ids() and sent and sent[-1][0] in kept_at:
                return True
            if not sent or time.monotonic() - sent[-1][1] > 0.1:
                message = publisher.publish(Pose2D(0.0, 0.0, 0.0, 0.0, 0.0))
                sent.append((message.seq, time.monotonic()))
            return False

        wait_until(last_one_held)
        # Ages on the receiver's clock from that receive time, whatever the test thread's
        # scheduling: visible under max_pose_age_s, dropped beyond it.
        received_s = kept_at[sent[-1][0]]
        assert tracker.neighbour_offsets(received_s + 0.1)
        assert tracker.neighbour_offsets(received_s + 0.25) == []


def test_telemetry_and_events_never_reach_the_neighbour_tracker(two_sessions: Sessions) -> None:
    first, second = two_sessions
    for subscribed in tracker_for(second).subscribed_key_exprs:
        for topic in keys.MONITORING_TOPICS:
            assert not zenoh.KeyExpr(subscribed).intersects(
                zenoh.KeyExpr(keys.topic_key(SWARM, "b1", topic))
            )
    ground_got: list[str] = []
    with ExitStack() as stack:
        tracker = stack.enter_context(tracker_for(second))
        stack.enter_context(Presence(first, swarm_id=SWARM, robot_id="b1"))
        monitoring = stack.enter_context(MonitoringPublisher(first, swarm_id=SWARM, robot_id="b1"))
        # A witness subscriber on the same session as the tracker proves the flood arrived.
        stack.enter_context(
            second.declare_subscriber(
                keys.all_topics_key(SWARM, "telemetry"),
                lambda sample: ground_got.append(str(sample.key_expr)),
            )
        )
        # BLOCK, like the monitoring publisher: the flood is counted exactly below, and a
        # declared publisher's default (DROP) may shed part of it on a loaded machine.
        garbage = first.declare_publisher(
            keys.telemetry_key(SWARM, "b1"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        wait_until(lambda: "b1" in tracker.book.alive_ids())
        # Until the witness's subscription has reached `first`, puts are not routed to it.
        wait_until(lambda: garbage.put(b"probe") or bool(ground_got))
        already = len(ground_got)
        for step in range(500):
            monitoring.telemetry(
                timestamp_s=float(step), z_measured=1e9 * step, q=(1.0, 0.0), loop_rate_hz=1e6
            )
            garbage.put(b"not even json")
        wait_until(lambda: len(ground_got) >= already + 1000)
        garbage.undeclare()
        assert tracker.book.refusals == {}
        assert tracker.book.visible(time.monotonic()) == []


def test_garbage_on_a_pose_key_is_counted_not_raised(two_sessions: Sessions) -> None:
    first, second = two_sessions
    with tracker_for(second) as tracker:
        key = keys.pose_key(SWARM, "b1")

        def refused() -> bool:
            first.put(key, b'{"schema_version": 1, "robot_id": "b1"}')
            return tracker.book.refusals["FieldError"] > 0

        wait_until(refused)
        assert key in (tracker.book.last_refusal or "")
        assert tracker.book.visible(time.monotonic()) == []


def test_the_tracker_applies_its_neighbour_policy(two_sessions: Sessions) -> None:
    first, second = two_sessions
    with ExitStack() as stack:
        tracker = stack.enter_context(tracker_for(second, policy=KNearest(k=2)))
        publishers = []
        for index, robot_id in enumerate(["b1", "b3", "b4"]):
            stack.enter_context(Presence(first, swarm_id=SWARM, robot_id=robot_id))
            publishers.append((index, stack.enter_context(publisher_for(first, robot_id))))

        def all_three() -> bool:
            for index, publisher in publishers:
                publisher.publish(Pose2D(1.0 + 10.0 * index, 1.0, 0.0, 0.0, 0.0))
            return len(tracker.book.visible(time.monotonic())) == 3

        wait_until(all_three)
        assert [o.robot_id for o in tracker.neighbour_offsets(time.monotonic())] == ["b1", "b3"]


def test_monitoring_publisher_delivers_every_message_in_order(two_sessions: Sessions) -> None:
    first, second = two_sessions
    received: list[TelemetryMessage] = []
    count = 3000
    with second.declare_subscriber(
        keys.telemetry_key(SWARM, "b1"),
        lambda sample: received.append(TelemetryMessage.decode(sample.payload.to_bytes())),
    ):
        # Wait until the subscription has propagated before the burst.
        probe = first.declare_publisher(keys.telemetry_key(SWARM, "b1"))
        ready = TelemetryMessage(robot_id="b1", seq=0, timestamp_s=1e6, wall_time_s=0.0)
        wait_until(lambda: probe.put(ready.encode()) or bool(received))
        probe.undeclare()
        with MonitoringPublisher(
            first, swarm_id=SWARM, robot_id="b1", queue_size=count
        ) as monitoring:
            for step in range(count):
                monitoring.telemetry(timestamp_s=float(step), deadline_overruns=step)
        burst = lambda: [m for m in received if m.timestamp_s < 1e6]  # noqa: E731
        wait_until(lambda: len(burst()) >= count)
        assert monitoring.dropped_count == 0
    assert [m.seq for m in burst()] == list(range(count))


def test_monitoring_overflow_is_counted_never_blocking(two_sessions: Sessions) -> None:
    first, second = two_sessions
    received: list[bytes] = []
    count = 3000
    with second.declare_subscriber(
        keys.telemetry_key(SWARM, "b1"), lambda sample: received.append(b"")
    ):
        with MonitoringPublisher(first, swarm_id=SWARM, robot_id="b1", queue_size=1) as monitoring:
            for step in range(count):
                monitoring.telemetry(timestamp_s=float(step))
        assert monitoring.dropped_count > 0
        # Whatever was not dropped is delivered (the subscriber may still be propagating, so
        # at most the dropped ones and those sent before it was matched are missing).
        assert monitoring.dropped_count < count


def test_pose_publisher_keeps_its_rate_and_numbers_its_poses() -> None:
    config = ZenohConfig(session=EmbeddedSession(rendezvous_port=free_port()))
    with open_session(config) as session, publisher_for(session) as publisher:
        pose = Pose2D(0.0, 0.0, 0.0, 0.0, 0.0)
        # A 200 Hz loop over one second publishes at 50 Hz: every fourth tick.
        sent = [publisher.publish_if_due(pose, tick / 200.0) for tick in range(200)]
        messages = [m for m in sent if m is not None]
        assert len(messages) == 50
        assert [m.seq for m in messages] == list(range(50))
        assert all(isinstance(m, PoseMessage) for m in messages)


def test_the_embedded_mesh_survives_the_rendezvous_holder() -> None:
    config = ZenohConfig(swarm_id=SWARM, session=EmbeddedSession(rendezvous_port=free_port()))
    holder = open_session(config)
    try:
        with (
            open_session(config) as second,
            open_session(config) as third,
            tracker_for(third, "b3") as tracker,
            Presence(second, swarm_id=SWARM, robot_id="b2"),
            publisher_for(second, "b2") as publisher,
        ):

            def sees_b2() -> bool:
                publisher.publish(Pose2D(0.0, 0.0, 0.0, 0.0, 0.0))
                return bool(tracker.book.visible(time.monotonic()))

            wait_until(sees_b2)
            holder.close()
            tracker.book.disappeared("b2")  # forget the pose held; b2 stays alive
            tracker.book.appeared("b2")
            wait_until(sees_b2)
    finally:
        if not holder.is_closed():
            holder.close()


def test_zenoh_json_of_embedded_is_loopback_with_multicast_off() -> None:
    from drivers.zenoh_link.config import zenoh_json

    document = zenoh_json(EmbeddedSession(rendezvous_port=7447), block_timeout_s=0.5)
    assert document["mode"] == "peer"
    assert document["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert document["scouting"]["multicast"]["enabled"] is False
    assert document["scouting"]["gossip"]["enabled"] is True
    zenoh.Config.from_json5(json.dumps(document))


def _mesh_complete(sessions: list[zenoh.Session], timeout_s: float) -> None:
    """Every session receives every other session's samples (Zenoh peers do not forward)."""
    received: list[set[str]] = [set() for _ in sessions]
    with ExitStack() as stack:
        for session, got in zip(sessions, received, strict=True):

            def collect(sample: zenoh.Sample, got: set[str] = got) -> None:
                got.add(str(sample.key_expr))

            stack.enter_context(session.declare_subscriber("mesh/*", collect))
        publishers = [
            stack.enter_context(session.declare_publisher(f"mesh/{index}"))
            for index, session in enumerate(sessions)
        ]

        def complete() -> bool:
            for publisher in publishers:
                publisher.put(b"x")
            return all(len(got) == len(sessions) for got in received)

        wait_until(complete, timeout_s=timeout_s)


def test_four_embedded_sessions_form_a_full_mesh_through_the_rendezvous() -> None:
    config = ZenohConfig(session=EmbeddedSession(rendezvous_port=free_port()))
    with ExitStack() as stack:
        sessions = [stack.enter_context(open_session(config)) for _ in range(4)]
        started_s = time.monotonic()
        _mesh_complete(sessions, timeout_s=10.0)
        print(f"full mesh of 4 in {time.monotonic() - started_s:.3f} s")


def test_a_new_process_takes_the_rendezvous_over_and_the_others_reconnect() -> None:
    config = ZenohConfig(session=EmbeddedSession(rendezvous_port=free_port()))
    holder = open_session(config)
    try:
        with open_session(config) as second, open_session(config) as third:
            holder.close()
            # The newcomer finds the port free, binds it, and the others' connectors retry.
            with open_session(config) as newcomer:
                _mesh_complete([second, third, newcomer], timeout_s=20.0)
    finally:
        if not holder.is_closed():
            holder.close()
