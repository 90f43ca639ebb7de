"""``swarm deploy``: from a swarm inventory to agents running on every companion computer.

    swarm deploy render   --inventory swarm.yaml --out build/configs   # one YAML per robot
    swarm deploy unit     --inventory swarm.yaml                       # the systemd template
    swarm deploy wheelhouse --wheel dist/active_perception_swarm-0.2.0-py3-none-any.whl \
                          --out build/wheels [--platform manylinux2014_aarch64] \
                          [--python-version 3.11]     # the robots' wheels, pinned and hashed
    swarm deploy push     --inventory swarm.yaml --wheel dist/active_perception_swarm-0.2.0-... \
                          --wheelhouse build/wheels [--robot blimp1] [--restart] [--dry-run]
    swarm deploy rollback --inventory swarm.yaml [--to 0.1.0] [--robot blimp1] [--restart]
    swarm deploy install-steps --inventory swarm.yaml --robot blimp1 --wheel FILE
                                                   # the same install, by hand, on the robot
    swarm deploy pki status|rotate|revoke --inventory swarm.yaml [--robot blimp1]
    swarm deploy gcs-config --inventory swarm.yaml --out gcs/ [--name gcs]
                                                   # the ground station's Zenoh config
    swarm deploy router-config --inventory swarm.yaml --out router/ [--name lab] \
                          [--listen tls/192.168.1.10:7447]   # the swarm's router, on the
                                                   # ground station: swarm gcs hosts it

Secure by default: the inventory's ``security`` (onboard/deploy/credentials.py) is mutual
TLS with a swarm CA kept next to the inventory (created on the first render or push); each
robot gets its certificate and key (0600) and the swarm's roster in its config. MAVLink 2
signing too (``autopilot_signing``, onboard/deploy/signing_keys.py): a key per robot next
to the CA (``<pki_dir>/mavlink/``), shipped as ``etc/pki/mavlink.key`` and named in its
config; ``swarm fc-check --install-signing-key`` on the robot puts it into the flight
controller.

A robot installs only from the wheelhouse pushed with its release, every file against its
SHA-256 in the wheelhouse's robot.lock, never from a package index
(onboard/deploy/wheelhouse.py); the versions are those of the project's constraints file.

Every subcommand validates the inventory and every robot's generated config first (keys
named ``robots[<id>].<key>``). ``--dry-run`` prints the exact ssh/rsync commands and runs
nothing. Exit 1 if any robot failed (the others are still done, and listed).
"""

from __future__ import annotations

import shlex
import sys
import tempfile
from pathlib import Path
from typing import Any

import click
import yaml

from drivers.zenoh_link.pki import Credential
from onboard.config import ConfigError
from onboard.deploy.credentials import MtlsDeployment, SwarmCredentials, copy_credential
from onboard.deploy.inventory import Inventory, load_inventory, render_all
from onboard.deploy.push import (
    DeployError,
    PushReport,
    RobotPlan,
    execute,
    plan_push,
    plan_rollback,
    version_of,
)
from onboard.deploy.release_script import SCRIPT_NAME
from onboard.deploy.unit import render_unit, stop_timeout_s, unit_name
from onboard.deploy.wheelhouse import LOCK_NAME

_INVENTORY = click.option(
    "--inventory",
    "inventory_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The swarm inventory (configs/inventory/example.yaml).",
)
_WHEEL = click.option(
    "--wheel",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="This project's wheel (pip wheel . --no-deps -w dist).",
)
_ROBOTS = click.option(
    "--robot",
    "robot_ids",
    multiple=True,
    metavar="ROBOT_ID",
    help="Only this robot (repeatable); default every robot.",
)


def _load(path: Path) -> Inventory:
    try:
        return load_inventory(path)
    except ConfigError as exc:
        click.echo(f"error: bad inventory {exc.source}:", err=True)
        for problem in exc.problems:
            click.echo(f"  {problem}", err=True)
        sys.exit(2)


@click.group("deploy")
def deploy_command() -> None:
    """Render configs and the systemd unit; push releases to the robots; roll back."""


@deploy_command.command("render")
@_INVENTORY
@click.option("--out", "out_dir", required=True, type=click.Path(path_type=Path))
def render_command(inventory_path: Path, out_dir: Path) -> None:
    """Write every robot's agent config, generated from the inventory."""
    inventory = _load(inventory_path)
    for path in render_all(inventory, out_dir, str(inventory_path), click.echo):
        click.echo(f"wrote {path}")


@deploy_command.command("unit")
@_INVENTORY
def unit_command(inventory_path: Path) -> None:
    """Print the systemd unit template (swarm-agent@.service)."""
    inventory = _load(inventory_path)
    configs = [inventory.agent_config(e) for e in inventory.robots]
    click.echo(render_unit(inventory.layout, stop_timeout_s(configs)), nl=False)


