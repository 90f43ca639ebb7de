"""Who may speak on the swarm's Zenoh network, and what: mutual TLS and access control.

    zenoh:
      security:
        kind: mtls
        ca_certificate: /etc/swarm/pki/ca.pem
        certificate: /etc/swarm/pki/robot.r1.g1.pem
        private_key: /etc/swarm/pki/robot.r1.g1.key      # 0600
        revoked: /etc/swarm/pki/revoked.json            # optional
        roster:
          robots: {r1: robot.r1.g1, r2: robot.r2.g1}    # robot id -> certificate name
          observers: [gcs.gcs.g1]                       # ground stations: subscribe only
   or security: {kind: none}                            # an open network, said out loud

Authentication: every link is TLS 1.3 with certificates on both sides, checked against the
swarm CA (pki.py); a process without such a certificate cannot open a link at all, so an
outsider on the network reaches nothing. Authorisation: Zenoh's access control, generated
here from the roster, with everything denied unless allowed. Zenoh applies a process's rules
to what *it* receives from each remote (ingress, subject = the remote certificate's common
name) and what it sends (egress); a sender's own rules protect nobody, so every honest
process carries the same rules, and an insider (a valid certificate) cannot get a forged
message accepted by anyone else. Robot R may put only on its own pose, telemetry and event
keys and declare only its own liveliness token; everyone may declare the subscriptions the
swarm uses; an observer may put nothing. A common name not in the roster (revoked, rotated
away, unknown) matches no rule and may do nothing. These facts were checked on loopback with
eclipse-zenoh 1.10.2 (docs/security.md).

Zenoh's TLS link has no certificate revocation list: revocation is the roster (a revoked
name leaves every generated rule set) plus :func:`drivers.zenoh_link.pki.verify_credential`,
which refuses a revoked, expired or foreign certificate by name before a session opens.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Final, Literal

from pydantic import Field, field_validator

from drivers.zenoh_link.keys import (
    LIVELINESS_SEGMENT,
    ROOT,
    TOPICS,
    liveliness_key,
    topic_key,
    validate_id,
)
from onboard.config import StrictModel

# Every message kind Zenoh 1.10's access control knows; receivers allow the declarations the
# swarm makes (a subscriber on poses, the ground station's on everything, liveliness).
_DECLARATIONS: Final = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")
_EVERYTHING: Final = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
)


class OpenNetwork(StrictModel):
    """No authentication: any process that reaches the network can steer the swarm."""

    kind: Literal["none"] = "none"


class Roster(StrictModel):
    """Who belongs to the swarm, by certificate common name."""

    robots: dict[str, str] = Field(min_length=1)
    """robot id -> the common name of its current certificate."""
    observers: tuple[str, ...] = ()
    """Ground stations and monitors: they may subscribe, never publish."""
    routers: tuple[str, ...] = ()
    """Zenoh routers: they forward everyone's messages, so what arrives from a router is
    accepted as it is; the router itself, carrying these rules, checks each publisher."""

    @field_validator("robots")
    @classmethod
    def _ids(cls, robots: dict[str, str]) -> dict[str, str]:
        for robot_id in robots:
            try:
                validate_id(robot_id)
            except Exception as exc:
                raise ValueError(str(exc)) from None
        return robots

    def common_names(self) -> tuple[str, ...]:
        return (*self.robots.values(), *self.observers, *self.routers)


class MutualTls(StrictModel):
    """Mutual TLS with the swarm CA's certificates, and access control from the roster."""

    kind: Literal["mtls"] = "mtls"
    ca_certificate: Path
    certificate: Path
    private_key: Path
    revoked: Path | None = None
    roster: Roster
    # The files are read when a session opens (session.py), not when the config loads: a
    # robot's config is rendered and validated on the workstation, with the robot's paths.


SecurityConfig = Annotated[OpenNetwork | MutualTls, Field(discriminator="kind")]


def tls_link_json(security: MutualTls) -> dict[str, Any]:
    """``transport.link.tls``: this process's certificate for both directions of every link.

    Name verification stays on (a connector trusts the public web roots besides the swarm
    CA, so skipping it would let any publicly certified listener through); a certificate
    names localhost, 127.0.0.1 and the hosts it is issued for. A link whose remote
    certificate expires is closed then, not left up until it drops.
    """
    certificate, key = str(security.certificate), str(security.private_key)
    return {
        "root_ca_certificate": str(security.ca_certificate),
        "enable_mtls": True,
        "verify_name_on_connect": True,
        "close_link_on_expiration": True,
        "listen_certificate": certificate,
        "listen_private_key": key,
        "connect_certificate": certificate,
        "connect_private_key": key,
    }


def access_control_json(swarm_id: str, roster: Roster) -> dict[str, Any]:
    """Zenoh ``access_control`` for the swarm: deny by default, each member its own keys."""
    swarm_id = validate_id(swarm_id, "swarm_id")
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for robot_id, cn in sorted(roster.robots.items()):
        rules.append(
            {
                "id": f"publish-{robot_id}",
                "flows": ["ingress"],
                "permission": "allow",
                "messages": ["put", "delete"],
                "key_exprs": [topic_key(swarm_id, robot_id, topic) for topic in TOPICS],
            }
        )
        rules.append(
            {
                "id": f"alive-{robot_id}",
                "flows": ["ingress"],
                "permission": "allow",
                "messages": ["liveliness_token"],
                "key_exprs": [liveliness_key(swarm_id, robot_id)],
            }
        )
        subjects.append({"id": f"robot-{robot_id}", "cert_common_names": [cn]})
        policies.append(
            {
                "subjects": [f"robot-{robot_id}"],
                "rules": [f"publish-{robot_id}", f"alive-{robot_id}"],
            }
        )
    swarm_keys = f"{ROOT}/{swarm_id}/**"
    rules.append(
        {
            "id": "declare",
            "flows": ["ingress"],
            "permission": "allow",
            "messages": list(_DECLARATIONS),
            "key_exprs": [swarm_keys, f"{ROOT}/{swarm_id}/{LIVELINESS_SEGMENT}/*"],
        }
    )
    rules.append(
        {
            "id": "send",
            "flows": ["egress"],
            "permission": "allow",
            "messages": list(_EVERYTHING),
            "key_exprs": [swarm_keys],
        }
    )
    subjects.append({"id": "members", "cert_common_names": list(roster.common_names())})
    policies.append({"subjects": ["members"], "rules": ["declare", "send"]})
    if roster.routers:
        # A client's only link is its router: the subject of every message it receives.
        rules.append(
            {
                "id": "forwarded",
                "flows": ["ingress"],
                "permission": "allow",
                "messages": list(_EVERYTHING),
                "key_exprs": [swarm_keys],
            }
        )
        subjects.append({"id": "routers", "cert_common_names": list(roster.routers)})
        policies.append({"subjects": ["routers"], "rules": ["forwarded"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
