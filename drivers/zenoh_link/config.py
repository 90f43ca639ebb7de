"""How a process joins the swarm's Zenoh network: one typed schema, validated at load time.

    zenoh:
      swarm_id: lab
      session: {kind: embedded, rendezvous_port: 7447}          # default: no router, one machine
            or {kind: peer, listen: [...], connect: [...], gossip: true, multicast: false}
            or {kind: client, connect: [tcp/10.0.0.1:7447]}      # deployments with a router
            or {kind: router, listen: [tcp/0.0.0.0:7447]}
            or {kind: file, path: configs/zenoh/peer.json5}      # a raw Zenoh JSON5 config
      block_timeout_s: 0.5

The embedded default and why (measured with eclipse-zenoh 1.10 on loopback, 4 peers):
each process must find the others without a router and without multicast (off, so that a
test or a simulation never talks to a real swarm on the LAN). Peers in Zenoh's default
peer-to-peer routing do not forward for each other, so the mesh must be complete. With
gossip scouting on, a peer that connects to any one member learns everyone else's locators
and connects to them: full mesh in about 0.04 s; without gossip the same star topology
never completes. So the first process to start binds the *rendezvous* port on 127.0.0.1,
every later one listens on an ephemeral loopback port and connects to the rendezvous, and
gossip does the rest. The mesh survives the rendezvous holder's death (measured), and
whoever starts next takes the port over, to which the others' connectors retry (about
3.5 s). Alternatives measured: a static all-to-all list (works, but each open waits 0.5 s
per unreachable endpoint and every process needs every port) and multicast scouting on
``lo`` (works here in about 0.5 s, but depends on the kernel's loopback multicast and is
off by policy).

Loss policy: publishers choose reliability and congestion control per topic (publish.py);
``block_timeout_s`` bounds how long a BLOCK publication can wait for a stuck peer before
Zenoh closes that link (Zenoh's default is 5 s, far too long for a control loop).
"""

from __future__ import annotations

import ipaddress
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Annotated, Any, Final, Literal

from pydantic import Field, field_validator, model_validator

from drivers.zenoh_link.errors import KeyExprError
from drivers.zenoh_link.keys import validate_id
from drivers.zenoh_link.security import (
    MutualTls,
    SecurityConfig,
    access_control_json,
    tls_link_json,
)
from onboard.config import StrictModel

LOOPBACK_HOST: Final = "127.0.0.1"
# How long opening a session waits for a connect endpoint to answer as Zenoh before the
# endpoint is probed (session.py): a loopback or LAN handshake takes milliseconds, and the
# issue's bound for reporting a port held by another program is 5 s.
ANSWER_TIMEOUT_S: Final = 3.0
# A client's handshake over a network path must outlive TCP's retransmissions: a lost segment
# costs a 1 s retransmission timeout, a lost SYN 1 s and then 2 s more. Across the lab's
# lossy link (5 % loss, docs/netlab.md) a robot's TLS handshake to the router took over 3 s
# and the robot failed to start; loopback loses nothing, and keeps the quick report.
NETWORK_ANSWER_TIMEOUT_S: Final = 10.0


def answer_timeout_s(endpoints: Iterable[str]) -> float:
    """How long a client's connect may take: ANSWER_TIMEOUT_S on loopback, else
    NETWORK_ANSWER_TIMEOUT_S."""
    return ANSWER_TIMEOUT_S if all(_on_loopback(e) for e in endpoints) else NETWORK_ANSWER_TIMEOUT_S


def _on_loopback(endpoint: str) -> bool:
    address = endpoint.partition("/")[2].split("#")[0].split("?")[0]
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name: assume a network path


_ENDPOINT_RE: Final = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/[^\s]+$")


def _check_endpoints(endpoints: tuple[str, ...]) -> tuple[str, ...]:
    for endpoint in endpoints:
        if not _ENDPOINT_RE.fullmatch(endpoint):
            raise ValueError(
                f"{endpoint!r} is not a Zenoh endpoint (expected e.g. tcp/127.0.0.1:7447)"
            )
    return endpoints


def loopback_endpoint(port: int, protocol: Literal["tcp", "tls"] = "tcp") -> str:
    return f"{protocol}/{LOOPBACK_HOST}:{port}"


class EmbeddedSession(StrictModel):
    """Peer on loopback, no router, multicast off, gossip on: see the module docstring."""

    kind: Literal["embedded"] = "embedded"
    rendezvous_port: int = Field(7447, ge=1, le=65535)
    connect_ports: tuple[int, ...] = ()
    """More loopback ports to connect to, e.g. a second rendezvous for redundancy."""


class PeerSession(StrictModel):
    """A peer with explicit endpoints, e.g. on a robot's Wi-Fi interface."""

    kind: Literal["peer"] = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    gossip: bool = True
    multicast: bool = False
    multicast_interface: str | None = None

    _endpoints = field_validator("listen", "connect")(_check_endpoints)

    @model_validator(mode="after")
    def _reachable(self) -> PeerSession:
        if not (self.listen or self.connect or self.multicast):
            raise ValueError("a peer needs listen or connect endpoints, or multicast scouting")
        return self


