"""Pushing a release and its configs to every robot of the inventory, and rolling back, with
ssh and rsync: the commands are built here as argv lists, printed by ``--dry-run`` exactly
as they would run, and run one robot after another.

Per robot, a push is five steps (ssh options and user from the inventory):

    ssh  HOST mkdir -p ROOT/releases/V                      # the release directory
    rsync -rlpt --chmod=... STAGING/ HOST:ROOT/releases/V/  # wheel(s), etc/ROBOT.yaml,
                                                            # swarm-release.sh, the unit
    rsync -rlpt --chmod=D700,F600 PKI/ HOST:ROOT/releases/V/etc/pki/   # its credentials
                                                            # (Zenoh; MAVLink signing key)
    ssh  HOST sudo -n sh ROOT/releases/V/swarm-release.sh install V ROBOT
    ssh  HOST sudo -n systemctl restart SERVICE@ROBOT       # only with --restart

and a rollback is ``sudo -n sh ROOT/current/swarm-release.sh rollback [V]`` (plus the
restart). Staging is a local directory per robot holding exactly what the release directory
must contain, so rsync's view is the release's. A ``local:/dir`` robot gets the same steps
with the ssh prefix dropped, the paths under /dir, ``SWARM_PREFIX=/dir`` and no systemd:
that is how the tests push for real without a network, and how a bench machine is staged.

One robot's failure is reported and the others go on (``PushReport``): a swarm with one
unreachable robot still gets its release everywhere else, and the report says which.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from onboard.deploy.credentials import PKI_SUBDIR, SwarmCredentials
from onboard.deploy.inventory import Inventory, RobotEntry, render_agent_config
from onboard.deploy.release_script import SCRIPT_NAME, render_release_script
from onboard.deploy.signing_keys import stage_robot_key
from onboard.deploy.unit import render_unit, stop_timeout_s, unit_name
from onboard.deploy.wheelhouse import WheelhouseError, check_wheelhouse

WHEEL_PREFIX = "active_perception_swarm-"
_WHEEL_VERSION = re.compile(r"^active_perception_swarm-(?P<version>[^-]+)-")
_VERSION = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,63}$")
RSYNC_OPTIONS = ("-rlpt", "--chmod=D755,F644", "--omit-dir-times")
"""Recursive, symlinks, permissions and times; no owner/group: the robot's root owns them."""
RSYNC_PRIVATE_OPTIONS = ("-rlpt", "--chmod=D700,F600", "--omit-dir-times")
"""The credentials: private from the first byte written (the release script then hands them
to the service user)."""


class DeployError(Exception):
    """A push or rollback could not be planned (bad wheel, version, robot)."""


def version_of(wheel: Path) -> str:
    match = _WHEEL_VERSION.match(wheel.name)
    if match is None or wheel.suffix != ".whl":
        raise DeployError(
            f"{wheel.name} is not this project's wheel ({WHEEL_PREFIX}<version>-...whl)"
        )
    return match.group("version")


def checked_version(version: str) -> str:
    if not _VERSION.fullmatch(version):
        raise DeployError(f"version {version!r}: letters, digits and . _ + - only")
    return version


@dataclass(frozen=True)
class Step:
    """One command: its argv, extra environment, and what it does (for the log)."""

    what: str
    argv: tuple[str, ...]
    env: tuple[tuple[str, str], ...] = ()

    def shell(self) -> str:
        """The exact command line, as --dry-run prints it."""
        prefix = " ".join(f"{k}={shlex.quote(v)}" for k, v in self.env)
        return (prefix + " " if prefix else "") + shlex.join(self.argv)


@dataclass(frozen=True)
class RobotPlan:
    robot_id: str
    steps: tuple[Step, ...]
    staging: Path | None = None


