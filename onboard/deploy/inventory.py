"""The swarm inventory: every robot's address, sensor and autopilot in one file, from which
each robot's agent config is generated.

    swarm_id: lab
    defaults:                      # agent-config keys every robot shares (onboard.agent_config)
      controller: {...}
      zenoh: {session: {kind: client, connect: ["tcp/192.168.1.10:7447"]}}
      blackbox: {directory: /var/log/swarm/blackbox}
      start: {trigger: armed}
    ssh: {user: swarm}             # how `swarm deploy push` reaches the robots
    layout: {root: /opt/swarm, config_dir: /etc/swarm, service: swarm-agent}
    robots:
      - robot_id: blimp1
        host: 192.168.1.21         # ssh address; or local:/some/dir (a directory target)
        autopilot: {profile: ardupilot_blimp, connection: /dev/ttyAMA0, baud_rate: 921600}
        light_sensor: {kind: bh1750, bus: 1, address: 0x23}
        config: {initial_heading: [0, 1]}   # any other agent-config key, merged last

A robot's config is ``defaults``, then its ``autopilot``/``light_sensor``/``config`` merged
on top (mappings merge key by key, anything else replaces), with ``zenoh.swarm_id`` set to
the inventory's. Loading validates the inventory *and every generated config*, so a bad key
is reported at the workstation, named as ``robots[blimp1].autopilot.profile``, before
anything is pushed. One schema for a robot's config exists (AgentConfig); the inventory
never repeats its fields or defaults.
"""

from __future__ import annotations

import copy
from pathlib import Path, PurePosixPath
from typing import Any

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from drivers.zenoh_link.keys import validate_id
from onboard.agent_config import AgentConfig, parse_agent_config
from onboard.config import ConfigError, StrictModel, format_validation_error, load_yaml_mapping
from onboard.deploy.credentials import (
    DeploymentSecurity,
    MtlsDeployment,
    SwarmCredentials,
    issue_credentials,
    provisional_roster,
)
from onboard.deploy.signing_keys import (
    AutopilotSigning,
    PerRobotSigning,
    ensure_robot_keys,
    with_key_file,
)

LOCAL_PREFIX = "local:"


def _id(value: str, what: str) -> str:
    try:
        return validate_id(value, what)
    except Exception as exc:
        raise ValueError(str(exc)) from None


class SshConfig(StrictModel):
    """How the workstation reaches a robot (OpenSSH; keys in the agent or ~/.ssh/config)."""

    user: str = "swarm"
    port: int = Field(22, ge=1, le=65535)
    options: tuple[str, ...] = ("-o", "BatchMode=yes", "-o", "ConnectTimeout=10")
    """BatchMode: a push never stops to ask for a password on one robot of many."""


class Layout(StrictModel):
    """Where a release lives on a robot.

    root/releases/<version>/  venv/, etc/<robot>.yaml, the wheel(s), install.sh, the unit
    root/current -> releases/<version>     root/previous -> the release current replaced
    config_dir/<robot>.yaml -> root/current/etc/<robot>.yaml (code and config flip together)
    """

    root: PurePosixPath = PurePosixPath("/opt/swarm")
    config_dir: PurePosixPath = PurePosixPath("/etc/swarm")
    unit_dir: PurePosixPath = PurePosixPath("/etc/systemd/system")
    service: str = "swarm-agent"
    service_user: str = "swarm"
    extra_groups: tuple[str, ...] = ("dialout", "i2c")
    """dialout: the flight controller's serial port; i2c: /dev/i2c-N of the light sensor."""

    @field_validator("root", "config_dir", "unit_dir")
    @classmethod
    def _absolute(cls, path: PurePosixPath) -> PurePosixPath:
        if not path.is_absolute():
            raise ValueError(f"must be an absolute path, got {path}")
        return path

    def release_dir(self, version: str) -> PurePosixPath:
        return self.root / "releases" / version


