"""A real `swarm sitl` under attack from outside processes (issue 10's attacks, transport part).

While the default mission flies, raw eclipse-zenoh sessions built here (no project code
between them and the wire) try what an attacker on the same machine tried against the open
network: announce a robot r9 with a liveliness token and poses at (-4, -4), put poses for
r1 and r2 far away with a poisoned sequence number, fake r2's telemetry; with no certificate
(plain TCP, and TLS without a client certificate), and as an insider holding r1's valid
certificate (which forges r2 and r9). Secure by default, in peer and in router mode: the
mission succeeds, the outsiders never get a link, and no foreign pose ever enters any agent's
neighbour set (read from the black boxes). With ``--insecure`` the same attack does get in:
the control case that shows the check can fail.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
import zenoh
from waiting import scaled, wait_for

from drivers.mcap_log.reader import read_log
from onboard.blackbox import TICK_TOPIC

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]
SWARM = "sitl"
ROBOTS = ("r1", "r2", "r3", "r4")
FAR_M = 50.0  # where the forged poses put r1 and r2: nowhere near the 4 m room
ATTACK_S = 8.0


def pose(robot_id: str, north_m: float, east_m: float, seq: int) -> bytes:
    return json.dumps({"schema_version": 1, "robot_id": robot_id, "seq": seq,
                       "timestamp_s": time.monotonic(), "wall_time_s": time.time(),
                       "frame_id": "swarm", "north_m": north_m, "east_m": east_m,
                       "vn_mps": 0.0, "ve_mps": 0.0}).encode()


def raw_session(endpoint: str, tls: dict[str, Any] | None) -> zenoh.Session:
    document: dict[str, Any] = {
        "mode": "peer",
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    }
    if tls is not None:
        document["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(document)))


def attack(session: zenoh.Session, insider: str | None) -> None:
    """One round of every forgery; an ``insider`` forges for everyone but itself (what it
    says of its own pose is for the plausibility checks, not the transport, to judge)."""
    session.put(f"swarm/{SWARM}/r9/pose", pose("r9", -4.0, -4.0, 2**62))
    for victim, east_m in (("r1", FAR_M), ("r2", -FAR_M)):
        if victim != insider:
            session.put(f"swarm/{SWARM}/{victim}/pose", pose(victim, FAR_M, east_m, 2**62))
    session.put(f"swarm/{SWARM}/r2/telemetry", b'{"schema_version": 1, "robot_id": "r2"}')


def rendezvous(out: Path) -> tuple[str, str]:
    """(plain, tls) endpoints of the run's Zenoh rendezvous or router, from its zenoh.yaml."""
    session = yaml.safe_load((out / "zenoh.yaml").read_text())["zenoh"]["session"]
    if session["kind"] == "embedded":
        port = int(session["rendezvous_port"])
    else:
        port = int(session["connect"][0].rsplit(":", 1)[1])
    return f"tcp/127.0.0.1:{port}", f"tls/127.0.0.1:{port}"


def neighbour_sets(out: Path) -> list[tuple[str, str, float, float]]:
    """(robot, neighbour id, north offset, east offset) of every tick of every black box."""
    seen = []
    for robot_id in ROBOTS:
        (path,) = sorted((out / "blackbox").glob(f"blackbox-{robot_id}_*.mcap"))
        for message in read_log(path).messages:
            if message.topic == TICK_TOPIC:
                for n in message.json()["neighbours"]:
                    seen.append((robot_id, n["robot_id"], n["north_m"], n["east_m"]))
    return seen


@pytest.mark.parametrize("mode", ["peer", "router", "insecure"])
def test_outsiders_and_an_insider_cannot_steer_the_default_mission(tmp_path: Path,
                                                                   mode: str) -> None:
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "onboard.cli", "sitl", "--headless", "--out", str(out)]
    if mode == "router":
        argv += ["--set", "process.zenoh_mode=router"]
    if mode == "insecure":
        argv += ["--insecure"]
    runner = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    attackers: list[tuple[zenoh.Session, str | None]] = []
    try:
        wait_for(lambda: len(list((out / "blackbox").glob("blackbox-r*_0000.mcap"))) == 4
                 or runner.poll() is not None, 240.0, "the swarm to fly")
        assert runner.poll() is None, runner.communicate()
        plain, tls = rendezvous(out)
        if mode == "insecure":
            attackers.append((raw_session(plain, None), None))
        else:
            attackers.append((raw_session(plain, None), None))
            ca = str(out / "pki" / "ca.pem")
            attackers.append((raw_session(tls, {"root_ca_certificate": ca}), None))
            issued = out / "pki" / "issued"
            attackers.append((raw_session(tls, {
                "root_ca_certificate": ca, "enable_mtls": True,
                "connect_certificate": str(issued / "robot.r1.g1.pem"),
                "connect_private_key": str(issued / "robot.r1.g1.key"),
                "listen_certificate": str(issued / "robot.r1.g1.pem"),
                "listen_private_key": str(issued / "robot.r1.g1.key")}), "r1"))
        tokens = [s.liveliness().declare_token(f"swarm/{SWARM}/alive/r9") for s, _ in attackers]
        deadline = time.monotonic() + ATTACK_S
        while time.monotonic() < deadline and runner.poll() is None:
            for session, insider in attackers:
                attack(session, insider)
            time.sleep(0.05)
        links = [len(list(s.info.peers_zid())) + len(list(s.info.routers_zid()))
                 for s, _ in attackers]
        for token in tokens:
            token.undeclare()
        _, stderr = runner.communicate(timeout=scaled(240.0))
    finally:
        for session, _ in attackers:
            session.close()
        if runner.poll() is None:
            runner.kill()
            runner.wait()
    seen = neighbour_sets(out)
    foreign = [s for s in seen if s[1] not in ROBOTS or max(abs(s[2]), abs(s[3])) > FAR_M / 2]
    gcs_log = (out / "logs" / "gcs.log").read_text()
    if mode == "insecure":
        assert links[0] > 0  # the open network let the outsider in ...
        assert foreign, "the attack on the open network did not reach any agent"
        assert "OPEN NETWORK" in gcs_log  # ... and the ground station says so
        return
    assert "OPEN NETWORK" not in gcs_log
    assert runner.returncode == 0, stderr
    assert json.loads((out / "metrics.json").read_text())["success"] is True
    assert links[:2] == [0, 0], "an outsider without a swarm certificate got a link"
    assert links[2] > 0  # the insider is a member ...
    assert foreign == [], foreign[:5]  # ... and still cannot speak for anyone else
    assert {s[1] for s in seen} == set(ROBOTS)
    assert "security: mutual TLS" in stderr
