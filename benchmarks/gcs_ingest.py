"""Ground station ingest: does it keep up with 100 robots at 50 Hz telemetry, dropping nothing?

Prints, from one run on this machine:

1. the raw MCAP writer rate (drivers.mcap_log, pre-encoded telemetry payloads, to a file);
2. the ingest pipeline's own rate (decode + validate + fold into the swarm state + record),
   fed directly, no network, no thread: the ceiling of the ground station. Twice, side by
   side: with the reference decoder the ingest used before issue 12 point 6
   (``decode_for_key`` per message: the stdlib JSON parser, then the dataclass constructor
   checking every field) and with the ingest as it is (``WireDecoder``);
3. the same pipeline as the ground station runs it: samples through the ingest queue to its
   thread, inside ``GroundStation.run`` (a Zenoh session open, nothing connected), without
   views, with the terminal table (rendered into memory at its refresh rate), and with the
   table and the rerun view (to an .rrd), the best of --rounds rounds taken in turn; the
   issue's target is >= 50k msg/s with the terminal view on, and the line says whether it
   is met. Figures 2 and 3 also give the rate per CPU second (the feeding thread's, the
   whole process's), which does not count time lost waiting for a core another process
   holds. On a shared machine, compare the two decoders of one run (the "x" figure);
4. end to end over Zenoh on loopback, the whole GroundStation run loop, from a separate
   publisher process: 100 robots x 50 Hz telemetry (5000 msg/s offered) for --duration
   seconds: received, recorded, lost (by seq, read back from the MCAP file), the ingest
   queue's largest depth, the sustained rate; once without views, once with the terminal
   table (rendered into memory) and the rerun view (to an .rrd) running as in the field;
5. the same publisher unpaced (as fast as it can): the sustained end-to-end rate.

    python benchmarks/gcs_ingest.py [--duration 10] [--robots 100] [--rate-hz 50]
                                    [--messages 100000] [--rounds 3] [--pipeline-only]

Two cores: the publisher process and the ground station share them, as they would not on a
real field network, so figure 4 is pessimistic.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import IO, NamedTuple

from drivers.mcap_log.reader import read_log
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.keys import telemetry_key
from drivers.zenoh_link.messages import TelemetryMessage, decode_for_key
from drivers.zenoh_link.session import open_session
from groundstation.ingest import BATCH_SIZE, SwarmIngest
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


# A queued sample as the ingest's subscriber callback makes it (groundstation.ingest._Item).
Item = tuple[str, float, int, str, bytes]
PIPELINE_TARGET_HZ = 50_000.0
STATION_VIEWS = {
    "none": "views off",
    "table": "terminal table on",
    "table+rerun": "terminal table + rerun view",
}


def ingest_items(count: int, robots: int) -> list[Item]:
    """``count`` telemetry samples, the robots in turn, each with its own seq."""
    return [
        (
            "sample",
            0.0,
            i,
            telemetry_key(SWARM_ID, f"r{i % robots}"),
            telemetry(i % robots, i // robots, robots).encode(),
        )
        for i in range(count)
    ]


def reference_process(state: SwarmState, recording: GcsRecording, item: Item) -> None:
    """SwarmIngest.process as it was before issue 12 point 6, for the side-by-side figure."""
    _, received_s, received_ns, key_expr, payload = item
    message = decode_for_key(key_expr, payload)
    if state.apply(message, received_s):
        recording.record(message, payload, received_ns)


class Rate(NamedTuple):
    """Messages per second of wall-clock time, and per second of CPU time (``cpu_hz``): the
    second does not count time lost waiting for a core another process holds (it still
    moves with a busy host: a shared cache, a slower virtual CPU)."""

    wall_hz: float
    cpu_hz: float

    def __str__(self) -> str:
        return f"{self.wall_hz:10,.0f} msg/s ({self.cpu_hz:,.0f} per CPU second)"


def pipeline_rate(directory: Path, items: list[Item], reference: bool) -> Rate:
    """Items fed straight to the pipeline on this thread; every one must be recorded."""
    out = directory / ("pipeline-reference" if reference else "pipeline")
    with GcsRecording.open(out) as recording:
        state = SwarmState()
        ingest = SwarmIngest(state, recording)
        started, started_cpu = time.perf_counter(), time.thread_time()
        if reference:
            for item in items:
                reference_process(state, recording, item)
        else:  # in the batches the ingest thread takes off its queue
            for start in range(0, len(items), BATCH_SIZE):
                ingest.process_batch(items[start : start + BATCH_SIZE])
        elapsed, elapsed_cpu = time.perf_counter() - started, time.thread_time() - started_cpu
    summary = recording.summary()
    assert summary["complete"], summary
    assert summary["messages_accepted"] == len(items), summary
    return Rate(len(items) / elapsed, len(items) / elapsed_cpu)


def station_pipeline_rate(directory: Path, items: list[Item], views: str) -> Rate:
    """Items through the ingest queue of a running GroundStation, ``views``: "none",
    "table" (the terminal table, into memory) or "table+rerun" (and the rerun view). The
    CPU time is the whole process's: the ingest, the views, this thread queueing."""
    import io
    import threading

    from rich.console import Console

    from groundstation.rerun_view import SwarmRerunView, rerun_recording
    from groundstation.station import GroundStation, StationSettings

    config = ZenohConfig(
        swarm_id=SWARM_ID,
        session=PeerSession(listen=(f"tcp/127.0.0.1:{free_port()}",), gossip=False),
    )
    out = directory / f"station-{views.replace('+', '-')}"
    with ExitStack() as stack:
        session = stack.enter_context(open_session(config))
        recording = stack.enter_context(GcsRecording.open(out))
        console = view = None
        if views != "none":
            console = Console(file=io.StringIO(), width=160, height=120, force_terminal=True)
        if views == "table+rerun":
            output = stack.enter_context(rerun_recording("bench", out / "view.rrd", False))
            view = SwarmRerunView(output.recording)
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
        try:
            started, started_cpu = time.perf_counter(), time.process_time()
            for _, _, _, key_expr, payload in items:
                station.ingest.submit_sample(key_expr, payload)
            deadline = time.monotonic() + 120
            while station.ingest.counters.recorded < len(items) and time.monotonic() < deadline:
                time.sleep(0.001)
            elapsed = time.perf_counter() - started
            elapsed_cpu = time.process_time() - started_cpu
        finally:
            station.stop()
            runner.join(60)
        counters = station.ingest.counters
        assert counters.received == counters.recorded == len(items), counters
    return Rate(len(items) / elapsed, len(items) / elapsed_cpu)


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


