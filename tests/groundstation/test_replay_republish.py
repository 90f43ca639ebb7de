"""Re-publishing a recording over Zenoh reaches a subscriber, on schedule, and refuses to
feed recorded poses into a swarm whose robots are alive."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from waiting import scaled, wait_for

from drivers.zenoh_link.keys import liveliness_key
from drivers.zenoh_link.messages import PoseMessage, TelemetryMessage
from groundstation.recording import GcsRecording
from groundstation.replay.cli import replay_command
from groundstation.replay.recording import load_recordings
from groundstation.replay.republish import LiveSwarmError, Republisher, live_robots
from groundstation.station import GroundStation, StationSettings

T0_NS = 1_800_000_000 * 10**9


@pytest.fixture
def two_second_run(tmp_path: Path) -> Path:
    """Two robots, a pose and a telemetry message each every 0.1 s for 2 s."""
    with GcsRecording.open(tmp_path) as recording:
        for k in range(20):
            for robot in ("b1", "b2"):
                for message in (
                    PoseMessage(
                        robot_id=robot,
                        seq=k,
                        timestamp_s=k / 10,
                        wall_time_s=1.8e9,
                        frame_id="local_ned",
                        north_m=k,
                        east_m=0.0,
                        vn_mps=0.0,
                        ve_mps=0.0,
                    ),
                    TelemetryMessage(
                        robot_id=robot,
                        seq=k,
                        timestamp_s=k / 10,
                        wall_time_s=1.8e9,
                        loop_rate_hz=50.0,
                    ),
                ):
                    recording.record(message, message.encode(), T0_NS + k * 100_000_000)
        path = recording.path
    assert path is not None
    return path


def test_republished_run_reaches_a_subscriber_in_order_at_the_chosen_speed(
    peer_pair: tuple[Any, Any], two_second_run: Path, loopback: Any
) -> None:
    watcher, replayer = peer_pair
    received: list[tuple[str, bytes]] = []
    done = threading.Event()

    def on_sample(sample: Any) -> None:
        received.append((str(sample.key_expr), sample.payload.to_bytes()))
        if len(received) == 80:
            done.set()

    subscriber = watcher.declare_subscriber("swarm/replay/**", on_sample)
    try:
        loopback.wait_for_subscriber(replayer, "swarm/replay/b1/pose")
        records = load_recordings([two_second_run]).records
        started = time.monotonic()
        result = Republisher(replayer, "replay", speed=4.0).run(records)
        elapsed_s = time.monotonic() - started
        assert done.wait(scaled(10.0)), f"only {len(received)} of 80 arrived"
    finally:
        subscriber.undeclare()
    assert result.messages == 80
    # 1.9 s of recording at 4x: 0.475 s. The upper bound leaves a loaded machine room
    # (declaring publishers and tokens, late wake-ups) yet fails a replay at 1x (1.9 s).
    assert 0.47 <= result.duration_s <= 1.5
    assert elapsed_s >= 0.45
    assert [payload for _, payload in received] == [r.payload for r in records]
    assert received[0][0] == "swarm/replay/b1/pose"


def test_republish_refuses_a_swarm_with_live_robots(
    peer_pair: tuple[Any, Any], two_second_run: Path
) -> None:
    live_side, replayer = peer_pair
    token = live_side.liveliness().declare_token(liveliness_key("field", "b7"))
    try:
        wait_for(
            lambda: live_robots(replayer, "field") == ["b7"],
            10.0,
            "the live robot b7",
            last_seen=lambda: live_robots(replayer, "field"),
        )
        republisher = Republisher(replayer, "field")
        with pytest.raises(LiveSwarmError, match="refusing"):
            republisher.run(load_recordings([two_second_run]).records)
    finally:
        token.undeclare()


def test_speed_must_be_positive(peer_pair: tuple[Any, Any]) -> None:
    with pytest.raises(ValueError, match="speed"):
        Republisher(peer_pair[0], "replay", speed=0.0)


def test_ground_station_watches_a_republished_run_as_if_live(
    peer_pair: tuple[Any, Any], two_second_run: Path, loopback: Any, tmp_path: Path
) -> None:
    watcher, replayer = peer_pair
    with GcsRecording.open(tmp_path / "watched") as recording:
        station = GroundStation(StationSettings(swarm_id="replay"), watcher, recording)
        thread = threading.Thread(target=station.run, daemon=True)
        thread.start()
        try:
            assert station.ready.wait(scaled(10.0))
            loopback.wait_for_subscriber(replayer, "swarm/replay/b1/pose")
            Republisher(replayer, "replay", speed=8.0).run(
                load_recordings([two_second_run]).records
            )
            wait_for(
                lambda: station.ingest.counters.recorded >= 80,
                10.0,
                "the station to record the whole run (80 messages)",
                last_seen=lambda: station.ingest.counters.recorded,
            )
            # The replayed robots held tokens, dropped at the end as when agents stop.
            wait_for(
                lambda: all(s.alive is False for s in station.state.snapshot(0.0)),
                10.0,
                "the replayed robots to go away",
                last_seen=lambda: station.state.snapshot(0.0),
            )
        finally:
            station.stop()
            thread.join(10)
    robots = {s.robot_id: s for s in station.state.snapshot(time.monotonic())}
    assert sorted(robots) == ["b1", "b2"]
    assert robots["b1"].position_m == (19.0, 0.0)
    assert station.ingest.counters.liveliness_changes == 4  # two robots came and went


def test_replay_command_republishes(loopback: Any, two_second_run: Path, tmp_path: Path) -> None:
    from drivers.zenoh_link.session import open_session

    port = loopback.free_port()
    config_path = tmp_path / "replayer.yaml"
    config_path.write_text(loopback.yaml(loopback.connector(port, "replay")))
    received: list[str] = []
    with open_session(loopback.listener(port, "replay")) as watcher:
        subscriber = watcher.declare_subscriber(
            "swarm/replay/**", lambda sample: received.append(str(sample.key_expr))
        )
        try:
            result = CliRunner().invoke(
                replay_command,
                [
                    str(two_second_run),
                    "--republish",
                    "--speed",
                    "20",
                    "--zenoh-config",
                    str(config_path),
                ],
            )
            assert result.exit_code == 0, result.output
            assert "republished 80 messages" in result.output
            wait_for(
                lambda: len(received) >= 80,
                10.0,
                "80 republished messages",
                last_seen=lambda: len(received),
            )
        finally:
            subscriber.undeclare()
