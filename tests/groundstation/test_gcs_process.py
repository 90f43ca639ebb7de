"""``swarm gcs`` as a real process on loopback: a clean stop on SIGTERM leaves a complete,
indexed file; a SIGKILL loses at most the last second, at low and high message rates; a
restarted ground station records into the next file and the robots do not notice; a
recording that hits the file size limit (as a full disk would fail it) is reported as
incomplete by the station, its summary and its exit code, and keeps what it wrote."""

from __future__ import annotations

import json
import os
import queue
import resource
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

import pytest
from waiting import scaled, wait_for

from drivers.mcap_log.errors import TruncatedLogError
from drivers.mcap_log.reader import read_log
from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.keys import telemetry_key
from drivers.zenoh_link.messages import TelemetryMessage
from drivers.zenoh_link.publish import MONITORING_DELIVERY, declare_publisher

SWARM_ID = "test"


@contextmanager
def gcs_process(
    out_dir: Path, config_path: Path, *extra: str, preexec_fn: Callable[[], None] | None = None
) -> Iterator[subprocess.Popen[str]]:
    """``swarm gcs --no-tui`` connecting to the test's session; killed by PID on exit."""
    command = [
        sys.executable,
        "-c",
        "from onboard.cli import main; main()",
        "gcs",
        "--zenoh-config",
        str(config_path),
        "--out",
        str(out_dir),
        "--no-tui",
        "--no-rerun",
        *extra,
    ]
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        preexec_fn=preexec_fn,  # noqa: PLW1509 - only setrlimit and signal, no threads yet
    )
    lines: queue.Queue[str] = queue.Queue()

    def pump(stdout: IO[str]) -> None:
        for line in stdout:
            lines.put(line)

    assert process.stdout is not None
    threading.Thread(target=pump, args=(process.stdout,), daemon=True).start()
    process.output_lines = lines  # type: ignore[attr-defined]
    try:
        # Generous: importing zenoh, rerun and mcap takes seconds on a loaded machine.
        deadline = time.monotonic() + scaled(60.0)
        while True:
            try:
                line = lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError("swarm gcs never said it was listening") from None
            if line.startswith("gcs: listening"):
                break
        yield process
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(scaled(10.0))


def output_of(process: subprocess.Popen[str]) -> str:
    lines: queue.Queue[str] = process.output_lines  # type: ignore[attr-defined]
    collected = []
    while not lines.empty():
        collected.append(lines.get())
    return "".join(collected)


class Robot:
    """One robot's telemetry publisher on the test's session, remembering when it sent what."""

    def __init__(self, session: Any, robot_id: str = "b1") -> None:
        self.robot_id = robot_id
        self._publisher = declare_publisher(
            session, telemetry_key(SWARM_ID, robot_id), MONITORING_DELIVERY
        )
        self.sent_wall_s: dict[int, float] = {}

    def send(self) -> None:
        seq = len(self.sent_wall_s)
        now = time.time()
        message = TelemetryMessage(
            robot_id=self.robot_id,
            seq=seq,
            timestamp_s=time.monotonic(),
            wall_time_s=now,
            z_measured=0.5,
            loop_rate_hz=50.0,
        )
        self._publisher.put(message.encode())
        self.sent_wall_s[seq] = now

    def close(self) -> None:
        self._publisher.undeclare()


def recorded_seqs(out_dir: Path) -> list[int]:
    seqs = []
    for path in sorted(out_dir.glob("*.mcap")):
        for message in read_log(path).messages:
            seqs.append(int(message.json()["seq"]))
    return seqs