def _report(plans: list[RobotPlan], report: PushReport, verb: str) -> None:
    click.echo(
        f"{verb}: {len(report.done)} of {len(plans)} robots done"
        + (f" ({', '.join(report.done)})" if report.done else "")
    )
    for robot_id, why in report.failures.items():
        click.echo(f"FAILED {robot_id}: {why}", err=True)
    if report.failures:
        sys.exit(1)


def _dry_run(plans: list[RobotPlan]) -> None:
    for plan in plans:
        for step in plan.steps:
            click.echo(f"[{plan.robot_id}] {step.shell()}")


@deploy_command.command("push")
@_INVENTORY
@_WHEEL
@click.option(
    "--wheelhouse",
    required=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="The robots' wheels and their robot.lock (swarm deploy wheelhouse).",
)
@click.option(
    "--version", "version", default=None, help="Release label (default: the wheel's version)."
)
@_ROBOTS
@click.option("--restart", is_flag=True, help="Restart each agent on its new release.")
@click.option("--dry-run", is_flag=True, help="Print the exact commands; run nothing.")
def push_command(
    *,
    inventory_path: Path,
    wheel: Path,
    wheelhouse: Path,
    version: str | None,
    robot_ids: tuple[str, ...],
    restart: bool,
    dry_run: bool,
) -> None:
    """Push a release and every robot's config; install it side by side and make it current."""
    inventory = _load(inventory_path)
    with tempfile.TemporaryDirectory(prefix="swarm-deploy-") as staging:
        try:
            plans = plan_push(
                inventory,
                wheel,
                Path(staging),
                source=str(inventory_path),
                version=version,
                wheelhouse=wheelhouse,
                robot_ids=robot_ids,
                restart=restart,
                echo=click.echo,
            )
        except DeployError as exc:
            raise click.ClickException(str(exc)) from exc
        if dry_run:
            _dry_run(plans)
            return
        report = execute(plans, click.echo)
    _report(plans, report, "push")
    if not restart and report.done:
        click.echo(
            "agents keep running their old release until restarted "
            f"(`systemctl restart {inventory.layout.service}@<robot>`, or --restart)"
        )


@deploy_command.command("wheelhouse")
@_WHEEL
@click.option(
    "--out",
    required=True,
    type=click.Path(file_okay=False, path_type=Path),
    help="Where the wheels and their robot.lock go: a new or empty directory, or an "
    "earlier wheelhouse (replaced).",
)
@click.option(
    "--constraints",
    default=Path("constraints.txt"),
    show_default=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="The versions to pin (the checkout's constraints.txt, which CI tests).",
)
@click.option(
    "--platform",
    "platforms",
    multiple=True,
    help="The robots' platform tag, if not this machine's (repeatable): "
    "manylinux2014_aarch64 for a 64-bit Raspberry Pi OS.",
)
@click.option("--python-version", default=None, help="The robots' Python, e.g. 3.11.")
def wheelhouse_command(
    wheel: Path,
    out: Path,
    constraints: Path,
    platforms: tuple[str, ...],
    python_version: str | None,
) -> None:
    """Build the robots' wheelhouse: every wheel pinned and hashed in robot.lock."""
    from onboard.deploy.wheelhouse import WheelhouseError, build_wheelhouse

    try:
        version_of(wheel)
        build_wheelhouse(
            wheel,
            out,
            constraints,
            platforms=platforms,
            python_version=python_version,
            echo=click.echo,
        )
    except (DeployError, WheelhouseError) as exc:
        raise click.ClickException(str(exc)) from exc


@deploy_command.command("rollback")
@_INVENTORY
@click.option("--to", "to_version", default=None, help="Release to flip to (default: previous).")
@_ROBOTS
@click.option("--restart", is_flag=True, help="Restart each agent on the release flipped to.")
@click.option("--dry-run", is_flag=True, help="Print the exact commands; run nothing.")
def rollback_command(
    inventory_path: Path,
    to_version: str | None,
    robot_ids: tuple[str, ...],
    restart: bool,
    dry_run: bool,
) -> None:
    """Flip each robot's current release back (to previous, or --to VERSION)."""
    inventory = _load(inventory_path)
    try:
        plans = plan_rollback(
            inventory, to_version=to_version, robot_ids=robot_ids, restart=restart
        )
    except DeployError as exc:
        raise click.ClickException(str(exc)) from exc
    if dry_run:
        _dry_run(plans)
        return
    _report(plans, execute(plans, click.echo), "rollback")


