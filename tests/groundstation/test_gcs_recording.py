"""The ground station in-process against real Zenoh publishers on loopback: it records every
message, counts bad ones without stopping, tracks liveliness, and writes an MCAP file that
mcap's Python reader (indexed and streaming) and the TypeScript @mcap/core both read."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import pytest
import zenoh
from mcap.reader import NonSeekingReader, SeekingReader
from waiting import scaled, wait_for

from drivers.zenoh_link.keys import pose_key
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.publish import (
    MONITORING_DELIVERY,
    MonitoringPublisher,
    Presence,
    declare_publisher,
)
from groundstation.recording import GcsRecording
from groundstation.station import GroundStation, StationSettings
from onboard.interfaces import Pose2D

ROBOTS = ("b1", "b2", "b3")
STEPS = 40


@contextmanager
def running_station(session: Any, out_dir: Path) -> Iterator[GroundStation]:
    """A ground station recording into ``out_dir`` on its own thread; stopped on exit."""
    with GcsRecording.open(out_dir, swarm_id="test") as recording:
        station = GroundStation(
            StationSettings(swarm_id="test"),
            session,
            recording,
            recording_name=str(recording.path),
        )
        thread = threading.Thread(target=station.run, daemon=True)
        thread.start()
        try:
            assert station.ready.wait(scaled(10.0)), "the ground station never became ready"
            yield station
        finally:
            station.stop()
            thread.join(10)
            assert not thread.is_alive()


def publish_swarm(session: Any, steps: int) -> int:
    """Poses, telemetry and one event from each robot; returns how many were sent.

    Poses go out RELIABLE + BLOCK here, not with the agents' DROP policy: under a loaded CPU
    DROP may shed a burst of poses at the sender, and this test is about the receiver.
    """
    sent = 0
    with ExitStack() as stack:
        poses = {
            r: declare_publisher(session, pose_key("test", r), MONITORING_DELIVERY) for r in ROBOTS
        }
        for publisher in poses.values():
            stack.callback(publisher.undeclare)
        monitors = {
            r: stack.enter_context(MonitoringPublisher(session, swarm_id="test", robot_id=r))
            for r in ROBOTS
        }
        for k in range(steps):
            for i, robot_id in enumerate(ROBOTS):
                pose = Pose2D(float(i), 0.1 * k, 0.0, 1.0, 0.01 * k)
                message = PoseMessage.from_pose2d(
                    pose, robot_id=robot_id, seq=k, wall_time_s=time.time(), frame_id="local_ned"
                )
                poses[robot_id].put(message.encode())
                monitors[robot_id].telemetry(
                    timestamp_s=0.01 * k,
                    z_measured=1.0 + k,
                    loop_rate_hz=50.0,
                    neighbour_ids=tuple(r for r in ROBOTS if r != robot_id),
                )
                sent += 2
        for robot_id in ROBOTS:
            monitors[robot_id].event(timestamp_s=1.0, severity="warning", code="test", text="hi")
            sent += 1
    return sent


def topics_in_file(path: Path, streaming: bool) -> dict[str, int]:
    counts: dict[str, int] = {}
    with path.open("rb") as stream:
        reader = NonSeekingReader(stream) if streaming else SeekingReader(stream)
        for _, channel, message in reader.iter_messages():
            json.loads(message.data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


EXPECTED = {
    **{f"/{r}/pose": STEPS for r in ROBOTS},
    **{f"/{r}/telemetry": STEPS for r in ROBOTS},
    **{f"/{r}/event": 1 for r in ROBOTS},
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, loopback: Any) -> dict[str, Any]:
    """One recording session shared by the checks below (a module-scoped Zenoh pair)."""
    from drivers.zenoh_link.session import open_session

    out_dir = tmp_path_factory.mktemp("gcs")
    port = loopback.free_port()
    with (
        open_session(loopback.listener(port)) as gcs_session,
        open_session(loopback.connector(port)) as robot_session,
        running_station(gcs_session, out_dir) as station,
    ):
        # Anything reaching the robots' session from elsewhere came from the ground station.
        from_gcs: list[str] = []
        observer = robot_session.declare_subscriber(
            "**",
            lambda sample: from_gcs.append(str(sample.key_expr)),
            allowed_origin=zenoh.Locality.REMOTE,
        )
        with Presence(robot_session, swarm_id="test", robot_id="b9"):
            wait_for(lambda: any(s.alive for s in station.state.snapshot(0.0)), 10, "token")
            loopback.wait_for_subscriber(robot_session, "swarm/test/b1/pose")
            sent = publish_swarm(robot_session, STEPS)
            # A malformed payload and a robot speaking for another: counted, never fatal.
            # BLOCK, as publish_swarm's: a session put defaults to DROP, which may shed these
            # two right after the burst, and the test counts them exactly.
            block = zenoh.CongestionControl.BLOCK
            robot_session.put("swarm/test/b1/pose", b"{not json", congestion_control=block)
            robot_session.put(
                "swarm/test/b2/telemetry", b'{"schema_version": 1}', congestion_control=block
            )
            wait_for(
                lambda: station.ingest.counters.received >= sent + 2,
                20,
                f"all {sent + 2} messages",
            )
        wait_for(lambda: station.ingest.counters.liveliness_changes >= 2, 10, "token drop")
        observer.undeclare()
        snapshot = {s.robot_id: s for s in station.state.snapshot(time.monotonic())}
        counters = station.ingest.counters
    return {
        "out": out_dir,
        "sent": sent,
        "counters": counters,
        "robots": snapshot,
        "from_gcs": from_gcs,
    }


def test_every_valid_message_is_recorded_and_bad_ones_counted(recorded: dict[str, Any]) -> None:
    counters = recorded["counters"]
    assert counters.recorded == recorded["sent"]
    assert counters.bad == 2
    assert set(counters.bad_by_kind) == {"MalformedMessageError", "FieldError"}
    assert counters.record_failures == 0


def test_ground_station_never_publishes(recorded: dict[str, Any]) -> None:
    assert recorded["from_gcs"] == []


def test_liveliness_token_seen_and_its_loss_noticed(recorded: dict[str, Any]) -> None:
    assert recorded["robots"]["b9"].alive is False
    assert recorded["robots"]["b1"].neighbour_ids == ("b2", "b3")


def test_file_reads_indexed_and_streaming_with_one_channel_per_robot_and_topic(
    recorded: dict[str, Any],
) -> None:
    (path,) = sorted(recorded["out"].glob("*.mcap"))
    assert topics_in_file(path, streaming=False) == EXPECTED
    assert topics_in_file(path, streaming=True) == EXPECTED
    with path.open("rb") as stream:
        summary = SeekingReader(stream).get_summary()
    assert summary is not None
    assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
    assert {c.message_encoding for c in summary.channels.values()} == {"json"}


def test_file_reads_with_the_typescript_reader(
    recorded: dict[str, Any], ts_mcap_reader: Callable[[Path], dict[str, Any]]
) -> None:
    (path,) = sorted(recorded["out"].glob("*.mcap"))
    result = ts_mcap_reader(path)
    assert "error" not in result["indexed"], result["indexed"]
    assert "error" not in result["stream"], result["stream"]
    assert result["indexed"]["byTopic"] == EXPECTED
    assert result["stream"]["byTopic"] == EXPECTED
    assert result["stream"]["done"] is True
    assert {s["encoding"] for s in result["indexed"]["schemas"]} == {"jsonschema"}
