"""Ground station ingest: does it keep up with 100 robots at 50 Hz telemetry, dropping nothing?

Prints, from one run on this machine:

1. the raw MCAP writer rate (drivers.mcap_log, pre-encoded telemetry payloads, to a file);
2. the ingest pipeline's own rate (decode + validate + fold into the swarm state + record),
   fed directly, no network: the ceiling of the ground station;
3. end to end over Zenoh on loopback, the whole GroundStation run loop, from a separate
   publisher process: 100 robots x 50 Hz telemetry (5000 msg/s offered) for --duration
   seconds: received, recorded, lost (by seq, read back from the MCAP file), the ingest
   queue's largest depth, the sustained rate; once without views, once with the terminal
   table (rendered into memory) and the rerun view (to an .rrd) running as in the field;
4. the same publisher unpaced (as fast as it can): the sustained end-to-end rate.

    python benchmarks/gcs_ingest.py [--duration 10] [--robots 100] [--rate-hz 50]

Two cores: the publisher process and the ground station share them, as they would not on a
real field network, so figure 3 is pessimistic.
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

from drivers.mcap_log.reader import read_log
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.keys import telemetry_key
from drivers.zenoh_link.messages import TelemetryMessage
from drivers.zenoh_link.session import open_session
from groundstation.ingest import SwarmIngest
from groundstation.recording import GcsRecording
from groundstation.swarm_state import SwarmState

SWARM_ID = "bench"


def telemetry(robot: int, seq: int, robots: int) -> TelemetryMessage:
    """A realistic telemetry message: every field filled, 3 neighbours."""
    return TelemetryMessage(
        robot_id=f"r{robot}",
        seq=seq,
        timestamp_s=seq * 0.02,
        wall_time_s=time.time(),
        z_measured=0.123456 + seq * 1e-6,
        z_filtered=0.12345,
        z_filter_variance=1e-5,
        q=(0.6, 0.8),
        n=(-0.8, 0.6),
        lambda_q=1.2,
        lambda_n=0.3,
        setpoint_vn_mps=0.1,
        setpoint_ve_mps=-0.2,
        neighbour_ids=tuple(f"r{(robot + k) % robots}" for k in (1, 2, 3)),
        flags=(),
        loop_rate_hz=50.0,
        deadline_overruns=0,
        autopilot_mode="VELOCITY",
        armed=True,
        autopilot_link_state="ok",
        autopilot_link_age_s=0.05,
        battery_voltage_v=11.9,
        battery_remaining_pct=80.0,
    )


def raw_writer_rate(directory: Path, count: int) -> tuple[float, int]:
    payloads = [telemetry(i % 100, i, 100).encode() for i in range(1000)]
    schema = ChannelSchema.of(TelemetryMessage)
    with (directory / "raw.mcap").open("wb") as stream, McapLogWriter(stream) as writer:
        started = time.perf_counter()
        for i in range(count):
            writer.write(
                f"r{i % 100}",
                "telemetry",
                schema,
                payloads[i % 1000],
                log_time_ns=i,
                publish_time_ns=i,
                sequence=i,
            )
        elapsed = time.perf_counter() - started
    return count / elapsed, len(payloads[0])


def pipeline_rate(directory: Path, count: int) -> float:
    items = [
        (
            "sample",
            0.0,
            i,
            telemetry_key(SWARM_ID, f"r{i % 100}"),
            telemetry(i % 100, i, 100).encode(),
        )
        for i in range(count)
    ]
    with GcsRecording.open(directory / "pipeline") as recording:
        ingest = SwarmIngest(SwarmState(), recording)
        started = time.perf_counter()
        for item in items:
            ingest.process(item)
        elapsed = time.perf_counter() - started
    assert ingest.counters.recorded == count
    return count / elapsed


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def publisher_main(port: int, robots: int, rate_hz: float, duration_s: float) -> None:
    """The child process: every robot's telemetry on the schedule, RELIABLE + BLOCK."""
    from drivers.zenoh_link.publish import MONITORING_DELIVERY, declare_publisher

    config = ZenohConfig(
        swarm_id=SWARM_ID,
        session=PeerSession(connect=(f"tcp/127.0.0.1:{port}",), gossip=False),
    )
    with open_session(config) as session:
        publishers = [
            declare_publisher(session, telemetry_key(SWARM_ID, f"r{i}"), MONITORING_DELIVERY)
            for i in range(robots)
        ]
        deadline = time.monotonic() + 10
        while not publishers[0].matching_status.matching:
            if time.monotonic() > deadline:
                raise SystemExit("no ground station subscribed")
            time.sleep(0.01)
        print("publishing", flush=True)
        started = time.monotonic()
        seq = 0
        while time.monotonic() - started < duration_s:
            for i, publisher in enumerate(publishers):
                publisher.put(telemetry(i, seq, robots).encode())
            seq += 1
            if rate_hz > 0:
                time.sleep(max(0.0, started + seq / rate_hz - time.monotonic()))
        for publisher in publishers:
            publisher.undeclare()
        print(f"sent {seq * robots}", flush=True)


