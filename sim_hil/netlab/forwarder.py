"""The lab's network: one process carrying IPv4 packets between the namespaces' TUN devices.

This kernel has no ``sch_netem``, so the impairment is applied here, in userspace
(docs/netlab.md). The forwarder creates one TUN device per host in its own namespace, moves
each into its host's namespace (the fd stays the forwarder's), addresses them on the lab's
subnet and then, until SIGTERM or SIGINT: reads each packet a host sends, looks up the host
owning the destination address, passes the packet through that direction's DelayLine
(sim_hil/netlab/impairment.py) and writes it to the destination's TUN when it is due.
The impairment is applied once per packet, so the one-way delay is D ± J and a round trip
about 2D.

A packet the forwarder cannot carry (not IPv4, shorter than an IPv4 header, to an address
no host has) is dropped and counted, never a crash. The counters go to the lab's stats
file, replaced atomically every second and at exit.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import selectors
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

from sim_hil.netlab.impairment import DelayLine
from sim_hil.netlab.lab import READY_LINE, LabSpec, open_tun, run_ip

IPV4_HEADER_BYTES = 20
MAX_PACKET_BYTES = 65535
READS_PER_WAKEUP = 64
"""Packets read from one TUN before looking at the others (and at what is due)."""
STATS_SCHEMA_VERSION = 1


@dataclass
class Counters:
    """What happened to the packets the forwarder could not offer to any link."""

    non_ipv4_dropped: int = 0
    too_short_dropped: int = 0
    unknown_destination_dropped: int = 0
    write_errors: int = 0
    read_errors: int = 0


@dataclass
class Forwarder:
    """The routing and the impairment, separate from the TUNs: ``receive`` a packet from
    host ``source``, ``release`` what is due through ``send(destination, packet)``."""

    spec: LabSpec
    rng: random.Random
    counters: Counters = field(default_factory=Counters)
    lines: dict[tuple[int, int], DelayLine] = field(init=False)
    _host_of_address: dict[bytes, int] = field(init=False)

    def __post_init__(self) -> None:
        impairment = self.spec.impairment.impairment()
        count = len(self.spec.hosts)
        # One line per direction: its counters are that direction's loss.
        self.lines = {
            (source, destination): DelayLine(impairment, self.rng)
            for source in range(count)
            for destination in range(count)
            if source != destination
        }
        self._host_of_address = {
            host.address.packed: index for index, host in enumerate(self.spec.hosts)
        }

    def receive(self, source: int, packet: bytes, now_s: float) -> None:
        if packet and packet[0] >> 4 != 4:
            self.counters.non_ipv4_dropped += 1  # IPv6 router solicitations, mostly
            return
        if len(packet) < IPV4_HEADER_BYTES:
            self.counters.too_short_dropped += 1
            return
        destination = self._host_of_address.get(packet[16:20])
        if destination is None or destination == source:
            self.counters.unknown_destination_dropped += 1
            return
        self.lines[source, destination].offer(packet, destination, now_s)

    def release(self, now_s: float, send: Callable[[int, bytes], bool]) -> None:
        for line in self.lines.values():
            for destination, packet in line.due(now_s):
                if not send(int(destination), packet):
                    self.counters.write_errors += 1

    def next_release_s(self) -> float | None:
        times = [t for line in self.lines.values() if (t := line.next_release_s()) is not None]
        return min(times, default=None)

    def stats(self, *, running: bool, uptime_s: float) -> dict[str, Any]:
        hosts = self.spec.hosts
        directions = {}
        for (source, destination), line in self.lines.items():
            src, dst = hosts[source].netns, hosts[destination].netns
            directions[f"{src}->{dst}"] = {
                "source": src,
                "destination": dst,
                "offered": line.offered,
                "dropped": line.dropped,
                "delivered": line.delivered,
                "in_flight": line.in_flight,
            }
        return {
            "schema_version": STATS_SCHEMA_VERSION,
            "lab": self.spec.name,
            "running": running,
            "pid": os.getpid(),
            "updated_unix_s": time.time(),
            "uptime_s": uptime_s,
            "impairment": self.spec.impairment.model_dump(mode="json"),
            "directions": directions,
            "non_ipv4_dropped": self.counters.non_ipv4_dropped,
            "too_short_dropped": self.counters.too_short_dropped,
            "unknown_destination_dropped": self.counters.unknown_destination_dropped,
            "write_errors": self.counters.write_errors,
            "read_errors": self.counters.read_errors,
        }


def write_stats(path: Path, stats: dict[str, Any]) -> None:
    """Replace the stats file atomically: a reader never sees half of it."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(json.dumps(stats, indent=2) + "\n")
    os.replace(temporary, path)


