"""swarm netlab: the impairment's statistics, the forwarder's routing, and a real lab.

The real lab (marked slow) makes network namespaces and a forwarder, so it needs root and
a kernel that allows both; it skips, saying why, anywhere else. It always removes the lab
it made, whatever happens.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import statistics
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from ipaddress import IPv4Address, IPv4Network
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from waiting import scaled, wait_for

from sim_hil.netlab.cli import netlab_command
from sim_hil.netlab.forwarder import Forwarder
from sim_hil.netlab.impairment import DEFAULT_IMPAIRMENT, DelayLine, Impairment
from sim_hil.netlab.lab import (
    ImpairmentSpec,
    LabError,
    LabHost,
    LabSpec,
    build_lab,
    list_namespaces,
    load_lab,
    namespaces_supported,
    netns_exec,
    remove_lab,
    robot_host_suffix,
    save_lab,
)


# ---------------------------------------------------------------- the impairment
@pytest.mark.parametrize(
    ("delay_s", "jitter_s", "loss", "complaint"),
    [
        (-0.01, 0.0, 0.0, "delay_s"),
        (float("nan"), 0.0, 0.0, "delay_s"),
        (0.05, 0.06, 0.0, "jitter_s"),
        (0.05, -0.001, 0.0, "jitter_s"),
        (0.05, 0.01, 1.0, "loss"),
        (0.05, 0.01, -0.1, "loss"),
    ],
)
def test_an_impossible_impairment_is_refused(
    delay_s: float, jitter_s: float, loss: float, complaint: str
) -> None:
    with pytest.raises(ValueError, match=complaint):
        Impairment(delay_s, jitter_s, loss)


def test_the_impairment_reads_as_netem_does() -> None:
    impairment = Impairment.from_netem(50, 10, 5)
    assert impairment == DEFAULT_IMPAIRMENT
    assert impairment.netem == "delay 50ms 10ms loss 5%"
    assert Impairment(0.0, 0.0, 0.0).netem == "delay 0ms 0ms loss 0%"


def drain(line: DelayLine) -> list[tuple[float, bytes]]:
    """Every packet with the time it came out, stepping from one release to the next."""
    out = []
    while (release_s := line.next_release_s()) is not None:
        out += [(release_s, packet) for _, packet in line.due(release_s)]
    return out


def offer_many(line: DelayLine, count: int, spacing_s: float) -> dict[bytes, float]:
    sent = {}
    for i in range(count):
        packet = i.to_bytes(4, "big")
        sent[packet] = i * spacing_s
        line.offer(packet, "gcs", i * spacing_s)
    return sent


def test_a_delay_line_drops_and_delays_as_netem_does() -> None:
    line = DelayLine(DEFAULT_IMPAIRMENT, random.Random(7))
    sent = offer_many(line, 20_000, 0.001)
    out = drain(line)

    assert line.offered == 20_000
    assert line.dropped + line.delivered == 20_000
    assert line.in_flight == 0
    assert len(out) == line.delivered
    assert abs(line.dropped / line.offered - 0.05) <= 0.01
    delays = [release_s - sent[packet] for release_s, packet in out]
    assert min(delays) >= 0.040 - 1e-12
    assert max(delays) <= 0.060 + 1e-12
    # Uniform jitter: the whole window is used, centred on the delay.
    assert min(delays) < 0.041
    assert max(delays) > 0.059
    assert abs(statistics.fmean(delays) - 0.050) < 0.0005
    # Jitter larger than the spacing reorders packets, as netem's time-sorted queue does.
    order = [int.from_bytes(packet, "big") for _, packet in out]
    assert order != sorted(order)


def test_due_hands_packets_back_in_release_order() -> None:
    # The same seed and offers twice: drained release by release, and all at once late.
    stepwise, at_once = (DelayLine(DEFAULT_IMPAIRMENT, random.Random(3)) for _ in range(2))
    offer_many(stepwise, 2_000, 0.0005)
    offer_many(at_once, 2_000, 0.0005)
    released = drain(stepwise)
    assert [release_s for release_s, _ in released] == sorted(r for r, _ in released)
    assert at_once.due(0.039) == []  # nothing is out before its time
    everything = at_once.due(1e9)
    assert [packet for _, packet in everything] == [packet for _, packet in released]
    assert {destination for destination, _ in everything} == {"gcs"}
    assert at_once.next_release_s() is None
    assert at_once.due(1e9) == []


def test_a_delay_line_takes_a_numpy_generator_and_is_deterministic() -> None:
    lines = [DelayLine(DEFAULT_IMPAIRMENT, np.random.default_rng(11)) for _ in range(2)]
    fates = [[line.offer(b"x", 1, i * 0.001) for i in range(500)] for line in lines]
    assert fates[0] == fates[1]
    assert drain(lines[0]) == drain(lines[1])
    assert 0 < lines[0].dropped < 500


def test_without_loss_or_jitter_every_packet_comes_out_after_the_delay() -> None:
    line = DelayLine(Impairment(0.02, 0.0, 0.0), random.Random(0))
    assert all(line.offer(bytes([i]), i % 3, 1.0 + i * 0.001) for i in range(10))
    assert line.next_release_s() == pytest.approx(1.02)
    assert line.due(1.0249) == [(i % 3, bytes([i])) for i in range(5)]
    assert line.delivered == 5
    assert line.in_flight == 5


# ---------------------------------------------------------------- the lab's description
def a_spec(
    tmp_path: Path, impairment: Impairment = DEFAULT_IMPAIRMENT, name: str = "unit"
) -> LabSpec:
    return LabSpec(
        name=name,
        subnet=IPv4Network("10.77.0.0/24"),
        ground_station=LabHost(netns=f"{name}-gcs", address=IPv4Address("10.77.0.1")),
        robot_hosts=(
            LabHost(netns=f"{name}-robots-a", address=IPv4Address("10.77.0.2")),
            LabHost(netns=f"{name}-robots-b", address=IPv4Address("10.77.0.3")),
        ),
        impairment=ImpairmentSpec.of(impairment),
        stats_file=str(tmp_path / "stats.json"),
    )


def test_lab_json_has_the_documented_shape_and_reads_back(tmp_path: Path) -> None:
    spec = a_spec(tmp_path)
    save_lab(spec, tmp_path / "lab.json")
    document = json.loads((tmp_path / "lab.json").read_text())
    assert document == {
        "schema_version": 1,
        "name": "unit",
        "subnet": "10.77.0.0/24",
        "ground_station": {"netns": "unit-gcs", "address": "10.77.0.1"},
        "robot_hosts": [
            {"netns": "unit-robots-a", "address": "10.77.0.2"},
            {"netns": "unit-robots-b", "address": "10.77.0.3"},
        ],
        "impairment": {
            "delay_ms": 50.0,
            "jitter_ms": 10.0,
            "loss_percent": 5.0,
            "backend": "userspace",
        },
        "forwarder_pid": 0,
        "stats_file": str(tmp_path / "stats.json"),
    }
    assert load_lab(tmp_path / "lab.json") == spec
    assert load_lab(tmp_path) == spec  # the state directory holding it
    assert spec.impairment.impairment() == DEFAULT_IMPAIRMENT
    assert all(len(spec.tun_name(i)) <= 15 for i in range(254))


def test_a_bad_lab_json_is_a_lab_error(tmp_path: Path) -> None:
    with pytest.raises(LabError, match="cannot read"):
        load_lab(tmp_path / "missing.json")
    document = json.loads(a_spec(tmp_path).model_dump_json())
    document["robot_hosts"][0]["address"] = "10.78.0.2"
    document["impairment"]["jitter_ms"] = 80.0
    (tmp_path / "lab.json").write_text(json.dumps(document))
    with pytest.raises(LabError, match="not a lab description") as caught:
        load_lab(tmp_path / "lab.json")
    assert "jitter" in str(caught.value)
    (tmp_path / "lab.json").write_text("{not json")
    with pytest.raises(LabError, match="not a lab description"):
        load_lab(tmp_path / "lab.json")


def test_robot_hosts_are_lettered_like_columns() -> None:
    assert [robot_host_suffix(i) for i in (0, 1, 25, 26, 27, 51, 52)] == [
        "a",
        "b",
        "z",
        "aa",
        "ab",
        "az",
        "ba",
    ]


def test_netns_exec_is_ip_netns_exec() -> None:
    assert netns_exec("swarm-gcs") == ["ip", "netns", "exec", "swarm-gcs"]


# ---------------------------------------------------------------- the forwarder's routing
def ipv4_packet(source: str, destination: str, payload: bytes = b"hello") -> bytes:
    header = bytearray(20)
    header[0] = 0x45  # version 4, 5 words of header
    header[16:20] = IPv4Address(destination).packed
    header[12:16] = IPv4Address(source).packed
    return bytes(header) + payload


def test_the_forwarder_routes_by_destination_and_counts_what_it_cannot_carry(
    tmp_path: Path,
) -> None:
    forwarder = Forwarder(a_spec(tmp_path, Impairment(0.05, 0.0, 0.0)), random.Random(0))
    to_gcs = ipv4_packet("10.77.0.2", "10.77.0.1")
    to_b = ipv4_packet("10.77.0.2", "10.77.0.3", b"other")
    forwarder.receive(1, to_gcs, 10.0)
    forwarder.receive(1, to_b, 10.0)
    forwarder.receive(1, b"\x60" + bytes(39), 10.0)  # IPv6
    forwarder.receive(1, b"\x45" + bytes(10), 10.0)  # shorter than a header
    forwarder.receive(1, b"", 10.0)
    forwarder.receive(1, ipv4_packet("10.77.0.2", "10.77.0.9"), 10.0)  # nobody's
    forwarder.receive(
        1, ipv4_packet("10.77.0.2", "8.8.8.8"), 10.0
    )  # off the lab: dropped, not sent on

    sent: list[tuple[int, bytes]] = []

    def send(destination: int, packet: bytes) -> bool:
        sent.append((destination, packet))
        return destination != 2  # robots-b's TUN refuses the write

    forwarder.release(10.049, send)
    assert sent == []
    assert forwarder.next_release_s() == pytest.approx(10.05)
    forwarder.release(10.05, send)
    assert sorted(sent) == [(0, to_gcs), (2, to_b)]

    counters = forwarder.counters
    assert (counters.non_ipv4_dropped, counters.too_short_dropped) == (1, 2)
    assert counters.unknown_destination_dropped == 2
    assert counters.write_errors == 1  # the write to robots-b failed
    stats = forwarder.stats(running=True, uptime_s=1.0)
    a_to_gcs = stats["directions"]["unit-robots-a->unit-gcs"]
    assert a_to_gcs == {
        "source": "unit-robots-a",
        "destination": "unit-gcs",
        "offered": 1,
        "dropped": 0,
        "delivered": 1,
        "in_flight": 0,
    }
    assert len(stats["directions"]) == 6
    json.dumps(stats)  # what the stats file holds


# ---------------------------------------------------------------- the commands
def test_the_netlab_commands_load_no_heavy_library() -> None:
    probe = textwrap.dedent("""
        import sys
        from click.testing import CliRunner
        from sim_hil.netlab.cli import netlab_command
        for args in (["--help"], ["up", "--help"], ["status", "--help"], ["down", "--help"]):
            assert CliRunner().invoke(netlab_command, args).exit_code == 0, args
        print(sorted({m.split(".")[0] for m in sys.modules} & {"numpy", "numba", "zenoh"}))
    """)
    done = subprocess.run(
        [sys.executable, "-c", probe],
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=True,
    )
    assert done.stdout.strip() == "[]", done.stderr


def test_the_commands_refuse_bad_input_with_exit_2(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(netlab_command, ["up", "--delay-ms", "5", "--jitter-ms", "6"])
    assert result.exit_code == 2
    assert "error: --jitter-ms 6 is more than --delay-ms 5" in result.output
    result = runner.invoke(netlab_command, ["status", "--state-dir", str(tmp_path / "none")])
    assert result.exit_code == 2
    assert "error: cannot read" in result.output
    assert "Traceback" not in result.output
    result = runner.invoke(netlab_command, ["down", "--name", "a", "--state-dir", str(tmp_path)])
    assert result.exit_code == 2
    assert "not both" in result.output
    # The forwarder's own command is there, but not listed.
    assert netlab_command.commands["forward"].hidden
    assert "  forward" not in runner.invoke(netlab_command, ["--help"]).output


@pytest.mark.skipif(shutil.which("ip") is None, reason="`ip` (iproute2) is not installed")
def test_down_never_signals_a_process_that_is_not_the_forwarder(tmp_path: Path) -> None:
    # A recorded PID may since belong to anything: here a process of this test's own.
    # A name no lab has: remove_lab deletes the namespaces of the lab it is given.
    name = f"nolab{os.getpid()}"
    assert not [netns for netns in list_namespaces() if netns.startswith(f"{name}-")]
    state_dir = tmp_path / "state"
    state_dir.mkdir()
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        spec = a_spec(tmp_path, name=name).model_copy(update={"forwarder_pid": bystander.pid})
        save_lab(spec, state_dir / "lab.json")
        removed = remove_lab(state_dir)
        assert removed.forwarder_pid is None
        assert removed.namespaces == ()
        assert bystander.poll() is None
        assert not state_dir.exists()
    finally:
        bystander.kill()
        bystander.wait()


# ---------------------------------------------------------------- a real lab
ECHO_SERVER = textwrap.dedent("""
    import pathlib, socket, sys
    host, port, ready = sys.argv[1], int(sys.argv[2]), pathlib.Path(sys.argv[3])
    with socket.create_server((host, port)) as server:
        ready.write_text("listening")
        connection, _ = server.accept()
        with connection:
            connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            while data := connection.recv(4096):
                connection.sendall(data)
