"""What the swarm's network security costs: pose latency and CPU, secure against plain, one run.

Two processes on 127.0.0.1, as two agents: the publisher puts real PoseMessages (the agent's
wire format) at --rate-hz with its send time inside; the subscriber decodes each one with
the agent's decoder and records the one-way latency (same host, same clock) and its own CPU
time per message. Both open their sessions through drivers.zenoh_link.session.open_session,
once on the open network (security none) and once with mutual TLS and the swarm's access
control (a CA made for the run), alternating --rounds times so a drift of the machine's load
hits both alike.

    python benchmarks/zenoh_security.py [--samples 1000] [--rate-hz 20] [--rounds 2]

Prints p50/p99 latency and CPU per message for each, and the ratios secure/plain (issue 10's
targets: latency <= 1.3x, agent CPU <= +10 %). `benchmarks/sitl_capacity.py` runs whole
swarms, which are secure by default.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import resource
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.zenoh_link.config import EmbeddedSession, ZenohConfig
from drivers.zenoh_link.keys import pose_key
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.pki import CertificateAuthority
from drivers.zenoh_link.security import MutualTls, OpenNetwork, Roster
from drivers.zenoh_link.session import open_session

SWARM = "bench"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def config(port: int, security: dict[str, Any]) -> ZenohConfig:
    return ZenohConfig.model_validate(
        {
            "swarm_id": SWARM,
            "session": EmbeddedSession(rendezvous_port=port).model_dump(),
            "security": security,
        }
    )


def publisher(  # noqa: PLR0917
    port: int,
    security: dict[str, Any],
    samples: int,
    rate_hz: float,
    ready: Any,
    go: Any,
) -> None:
    with open_session(config(port, security)) as session:
        publisher = session.declare_publisher(pose_key(SWARM, "r1"))
        ready.set()
        go.wait()
        period_s = 1.0 / rate_hz
        start_s = time.monotonic()
        for seq in range(samples):
            due_s = start_s + seq * period_s
            if (delay_s := due_s - time.monotonic()) > 0:
                time.sleep(delay_s)
            message = PoseMessage(
                robot_id="r1",
                seq=seq,
                timestamp_s=time.monotonic(),
                wall_time_s=time.time(),
                frame_id="swarm",
                north_m=1.0,
                east_m=2.0,
                vn_mps=0.1,
                ve_mps=0.0,
            )
            publisher.put(message.encode())
        time.sleep(0.5)


def measure(
    security_r1: dict[str, Any], security_r2: dict[str, Any], samples: int, rate_hz: float
) -> tuple[list[float], float]:
    port = free_port()
    latencies_ms: list[float] = []
    with open_session(config(port, security_r2)) as session:

        def on_sample(sample: Any) -> None:
            message = PoseMessage.decode(sample.payload.to_bytes(), str(sample.key_expr))
            latencies_ms.append((time.monotonic() - message.timestamp_s) * 1e3)

        subscriber = session.declare_subscriber(pose_key(SWARM, "r1"), on_sample)
        spawn = mp.get_context("spawn")  # never fork a process with a Zenoh runtime in it
        ready, go = spawn.Event(), spawn.Event()
        child = spawn.Process(
            target=publisher, args=(port, security_r1, samples, rate_hz, ready, go)
        )
        child.start()
        ready.wait(60)
        time.sleep(1.0)  # the subscription reaches the publisher
        cpu_start = resource.getrusage(resource.RUSAGE_SELF)
        go.set()
        child.join(timeout=samples / rate_hz + 60)
        cpu_end = resource.getrusage(resource.RUSAGE_SELF)
        subscriber.undeclare()
    cpu_s = (cpu_end.ru_utime - cpu_start.ru_utime) + (cpu_end.ru_stime - cpu_start.ru_stime)
    return latencies_ms, cpu_s / max(1, len(latencies_ms))


def percentile(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100)[int(q) - 1] if len(values) > 1 else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--rate-hz", type=float, default=20.0)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ca = CertificateAuthority.create(Path(tmp) / "pki", SWARM)
        credentials = {r: ca.issue("robot", r) for r in ("r1", "r2")}
        roster = Roster(robots={r: c.common_name for r, c in credentials.items()})

        def secure(robot_id: str) -> dict[str, Any]:
            c = credentials[robot_id]
            return MutualTls(
                ca_certificate=c.ca_certificate,
                certificate=c.certificate,
                private_key=c.private_key,
                roster=roster,
            ).model_dump(mode="json")

        plain = OpenNetwork().model_dump()
        results: dict[str, list[tuple[list[float], float]]] = {"plain": [], "mtls+acl": []}
        for _ in range(args.rounds):
            results["plain"].append(measure(plain, plain, args.samples, args.rate_hz))
            results["mtls+acl"].append(
                measure(secure("r1"), secure("r2"), args.samples, args.rate_hz)
            )
    summary = {}
    for name, runs in results.items():
        latencies = [x for run, _ in runs for x in run]
        cpu_us = statistics.mean(cpu for _, cpu in runs) * 1e6
        summary[name] = {
            "received": len(latencies),
            "p50_ms": percentile(latencies, 50),
            "p99_ms": percentile(latencies, 99),
            "cpu_us_per_msg": cpu_us,
        }
        print(
            f"{name:9s} received {len(latencies):6d}  latency p50 "
            f"{summary[name]['p50_ms']:.3f} ms  p99 {summary[name]['p99_ms']:.3f} ms  "
            f"subscriber CPU {cpu_us:.0f} us/msg"
        )
    ratio = {
        key: summary["mtls+acl"][key] / summary["plain"][key]
        for key in ("p50_ms", "p99_ms", "cpu_us_per_msg")
    }
    print(
        f"secure/plain: p50 {ratio['p50_ms']:.2f}x  p99 {ratio['p99_ms']:.2f}x  "
        f"CPU per message {ratio['cpu_us_per_msg']:.2f}x "
        f"({args.samples} samples x {args.rounds} rounds at {args.rate_hz:g} Hz)"
    )
    print(json.dumps({"summary": summary, "ratio": ratio}))


if __name__ == "__main__":
    main()