def run_forwarder(
    spec: LabSpec,
    *,
    seed: int | None = None,
    stats_interval_s: float = 1.0,
    ready: TextIO | None = None,
) -> None:
    """Create and configure the lab's TUNs, print READY_LINE on ``ready`` (stdout), carry
    packets until SIGTERM or SIGINT. Must run in the main thread (it owns those signals)."""
    ready = ready or sys.stdout
    stats_path = Path(spec.stats_file)
    forwarder = Forwarder(spec, random.Random(seed))
    started_s = time.monotonic()
    tuns: list[int] = []
    wake_read, wake_write = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
    stopping: list[int] = []

    def stop(signum: int, _frame: FrameType | None) -> None:
        stopping.append(signum)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    previous_wakeup = signal.set_wakeup_fd(wake_write, warn_on_full_buffer=False)
    try:
        for index, host in enumerate(spec.hosts):
            fd, temporary_name = open_tun("netlab%d")
            tuns.append(fd)
            tun = spec.tun_name(index)
            # Moved and renamed in one step: its final name need only be free in its netns.
            run_ip("link", "set", "dev", temporary_name, "netns", host.netns, "name", tun)
            address = f"{host.address}/{spec.subnet.prefixlen}"
            run_ip("-n", host.netns, "addr", "add", address, "dev", tun)
            run_ip("-n", host.netns, "link", "set", tun, "up")
            run_ip("-n", host.netns, "link", "set", "lo", "up")
            os.set_blocking(fd, False)
        write_stats(stats_path, forwarder.stats(running=True, uptime_s=0.0))
        print(READY_LINE, file=ready, flush=True)
        _carry(
            forwarder,
            tuns=tuns,
            wake_read=wake_read,
            stopping=stopping,
            stats_path=stats_path,
            stats_interval_s=stats_interval_s,
            started_s=started_s,
        )
    finally:
        signal.set_wakeup_fd(previous_wakeup)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for fd in (*tuns, wake_read, wake_write):
            with contextlib.suppress(OSError):
                os.close(fd)  # closing a TUN's fd deletes the device
        with contextlib.suppress(OSError):
            uptime_s = time.monotonic() - started_s
            write_stats(stats_path, forwarder.stats(running=False, uptime_s=uptime_s))


def _carry(
    forwarder: Forwarder,
    *,
    tuns: list[int],
    wake_read: int,
    stopping: list[int],
    stats_path: Path,
    stats_interval_s: float,
    started_s: float,
) -> None:
    selector = selectors.DefaultSelector()
    for index, fd in enumerate(tuns):
        selector.register(fd, selectors.EVENT_READ, index)
    selector.register(wake_read, selectors.EVENT_READ, None)
    dead: set[int] = set()

    def send(destination: int, packet: bytes) -> bool:
        if destination in dead:
            return False
        try:
            os.write(tuns[destination], packet)
        except OSError:  # the TUN is down, full or gone: the packet is lost, as on a link
            return False
        return True

    next_stats_s = time.monotonic() + stats_interval_s
    while not stopping:
        release_s = forwarder.next_release_s()
        wake_s = next_stats_s if release_s is None else min(release_s, next_stats_s)
        for key, _ in selector.select(max(0.0, wake_s - time.monotonic())):
            if key.data is None:
                with contextlib.suppress(BlockingIOError):
                    os.read(wake_read, 512)
                continue
            source: int = key.data
            for _ in range(READS_PER_WAKEUP):
                try:
                    packet = os.read(key.fd, MAX_PACKET_BYTES)
                except BlockingIOError:
                    break
                except OSError as exc:
                    # Its namespace was deleted under us: carry on for the others.
                    forwarder.counters.read_errors += 1
                    print(f"TUN of {forwarder.spec.hosts[source].netns}: {exc}", flush=True)
                    selector.unregister(key.fd)
                    dead.add(source)
                    break
                forwarder.receive(source, packet, time.monotonic())
        if len(dead) == len(tuns):
            # Every namespace was deleted (a `down` that did not know this PID): nothing
            # is left to carry, and an orphan forwarder would run forever.
            print("every host's TUN is gone: stopping", flush=True)
            break
        now_s = time.monotonic()
        forwarder.release(now_s, send)
        if now_s >= next_stats_s:
            write_stats(stats_path, forwarder.stats(running=True, uptime_s=now_s - started_s))
            next_stats_s = now_s + stats_interval_s
    selector.close()
