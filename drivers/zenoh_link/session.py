"""Opening a Zenoh session from a ZenohConfig: the one place that turns config into sockets.

The returned ``zenoh.Session`` is a context manager (``with open_session(cfg) as session:``)
and is passed into the publishers and the neighbour tracker, which never open anything
themselves. Zenoh is imported here, lazily, so the wire formats and the MCAP tools work on
a machine without it.

The embedded session tries to hold the rendezvous port and, when another process already
holds it, listens on an ephemeral loopback port and connects to the rendezvous instead
(see config.py for why and what was measured).

With ``security: mtls`` the credential is checked first (pki.verify_credential: signed by
the swarm CA, valid now, not revoked, key matching, key file private), so a bad one is
refused here by name, not as an anonymous TLS failure on the first link; an open network
(``security: none``) is logged as a warning at every open.

A port held by something that is not Zenoh fails the open within ``ANSWER_TIMEOUT_S``,
naming the endpoint. Zenoh alone would not say so: a peer's open returns after about 0.5 s
with nobody connected and retries in the background for ever (the runner then waited its
60 s start timeout for robots that could never appear), and a client waits out the 10 s
handshake timeout (``transport.unicast.open_timeout``) on a listener that accepts and never
answers, or answers garbage (measured with eclipse-zenoh 1.10.2 on loopback). So a peer
whose connect endpoints gave no Zenoh session within the timeout probes them with a plain
TCP connect: one that accepts is held by another program, and the open fails; one that
refuses has nobody yet, and Zenoh's background retry is left to find it. A client's connect
is bounded by the same timeout (``connect.timeout_ms``, config.py) and probed the same way
when it fails.
"""

from __future__ import annotations

import json
import logging
import socket
import threading
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Literal

from drivers.zenoh_link.config import (
    ANSWER_TIMEOUT_S,
    EmbeddedSession,
    FileSession,
    ZenohConfig,
    loopback_endpoint,
    zenoh_json,
)
from drivers.zenoh_link.errors import ZenohLinkError
from drivers.zenoh_link.security import MutualTls, OpenNetwork

if TYPE_CHECKING:
    import zenoh

_LOG = logging.getLogger(__name__)


ZENOH_LOG_DEFAULT = "warn,zenoh::net::runtime::orchestrator=error"
"""Zenoh's own log (to stdout) unless RUST_LOG says otherwise: its warnings include every
TLS handshake it refuses (an outsider knocking), which the logs should show and sitl counts
(sim_hil/sitl/security_report.py); the scouting-delay notice of every peer start is not."""


def open_session(config: ZenohConfig) -> zenoh.Session:
    """Open the session ``config`` describes; ZenohLinkError if Zenoh refuses."""
    import zenoh

    zenoh.init_log_from_env_or(ZENOH_LOG_DEFAULT)  # idempotent; RUST_LOG wins
    session = config.session
    _check_security(config)
    if isinstance(session, FileSession):
        try:
            zenoh_config = zenoh.Config.from_file(str(session.path))
        except (zenoh.ZError, ValueError) as exc:
            raise ZenohLinkError(f"cannot use Zenoh config {session.path}: {exc}") from exc
        return _open(zenoh_config, str(session.path))
    if isinstance(session, EmbeddedSession):
        return _open_embedded(session, config)
    document = zenoh_json(
        session,
        block_timeout_s=config.block_timeout_s,
        security=config.security,
        swarm_id=config.swarm_id,
    )
    connect = list(document["connect"]["endpoints"])
    endpoints = ", ".join(connect + document["listen"]["endpoints"])
    opened = _open(_config_from(document), endpoints, probe=connect)
    if connect and document["mode"] == "peer":
        _require_zenoh_answer(opened, connect)
    return opened


def _check_security(config: ZenohConfig) -> None:
    security = config.security
    if isinstance(security, OpenNetwork):
        _LOG.warning(
            "zenoh: security none: this swarm network is OPEN, any process that "
            "reaches it can publish poses and steer the robots"
        )
    if not isinstance(security, MutualTls):
        return
    from drivers.zenoh_link.pki import PkiError, load_revoked, verify_credential

    try:
        revoked = load_revoked(security.revoked) if security.revoked is not None else frozenset()
        name = verify_credential(
            security.ca_certificate, security.certificate, security.private_key, revoked=revoked
        )
    except PkiError as exc:
        raise ZenohLinkError(f"refusing to join the swarm: {exc}") from None
    if name not in security.roster.common_names():
        raise ZenohLinkError(
            f"refusing to join the swarm: certificate {name} is not in the "
            "roster (revoked or rotated away?)"
        )
    _LOG.info(
        "zenoh: mutual TLS as %s, access control for %d robots", name, len(security.roster.robots)
    )


