"""The swarm's certificate authority: who may join the swarm's Zenoh network, and as whom.

One CA per swarm signs one certificate per robot, per ground station, per monitor (the
``swarm sitl`` runner) and per Zenoh router. Zenoh's TLS transport requires every peer to
present a certificate from this CA (mutual TLS), and its access control grants rights by the
certificate's common name (drivers/zenoh_link/security.py), so the common name *is* the
identity:

    <role>.<name>.g<generation>       e.g. robot.r1.g1, gcs.gcs.g1, monitor.sitl.g1

The generation counts re-issues of one name. Rotation issues generation + 1 and revokes the
old one; revocation takes a common name out of every access rule generated afterwards, so a
revoked certificate still completes the TLS handshake (Zenoh's TLS link checks the CA and
the validity period, it has no revocation list) but may do nothing at all on the network.
Revoked certificates are also refused, naming them, by :func:`verify_credential`, which
every process runs before it opens a session (session.py).

Keys are ECDSA P-256 (what rustls, Zenoh's TLS library, accepts), written 0600 and never
printed or logged. Layout of a CA directory:

    ca.pem  ca.key  index.json  revoked.json  issued/<role>.<name>.g<n>.{pem,key}

Times are passed in (``now``), so tests issue expired certificates without waiting.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, Literal

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

Role = Literal["robot", "gcs", "monitor", "router"]
ROLES: Final[tuple[Role, ...]] = ("robot", "gcs", "monitor", "router")
CA_VALIDITY_DAYS: Final = 3650
LEAF_VALIDITY_DAYS: Final = 365
_NAME_RE: Final = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_PRIVATE: Final = 0o600


class PkiError(Exception):
    """A credential problem, said so that an operator knows which file and what to do."""


class CredentialError(PkiError):
    """A certificate that must not be used: wrong CA, expired, revoked, or key mismatch."""

    def __init__(self, common_name: str, path: Path, reason: str) -> None:
        super().__init__(f"certificate {common_name} ({path}): {reason}")
        self.common_name = common_name
        self.path = path
        self.reason = reason


@dataclass(frozen=True)
class Credential:
    """One issued identity: its certificate, its private key, and the CA that signed it."""

    common_name: str
    certificate: Path
    private_key: Path
    ca_certificate: Path
    serial: int


def common_name(role: Role, name: str, generation: int) -> str:
    return f"{role}.{name}.g{generation}"


def _check_name(name: str) -> str:
    if not _NAME_RE.fullmatch(name):
        raise PkiError(f"{name!r} cannot name a credential (letters, digits, _ and -; 1-64)")
    return name


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


def write_private(path: Path, data: bytes) -> None:
    """Create ``path`` 0600 from the start (never world-readable, not even for a moment)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, _PRIVATE)
    with os.fdopen(descriptor, "wb") as file:
        file.write(data)
    os.chmod(path, _PRIVATE)  # an existing file keeps its old mode through O_CREAT


def _key_bytes(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _name(cn: str, swarm_id: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"swarm {swarm_id}"),
            x509.NameAttribute(NameOID.COMMON_NAME, cn),
        ]
    )