class Target:
    """How commands reach one robot: over ssh, or in a local directory (``local:``)."""

    def __init__(self, inventory: Inventory, entry: RobotEntry) -> None:
        self.inventory = inventory
        self.entry = entry
        self.local_root = entry.local_root
        user = entry.ssh_user or inventory.ssh.user
        self.destination = f"{user}@{entry.host}"

    def path(self, path: PurePosixPath) -> str:
        """A robot path as this target sees it."""
        if self.local_root is not None:
            return str(self.local_root) + str(path)
        return str(path)

    def remote(self, what: str, command: Sequence[str], *, sudo: bool = True) -> Step:
        """A command run on the robot (root for the release script and systemctl)."""
        if self.local_root is not None:
            return Step(
                what, ("sh", "-c", shlex.join(command)), (("SWARM_PREFIX", str(self.local_root)),)
            )
        ssh = self.inventory.ssh
        line = shlex.join((("sudo", "-n") if sudo else ()) + tuple(command))
        return Step(what, ("ssh", "-p", str(ssh.port), *ssh.options, self.destination, line))

    def rsync(
        self,
        what: str,
        source_dir: Path,
        dest: PurePosixPath,
        options: tuple[str, ...] = RSYNC_OPTIONS,
    ) -> Step:
        source = str(source_dir).rstrip("/") + "/"
        if self.local_root is not None:
            return Step(what, ("rsync", *options, source, self.path(dest) + "/"))
        ssh = self.inventory.ssh
        shell = shlex.join(("ssh", "-p", str(ssh.port), *ssh.options))
        return Step(
            what,
            (
                "rsync",
                *options,
                "-e",
                shell,
                "--rsync-path",
                "sudo -n rsync",
                source,
                f"{self.destination}:{dest}/",
            ),
        )


def _selected(inventory: Inventory, robot_ids: Sequence[str]) -> list[RobotEntry]:
    try:
        return [inventory.robot(r) for r in robot_ids] if robot_ids else list(inventory.robots)
    except KeyError as exc:
        raise DeployError(str(exc.args[0])) from None


def stage_release(
    inventory: Inventory,
    entry: RobotEntry,
    wheel: Path,
    *,
    wheelhouse: Path,
    staging: Path,
    source: str,
    credentials: SwarmCredentials | None = None,
    signing_key: Path | None = None,
) -> Path:
    """Lay out what releases/<V>/ must contain for this robot in a local directory (and,
    with ``credentials`` or a MAVLink ``signing_key``, what its etc/pki/ must contain,
    beside it: <robot>-pki/)."""
    robot_dir = staging / entry.robot_id
    (robot_dir / "etc").mkdir(parents=True, exist_ok=True)
    shutil.copy2(wheel, robot_dir / wheel.name)
    shutil.copytree(wheelhouse, robot_dir / "wheels", dirs_exist_ok=True)
    (robot_dir / "etc" / f"{entry.robot_id}.yaml").write_text(
        render_agent_config(inventory, entry, source, credentials)
    )
    if credentials is not None:
        credentials.stage(entry.robot_id, pki_staging(staging, entry.robot_id))
    if signing_key is not None:
        stage_robot_key(signing_key, pki_staging(staging, entry.robot_id))
    layout = inventory.layout
    script = robot_dir / SCRIPT_NAME
    script.write_text(render_release_script(layout))
    script.chmod(0o755)
    configs = [inventory.agent_config(e, source) for e in inventory.robots]
    (robot_dir / unit_name(layout)).write_text(render_unit(layout, stop_timeout_s(configs)))
    return robot_dir


def pki_staging(staging: Path, robot_id: str) -> Path:
    return staging / f"{robot_id}-pki"


