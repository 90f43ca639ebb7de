"""The robots' Zenoh credentials in a deployment: issued from the swarm CA on the workstation.

    security:                    # in the inventory; this is the default (secure by default)
      kind: mtls
      pki_dir: pki               # the swarm CA, relative to the inventory file (created once)
      ground_stations: [gcs]     # observers: subscribe only (swarm deploy gcs-config)
      routers: []                # Zenoh routers the robots are clients of (trusted to forward)
      router_hosts: {}           # router -> the addresses the robots reach it at (its
                                 # certificate names them: the robots verify it)
   or security: {kind: none}     # an open network, said out loud

``swarm deploy render``/``push`` issue each robot's certificate on first use (the CA keeps
the current generation of every name: drivers/zenoh_link/pki.py), stage the CA certificate,
the revocation list and the robot's certificate and key for ``<release>/etc/pki/``, and write
the same roster (every robot's and observer's current common name) into every robot's
config, so each robot carries the swarm's access rules. ``swarm deploy pki rotate|revoke``
changes a name's generation; a push afterwards carries the new roster to every robot.
The CA's private key never leaves the workstation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Annotated, Any, Literal

from pydantic import Field, model_validator

from drivers.zenoh_link.pki import CertificateAuthority, Credential, common_name, write_private
from drivers.zenoh_link.security import Roster
from onboard.config import StrictModel

PKI_SUBDIR = "pki"


class MtlsDeployment(StrictModel):
    kind: Literal["mtls"] = "mtls"
    pki_dir: Path = Path("pki")
    ground_stations: tuple[str, ...] = ("gcs",)
    routers: tuple[str, ...] = ()
    router_hosts: dict[str, tuple[str, ...]] = Field(
        default_factory=dict,
        description="each router's addresses as the robots connect to it (tls/<address>:port): "
        "its certificate names them, since a client verifies the name it connected to",
    )

    @model_validator(mode="after")
    def _hosts_of_routers(self) -> MtlsDeployment:
        unknown = sorted(set(self.router_hosts) - set(self.routers))
        if unknown:
            raise ValueError(
                f"router_hosts: {', '.join(unknown)} not in security.routers "
                f"({', '.join(self.routers) or 'none'})"
            )
        return self


class OpenDeployment(StrictModel):
    kind: Literal["none"] = "none"


DeploymentSecurity = Annotated[MtlsDeployment | OpenDeployment, Field(discriminator="kind")]


def provisional_roster(robot_ids: list[str], security: MtlsDeployment) -> Roster:
    """The roster with every name at generation 1: enough to validate configs before a CA."""
    return Roster(
        robots={r: common_name("robot", r, 1) for r in robot_ids},
        observers=tuple(common_name("gcs", g, 1) for g in security.ground_stations),
        routers=tuple(common_name("router", r, 1) for r in security.routers),
    )


@dataclass(frozen=True)
class SwarmCredentials:
    """The CA, every robot's current credential, and the roster they share."""

    ca: CertificateAuthority | None
    robots: dict[str, str]  # robot id -> current common name
    roster: Roster
    issued: dict[str, Credential] | None = None

    @classmethod
    def provisional(cls, robot_ids: list[str], roster: Roster) -> SwarmCredentials:
        """Names only, no CA: for validating configs before anything is issued."""
        return cls(None, {r: roster.robots[r] for r in robot_ids}, roster)

    def security_document(self, robot_id: str, release_etc: PurePosixPath) -> dict[str, Any]:
        """``zenoh.security`` of one robot, with the paths its credentials have on the robot."""
        pki = release_etc / PKI_SUBDIR
        cn = self.robots[robot_id]
        return {
            "kind": "mtls",
            "ca_certificate": str(pki / "ca.pem"),
            "certificate": str(pki / f"{cn}.pem"),
            "private_key": str(pki / f"{cn}.key"),
            "revoked": str(pki / "revoked.json"),
            "roster": self.roster.model_dump(mode="json"),
        }

    def stage(self, robot_id: str, directory: Path) -> None:
        """What ``<release>/etc/pki/`` holds for this robot (pushed with 0700/0600)."""
        if self.ca is None or self.issued is None:
            raise RuntimeError("provisional credentials cannot be staged")
        copy_credential(self.issued[robot_id], self.ca.directory / "revoked.json", directory)


def copy_credential(credential: Credential, revoked: Path, directory: Path) -> None:
    """The CA certificate, the revocation list and one certificate with its key into
    ``directory`` (0700), the key 0600 from its first byte."""
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    for source in (credential.ca_certificate, credential.certificate, revoked):
        (directory / source.name).write_bytes(source.read_bytes())
    write_private(directory / credential.private_key.name, credential.private_key.read_bytes())


def issue_credentials(
    security: MtlsDeployment, swarm_id: str, robots: Mapping[str, tuple[str, ...]], echo: Any = None
) -> SwarmCredentials:
    """Open (or create, saying so) the CA and issue what is missing; robots: id -> hosts."""
    directory = security.pki_dir
    if not (directory / "ca.key").exists():
        if echo is not None:
            echo(f"creating the swarm CA in {directory} (keep ca.key private: it admits robots)")
        ca = CertificateAuthority.create(directory, swarm_id)
    else:
        ca = CertificateAuthority(directory)
    credentials = {r: ca.issue("robot", r, hosts=hosts) for r, hosts in robots.items()}
    observers = tuple(ca.issue("gcs", g).common_name for g in security.ground_stations)
    routers = tuple(
        ca.issue("router", r, hosts=security.router_hosts.get(r, ())).common_name
        for r in security.routers
    )
    roster = Roster(
        robots={r: c.common_name for r, c in credentials.items()},
        observers=observers,
        routers=routers,
    )
    return SwarmCredentials(
        ca, {r: c.common_name for r, c in credentials.items()}, roster, credentials
    )