def end_to_end(
    directory: Path, robots: int, rate_hz: float, duration_s: float, views: bool
) -> dict[str, float]:
    """The whole GroundStation (with its terminal table and rerun view when ``views``)."""
    import io
    import threading

    from rich.console import Console

    from groundstation.rerun_view import SwarmRerunView, rerun_recording
    from groundstation.station import GroundStation, StationSettings

    port = free_port()
    config = ZenohConfig(
        swarm_id=SWARM_ID,
        session=PeerSession(listen=(f"tcp/127.0.0.1:{port}",), gossip=False),
    )
    out = directory / f"e2e-{rate_hz:g}-{views}"
    with ExitStack() as stack:
        session = stack.enter_context(open_session(config))
        recording = stack.enter_context(GcsRecording.open(out))
        console = view = None
        if views:
            console = Console(file=io.StringIO(), width=160, height=120, force_terminal=True)
            stream = stack.enter_context(rerun_recording("bench", out / "view.rrd", False))
            view = SwarmRerunView(stream)
        station = GroundStation(
            StationSettings(swarm_id=SWARM_ID),
            session,
            recording,
            console=console,
            rerun_view=view,
        )
        runner = threading.Thread(target=station.run, daemon=True)
        runner.start()
        station.ready.wait(30)
        child = subprocess.Popen(
            [
                sys.executable,
                __file__,
                "--publisher",
                str(port),
                str(robots),
                str(rate_hz),
                str(duration_s),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "publishing"
            started = time.monotonic()
            sent = int(child.stdout.readline().split()[1])
            child.wait(30)
            deadline = time.monotonic() + 30
            while station.ingest.counters.received < sent and time.monotonic() < deadline:
                time.sleep(0.005)
            elapsed = time.monotonic() - started
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
            station.stop()
            runner.join(30)
        counters = station.ingest.counters
    seqs: dict[str, list[int]] = {}
    for path in sorted(out.glob("*.mcap")):
        for message in read_log(path).messages:
            seqs.setdefault(message.robot_id or "?", []).append(message.sequence)
    lost = sum(max(s) + 1 - len(set(s)) for s in seqs.values())
    expected_per_robot = sent // robots
    missing_tail = sum(expected_per_robot - (max(s) + 1) for s in seqs.values())
    return {
        "sent": sent,
        "received": counters.received,
        "recorded": counters.recorded,
        "lost": lost + missing_tail + robots - len(seqs),
        "max_queue_depth": counters.max_queue_depth,
        "rate": counters.received / elapsed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--robots", type=int, default=100)
    parser.add_argument("--rate-hz", type=float, default=50.0)
    parser.add_argument("--publisher", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:
        port, robots, rate_hz, duration_s = args.publisher
        publisher_main(int(port), int(robots), float(rate_hz), float(duration_s))
        return
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        raw_hz, size = raw_writer_rate(directory, 100_000)
        print(f"raw mcap writer (drivers.mcap_log, {size} B telemetry):  {raw_hz:10,.0f} msg/s")
        pipe_hz = pipeline_rate(directory, 50_000)
        print(f"ingest pipeline (decode+validate+state+record):    {pipe_hz:10,.0f} msg/s")
        offered = args.robots * args.rate_hz
        for views in (False, True):
            paced = end_to_end(directory, args.robots, args.rate_hz, args.duration, views)
            label = "with terminal table + rerun view" if views else "ingest + recording only"
            print(
                f"zenoh end to end ({label}), {args.robots} robots x {args.rate_hz:g} Hz = "
                f"{offered:,.0f} msg/s offered for {args.duration:g} s: sent {paced['sent']:,}, "
                f"received {paced['received']:,}, recorded {paced['recorded']:,}, lost "
                f"{paced['lost']}, max queue {paced['max_queue_depth']}, sustained "
                f"{paced['rate']:,.0f} msg/s"
            )
        flat_out = end_to_end(directory, args.robots, 0.0, min(args.duration, 5.0), False)
        print(
            f"zenoh end to end, unpaced publisher: sent {flat_out['sent']:,}, received "
            f"{flat_out['received']:,}, lost {flat_out['lost']}, max queue "
            f"{flat_out['max_queue_depth']}, sustained {flat_out['rate']:,.0f} msg/s"
        )
        ok = paced["lost"] == 0 and paced["recorded"] == paced["sent"]
        print("verdict: " + ("keeps up, nothing dropped" if ok else "DROPPED MESSAGES"))


if __name__ == "__main__":
    main()
