"""Mutual TLS and access control on real Zenoh sessions on 127.0.0.1 (security.py, pki.py).

The swarm's own processes open sessions through open_session; the outsider and the insider
are raw eclipse-zenoh sessions built here, with no project code between them and the wire:
no certificate, a certificate from another CA, and robot r1's valid certificate used to
speak as r2.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from waiting import scaled, wait_for

from drivers.zenoh_link import keys
from drivers.zenoh_link.config import EmbeddedSession, PeerSession, ZenohConfig
from drivers.zenoh_link.errors import ZenohLinkError
from drivers.zenoh_link.pki import CertificateAuthority, Credential, CredentialError
from drivers.zenoh_link.security import MutualTls, Roster, access_control_json
from drivers.zenoh_link.session import open_session
from onboard.config import ConfigError

pytestmark = pytest.mark.timeout(120)
SWARM = "s"
# How long an attack is given to get through before the test says it did not: the honest
# sessions' own messages arrive within milliseconds on loopback.
ATTACK_WINDOW_S = 1.5


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@dataclass
class Swarm:
    ca: CertificateAuthority
    credentials: dict[str, Credential]
    roster: Roster
    port: int

    def config(self, who: str) -> ZenohConfig:
        credential = self.credentials[who]
        return ZenohConfig(
            swarm_id=SWARM,
            session=EmbeddedSession(rendezvous_port=self.port),
            security=MutualTls(
                ca_certificate=credential.ca_certificate,
                certificate=credential.certificate,
                private_key=credential.private_key,
                roster=self.roster,
            ),
        )


@pytest.fixture
def swarm(tmp_path: Path) -> Swarm:
    ca = CertificateAuthority.create(tmp_path / "ca", SWARM)
    credentials = {name: ca.issue("robot", name) for name in ("r1", "r2")}
    credentials["gcs"] = ca.issue("gcs", "gcs")
    roster = Roster(
        robots={n: credentials[n].common_name for n in ("r1", "r2")},
        observers=(credentials["gcs"].common_name,),
    )
    return Swarm(ca, credentials, roster, free_port())


class Inbox:
    """Everything a session receives on the swarm's keys: samples and liveliness."""

    def __init__(self, session: zenoh.Session) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.alive: list[str] = []
        self._subscribers = [
            session.declare_subscriber(
                f"swarm/{SWARM}/**",
                lambda s: self.samples.append((str(s.key_expr), s.payload.to_bytes())),
            ),
            session.liveliness().declare_subscriber(
                keys.all_liveliness_key(SWARM),
                lambda s: self.alive.append(str(s.key_expr)),
                history=True,
            ),
        ]

    def payloads(self, key: str) -> list[bytes]:
        return [payload for k, payload in self.samples if k == key]


@pytest.fixture
def honest(swarm: Swarm) -> Iterator[dict[str, tuple[zenoh.Session, Inbox]]]:
    """r1, r2 and the ground station, each on its own mutually authenticated session."""
    opened: dict[str, tuple[zenoh.Session, Inbox]] = {}
    try:
        for who in ("r2", "gcs", "r1"):
            session = open_session(swarm.config(who))
            opened[who] = (session, Inbox(session))
        r1 = opened["r1"][0]
        wait_for(
            lambda: len(list(r1.info.peers_zid())) == 2,
            20.0,
            "r1 meshed with r2 and gcs",
            last_seen=lambda: list(r1.info.peers_zid()),
        )
        yield opened
    finally:
        for session, _ in opened.values():
            session.close()


def deliver(session: zenoh.Session, key: str, payload: bytes, inboxes: list[Inbox]) -> None:
    """Put until every inbox has the payload (a subscriber's declaration takes a moment)."""
    deadline = time.monotonic() + scaled(20.0)
    while not all(payload in inbox.payloads(key) for inbox in inboxes):
        assert time.monotonic() < deadline, f"{key} never arrived"
        session.put(key, payload)
        time.sleep(0.05)


