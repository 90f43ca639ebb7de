"""The robots' MAVLink 2 signing keys in a deployment: one per robot, made on the workstation.

    autopilot_signing:            # in the inventory; this is the default (secure by default)
      kind: per_robot
      key_dir: null               # null: <security.pki_dir>/mavlink (pki/mavlink without mTLS)
   or autopilot_signing: {kind: none}   # unsigned MAVLink to the flight controllers, said out loud

``swarm deploy render``/``push`` make each robot's key on first use: 32 random bytes written
as 64 hex digits to ``<key_dir>/<robot>.key``, 0600 from the first byte, and never again
(a flight controller keeps the key it was given, so a key must outlive every push). Each
robot's config gets ``autopilot.signing.key_file`` at the key's place in its release
(``<release>/etc/pki/mavlink.key``), and push ships the key there with the Zenoh credentials
(rsync --chmod=D700,F600). A robot whose inventory entry sets its own key source
(``autopilot.signing.key_hex``/``key_file``/``passphrase``) keeps it.

Putting the key into the flight controller is ``swarm fc-check --install-signing-key`` on
the robot (drivers/mavlink/cli.py; docs/security.md says what ArduPilot and PX4 require).
"""

from __future__ import annotations

import secrets
from pathlib import Path, PurePosixPath
from typing import Annotated, Any, Literal

from pydantic import Field

from drivers.mavlink.errors import SigningKeyError
from drivers.mavlink.wire import SIGNING_KEY_BYTES, signing_key_from_file
from drivers.zenoh_link.pki import write_private
from onboard.config import ConfigError, StrictModel

ROBOT_KEY_NAME = "mavlink.key"
"""The key's file name in a robot's release (etc/pki/)."""
KEY_SOURCES = ("key_hex", "key_file", "passphrase")


class PerRobotSigning(StrictModel):
    kind: Literal["per_robot"] = "per_robot"
    key_dir: Path | None = None


class NoSigning(StrictModel):
    kind: Literal["none"] = "none"


AutopilotSigning = Annotated[PerRobotSigning | NoSigning, Field(discriminator="kind")]


def robot_key_path(key_dir: Path, robot_id: str) -> Path:
    return key_dir / f"{robot_id}.key"


def ensure_robot_keys(key_dir: Path, robot_ids: list[str], echo: Any = None) -> dict[str, Path]:
    """Every robot's key file, making the missing ones; a damaged one is a ConfigError."""
    key_dir.mkdir(parents=True, exist_ok=True)
    key_dir.chmod(0o700)
    keys: dict[str, Path] = {}
    problems: list[str] = []
    for robot_id in robot_ids:
        path = robot_key_path(key_dir, robot_id)
        if not path.exists():
            write_private(path, (secrets.token_hex(SIGNING_KEY_BYTES) + "\n").encode("ascii"))
            if echo is not None:
                echo(
                    f"made the MAVLink signing key of {robot_id}: {path} (install it into the "
                    "flight controller: swarm fc-check --install-signing-key on the robot)"
                )
        else:
            try:
                signing_key_from_file(str(path))
            except SigningKeyError as exc:
                problems.append(str(exc))
        keys[robot_id] = path
    if problems:
        raise ConfigError(str(key_dir), problems)
    return keys


def with_key_file(autopilot: dict[str, Any], release_etc: PurePosixPath) -> dict[str, Any]:
    """``autopilot`` with ``signing.key_file`` at the robot's key in its release, unless the
    inventory gave this robot a key source of its own."""
    signing = dict(autopilot.get("signing") or {})
    if not any(signing.get(source) is not None for source in KEY_SOURCES):
        signing["key_file"] = str(release_etc / "pki" / ROBOT_KEY_NAME)
    return {**autopilot, "signing": signing}


def stage_robot_key(key: Path, directory: Path) -> None:
    """Copy one robot's key into what becomes its ``<release>/etc/pki/`` (0700, key 0600)."""
    directory.mkdir(parents=True, exist_ok=True)
    directory.chmod(0o700)
    write_private(directory / ROBOT_KEY_NAME, key.read_bytes())