class RobotEntry(StrictModel):
    robot_id: str
    host: str
    """An ssh address (name or IP), or ``local:/dir``: that directory stands for the robot's
    filesystem root (a bench target, and how the tests push for real without a network)."""
    ssh_user: str | None = None
    autopilot: dict[str, Any]
    light_sensor: dict[str, Any]
    config: dict[str, Any] = Field(default_factory=dict)

    _robot_id = field_validator("robot_id")(lambda v: _id(v, "robot_id"))

    @field_validator("host")
    @classmethod
    def _host(cls, host: str) -> str:
        if host.startswith(LOCAL_PREFIX):
            if not PurePosixPath(host.removeprefix(LOCAL_PREFIX)).is_absolute():
                raise ValueError("local: needs an absolute directory, e.g. local:/tmp/robot1")
        elif not host or any(c.isspace() for c in host) or host.startswith("-"):
            raise ValueError(f"{host!r} is not an ssh host")
        return host

    @property
    def local_root(self) -> Path | None:
        """The directory standing for the robot's root, for a local: target."""
        if self.host.startswith(LOCAL_PREFIX):
            return Path(self.host.removeprefix(LOCAL_PREFIX))
        return None


def deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``: mappings merge key by key, anything else replaces."""
    merged = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


class Inventory(StrictModel):
    swarm_id: str
    defaults: dict[str, Any] = Field(default_factory=dict)
    ssh: SshConfig = Field(default_factory=SshConfig)
    layout: Layout = Field(default_factory=Layout)
    security: DeploymentSecurity = Field(default_factory=MtlsDeployment)
    """Secure by default: mutual TLS with the swarm CA's certificates (credentials.py)."""
    autopilot_signing: AutopilotSigning = Field(default_factory=PerRobotSigning)
    """Secure by default: MAVLink 2 signing with a key per robot (signing_keys.py)."""
    robots: tuple[RobotEntry, ...] = Field(min_length=1)

    _swarm_id = field_validator("swarm_id")(lambda v: _id(v, "swarm_id"))

    @model_validator(mode="after")
    def _unique(self) -> Inventory:
        for what in ("robot_id", "host"):
            values = [getattr(r, what) for r in self.robots]
            repeated = sorted({v for v in values if values.count(v) > 1})
            if repeated:
                raise ValueError(f"robots: {what} repeated: {', '.join(repeated)}")
        return self

    def robot(self, robot_id: str) -> RobotEntry:
        for entry in self.robots:
            if entry.robot_id == robot_id:
                return entry
        raise KeyError(
            f"no robot {robot_id!r} in the inventory ({', '.join(r.robot_id for r in self.robots)})"
        )

    def agent_document(
        self, entry: RobotEntry, credentials: SwarmCredentials | None = None
    ) -> dict[str, Any]:
        """The robot's agent config as a plain mapping (what is written to its YAML).

        ``zenoh.security`` comes from the inventory's ``security``: the robot's credentials
        as they lie on the robot (``credentials``; without them, generation-1 names, enough
        to validate), or the explicit open network.
        """
        own = {
            "robot_id": entry.robot_id,
            "autopilot": entry.autopilot,
            "light_sensor": entry.light_sensor,
        }
        document = deep_merge(deep_merge(self.defaults, own), entry.config)
        zenoh = document.setdefault("zenoh", {})
        zenoh["swarm_id"] = self.swarm_id
        document.setdefault("autopilot", {}).setdefault("kind", "mavlink")
        release_etc = self.layout.root / "current" / "etc"
        if isinstance(self.autopilot_signing, PerRobotSigning):
            document["autopilot"] = with_key_file(document["autopilot"], release_etc)
        if not isinstance(self.security, MtlsDeployment):
            zenoh["security"] = {"kind": "none"}
            return document
        if credentials is None:
            credentials = SwarmCredentials.provisional(
                [r.robot_id for r in self.robots],
                provisional_roster([r.robot_id for r in self.robots], self.security),
            )
        zenoh["security"] = credentials.security_document(entry.robot_id, release_etc)
        return document

    @property
    def signing_key_dir(self) -> Path | None:
        """Where the robots' MAVLink signing keys live; None when signing is off."""
        signing = self.autopilot_signing
        if not isinstance(signing, PerRobotSigning):
            return None
        if signing.key_dir is not None:
            return signing.key_dir
        pki = self.security.pki_dir if isinstance(self.security, MtlsDeployment) else Path("pki")
        return pki / "mavlink"

    def signing_keys(self, echo: Any = None) -> dict[str, Path] | None:
        """Every robot's MAVLink signing key file (made on first use); None when the
        inventory runs unsigned MAVLink (autopilot_signing: none)."""
        key_dir = self.signing_key_dir
        if key_dir is None:
            return None
        return ensure_robot_keys(key_dir, [r.robot_id for r in self.robots], echo)

    def credentials(self, echo: Any = None) -> SwarmCredentials | None:
        """Every robot's credentials from the swarm CA (issued on first use); None when the
        inventory runs an open network."""
        if not isinstance(self.security, MtlsDeployment):
            return None
        hosts = {r.robot_id: (() if r.local_root is not None else (r.host,)) for r in self.robots}
        return issue_credentials(self.security, self.swarm_id, hosts, echo)

    def agent_config(self, entry: RobotEntry, source: str = "inventory") -> AgentConfig:
        """Validated; ConfigError lines are named robots[<id>].<key>."""
        try:
            config = parse_agent_config(self.agent_document(entry), source)
        except ConfigError as exc:
            raise ConfigError(
                source, [f"robots[{entry.robot_id}].{p}" for p in exc.problems]
            ) from None
        if config.start.trigger == "flag":
            raise ConfigError(
                source,
                [
                    f"robots[{entry.robot_id}].start.trigger: flag needs `swarm agent --go` typed "
                    "by the crew, which the service cannot give; use armed or mode"
                ],
            )
        return config