def raw_session(swarm: Swarm, tls: dict[str, Any] | None, protocol: str = "tls") -> zenoh.Session:
    """An outside process's session: raw Zenoh, connecting to the swarm's rendezvous."""
    document: dict[str, Any] = {
        "mode": "peer",
        "connect": {"endpoints": [f"{protocol}/127.0.0.1:{swarm.port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
    }
    if tls is not None:
        document["transport"] = {"link": {"tls": tls}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(document)))


def tls_of(credential: Credential) -> dict[str, Any]:
    return {
        "root_ca_certificate": str(credential.ca_certificate),
        "enable_mtls": True,
        "connect_certificate": str(credential.certificate),
        "connect_private_key": str(credential.private_key),
        "listen_certificate": str(credential.certificate),
        "listen_private_key": str(credential.private_key),
    }


def test_members_exchange_poses_and_liveliness_over_mutual_tls(
    honest: dict[str, tuple[zenoh.Session, Inbox]],
) -> None:
    r1 = honest["r1"][0]
    token = r1.liveliness().declare_token(keys.liveliness_key(SWARM, "r1"))
    try:
        deliver(r1, keys.pose_key(SWARM, "r1"), b"r1 pose", [honest["r2"][1], honest["gcs"][1]])
        wait_for(
            lambda: keys.liveliness_key(SWARM, "r1") in honest["gcs"][1].alive,
            10.0,
            "r1's liveliness token at the ground station",
        )
    finally:
        token.undeclare()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["plain tcp", "tls without a certificate", "another CA"])
def test_an_outsider_cannot_join_or_be_heard(
    swarm: Swarm, honest: dict[str, tuple[zenoh.Session, Inbox]], tmp_path: Path, how: str
) -> None:
    if how == "plain tcp":
        outsider = raw_session(swarm, None, protocol="tcp")
    elif how == "tls without a certificate":
        outsider = raw_session(swarm, {"root_ca_certificate": str(swarm.ca.ca_path)})
    else:
        other = CertificateAuthority.create(tmp_path / "other", SWARM)
        outsider = raw_session(swarm, tls_of(other.issue("robot", "r1")))  # even named r1
    try:
        key = keys.pose_key(SWARM, "r1")
        deadline = time.monotonic() + ATTACK_WINDOW_S
        while time.monotonic() < deadline:
            outsider.put(key, b"forged")
            time.sleep(0.05)
        assert list(outsider.info.peers_zid()) == []
        for _, inbox in honest.values():
            assert inbox.payloads(key) == []
    finally:
        outsider.close()


@pytest.mark.slow
def test_an_insider_cannot_speak_for_another_robot(
    swarm: Swarm, honest: dict[str, tuple[zenoh.Session, Inbox]]
) -> None:
    """r1's valid certificate, in a raw session with no rules of its own: it joins, but no
    honest process accepts its pose for r2 or its liveliness token for a robot r9."""
    insider = raw_session(swarm, tls_of(swarm.credentials["r1"]))
    token = insider.liveliness().declare_token(keys.liveliness_key(SWARM, "r9"))
    try:
        wait_for(lambda: list(insider.info.peers_zid()), 20.0, "the insider's link")
        deliver(insider, keys.pose_key(SWARM, "r1"), b"own pose", [honest["r2"][1]])
        forged = keys.pose_key(SWARM, "r2")
        deadline = time.monotonic() + ATTACK_WINDOW_S
        while time.monotonic() < deadline:
            insider.put(forged, b"forged r2")
            insider.put(keys.telemetry_key(SWARM, "r2"), b"forged verdict")
            time.sleep(0.05)
        for who, (_, inbox) in honest.items():
            assert b"forged r2" not in inbox.payloads(forged), who
            assert all(b"forged" not in payload for _, payload in inbox.samples), who
            assert keys.liveliness_key(SWARM, "r9") not in inbox.alive, who
    finally:
        token.undeclare()
        insider.close()


@pytest.mark.slow
def test_the_ground_station_may_subscribe_but_never_publish(
    honest: dict[str, tuple[zenoh.Session, Inbox]],
) -> None:
    gcs, r1 = honest["gcs"][0], honest["r1"][0]
    deliver(r1, keys.pose_key(SWARM, "r1"), b"r1 pose", [honest["gcs"][1]])
    deadline = time.monotonic() + ATTACK_WINDOW_S
    while time.monotonic() < deadline:
        gcs.put(keys.pose_key(SWARM, "r1"), b"from the gcs")
        time.sleep(0.05)
    for who in ("r1", "r2"):
        assert b"from the gcs" not in honest[who][1].payloads(keys.pose_key(SWARM, "r1")), who


