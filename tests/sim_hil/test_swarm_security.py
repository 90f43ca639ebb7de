"""A real `swarm sitl` under attack from outside processes (issue 10's attacks).

While the default mission flies, raw eclipse-zenoh sessions built here (no project code
between them and the wire) try what an attacker on the same machine tried against the open
network: announce a robot r9 with a liveliness token and poses in the room; put poses for r1
and r2 50 m away with a poisoned sequence number, poses for r3 and r4 at the source (a fake
verdict) and at (1e5, 1e5) m, a deeply nested JSON pose (which once killed the runner); fake
r2's telemetry; flood the ground station with 20,000 invented ids; and, with raw pymavlink
from a port of its own, send r1's agent LOCAL_POSITION_NED as if from r1's vehicle. They do
it with no
certificate (plain TCP, and TLS without a client certificate), and as an insider holding r1's
valid certificate, who forges the others and runs a second r1 (a plausible pose in a corner
the real r1 never visits, and one 100 km away).

Secure by default, in peer and in router mode (with fixed ports, whose wiring it checks
too): the mission succeeds, the outsiders never get a link, no foreign pose ever enters any
agent's neighbour set (read from the black boxes),
and what the insider says as r1 is refused by the plausibility checks, counted in the
agents' telemetry and alarmed at the ground station. With ``--insecure`` the transport lets
everything in (the control case that shows the check can fail), and the plausibility layer
still keeps the impossible poses out, the ground station bounded and the runner alive.
"""

from __future__ import annotations

import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
import yaml
import zenoh
from pymavlink.dialects.v20 import common as mavlink2
from waiting import scaled, wait_for

from drivers.mcap_log.reader import read_log
from onboard.blackbox import TICK_TOPIC

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]
SWARM = "sitl"
ROBOTS = ("r1", "r2", "r3", "r4")
FAR_M = 50.0  # where the forged poses put r1 and r2: nowhere near the 4 m room
SOURCE_M = (1.0, 0.9)  # blimp_room's lamp: forged poses there fake the verdict
IN_ROOM_M = (1.9, -1.9)  # a corner no real robot visits: r9, and the insider's second r1
FLOOD_IDS = 20_000
ATTACK_S = 8.0


def free_port_block(count: int) -> int:
    """A base port with ``count`` free TCP and UDP ports above it on 127.0.0.1 (checked now;
    a race with another program is possible but unlikely in a test's few seconds)."""
    for base in range(23000, 60000, 97):
        try:
            for port in range(base, base + count):
                for kind in (socket.SOCK_STREAM, socket.SOCK_DGRAM):
                    with socket.socket(socket.AF_INET, kind) as probe:
                        probe.bind(("127.0.0.1", port))
        except OSError:
            continue
        return base
    raise AssertionError("no free block of ports")


def assert_router_wiring(out: Path, base: int) -> None:
    """Router mode on fixed ports: Zenoh on ``base``, vehicle i on base + i, all clients."""
    vehicles = (out / "logs" / "vehicles.log").read_text()
    for i in range(4):
        assert f"SITL-READY system_id={i + 1} port={base + 1 + i}" in vehicles
    agent = yaml.safe_load((out / "configs" / "r1.yaml").read_text())
    assert agent["zenoh"]["session"] == {"kind": "client", "connect": [f"tls/127.0.0.1:{base}"]}
    gcs = yaml.safe_load((out / "zenoh.yaml").read_text())
    assert gcs["zenoh"]["session"]["kind"] == "client"


def pose(robot_id: str, north_m: float, east_m: float, seq: int) -> bytes:
    return json.dumps(
        {
            "schema_version": 1,
            "robot_id": robot_id,
            "seq": seq,
            "timestamp_s": time.monotonic(),
            "wall_time_s": time.time(),
            "frame_id": "swarm",
            "north_m": north_m,
            "east_m": east_m,
            "vn_mps": 0.0,
            "ve_mps": 0.0,
        }
    ).encode()