@pytest.fixture
def robot_side(loopback: Any, tmp_path: Path) -> Iterator[tuple[Any, Path]]:
    """The robots' session listening on a free port, and a gcs config connecting to it."""
    from drivers.zenoh_link.session import open_session

    port = loopback.free_port()
    config_path = tmp_path / "gcs-zenoh.yaml"
    gcs_config = ZenohConfig(
        swarm_id=SWARM_ID,
        session=PeerSession(connect=(f"tcp/127.0.0.1:{port}",), gossip=False),
    )
    config_path.write_text(loopback.yaml(gcs_config))
    with open_session(loopback.listener(port, SWARM_ID)) as session:
        yield session, config_path


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_signal_closes_the_file_cleanly_with_every_message(
    robot_side: tuple[Any, Path], tmp_path: Path, loopback: Any, signum: int
) -> None:
    session, config_path = robot_side
    out_dir = tmp_path / "rec"
    rrd = tmp_path / "view.rrd"
    robot = Robot(session)
    with gcs_process(out_dir, config_path, "--rrd", str(rrd)) as gcs:
        loopback.wait_for_subscriber(session, telemetry_key(SWARM_ID, "b1"))
        for _ in range(300):
            robot.send()
        # The open file is readable by the streaming reader while it grows.
        wait_for(lambda: len(recorded_seqs(out_dir)) == 300, 15, "300 messages on disk")
        gcs.send_signal(signum)
        assert gcs.wait(scaled(15.0)) == 0, output_of(gcs)
    robot.close()
    (path,) = sorted(out_dir.glob("*.mcap"))
    log = read_log(path)
    assert log.mode == "indexed"
    assert log.problem is None
    assert sorted(int(m.json()["seq"]) for m in log.messages) == list(range(300))
    # The rerun view went to the .rrd file, without a display, and was closed properly.
    from rerun.chunk import RrdReader

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        entities = {str(chunk.entity_path) for chunk in RrdReader(rrd).stream()}
    assert {"/swarm/robots", "/swarm/trails", "/swarm/graph"} <= entities


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [2.0, 500.0])
def test_sigkill_loses_at_most_the_last_second(
    robot_side: tuple[Any, Path], tmp_path: Path, loopback: Any, rate_hz: float
) -> None:
    session, config_path = robot_side
    out_dir = tmp_path / "rec"
    robot = Robot(session)
    with gcs_process(out_dir, config_path) as gcs:
        loopback.wait_for_subscriber(session, telemetry_key(SWARM_ID, "b1"))
        started = time.monotonic()
        next_due = started
        while time.monotonic() - started < 3.0:
            robot.send()
            next_due += 1.0 / rate_hz
            time.sleep(max(0.0, next_due - time.monotonic()))
        killed_wall_s = time.time()
        gcs.kill()
        gcs.wait(scaled(10.0))
    robot.close()
    (path,) = sorted(out_dir.glob("*.mcap"))
    log = read_log(path)
    assert log.mode == "streaming"  # no index after a kill: read record by record
    recorded = set(recorded_seqs(out_dir))
    # The bound is the recorder's: what it had received a second before the kill is on disk.
    # A message reaches it some time after the test sent it (Zenoh, and the scheduling of a
    # child process on a loaded machine); the log time of each recovered message is its
    # receipt, so the longest delay seen is taken off the second. With nothing recovered
    # (a writer that never closes a chunk by age, at 2 Hz) no delay is allowed at all.
    delay_s = max(
        (m.log_time_s - robot.sent_wall_s[int(m.json()["seq"])] for m in log.messages),
        default=0.0,
    )
    due = {
        seq for seq, sent_s in robot.sent_wall_s.items() if sent_s < killed_wall_s - 1.0 - delay_s
    }
    assert due, f"the test sent nothing more than {1.0 + delay_s:.2f} s before the kill"
    missing = sorted(due - recorded)
    assert not missing, (
        f"{len(missing)} messages lost that were sent over {1.0 + delay_s:.2f} s before the "
        f"kill (delivery up to {delay_s:.3f} s), first {missing[:5]}"
    )


@pytest.mark.slow
def test_restarted_gcs_records_into_the_next_file_and_robots_carry_on(
    robot_side: tuple[Any, Path], tmp_path: Path, loopback: Any
) -> None:
    from drivers.zenoh_link.publish import MonitoringPublisher

    session, config_path = robot_side
    out_dir = tmp_path / "rec"
    with MonitoringPublisher(session, swarm_id=SWARM_ID, robot_id="b2") as monitor:
        for run in range(2):
            with gcs_process(out_dir, config_path) as gcs:
                loopback.wait_for_subscriber(session, telemetry_key(SWARM_ID, "b2"))
                for _ in range(50):
                    monitor.telemetry(timestamp_s=time.monotonic(), loop_rate_hz=50.0)

                def this_run_recorded(expected: int = 50 * (run + 1)) -> bool:
                    return len(recorded_seqs(out_dir)) == expected

                wait_for(this_run_recorded, 15, "the messages of this run")
                gcs.send_signal(signal.SIGTERM)
                assert gcs.wait(scaled(15.0)) == 0, output_of(gcs)
            # The robot keeps publishing while no ground station listens.
            for _ in range(10):
                monitor.telemetry(timestamp_s=time.monotonic(), loop_rate_hz=50.0)
        assert monitor.dropped_count == 0
    names = [p.name for p in sorted(out_dir.glob("*.mcap"))]
    assert names == ["gcs_0000.mcap", "gcs_0001.mcap"]
    seqs = recorded_seqs(out_dir)
    assert seqs[:50] == list(range(50))
    assert seqs[50:] == list(range(60, 110))


FILE_SIZE_LIMIT_BYTES = 16 * 1024


def limit_file_size() -> None:
    """In the child: files may not grow past the limit, and a write past it fails with EFBIG
    (SIGXFSZ ignored, else it would kill the process), as on a disk that is full."""
    resource.setrlimit(resource.RLIMIT_FSIZE, (FILE_SIZE_LIMIT_BYTES, FILE_SIZE_LIMIT_BYTES))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)