@deploy_command.command("install-steps")
@_INVENTORY
@click.option("--robot", "robot_id", required=True)
@click.option("--wheel", required=True, type=click.Path(path_type=Path))
def install_steps_command(inventory_path: Path, robot_id: str, wheel: Path) -> None:
    """Print the install as shell commands to type on a fresh companion computer."""
    inventory = _load(inventory_path)
    layout = inventory.layout
    try:
        inventory.robot(robot_id)
        version = version_of(wheel)
    except (KeyError, DeployError) as exc:
        raise click.ClickException(str(exc)) from exc
    release = layout.release_dir(version)
    venv = release / "venv"
    q = shlex.quote
    unit = render_unit(
        layout, stop_timeout_s([inventory.agent_config(e) for e in inventory.robots])
    )
    lines = [
        "# as root on the robot, with the wheelhouse (swarm deploy wheelhouse) copied to "
        f"{release}/wheels:",
        f"apt-get install -y python3-venv && mkdir -p {release}/etc",
        f"python3 -m venv {venv} && {venv}/bin/pip install --no-index --find-links "
        f"{release}/wheels --require-hashes --no-deps -r {release}/wheels/{LOCK_NAME}",
        f"# copy {robot_id}.yaml (swarm deploy render) to {release}/etc/{robot_id}.yaml, then:",
        f"ln -sfn releases/{version} {layout.root}/current",
        f"mkdir -p {layout.config_dir} && ln -sfn {layout.root}/current/etc/{robot_id}.yaml "
        f"{layout.config_dir}/{robot_id}.yaml",
        *(
            [
                "# once per flight controller (disarmed, agent stopped), its MAVLink signing key:",
                f"{layout.root}/current/venv/bin/swarm fc-check "
                f"{layout.config_dir}/{robot_id}.yaml --install-signing-key",
            ]
            if inventory.signing_key_dir is not None
            else []
        ),
        f"{layout.root}/current/venv/bin/swarm doctor --config {layout.config_dir}/{robot_id}.yaml",
        # The robot has no inventory to render the unit from: it is written out here.
        f"# the systemd unit, as `swarm deploy unit --inventory {q(str(inventory_path))}` "
        "prints it on this workstation:",
        f"cat > {layout.unit_dir}/{unit_name(layout)} <<'UNIT'\n{unit.rstrip(chr(10))}\nUNIT",
        f"systemctl daemon-reload && systemctl enable --now {unit_name(layout, robot_id)}",
        f"# or all of it from the workstation: swarm deploy push --inventory "
        f"{q(str(inventory_path))} --wheel {q(str(wheel))} --robot {robot_id} "
        f"(runs {SCRIPT_NAME})",
    ]
    click.echo("\n".join(lines))


def _credentials(inventory: Inventory) -> SwarmCredentials:
    credentials = inventory.credentials(click.echo)
    if credentials is None or credentials.ca is None:
        raise click.ClickException(
            "the inventory runs an open network (security: none): there are no credentials"
        )
    return credentials


@deploy_command.group("pki")
def pki_command() -> None:
    """The swarm CA next to the inventory: status, rotation and revocation of credentials."""


@pki_command.command("status")
@_INVENTORY
def pki_status_command(inventory_path: Path) -> None:
    """Every current credential and every revoked one (issuing what is missing)."""
    credentials = _credentials(_load(inventory_path))
    assert credentials.ca is not None
    for name, cn in sorted(credentials.ca.current_common_names().items()):
        click.echo(f"current  {name:24s} {cn}")
    for cn in sorted(credentials.ca.revoked_common_names()):
        click.echo(f"revoked  {cn}")


def _change(inventory_path: Path, robot_ids: tuple[str, ...], revoke: bool) -> None:
    inventory = _load(inventory_path)
    ca = _credentials(inventory).ca
    assert ca is not None
    for robot_id in robot_ids or [r.robot_id for r in inventory.robots]:
        entry = next((r for r in inventory.robots if r.robot_id == robot_id), None)
        if entry is None:
            raise click.ClickException(f"no robot {robot_id!r} in the inventory")
        if revoke:
            click.echo(f"revoked {ca.revoke('robot', robot_id)}")
        else:
            hosts = () if entry.local_root is not None else (entry.host,)
            click.echo(f"issued {ca.rotate('robot', robot_id, hosts=hosts).common_name}")
    click.echo("push to every robot now: each carries the roster (who may speak) in its config")


@pki_command.command("rotate")
@_INVENTORY
@_ROBOTS
def pki_rotate_command(inventory_path: Path, robot_ids: tuple[str, ...]) -> None:
    """Issue the next generation of each robot's credential; the old one is revoked."""
    _change(inventory_path, robot_ids, revoke=False)