""")

ECHO_CLIENT = textwrap.dedent("""
    import json, socket, sys, time
    host, port, count = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    with socket.create_connection((host, port), timeout=60) as connection:
        connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        round_trips = []
        for i in range(count):
            message = f"{i:08d}".encode() * 4
            start = time.monotonic()
            connection.sendall(message)
            echo = b""
            while len(echo) < len(message):
                chunk = connection.recv(len(message) - len(echo))
                if not chunk:
                    sys.exit(f"the server closed after {i} messages")
                echo += chunk
            round_trips.append(time.monotonic() - start)
            if echo != message:
                sys.exit(f"message {i}: sent {message!r}, echoed {echo!r}")
    print(json.dumps(round_trips))
""")

# Datagrams to a port nobody listens on: enough packets for the loss to show per direction.
DATAGRAMS = textwrap.dedent("""
    import socket, sys, time
    host, count = sys.argv[1], int(sys.argv[2])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for i in range(count):
            sender.sendto(i.to_bytes(4, "big"), (host, 9))
            time.sleep(0.002)  # paced, so the TUN's queue never overflows
""")

IN_NETNS = textwrap.dedent("""
    import sys
    from sim_hil.netlab.lab import current_netns_is
    print(current_netns_is(sys.argv[1]))
""")


def python_in(netns: str, script: str, *args: str) -> list[str]:
    """This interpreter running ``script`` on the lab's host ``netns`` (ip netns exec
    execs it: the PID is the script's own)."""
    return [*netns_exec(netns), sys.executable, "-c", script, *args]