def test_a_recording_past_the_file_size_limit_is_reported_incomplete_and_stays_readable(
    robot_side: tuple[Any, Path], tmp_path: Path, loopback: Any
) -> None:
    session, config_path = robot_side
    out_dir = tmp_path / "rec"
    robot = Robot(session)
    seen: list[str] = []

    def said(text: str) -> bool:
        seen.append(output_of(gcs))
        return text in "".join(seen)

    with gcs_process(out_dir, config_path, preexec_fn=limit_file_size) as gcs:
        loopback.wait_for_subscriber(session, telemetry_key(SWARM_ID, "b1"))

        def stopped_after_a_burst() -> bool:
            for _ in range(200):
                robot.send()
            return said("RECORDING STOPPED")

        wait_for(
            stopped_after_a_burst, 30, "the station to report the failed recording", poll_s=0.05
        )
        assert gcs.poll() is None  # monitoring goes on
        # The status line comes every 5 s.
        wait_for(lambda: said("NOT RECORDED"), 12, "a status line counting the loss")
        gcs.send_signal(signal.SIGTERM)
        code = gcs.wait(scaled(15.0))
        seen.append(output_of(gcs))
    robot.close()
    output = "".join(seen)
    assert code == 3, output
    assert "RECORDING INCOMPLETE" in output
    assert "File too large" in output

    summary = json.loads((out_dir / "recording.json").read_text())
    assert summary["complete"] is False
    assert summary["files"] == ["gcs_0000.mcap"]
    assert summary["failure"]["file"] == "gcs_0000.mcap"
    assert "File too large" in summary["failure"]["reason"]

    path = out_dir / "gcs_0000.mcap"
    assert path.stat().st_size <= FILE_SIZE_LIMIT_BYTES
    log = read_log(path)
    assert isinstance(log.problem, TruncatedLogError)
    kept = sorted(int(m.json()["seq"]) for m in log.messages)
    assert kept, "nothing written before the failure survived"
    assert kept == list(range(len(kept)))  # a readable prefix, no holes
    failure = summary["failure"]
    at_least, at_most = failure["messages_kept_at_least"], failure["messages_lost_at_most"]
    assert at_least <= len(kept) <= at_least + at_most


def test_swarm_gcs_serves_the_foxglove_view_live_and_records_it(
    robot_side: tuple[Any, Path], tmp_path: Path, loopback: Any
) -> None:
    """``swarm gcs --foxglove``: a Foxglove WebSocket client (the protocol's own subprotocol)
    is told the scene channel with Foxglove's schema, subscribes and receives scenes while
    a robot is heard; the same view is recorded under foxglove/ beside the typed MCAP."""
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    from drivers.zenoh_link.keys import pose_key
    from drivers.zenoh_link.messages import PoseMessage

    session, config_path = robot_side
    port = loopback.free_port()
    out = tmp_path / "rec"
    with gcs_process(out, config_path, "--foxglove", "--foxglove-port", str(port)) as gcs:
        publisher = declare_publisher(session, pose_key(SWARM_ID, "b1"), MONITORING_DELIVERY)
        seq = iter(range(1_000_000))

        def send_pose() -> None:
            publisher.put(
                PoseMessage(
                    robot_id="b1",
                    seq=next(seq),
                    timestamp_s=time.monotonic(),
                    wall_time_s=time.time(),
                    frame_id="swarm",
                    north_m=1.0,
                    east_m=2.0,
                    vn_mps=0.0,
                    ve_mps=0.0,
                ).encode()
            )

        with connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=[Subprotocol("foxglove.sdk.v1")],
            open_timeout=scaled(10.0),
        ) as ws:
            channels: dict[str, Any] = {}

            def advertised() -> bool:
                send_pose()
                try:
                    text = ws.recv(timeout=0.1)
                except TimeoutError:
                    return False
                if isinstance(text, str) and json.loads(text)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(text)["channels"]})
                return "/swarm/scene" in channels

            wait_for(advertised, 30.0, "the scene channel advertised", last_seen=lambda: channels)
            assert channels["/swarm/scene"]["schemaName"] == "foxglove.SceneUpdate"
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [{"id": 1, "channelId": channels["/swarm/scene"]["id"]}],
                    }
                )
            )

            def scene_received() -> bool:
                send_pose()
                try:
                    data = ws.recv(timeout=0.1)
                except TimeoutError:
                    return False
                return isinstance(data, bytes) and data[0] == 0x01 and b"robot/b1" in data

            wait_for(scene_received, 30.0, "a scene with robot b1")
        publisher.undeclare()
        gcs.send_signal(signal.SIGTERM)
        gcs.wait(scaled(20.0))
    (fox,) = sorted((out / "foxglove").glob("foxglove_*.mcap"))
    assert fox.stat().st_size > 0
    assert not any(p.name.startswith("foxglove") for p in out.glob("*.mcap"))