def _open_embedded(session: EmbeddedSession, config: ZenohConfig) -> zenoh.Session:
    import zenoh

    block_timeout_s = config.block_timeout_s
    security, swarm_id = config.security, config.swarm_id
    protocol: Literal["tcp", "tls"] = "tls" if config.secured else "tcp"
    rendezvous = loopback_endpoint(session.rendezvous_port, protocol)
    try:
        opened = zenoh.open(
            _config_from(
                zenoh_json(
                    session, block_timeout_s=block_timeout_s, security=security, swarm_id=swarm_id
                )
            )
        )
    except zenoh.ZError as exc:
        # Most likely another process holds the rendezvous port: join it instead.
        _LOG.debug("rendezvous %s not bindable (%s); joining it", rendezvous, exc)
    else:
        _LOG.info("zenoh: holding the rendezvous %s", rendezvous)
        return opened
    document = zenoh_json(
        session,
        block_timeout_s=block_timeout_s,
        listen_override=(loopback_endpoint(0, protocol),),
        security=security,
        swarm_id=swarm_id,
    )
    document["connect"]["endpoints"].insert(0, rendezvous)
    _LOG.info("zenoh: joining the swarm through the rendezvous %s", rendezvous)
    joined = _open(_config_from(document), rendezvous)
    _require_zenoh_answer(joined, [rendezvous])
    return joined


def _require_zenoh_answer(session: zenoh.Session, endpoints: list[str]) -> None:
    """Fail if no Zenoh answered within ANSWER_TIMEOUT_S and an endpoint is held by another
    program (accepts TCP); only warn if nobody listens there yet (the retry will find it)."""
    deadline = time.monotonic() + ANSWER_TIMEOUT_S
    while not _connected(session):
        if time.monotonic() >= deadline:
            break
        time.sleep(0.05)
    else:
        return
    held = _held_by_another_program(endpoints)
    if held:
        # Closed on the side: close() waits for the handshake in flight, which only gives
        # up at Zenoh's 10 s open timeout, and the caller is to hear of this now.
        threading.Thread(target=session.close, name="zenoh-close", daemon=True).start()
        raise ZenohLinkError(
            f"{', '.join(held)} accepts connections but does not answer as Zenoh within "
            f"{ANSWER_TIMEOUT_S:.0f} s: another program holds the port (or its TLS "
            "credentials are not this swarm's)",
            endpoint=held[0],
        )
    _LOG.warning("zenoh: nothing answered at %s; retrying in the background", ", ".join(endpoints))


def _connected(session: zenoh.Session) -> bool:
    return bool(list(session.info.peers_zid()) or list(session.info.routers_zid()))


def _held_by_another_program(endpoints: Iterable[str]) -> list[str]:
    """The tcp/tls endpoints where a plain TCP connect is accepted."""
    held = []
    for endpoint in endpoints:
        address = tcp_address(endpoint)
        if address is None:
            continue
        try:
            with socket.create_connection(address, timeout=0.5):
                held.append(endpoint)
        except OSError:
            continue  # refused or unreachable: nobody holds it
    return held


def tcp_address(endpoint: str) -> tuple[str, int] | None:
    """(host, port) of a ``tcp/`` or ``tls/`` endpoint (metadata and IPv6 brackets off)."""
    protocol, _, rest = endpoint.partition("/")
    if protocol not in ("tcp", "tls"):
        return None
    address = rest.split("#", 1)[0].split("?", 1)[0]
    host, colon, port = address.rpartition(":")
    if not colon or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def _config_from(document: dict[str, Any]) -> zenoh.Config:
    import zenoh

    return zenoh.Config.from_json5(json.dumps(document))


def _open(
    zenoh_config: zenoh.Config, endpoint: str, probe: list[str] | None = None
) -> zenoh.Session:
    """``probe``: connect endpoints to check on failure, so the error can say which one is
    held by a program that is not Zenoh."""
    import zenoh

    try:
        return zenoh.open(zenoh_config)
    except zenoh.ZError as exc:
        held = _held_by_another_program(probe or [])
        if held:
            raise ZenohLinkError(
                f"cannot open a Zenoh session: {', '.join(held)} accepts connections but does "
                f"not answer as Zenoh ({exc})",
                endpoint=held[0],
            ) from exc
        raise ZenohLinkError(f"cannot open a Zenoh session: {exc}", endpoint=endpoint) from exc