@pytest.fixture
def lab_dir(tmp_path: Path) -> Iterator[Path]:
    why_not = namespaces_supported()
    if why_not is not None:
        pytest.skip(why_not)
    state_dir = tmp_path / "lab"
    try:
        yield state_dir
    finally:
        remove_lab(state_dir)


def lab_name() -> str:
    return f"t{os.getpid() % 100000}"


def direction(stats: dict, source: str, destination: str) -> dict:
    return stats["directions"][f"{source}->{destination}"]


@pytest.mark.slow
def test_a_real_lab_carries_tcp_with_the_delay_and_the_loss(lab_dir: Path, tmp_path: Path) -> None:
    spec = build_lab(lab_name(), 2, DEFAULT_IMPAIRMENT, lab_dir)
    gcs, robots_a = spec.ground_station, spec.robot_hosts[0]
    assert (gcs.netns, robots_a.netns) == (f"{spec.name}-gcs", f"{spec.name}-robots-a")
    assert (str(gcs.address), str(robots_a.address)) == ("10.77.0.1", "10.77.0.2")
    assert load_lab(lab_dir / "lab.json") == spec
    assert spec.forwarder_pid > 0
    assert {host.netns for host in spec.hosts} <= set(list_namespaces())
    with pytest.raises(LabError, match=f"swarm netlab down --name {spec.name}"):
        build_lab(spec.name, 1, DEFAULT_IMPAIRMENT, tmp_path / "again")

    inside = subprocess.run(
        python_in(gcs.netns, IN_NETNS, gcs.netns),
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=True,
    )
    assert inside.stdout.strip() == "True", inside.stderr

    ready = tmp_path / "server-ready"
    port = "5001"
    server = subprocess.Popen(python_in(gcs.netns, ECHO_SERVER, str(gcs.address), port, str(ready)))
    try:
        wait_for(ready.exists, 30.0, "the echo server to listen on the ground station")
        client = subprocess.run(
            python_in(robots_a.netns, ECHO_CLIENT, str(gcs.address), port, "50"),
            capture_output=True,
            text=True,
            timeout=scaled(120.0),
            check=False,
        )
        assert client.returncode == 0, client.stderr
        round_trips = json.loads(client.stdout)
        server.wait(timeout=scaled(30.0))  # it ends with the connection
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
    assert len(round_trips) == 50  # every message, echoed intact: TCP retransmits the lost
    assert 0.080 <= statistics.median(round_trips) <= 0.140, sorted(round_trips)

    count = 400
    for source, destination in ((robots_a, gcs), (gcs, robots_a)):
        subprocess.run(
            python_in(source.netns, DATAGRAMS, str(destination.address), str(count)),
            timeout=scaled(60.0),
            check=True,
        )
    stats_file = Path(spec.stats_file)

    def counted() -> dict | None:
        try:
            stats = json.loads(stats_file.read_text())
        except (OSError, ValueError):
            return None
        pair = [direction(stats, robots_a.netns, gcs.netns)]
        pair.append(direction(stats, gcs.netns, robots_a.netns))
        return stats if all(d["offered"] >= count and d["in_flight"] == 0 for d in pair) else None

    stats = wait_for(counted, 15.0, "the forwarder's counters of the datagrams")
    for source, destination in ((robots_a, gcs), (gcs, robots_a)):
        counts = direction(stats, source.netns, destination.netns)
        assert counts["offered"] == counts["dropped"] + counts["delivered"]
        loss = counts["dropped"] / counts["offered"]
        assert 0 < loss < 0.15, (source.netns, destination.netns, counts)
    assert stats["running"] is True
    assert stats["write_errors"] == 0

    status = CliRunner().invoke(netlab_command, ["status", "--state-dir", str(lab_dir)])
    assert status.exit_code == 0, status.output
    assert f"forwarder: PID {spec.forwarder_pid}, running" in status.output
    assert f"{robots_a.netns}->{gcs.netns}" in status.output

    removed = remove_lab(lab_dir)
    assert removed.forwarder_pid == spec.forwarder_pid
    assert set(removed.namespaces) == {host.netns for host in spec.hosts}
    assert not {host.netns for host in spec.hosts} & set(list_namespaces())
    assert not Path(f"/proc/{spec.forwarder_pid}").exists()
    assert not lab_dir.exists()
    assert remove_lab(lab_dir).namespaces == ()  # again: nothing left, no error