def publisher_says(stdout: IO[str], word: str) -> str:
    """The publisher's next line starting with ``word``; Zenoh's own log lines (its warnings
    go to stdout too, drivers.zenoh_link.session) are passed over."""
    for line in stdout:
        if line.startswith(word):
            return line
    raise SystemExit(f"the publisher ended without saying {word!r}")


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
            output = stack.enter_context(rerun_recording("bench", out / "view.rrd", False))
            view = SwarmRerunView(output.recording)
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
            publisher_says(child.stdout, "publishing")
            started = time.monotonic()
            sent = int(publisher_says(child.stdout, "sent").split()[1])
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
    parser.add_argument(
        "--messages",
        type=int,
        default=100_000,
        help="messages fed to the pipeline figures (2 and 3)",
    )
    parser.add_argument(
        "--rounds", type=int, default=3, help="rounds of figure 3, the best of each kind kept"
    )
    parser.add_argument(
        "--pipeline-only", action="store_true", help="figures 1-3 only, no Zenoh publisher process"
    )
    parser.add_argument("--publisher", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publisher:
        port, robots, rate_hz, duration_s = args.publisher
        publisher_main(int(port), int(robots), float(rate_hz), float(duration_s))
        return
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        print(f"machine load {os.getloadavg()[0]:.1f} at the start, {os.cpu_count()} cores")
        raw_hz, size = raw_writer_rate(directory, 100_000)
        print(f"raw mcap writer (drivers.mcap_log, {size} B telemetry):  {raw_hz:10,.0f} msg/s")
        items = ingest_items(args.messages, args.robots)
        print(
            f"ingest pipeline (decode+validate+state+record), {len(items):,} telemetry "
            "messages, fed directly:"
        )
        reference = pipeline_rate(directory, items, reference=True)
        print(f"  {'reference (decode_for_key per message, as before):':60s}{reference}")
        now = pipeline_rate(directory, items, reference=False)
        print(
            f"  {f'now (WireDecoder, in batches of {BATCH_SIZE}):':60s}{now}, "
            f"x{now.wall_hz / reference.wall_hz:.1f}"
        )
        print(
            f"ingest pipeline in GroundStation.run (ingest queue and thread), best of "
            f"{args.rounds} rounds:"
        )
        # Rounds in turn, the best of each kept: another process taking the CPU for a while
        # (this machine is shared) then spoils one round of each, not all of one kind.
        station: dict[str, Rate] = {}
        for _ in range(args.rounds):
            for views in STATION_VIEWS:
                rate = station_pipeline_rate(directory, items, views)
                if views not in station or rate.wall_hz > station[views].wall_hz:
                    station[views] = rate
        for views, label in STATION_VIEWS.items():
            print(f"  {label + ':':60s}{station[views]}")
        met = station["table"].wall_hz >= PIPELINE_TARGET_HZ
        print(
            f"target >= {PIPELINE_TARGET_HZ:,.0f} msg/s with the terminal view on: "
            f"{'met' if met else 'MISSED'} (machine load {os.getloadavg()[0]:.1f}, "
            f"{os.cpu_count()} cores)"
        )
        if args.pipeline_only:
            return
        offered = args.robots * args.rate_hz
        for views_on in (False, True):
            paced = end_to_end(directory, args.robots, args.rate_hz, args.duration, views_on)
            label = "with terminal table + rerun view" if views_on else "ingest + recording only"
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