def parse_inventory(
    document: dict[str, Any], source: str = "inventory", base_dir: Path | None = None
) -> Inventory:
    """Validate the inventory and every robot's generated config; all problems at once.

    ``base_dir``: what a relative ``security.pki_dir`` is relative to (the inventory's
    folder; default the working folder).
    """
    try:
        inventory = Inventory.model_validate(document)
    except ValidationError as exc:
        raise ConfigError(source, format_validation_error(exc, document)) from None
    security = inventory.security
    if (
        isinstance(security, MtlsDeployment)
        and base_dir is not None
        and not security.pki_dir.is_absolute()
    ):
        inventory = inventory.model_copy(
            update={
                "security": security.model_copy(update={"pki_dir": base_dir / security.pki_dir})
            }
        )
    signing = inventory.autopilot_signing
    if isinstance(signing, PerRobotSigning) and base_dir is not None:
        key_dir = inventory.signing_key_dir
        assert key_dir is not None
        if not key_dir.is_absolute():
            key_dir = base_dir / key_dir
        inventory = inventory.model_copy(
            update={"autopilot_signing": signing.model_copy(update={"key_dir": key_dir})}
        )
    problems: list[str] = []
    for entry in inventory.robots:
        try:
            inventory.agent_config(entry, source)
        except ConfigError as exc:
            problems += exc.problems
    if problems:
        raise ConfigError(source, problems)
    return inventory


def load_inventory(path: Path | str) -> Inventory:
    return parse_inventory(load_yaml_mapping(path), str(path), Path(path).parent)


def render_agent_config(
    inventory: Inventory,
    entry: RobotEntry,
    source: str,
    credentials: SwarmCredentials | None = None,
) -> str:
    """The YAML written to <config_dir>/<robot>.yaml, with a header saying where it came from."""
    header = (
        f"# {entry.robot_id}: generated by `swarm deploy render` from {source}.\n"
        "# Edit the inventory and push again; changes made here are overwritten.\n"
    )
    return header + yaml.safe_dump(inventory.agent_document(entry, credentials), sort_keys=False)


def render_all(inventory: Inventory, out_dir: Path, source: str, echo: Any = None) -> list[Path]:
    """Write every robot's config to out_dir/<robot>.yaml (issuing credentials the swarm CA
    has not issued yet); returns the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    credentials = inventory.credentials(echo)
    inventory.signing_keys(echo)
    paths = []
    for entry in inventory.robots:
        path = out_dir / f"{entry.robot_id}.yaml"
        path.write_text(render_agent_config(inventory, entry, source, credentials))
        paths.append(path)
    return paths