@pytest.mark.slow
def test_a_lab_whose_forwarder_fails_is_removed_and_says_why(
    lab_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sim_hil.netlab import lab

    failing = [sys.executable, "-c", "print('no TUN for you'); raise SystemExit(3)"]
    monkeypatch.setattr(lab, "forwarder_argv", lambda _spec_path: failing)
    name = lab_name()
    with pytest.raises(LabError, match=r"exited \(code 3\)") as caught:
        build_lab(name, 1, DEFAULT_IMPAIRMENT, lab_dir)
    assert "no TUN for you" in str(caught.value)
    assert not [netns for netns in list_namespaces() if netns.startswith(f"{name}-")]
    assert not lab_dir.exists()


@pytest.mark.parametrize("stats", ['{"directions": {"a->b": {"offered": 3}}}', "[1, 2]"])
def test_status_of_a_lab_with_a_foreign_counters_file_says_so(tmp_path: Path, stats: str) -> None:
    """A stats.json that is not the forwarder's (edited, another tool's) is reported as
    unreadable, not a traceback; a lab without a running forwarder exits 1."""
    (tmp_path / "stats.json").write_text(stats)
    (tmp_path / "lab.json").write_text(
        json.dumps(
            {
                "schema_version": 1,
                "name": "foreign",
                "subnet": "10.77.0.0/24",
                "ground_station": {"netns": "foreign-gcs", "address": "10.77.0.1"},
                "robot_hosts": [{"netns": "foreign-robots-a", "address": "10.77.0.2"}],
                "impairment": {"delay_ms": 50, "jitter_ms": 10, "loss_percent": 5},
                "forwarder_pid": 0,
                "stats_file": str(tmp_path / "stats.json"),
            }
        )
    )
    result = CliRunner().invoke(netlab_command, ["status", "--state-dir", str(tmp_path)])
    assert result.exit_code == 1, result.output
    assert "counters unreadable" in result.output
    assert "NOT RUNNING" in result.output