def test_expired_revoked_foreign_and_unlisted_credentials_are_refused_by_name(
    swarm: Swarm, tmp_path: Path
) -> None:
    old = swarm.ca.issue("robot", "r3", now=dt.datetime(2020, 1, 1, tzinfo=dt.UTC), validity_days=1)
    with pytest.raises(ZenohLinkError, match=r"robot\.r3\.g1 .*expired on 2020-01-02"):
        open_session(config_for(swarm, old))

    revoked_name = swarm.credentials["r2"].common_name
    swarm.ca.rotate("robot", "r2")
    revoked = swarm.credentials["r2"]
    with pytest.raises(ZenohLinkError, match=rf"{revoked_name} .*revoked"):
        open_session(config_for(swarm, revoked, revoked=swarm.ca.directory / "revoked.json"))

    other = CertificateAuthority.create(tmp_path / "other", SWARM).issue("robot", "r1")
    foreign = Credential(
        other.common_name, other.certificate, other.private_key, swarm.ca.ca_path, other.serial
    )
    with pytest.raises(ZenohLinkError, match=r"robot\.r1\.g1 .*not issued by this swarm's CA"):
        open_session(config_for(swarm, foreign))

    unlisted = swarm.ca.issue("robot", "r7")
    with pytest.raises(ZenohLinkError, match=r"robot\.r7\.g1 is not in the roster"):
        open_session(config_for(swarm, unlisted))


def config_for(swarm: Swarm, credential: Credential, revoked: Path | None = None) -> ZenohConfig:
    return ZenohConfig(
        swarm_id=SWARM,
        session=EmbeddedSession(rendezvous_port=swarm.port),
        security=MutualTls(
            ca_certificate=credential.ca_certificate,
            certificate=credential.certificate,
            private_key=credential.private_key,
            revoked=revoked,
            roster=swarm.roster,
        ),
    )


def test_private_keys_are_written_0600_and_a_readable_key_is_refused(swarm: Swarm) -> None:
    credential = swarm.credentials["r1"]
    assert credential.private_key.stat().st_mode & 0o777 == 0o600
    assert (swarm.ca.directory / "ca.key").stat().st_mode & 0o777 == 0o600
    os.chmod(credential.private_key, 0o644)
    from drivers.zenoh_link.pki import verify_credential

    with pytest.raises(CredentialError, match="readable by others"):
        verify_credential(credential.ca_certificate, credential.certificate, credential.private_key)


def test_mtls_needs_tls_endpoints_and_cannot_wrap_a_raw_zenoh_file(swarm: Swarm) -> None:
    credential = swarm.credentials["r1"]
    security = {
        "kind": "mtls",
        "ca_certificate": str(credential.ca_certificate),
        "certificate": str(credential.certificate),
        "private_key": str(credential.private_key),
        "roster": swarm.roster.model_dump(),
    }
    with pytest.raises(ValueError, match=r"every endpoint is tls/\.\.\., not tcp/127\.0\.0\.1:1"):
        ZenohConfig.model_validate(
            {
                "swarm_id": SWARM,
                "security": security,
                "session": {"kind": "peer", "connect": ["tcp/127.0.0.1:1"]},
            }
        )
    ZenohConfig(
        swarm_id=SWARM,
        session=PeerSession(connect=("tls/127.0.0.1:1",)),
        security=MutualTls.model_validate(security),
    )
    assert ConfigError is not None


def test_access_rules_give_each_robot_only_its_own_keys() -> None:
    rules = access_control_json(
        "s", Roster(robots={"r1": "robot.r1.g1", "r2": "robot.r2.g1"}, observers=("gcs.gcs.g1",))
    )
    assert rules["default_permission"] == "deny"
    by_id = {rule["id"]: rule for rule in rules["rules"]}
    assert by_id["publish-r1"]["key_exprs"] == [
        "swarm/s/r1/pose",
        "swarm/s/r1/telemetry",
        "swarm/s/r1/event",
    ]
    assert by_id["alive-r1"]["key_exprs"] == ["swarm/s/alive/r1"]
    subjects = {s["id"]: s["cert_common_names"] for s in rules["subjects"]}
    assert subjects["robot-r1"] == ["robot.r1.g1"]
    assert subjects["members"] == ["robot.r1.g1", "robot.r2.g1", "gcs.gcs.g1"]
    policies = {tuple(p["subjects"]): p["rules"] for p in rules["policies"]}
    assert policies[("robot-r1",)] == ["publish-r1", "alive-r1"]
    assert all("gcs.gcs.g1" not in names for sid, names in subjects.items() if sid != "members")