def plan_push(
    inventory: Inventory,
    wheel: Path,
    staging: Path,
    *,
    source: str,
    version: str | None = None,
    wheelhouse: Path,
    robot_ids: Sequence[str] = (),
    restart: bool = False,
    echo: Callable[[str], None] | None = None,
) -> list[RobotPlan]:
    """Stage every selected robot's release and build its steps (nothing is run here).

    ``wheelhouse`` (``swarm deploy wheelhouse``) must be the one built for ``wheel``: the
    robot installs from it alone, each file against its hash."""
    version = checked_version(version or version_of(wheel))
    try:
        check_wheelhouse(wheelhouse, wheel)
    except WheelhouseError as exc:
        raise DeployError(str(exc)) from None
    layout = inventory.layout
    release = layout.release_dir(version)
    plans = []
    credentials = inventory.credentials(echo)
    signing_keys = inventory.signing_keys(echo)
    for entry in _selected(inventory, robot_ids):
        target = Target(inventory, entry)
        signing_key = None if signing_keys is None else signing_keys[entry.robot_id]
        robot_dir = stage_release(
            inventory,
            entry,
            wheel,
            wheelhouse=wheelhouse,
            staging=staging,
            source=source,
            credentials=credentials,
            signing_key=signing_key,
        )
        install = ["sh", target.path(release / SCRIPT_NAME), "install", version, entry.robot_id]
        if target.local_root is not None:
            install.append("--no-systemd")
        steps = [
            target.remote("make the release directory", ["mkdir", "-p", target.path(release)]),
            target.rsync("copy the release (wheel, config, script, unit)", robot_dir, release),
        ]
        if credentials is not None or signing_key is not None:
            steps.append(
                target.rsync(
                    "copy its credentials (0600)",
                    pki_staging(staging, entry.robot_id),
                    release / "etc" / PKI_SUBDIR,
                    RSYNC_PRIVATE_OPTIONS,
                )
            )
        steps.append(target.remote("install and make current", install))
        if restart and target.local_root is None:
            steps.append(
                target.remote(
                    "restart the agent", ["systemctl", "restart", unit_name(layout, entry.robot_id)]
                )
            )
        plans.append(RobotPlan(entry.robot_id, tuple(steps), robot_dir))
    return plans


def plan_rollback(
    inventory: Inventory,
    *,
    to_version: str | None = None,
    robot_ids: Sequence[str] = (),
    restart: bool = False,
) -> list[RobotPlan]:
    layout = inventory.layout
    plans = []
    for entry in _selected(inventory, robot_ids):
        target = Target(inventory, entry)
        command = ["sh", target.path(layout.root / "current" / SCRIPT_NAME), "rollback"]
        if to_version is not None:
            command.append(checked_version(to_version))
        steps = [target.remote("flip current back", command)]
        if restart and target.local_root is None:
            steps.append(
                target.remote(
                    "restart the agent", ["systemctl", "restart", unit_name(layout, entry.robot_id)]
                )
            )
        plans.append(RobotPlan(entry.robot_id, tuple(steps)))
    return plans


@dataclass
class PushReport:
    """Per robot: None when every step ran, else the step that failed and why."""

    failures: dict[str, str] = field(default_factory=dict)
    done: list[str] = field(default_factory=list)


Runner = Callable[[Step], subprocess.CompletedProcess[str]]


def run_step(step: Step) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, **dict(step.env)}
    # argv comes from plan_push/plan_rollback, built from a validated inventory (no shell).
    return subprocess.run(  # noqa: S603
        step.argv,
        env=env,
        capture_output=True,
        text=True,
        check=False,
        timeout=900,
    )


def execute(
    plans: Sequence[RobotPlan], echo: Callable[[str], None], runner: Runner = run_step
) -> PushReport:
    """Run each robot's steps in order; a failed step ends that robot, not the others."""
    report = PushReport()
    for plan in plans:
        for step in plan.steps:
            echo(f"[{plan.robot_id}] {step.what}: {step.shell()}")
            try:
                result = runner(step)
            except (OSError, subprocess.TimeoutExpired) as exc:
                report.failures[plan.robot_id] = f"{step.what}: {exc}"
                break
            for line in (result.stdout + result.stderr).splitlines()[-20:]:
                echo(f"[{plan.robot_id}]   {line}")
            if result.returncode != 0:
                report.failures[plan.robot_id] = f"{step.what}: exit {result.returncode}"
                break
        else:
            report.done.append(plan.robot_id)
    return report
