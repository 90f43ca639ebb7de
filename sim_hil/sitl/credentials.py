"""The credentials of one ``swarm sitl`` run: secure by default, open only when asked.

By default every run makes an ephemeral swarm CA in ``<out>/pki`` and issues one certificate
per robot, one for the ground station and one for the runner's own monitor session (which
is also the router in ``process.zenoh_mode: router``); every process then joins with mutual
TLS and carries the same access rules (drivers/zenoh_link/security.py), exactly as a
deployed swarm does. ``process.security: none`` (``swarm sitl --insecure``) runs the open
network instead, and says so. A secured run also signs MAVLink 2 between each agent and its
SITL vehicle with a key of that robot's own (``<out>/pki/mavlink-<robot>.key``, 0600), as a
deployed robot does with its flight controller.
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.zenoh_link.pki import CertificateAuthority, Credential
from drivers.zenoh_link.security import Roster

GCS_NAME = "gcs"
MONITOR_NAME = "sitl"


@dataclass(frozen=True)
class RunSecurity:
    """``zenoh.security`` documents for every process of a run."""

    robots: dict[str, dict[str, Any]]
    gcs: dict[str, Any]
    monitor: dict[str, Any]
    pki_dir: Path | None = None
    mavlink_keys: dict[str, Path] = field(default_factory=dict)
    """robot id -> its MAVLink 2 signing key (32 bytes, hex) for agent and vehicle."""

    @property
    def secured(self) -> bool:
        return self.pki_dir is not None

    @classmethod
    def open_network(cls, robot_ids: list[str]) -> RunSecurity:
        none: dict[str, Any] = {"kind": "none"}
        return cls(dict.fromkeys(robot_ids, none), none, none)

    @classmethod
    def provision(
        cls,
        directory: Path,
        swarm_id: str,
        robot_ids: list[str],
        *,
        runner_routes: bool = False,
        runner_hosts: tuple[str, ...] = (),
    ) -> RunSecurity:
        """A new CA in ``directory`` and a credential for every process of the run.

        ``runner_routes``: the runner's session is the swarm's Zenoh router (router mode),
        trusted to forward; otherwise it is a subscribe-only monitor. ``runner_hosts``: the
        addresses the others reach the runner at beside loopback (the ground station host's,
        process.hosts): its certificate must name them, as the clients check it does.
        """
        ca = CertificateAuthority.create(directory, swarm_id)
        robots = {robot_id: ca.issue("robot", robot_id) for robot_id in robot_ids}
        gcs = ca.issue("gcs", GCS_NAME)
        monitor = ca.issue(
            "router" if runner_routes else "monitor", MONITOR_NAME, hosts=runner_hosts
        )
        observers = (gcs.common_name,) if runner_routes else (gcs.common_name, monitor.common_name)
        roster = Roster(
            robots={r: c.common_name for r, c in robots.items()},
            observers=observers,
            routers=(monitor.common_name,) if runner_routes else (),
        ).model_dump(mode="json")
        keys = {}
        for robot_id in robot_ids:
            keys[robot_id] = directory / f"mavlink-{robot_id}.key"
            descriptor = os.open(keys[robot_id], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            with os.fdopen(descriptor, "w") as key_file:
                key_file.write(secrets.token_hex(32) + "\n")
        return cls(
            {r: _document(c, roster) for r, c in robots.items()},
            _document(gcs, roster),
            _document(monitor, roster),
            directory,
            keys,
        )


def _document(credential: Credential, roster: dict[str, Any]) -> dict[str, Any]:
    return {
        "kind": "mtls",
        "ca_certificate": str(credential.ca_certificate),
        "certificate": str(credential.certificate),
        "private_key": str(credential.private_key),
        "roster": roster,
    }