class ClientSession(StrictModel):
    """A client of one or more routers: fails at once if none is reachable."""

    kind: Literal["client"] = "client"
    connect: tuple[str, ...] = Field(min_length=1)

    _endpoints = field_validator("connect")(_check_endpoints)


class RouterSession(StrictModel):
    """A router in this process (a deployment's hub, or tests); clients connect to it."""

    kind: Literal["router"] = "router"
    listen: tuple[str, ...] = Field(min_length=1)
    connect: tuple[str, ...] = ()

    _endpoints = field_validator("listen", "connect")(_check_endpoints)


class FileSession(StrictModel):
    """A raw Zenoh JSON5 configuration file, used as it is."""

    kind: Literal["file"] = "file"
    path: Path

    @field_validator("path")
    @classmethod
    def _exists(cls, path: Path) -> Path:
        if not path.is_file():
            raise ValueError(f"no such Zenoh config file: {path}")
        return path


SessionConfig = Annotated[
    EmbeddedSession | PeerSession | ClientSession | RouterSession | FileSession,
    Field(discriminator="kind"),
]


class ZenohConfig(StrictModel):
    """The ``zenoh:`` section of an agent's or the ground station's config."""

    swarm_id: str = "default"
    session: SessionConfig = Field(default_factory=EmbeddedSession)
    block_timeout_s: float = Field(0.5, gt=0, le=60)
    security: SecurityConfig | None = None
    """mtls or none (security.py); an agent's config must say which (agent_config.py)."""

    @model_validator(mode="after")
    def _tls_endpoints(self) -> ZenohConfig:
        if not isinstance(self.security, MutualTls):
            return self
        if isinstance(self.session, FileSession):
            raise ValueError(
                "security: mtls cannot be combined with a raw Zenoh file "
                "session (configure TLS in that file, or use another session kind)"
            )
        endpoints = [*getattr(self.session, "listen", ()), *getattr(self.session, "connect", ())]
        plain = [e for e in endpoints if not e.startswith("tls/")]
        if plain:
            raise ValueError(
                f"session: with security mtls every endpoint is tls/..., not {', '.join(plain)}"
            )
        return self

    @property
    def secured(self) -> bool:
        return isinstance(self.security, MutualTls)

    def robot_roster(self) -> tuple[str, ...] | None:
        """The robot ids a secured network admits; None on an open network."""
        if isinstance(self.security, MutualTls):
            return tuple(self.security.roster.robots)
        return None

    @field_validator("swarm_id")
    @classmethod
    def _valid_swarm_id(cls, swarm_id: str) -> str:
        try:
            return validate_id(swarm_id, "swarm_id")
        except KeyExprError as exc:
            raise ValueError(exc.reason) from None


def zenoh_json(
    session: SessionConfig,
    *,
    block_timeout_s: float,
    listen_override: tuple[str, ...] | None = None,
    security: SecurityConfig | None = None,
    swarm_id: str = "default",
) -> dict[str, Any]:
    """The Zenoh configuration (as JSON) for a non-file session.

    ``listen_override`` replaces the listen endpoints: the embedded session's fallback to an
    ephemeral port when another process holds the rendezvous. With ``security`` mtls, the
    embedded session's loopback endpoints are TLS, and the TLS link settings and the swarm's
    access control (security.py) are added.
    """
    secure = isinstance(security, MutualTls)
    if isinstance(session, FileSession):
        raise TypeError("a file session is read by Zenoh itself")
    mode: str
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    gossip, multicast, interface = True, False, None
    if isinstance(session, EmbeddedSession):
        mode = "peer"
        protocol: Literal["tcp", "tls"] = "tls" if secure else "tcp"
        listen = (loopback_endpoint(session.rendezvous_port, protocol),)
        connect = tuple(loopback_endpoint(port, protocol) for port in session.connect_ports)
    elif isinstance(session, PeerSession):
        mode, listen, connect = "peer", session.listen, session.connect
        gossip, multicast = session.gossip, session.multicast
        interface = session.multicast_interface
    elif isinstance(session, ClientSession):
        mode, listen, connect, gossip = "client", (), session.connect, False
    else:
        mode, listen, connect = "router", session.listen, session.connect
    if listen_override is not None:
        listen = listen_override
    multicast_json: dict[str, Any] = {"enabled": multicast}
    if interface is not None:
        multicast_json["interface"] = interface
    link: dict[str, Any] = {
        "tx": {
            "queue": {
                "congestion_control": {"block": {"wait_before_close": int(block_timeout_s * 1e6)}}
            }
        }
    }
    connect_json: dict[str, Any] = {"endpoints": list(connect)}
    if mode == "client":
        # Zenoh's own bound is the 10 s handshake timeout; on loopback, fail in time to say why.
        connect_json["timeout_ms"] = int(answer_timeout_s(connect) * 1000)
    document: dict[str, Any] = {
        "mode": mode,
        "listen": {"endpoints": list(listen)},
        "connect": connect_json,
        "scouting": {"multicast": multicast_json, "gossip": {"enabled": gossip}},
        "transport": {"link": link},
    }
    if isinstance(security, MutualTls):
        link["tls"] = tls_link_json(security)
        document["access_control"] = access_control_json(swarm_id, security.roster)
    return document