@pki_command.command("revoke")
@_INVENTORY
@click.option(
    "--robot",
    "robot_ids",
    multiple=True,
    required=True,
    metavar="ROBOT_ID",
    help="The robot whose credential is revoked (repeatable).",
)
def pki_revoke_command(inventory_path: Path, robot_ids: tuple[str, ...]) -> None:
    """Revoke a robot's credential (a lost or compromised robot): it leaves the roster."""
    _change(inventory_path, robot_ids, revoke=True)


@deploy_command.command("gcs-config")
@_INVENTORY
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="Folder for zenoh.yaml and the ground station's credentials.",
)
@click.option(
    "--name",
    default="gcs",
    show_default=True,
    help="One of the inventory's security.ground_stations.",
)
def gcs_config_command(inventory_path: Path, out_dir: Path, name: str) -> None:
    """The ground station's Zenoh config (`swarm gcs --zenoh-config DIR/zenoh.yaml`)."""
    inventory = _load(inventory_path)
    credentials = _credentials(inventory)
    security = inventory.security
    assert credentials.ca is not None
    assert isinstance(security, MtlsDeployment)
    if name not in security.ground_stations:
        raise click.ClickException(
            f"{name!r} is not one of security.ground_stations "
            f"({', '.join(security.ground_stations)})"
        )
    credential = credentials.ca.issue("gcs", name)
    session = inventory.defaults.get("zenoh", {}).get("session", {"kind": "embedded"})
    path = _write_station_config(inventory, credentials, credential, session, out_dir)
    click.echo(f"wrote {path}: swarm gcs --zenoh-config {path}")


@deploy_command.command("router-config")
@_INVENTORY
@click.option(
    "--out",
    "out_dir",
    required=True,
    type=click.Path(path_type=Path),
    help="Folder for zenoh.yaml and the router's credentials.",
)
@click.option("--name", default=None, help="One of security.routers (default: the only one).")
@click.option(
    "--listen",
    "listen",
    multiple=True,
    metavar="ENDPOINT",
    help="Where it listens (default: the endpoints the robots connect to, from the "
    "inventory's zenoh.session.connect). Repeatable.",
)
def router_config_command(
    inventory_path: Path, out_dir: Path, name: str | None, listen: tuple[str, ...]
) -> None:
    """The swarm's Zenoh router on the ground station (`swarm gcs --zenoh-config DIR/zenoh.yaml`
    then hosts it): its own credential, naming the addresses the robots reach it at."""
    inventory = _load(inventory_path)
    security = inventory.security
    if not isinstance(security, MtlsDeployment) or not security.routers:
        raise click.ClickException(
            "the inventory names no router: give security.routers (and security.router_hosts: "
            "the addresses the robots connect to)"
        )
    if name is None:
        if len(security.routers) > 1:
            raise click.ClickException(
                f"several routers ({', '.join(security.routers)}): say which with --name"
            )
        name = security.routers[0]
    if name not in security.routers:
        raise click.ClickException(
            f"{name!r} is not one of security.routers ({', '.join(security.routers)})"
        )
    credentials = _credentials(inventory)
    assert credentials.ca is not None
    endpoints = list(listen) or list(
        inventory.defaults.get("zenoh", {}).get("session", {}).get("connect", [])
    )
    if not endpoints:
        raise click.ClickException(
            "no endpoint to listen on: the robots' zenoh.session connects to none; give --listen"
        )
    credential = credentials.ca.issue("router", name, hosts=security.router_hosts.get(name, ()))
    session = {"kind": "router", "listen": endpoints}
    path = _write_station_config(inventory, credentials, credential, session, out_dir)
    click.echo(
        f"wrote {path}: the router listens on {', '.join(endpoints)}; run it on the ground "
        f"station with: swarm gcs --zenoh-config {path}"
    )


def _write_station_config(
    inventory: Inventory,
    credentials: SwarmCredentials,
    credential: Credential,
    session: dict[str, Any],
    out_dir: Path,
) -> Path:
    """DIR/zenoh.yaml for a ground-station process with ``credential`` (copied to DIR/pki)."""
    assert credentials.ca is not None
    pki = out_dir / "pki"
    copy_credential(credential, credentials.ca.directory / "revoked.json", pki)
    document = {
        "zenoh": {
            "swarm_id": inventory.swarm_id,
            "session": session,
            "security": {
                "kind": "mtls",
                "ca_certificate": str((pki / "ca.pem").resolve()),
                "certificate": str((pki / credential.certificate.name).resolve()),
                "private_key": str((pki / credential.private_key.name).resolve()),
                "revoked": str((pki / "revoked.json").resolve()),
                "roster": credentials.roster.model_dump(mode="json"),
            },
        }
    }
    path = out_dir / "zenoh.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path