class CertificateAuthority:
    """A swarm CA in a directory: create it once, then issue, rotate and revoke."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        if not (self.directory / "ca.pem").is_file() or not (self.directory / "ca.key").is_file():
            raise PkiError(f"no swarm CA in {self.directory} (create one with `swarm pki init`)")
        self.certificate = x509.load_pem_x509_certificate((self.directory / "ca.pem").read_bytes())
        key = serialization.load_pem_private_key((self.directory / "ca.key").read_bytes(), None)
        if not isinstance(key, ec.EllipticCurvePrivateKey):
            raise PkiError(f"{self.directory / 'ca.key'} is not an EC key")
        self._key = key

    # ---------------------------------------------------------------- creation
    @classmethod
    def create(
        cls,
        directory: Path,
        swarm_id: str,
        *,
        now: dt.datetime | None = None,
        validity_days: int = CA_VALIDITY_DAYS,
    ) -> CertificateAuthority:
        """A new CA in ``directory``; refuses to overwrite one that exists."""
        directory = Path(directory)
        _check_name(swarm_id)
        if (directory / "ca.key").exists():
            raise PkiError(f"{directory} already holds a swarm CA: not overwritten")
        now = now or _now()
        key = ec.generate_private_key(ec.SECP256R1())
        name = _name(f"swarm {swarm_id} CA", swarm_id)
        certificate = (
            x509.CertificateBuilder()
            .subject_name(name)
            .issuer_name(name)
            .public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=validity_days))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(
                x509.KeyUsage(
                    digital_signature=True,
                    content_commitment=False,
                    key_encipherment=False,
                    data_encipherment=False,
                    key_agreement=False,
                    key_cert_sign=True,
                    crl_sign=True,
                    encipher_only=False,
                    decipher_only=False,
                ),
                critical=True,
            )
            .add_extension(
                x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False
            )
            .sign(key, hashes.SHA256())
        )
        directory.mkdir(parents=True, exist_ok=True)
        os.chmod(directory, 0o700)
        write_private(directory / "ca.key", _key_bytes(key))
        (directory / "ca.pem").write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
        (directory / "index.json").write_text(json.dumps({"swarm_id": swarm_id, "issued": {}}))
        (directory / "revoked.json").write_text(json.dumps({"revoked": []}))
        return cls(directory)

    @property
    def swarm_id(self) -> str:
        return str(self._index()["swarm_id"])

    @property
    def ca_path(self) -> Path:
        return self.directory / "ca.pem"

    # ---------------------------------------------------------------- issuing
    def issue(
        self,
        role: Role,
        name: str,
        *,
        hosts: tuple[str, ...] = (),
        now: dt.datetime | None = None,
        validity_days: int = LEAF_VALIDITY_DAYS,
    ) -> Credential:
        """The current credential of ``role``/``name``, issuing generation 1 if none exists.

        ``hosts``: addresses other machines reach this one at (subject alternative names,
        besides localhost and 127.0.0.1).
        """
        if role not in ROLES:
            raise PkiError(f"role {role!r} is not one of {', '.join(ROLES)}")
        _check_name(name)
        current = self._index()["issued"].get(f"{role}.{name}")
        if current is not None and not current.get("revoked"):
            return self._credential(current["common_name"], int(current["serial"]))
        # Never generation 1 again after a revocation: that name stays revoked.
        generation = 1 if current is None else int(current["generation"]) + 1
        return self._issue(
            role, name, generation, hosts=hosts, now=now or _now(), validity_days=validity_days
        )

    def rotate(
        self,
        role: Role,
        name: str,
        *,
        hosts: tuple[str, ...] = (),
        now: dt.datetime | None = None,
        validity_days: int = LEAF_VALIDITY_DAYS,
    ) -> Credential:
        """A new generation for ``role``/``name``; the one it replaces is revoked."""
        now = now or _now()
        current = self._index()["issued"].get(f"{role}.{name}")
        generation = 1 if current is None else int(current["generation"]) + 1
        if current is not None and not current.get("revoked"):
            self._add_revoked(current["common_name"], int(current["serial"]), now, "rotated")
        return self._issue(
            role, name, generation, hosts=hosts, now=now, validity_days=validity_days
        )

    def revoke(self, role: Role, name: str, *, now: dt.datetime | None = None) -> str:
        """Revoke the current credential of ``role``/``name``; returns its common name."""
        index = self._index()
        current = index["issued"].get(f"{role}.{name}")
        if current is None or current.get("revoked"):
            raise PkiError(f"no current credential for {role} {name} to revoke")
        current["revoked"] = True
        self._add_revoked(current["common_name"], int(current["serial"]), now or _now(), "revoked")
        self._write_index(index)
        return str(current["common_name"])

    def current_common_names(self) -> dict[str, str]:
        """``<role>.<name>`` -> the common name of its current (unrevoked) credential."""
        return {
            key: str(entry["common_name"])
            for key, entry in self._index()["issued"].items()
            if not entry.get("revoked")
        }

    def revoked_common_names(self) -> frozenset[str]:
        return frozenset(entry["common_name"] for entry in _revoked(self.directory))

    def _issue(
        self,
        role: Role,
        name: str,
        generation: int,
        *,
        hosts: tuple[str, ...],
        now: dt.datetime,
        validity_days: int,
    ) -> Credential:
        cn = common_name(role, name, generation)
        key = ec.generate_private_key(ec.SECP256R1())
        serial = x509.random_serial_number()
        certificate = (
            x509.CertificateBuilder()
            .subject_name(_name(cn, self.swarm_id))
            .issuer_name(self.certificate.subject)
            .public_key(key.public_key())
            .serial_number(serial)
            .not_valid_before(now - dt.timedelta(minutes=5))
            .not_valid_after(now + dt.timedelta(days=validity_days))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(_alternative_names(hosts)), critical=False)
            # Every peer is a TLS server (it listens) and a client (it connects).
            .add_extension(
                x509.ExtendedKeyUsage(
                    [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                ),
                critical=False,
            )
            .add_extension(
                x509.AuthorityKeyIdentifier.from_issuer_public_key(self._key.public_key()),
                critical=False,
            )
            .sign(self._key, hashes.SHA256())
        )
        issued = self.directory / "issued"
        write_private(issued / f"{cn}.key", _key_bytes(key))
        (issued / f"{cn}.pem").write_bytes(certificate.public_bytes(serialization.Encoding.PEM))
        index = self._index()
        index["issued"][f"{role}.{name}"] = {
            "common_name": cn,
            "serial": str(serial),
            "generation": generation,
            "not_after": certificate.not_valid_after_utc.isoformat(),
        }
        self._write_index(index)
        return self._credential(cn, serial)

    def _credential(self, cn: str, serial: int) -> Credential:
        issued = self.directory / "issued"
        return Credential(cn, issued / f"{cn}.pem", issued / f"{cn}.key", self.ca_path, serial)

    def _index(self) -> dict[str, Any]:
        return dict(json.loads((self.directory / "index.json").read_text()))

    def _write_index(self, index: dict[str, Any]) -> None:
        (self.directory / "index.json").write_text(json.dumps(index, indent=1))

    def _add_revoked(self, cn: str, serial: int, now: dt.datetime, why: str) -> None:
        entries = _revoked(self.directory)
        entries.append(
            {"common_name": cn, "serial": str(serial), "when": now.isoformat(), "why": why}
        )
        (self.directory / "revoked.json").write_text(json.dumps({"revoked": entries}, indent=1))


def _alternative_names(hosts: tuple[str, ...]) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = [
        x509.DNSName("localhost"),
        x509.IPAddress(ipaddress.ip_address("127.0.0.1")),
    ]
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    return names


def _revoked(directory: Path) -> list[dict[str, str]]:
    path = directory / "revoked.json"
    if not path.is_file():
        return []
    return list(json.loads(path.read_text()).get("revoked", []))


def load_revoked(path: Path) -> frozenset[str]:
    """The revoked common names in a ``revoked.json`` (a CA's, or the copy a robot holds)."""
    if not path.is_file():
        raise PkiError(f"no revocation list at {path}")
    try:
        entries = json.loads(path.read_text()).get("revoked", [])
        return frozenset(str(entry["common_name"]) for entry in entries)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise PkiError(f"{path} is not a revocation list: {exc}") from None


def verify_credential(
    ca_certificate: Path,
    certificate: Path,
    private_key: Path,
    *,
    revoked: frozenset[str] = frozenset(),
    now: dt.datetime | None = None,
) -> str:
    """Check a credential before use; its common name, or CredentialError naming it.

    The same checks the TLS peers make (signed by the swarm CA, inside its validity period)
    plus what they cannot: not revoked, and the key is the certificate's.
    """
    now = now or _now()
    try:
        ca = x509.load_pem_x509_certificate(Path(ca_certificate).read_bytes())
    except (OSError, ValueError) as exc:
        raise PkiError(f"cannot read the swarm CA certificate {ca_certificate}: {exc}") from None
    try:
        cert = x509.load_pem_x509_certificate(Path(certificate).read_bytes())
    except (OSError, ValueError) as exc:
        raise PkiError(f"cannot read certificate {certificate}: {exc}") from None
    names = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    cn = str(names[0].value) if names else "(no common name)"
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        ca_names = ca.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        ca_cn = str(ca_names[0].value) if ca_names else str(ca.subject)
        raise CredentialError(
            cn, Path(certificate), f"not issued by this swarm's CA ({ca_cn})"
        ) from None
    if now < cert.not_valid_before_utc:
        raise CredentialError(
            cn, Path(certificate), f"not valid before {cert.not_valid_before_utc.isoformat()}"
        )
    if now > cert.not_valid_after_utc:
        raise CredentialError(
            cn, Path(certificate), f"expired on {cert.not_valid_after_utc.isoformat()}"
        )
    if cn in revoked:
        raise CredentialError(cn, Path(certificate), "revoked")
    try:
        key = serialization.load_pem_private_key(Path(private_key).read_bytes(), None)
    except (OSError, ValueError, TypeError) as exc:
        raise PkiError(f"cannot read private key {private_key}: {exc}") from None
    if key.public_key().public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    ) != cert.public_key().public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    ):
        raise CredentialError(cn, Path(certificate), f"{private_key} is not its private key")
    mode = Path(private_key).stat().st_mode & 0o777
    if mode & 0o077:
        raise CredentialError(
            cn, Path(certificate), f"{private_key} is readable by others (mode {mode:o}; chmod 600)"
        )
    return cn