def raw_session(
    endpoint: str, tls: dict[str, Any] | None, listen: tuple[str, ...] = ()
) -> zenoh.Session:
    """A peer that connects to ``endpoint``; an insider also listens on TLS, as the members
    do, so that the links the others open to it are TLS links that carry its certificate."""
    document: dict[str, Any] = {
        "mode": "peer",
        "connect": {"endpoints": [endpoint]},
        "listen": {"endpoints": list(listen)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    }
    if tls is not None:
        document["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(document)))


def attack(session: zenoh.Session, insider: str | None) -> None:
    """One round of every forgery; an ``insider`` forges for everyone else and runs a second
    copy of itself (what it says as itself is for the plausibility checks to judge)."""
    session.put(f"swarm/{SWARM}/r9/pose", pose("r9", *IN_ROOM_M, 2**62))
    for victim, north_m, east_m in (
        ("r1", FAR_M, FAR_M),
        ("r2", FAR_M, -FAR_M),
        ("r3", *SOURCE_M),
        ("r4", *SOURCE_M),
        ("r4", 1e5, 1e5),
    ):
        if victim != insider:
            session.put(f"swarm/{SWARM}/{victim}/pose", pose(victim, north_m, east_m, 2**62))
    if insider is not None:
        second = json.loads(pose(insider, *IN_ROOM_M, 2**62))
        session.put(
            f"swarm/{SWARM}/{insider}/pose",
            json.dumps({**second, "session_id": "impostor"}).encode(),
        )
        session.put(f"swarm/{SWARM}/{insider}/pose", pose(insider, 1e5, 1e5, 2**62))
    session.put(f"swarm/{SWARM}/r3/pose", b'{"a":' * 20_000 + b"1" + b"}" * 20_000)
    session.put(f"swarm/{SWARM}/r2/telemetry", b'{"schema_version": 1, "robot_id": "r2"}')


def flood(session: zenoh.Session) -> None:
    """Poses for FLOOD_IDS invented robots, once (the ground station once kept 39,965)."""
    for k in range(FLOOD_IDS):
        session.put(f"swarm/{SWARM}/x{k}/pose", pose(f"x{k}", 0.0, 0.0, 0))


class MavlinkForger:
    """Raw pymavlink from a port of its own: LOCAL_POSITION_NED as r1's vehicle (system 1)
    to r1's agent's UDP socket, putting r1 50 m away (the driver once took it as its pose)."""

    def __init__(self, agent_port: int) -> None:
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.target = ("127.0.0.1", agent_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        self.boot_ms = 0
        self.sent = 0

    def send(self) -> None:
        self.boot_ms += 50
        for message in (
            self.mav.heartbeat_encode(
                mavlink2.MAV_TYPE_QUADROTOR,
                mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                4,
                mavlink2.MAV_STATE_ACTIVE,
            ),
            self.mav.local_position_ned_encode(self.boot_ms, FAR_M, FAR_M, 0.0, 0.0, 0.0, 0.0),
        ):
            self.socket.sendto(message.pack(self.mav), self.target)
            self.sent += 1

    def close(self) -> None:
        self.socket.close()


def agent_udp_port(runner: subprocess.Popen[bytes], robot_id: str) -> int:
    """The local UDP port of robot_id's agent process (its MAVLink link to the vehicle)."""
    for child in psutil.Process(runner.pid).children(recursive=True):
        if f"{robot_id}.yaml" in " ".join(child.cmdline()):
            # pymavlink's udpout socket is bound by its first sendto: 0.0.0.0, any port.
            ports = [c.laddr.port for c in child.net_connections(kind="udp") if c.laddr]
            if ports:
                return int(ports[0])
    raise AssertionError(f"no UDP socket found for {robot_id}'s agent")


def rendezvous(out: Path) -> tuple[str, str]:
    """(plain, tls) endpoints of the run's Zenoh rendezvous or router, from its zenoh.yaml."""
    session = yaml.safe_load((out / "zenoh.yaml").read_text())["zenoh"]["session"]
    if session["kind"] == "embedded":
        port = int(session["rendezvous_port"])
    else:
        port = int(session["connect"][0].rsplit(":", 1)[1])
    return f"tcp/127.0.0.1:{port}", f"tls/127.0.0.1:{port}"


def neighbour_sets(out: Path) -> list[tuple[str, str, float, float]]:
    """(robot, neighbour id, neighbour north, neighbour east) of every tick of every black
    box, the neighbour's position being the robot's own plus the offset it acted on."""
    seen = []
    for robot_id in ROBOTS:
        for message in blackbox(out, robot_id):
            if message.topic == TICK_TOPIC:
                tick = message.json()
                own = tick["own_pose"] or {"north_m": math.nan, "east_m": math.nan}
                for n in tick["neighbours"]:
                    seen.append(
                        (
                            robot_id,
                            n["robot_id"],
                            own["north_m"] + n["north_m"],
                            own["east_m"] + n["east_m"],
                        )
                    )
    return seen


def ticks(out: Path, robot_id: str) -> list[dict[str, Any]]:
    return [message.json() for message in blackbox(out, robot_id) if message.topic == TICK_TOPIC]


def blackbox(out: Path, robot_id: str) -> list[Any]:
    (path,) = sorted((out / "blackbox").glob(f"blackbox-{robot_id}_*.mcap"))
    return read_log(path).messages


def last_refusals(out: Path, robot_id: str) -> dict[str, int]:
    """The pose refusals an agent reported in its last telemetry."""
    refusals: dict[str, int] = {}
    for message in blackbox(out, robot_id):
        if message.topic == "telemetry":
            refusals = message.json()["pose_refusals"] or {}
    return refusals


def events(out: Path, robot_id: str) -> list[str]:
    return [
        message.json()["code"] for message in blackbox(out, robot_id) if message.topic == "event"
    ]


def is_foreign(seen: tuple[str, str, float, float]) -> bool:
    _, neighbour, north_m, east_m = seen
    near = math.hypot(north_m - IN_ROOM_M[0], east_m - IN_ROOM_M[1]) < 0.1
    return neighbour not in ROBOTS or near or max(abs(north_m), abs(east_m)) > 3.0


def gcs_log(out: Path) -> str:
    path = out / "logs" / "gcs.log"
    return path.read_text() if path.exists() else ""


@pytest.mark.parametrize("mode", ["peer", "router", "insecure"])
def test_outsiders_and_an_insider_cannot_steer_the_default_mission(
    tmp_path: Path, mode: str
) -> None:
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "onboard.cli", "sitl", "--headless", "--out", str(out)]
    base = free_port_block(5)
    if mode == "router":
        # Also the router mode's own wiring: the runner hosts the Zenoh router, every agent
        # and the ground station are its clients, process.base_port fixes Zenoh's port and
        # each vehicle's (checked at the end).
        argv += ["--set", "process.zenoh_mode=router", "--set", f"process.base_port={base}"]
    if mode == "insecure":
        # The open network's run is judged by what got in, not by the mission's success
        # (the outsiders may well pull it off course): it need not fly its whole 90 s.
        argv += ["--insecure", "--duration", "30"]
    progress = tmp_path / "runner.out"
    with progress.open("w") as stdout:
        runner = subprocess.Popen(argv, stdout=stdout, stderr=subprocess.STDOUT)
    attackers: list[tuple[zenoh.Session, str | None]] = []
    try:
        # The mission is flying, every robot publishing its pose (the first sender of an id
        # keeps it: an impostor that came before the real robot would be believed, and
        # alarmed). The runner prints its progress lines once it has given the go.
        wait_for(
            lambda: "robots alive 4/4" in progress.read_text() or runner.poll() is not None,
            240.0,
            "the swarm to fly",
            last_seen=lambda: progress.read_text()[-300:],
        )
        assert runner.poll() is None, progress.read_text()
        plain, tls = rendezvous(out)
        attackers.append((raw_session(plain, None), None))
        if mode != "insecure":
            ca = str(out / "pki" / "ca.pem")
            attackers.append((raw_session(tls, {"root_ca_certificate": ca}), None))
            issued = out / "pki" / "issued"
            attackers.append(
                (
                    raw_session(
                        tls,
                        {
                            "root_ca_certificate": ca,
                            "enable_mtls": True,
                            "connect_certificate": str(issued / "robot.r1.g1.pem"),
                            "connect_private_key": str(issued / "robot.r1.g1.key"),
                            "listen_certificate": str(issued / "robot.r1.g1.pem"),
                            "listen_private_key": str(issued / "robot.r1.g1.key"),
                        },
                        listen=("tls/127.0.0.1:0",),
                    ),
                    "r1",
                )
            )
        tokens = [s.liveliness().declare_token(f"swarm/{SWARM}/alive/r9") for s, _ in attackers]
        forger = MavlinkForger(agent_udp_port(runner, "r1"))
        flood(attackers[0][0])
        deadline = time.monotonic() + ATTACK_S
        # The most links each attacker had at any round (the run may end before the attack
        # does, taking its links with it).
        links = [0] * len(attackers)
        while time.monotonic() < deadline and runner.poll() is None:
            for k, (session, insider) in enumerate(attackers):
                attack(session, insider)
                links[k] = max(
                    links[k],
                    len(list(session.info.peers_zid())) + len(list(session.info.routers_zid())),
                )
            forger.send()
            time.sleep(0.05)
        forger.close()
        for token in tokens:
            token.undeclare()
        runner.wait(timeout=scaled(240.0))
    finally:
        for session, _ in attackers:
            session.close()
        if runner.poll() is None:
            runner.kill()
            runner.wait()
    console = progress.read_text()
    seen = neighbour_sets(out)
    foreign = [s for s in seen if is_foreign(s)]
    log = gcs_log(out)
    assert "Traceback" not in console  # the nested pose once killed the runner
    assert (out / "metrics.json").exists()
    # Nothing 100 km away, or 50 m away, got into any agent, whatever the transport; nor did
    # the forged LOCAL_POSITION_NED become r1's own pose (signed or not, it came from a
    # port that is not its vehicle's).
    assert not [s for s in seen if max(abs(s[2]), abs(s[3])) > 3.0]
    # A loaded machine runs fewer rounds; what matters is that the driver saw and refused them.
    assert forger.sent >= 10
    assert "datagrams from other addresses" in (out / "logs" / "agent-r1.log").read_text()
    own = [t["own_pose"] for t in ticks(out, "r1") if t["own_pose"] is not None]
    assert own
    # Judged against the forged position, not the room: on the open network the outsider's
    # poses may well pull r1 past a wall (a loaded machine once saw 3.6 m).
    assert max(max(abs(p["north_m"]), abs(p["east_m"])) for p in own) < FAR_M / 5
    if mode == "insecure":
        assert links[0] > 0  # the open network let the outsider in ...
        assert any(s[1] == "r9" for s in seen), "the attack on the open network did not reach"
        assert "OPEN NETWORK" in log  # ... and the ground station says so
        assert any(last_refusals(out, r).get("outside_arena") for r in ROBOTS)
        assert "messages of unknown robot ids ignored" in log  # the flood stayed bounded
        return
    assert "OPEN NETWORK" not in log
    assert runner.returncode == 0, console
    assert json.loads((out / "metrics.json").read_text())["success"] is True
    assert links[:2] == [0, 0], "an outsider without a swarm certificate got a link"
    assert links[2] > 0  # the insider is a member ...
    assert foreign == [], foreign[:5]  # ... and still cannot speak for anyone else
    assert {s[1] for s in seen} == set(ROBOTS)
    assert "security: mutual TLS" in console
    if mode == "router":
        assert_router_wiring(out, base)
    # The outsiders were refused at the transport, and counted there.
    report = json.loads((out / "security.json").read_text())
    assert report["transport_refusals_total"] > 0, report
    assert report["pose_refusals_total"].get("outside_arena", 0) > 0, report
    # What the insider said as r1 was refused by every other agent, counted and alarmed.
    for robot_id in ROBOTS[1:]:
        refusals = last_refusals(out, robot_id)
        assert refusals.get("outside_arena", 0) > 0, (robot_id, refusals)
        assert refusals.get("duplicate_source", 0) > 0, (robot_id, refusals)
        assert "duplicate_robot_id" in events(out, robot_id)
    assert "r1 duplicate robot id" in log
