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
"""

from __future__ import annotations

import json
import logging
from typing import TYPE_CHECKING, Any, Literal

from drivers.zenoh_link.config import (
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


def open_session(config: ZenohConfig) -> zenoh.Session:
    """Open the session ``config`` describes; ZenohLinkError if Zenoh refuses."""
    import zenoh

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
    document = zenoh_json(session, block_timeout_s=config.block_timeout_s,
                          security=config.security, swarm_id=config.swarm_id)
    endpoints = ", ".join(document["connect"]["endpoints"] + document["listen"]["endpoints"])
    return _open(_config_from(document), endpoints)


def _check_security(config: ZenohConfig) -> None:
    security = config.security
    if isinstance(security, OpenNetwork):
        _LOG.warning("zenoh: security none: this swarm network is OPEN, any process that "
                     "reaches it can publish poses and steer the robots")
    if not isinstance(security, MutualTls):
        return
    from drivers.zenoh_link.pki import PkiError, load_revoked, verify_credential

    try:
        revoked = load_revoked(security.revoked) if security.revoked is not None else frozenset()
        name = verify_credential(security.ca_certificate, security.certificate,
                                 security.private_key, revoked=revoked)
    except PkiError as exc:
        raise ZenohLinkError(f"refusing to join the swarm: {exc}") from None
    if name not in security.roster.common_names():
        raise ZenohLinkError(f"refusing to join the swarm: certificate {name} is not in the "
                             "roster (revoked or rotated away?)")
    _LOG.info("zenoh: mutual TLS as %s, access control for %d robots",
              name, len(security.roster.robots))


def _open_embedded(session: EmbeddedSession, config: ZenohConfig) -> zenoh.Session:
    import zenoh

    block_timeout_s = config.block_timeout_s
    security, swarm_id = config.security, config.swarm_id
    protocol: Literal["tcp", "tls"] = "tls" if config.secured else "tcp"
    rendezvous = loopback_endpoint(session.rendezvous_port, protocol)
    try:
        opened = zenoh.open(_config_from(zenoh_json(
            session, block_timeout_s=block_timeout_s, security=security, swarm_id=swarm_id)))
    except zenoh.ZError as exc:
        # Most likely another process holds the rendezvous port: join it instead.
        _LOG.debug("rendezvous %s not bindable (%s); joining it", rendezvous, exc)
    else:
        _LOG.info("zenoh: holding the rendezvous %s", rendezvous)
        return opened
    document = zenoh_json(
        session, block_timeout_s=block_timeout_s,
        listen_override=(loopback_endpoint(0, protocol),), security=security, swarm_id=swarm_id,
    )
    document["connect"]["endpoints"].insert(0, rendezvous)
    _LOG.info("zenoh: joining the swarm through the rendezvous %s", rendezvous)
    joined = _open(_config_from(document), rendezvous)
    if not list(joined.info.peers_zid()):
        # The port is held, but not by a Zenoh peer that answered (another program, or a
        # holder that is just exiting): say so, since this process is alone until it is.
        _LOG.warning(
            "zenoh: nothing answered at the rendezvous %s; retrying in the background", rendezvous
        )
    return joined


def _config_from(document: dict[str, Any]) -> zenoh.Config:
    import zenoh

    return zenoh.Config.from_json5(json.dumps(document))


def _open(zenoh_config: zenoh.Config, endpoint: str) -> zenoh.Session:
    import zenoh

    try:
        return zenoh.open(zenoh_config)
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"cannot open a Zenoh session: {exc}", endpoint=endpoint) from exc
