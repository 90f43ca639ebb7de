"""The robots' wheelhouse: every wheel a robot installs, pinned by version and by hash.

A robot installs nothing from a package index. ``swarm deploy wheelhouse`` resolves the
release wheel's ``robot`` extra on the workstation, within the project's constraints file
(the versions CI tested), downloads or builds one wheel per dependency into a directory and
writes ``robot.lock`` beside them: ``name==version --hash=sha256:...`` for each, the release
wheel included. The robot's release script then runs

    pip install --no-index --find-links wheels --require-hashes --no-deps -r wheels/robot.lock

so a robot gets exactly the files hashed here: no name is ever looked up on an index (the
old distribution name belongs to a stranger's project there), and a swapped file fails the
install instead of running.

The closure is the agent's dependency graph, not pip's: filterpy declares matplotlib but
imports it only inside plotting helpers the agent never calls (LEFT_OUT), so matplotlib and
what only it needs stay off the robots; ``--no-deps`` keeps pip from asking for it.

Another platform (``--platform manylinux2014_aarch64 --python-version 3.11`` for a 64-bit
Raspberry Pi OS) keeps the pure-Python wheels and fetches the target's binary wheels of the
same versions; the graph's markers are the workstation's, so a dependency that only the
target's markers would add is not seen (none of this project's has one).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

LOCK_NAME = "robot.lock"
ROBOT_EXTRAS = ("robot",)
LEFT_OUT = frozenset({"matplotlib"})
"""Declared by a dependency (filterpy), never imported on the agent's path."""


class WheelhouseError(Exception):
    """The wheelhouse could not be built, or a lock does not match its wheel."""


@dataclass(frozen=True)
class Pin:
    name: str  # canonical (PEP 503)
    version: str


@dataclass(frozen=True)
class Resolved:
    """One distribution of pip's resolution: its version and its declared requirements."""

    version: str
    requires_dist: tuple[str, ...]


def canonical(name: str) -> str:
    from packaging.utils import canonicalize_name

    return str(canonicalize_name(name))


def robot_closure(
    resolution: dict[str, Resolved],
    project: str,
    extras: Sequence[str] = ROBOT_EXTRAS,
    left_out: Iterable[str] = LEFT_OUT,
) -> list[Pin]:
    """The distributions the project with ``extras`` needs, walking requires_dist from it
    (markers evaluated here, each node's extras applied), minus ``left_out`` and whatever
    only they need. ``resolution`` is keyed by canonical name."""
    from packaging.requirements import InvalidRequirement, Requirement

    skip = {canonical(n) for n in left_out}
    wanted: dict[str, set[str]] = {canonical(project): set(extras)}
    queue = [canonical(project)]
    while queue:
        name = queue.pop()
        node = resolution.get(name)
        if node is None:
            raise WheelhouseError(f"{name} is required but pip's resolution does not have it")
        for line in node.requires_dist:
            try:
                requirement = Requirement(line)
            except InvalidRequirement as exc:
                raise WheelhouseError(f"{name} requires {line!r}: {exc}") from None
            dependency = canonical(requirement.name)
            if dependency in skip:
                continue
            marker = requirement.marker
            applies = marker is None or any(
                marker.evaluate({"extra": extra}) for extra in (*wanted[name], "")
            )
            if not applies:
                continue
            if dependency not in wanted:
                wanted[dependency] = set(requirement.extras)
                queue.append(dependency)
            elif not requirement.extras <= wanted[dependency]:
                wanted[dependency] |= requirement.extras  # its extras' requirements too
                queue.append(dependency)
    return sorted((Pin(name, resolution[name].version) for name in wanted), key=lambda p: p.name)


def pip_resolution(
    wheel: Path, constraints: Path, run: Callable[..., subprocess.CompletedProcess[str]]
) -> dict[str, Resolved]:
    """What pip would install for ``wheel[robot]`` within ``constraints`` (a dry run)."""
    with tempfile.TemporaryDirectory(prefix="swarm-resolve-") as scratch:
        report = Path(scratch) / "report.json"
        extras = ",".join(ROBOT_EXTRAS)
        run(
            [
                *_pip(),
                "install",
                "--dry-run",
                "--ignore-installed",
                "--quiet",
                "--report",
                str(report),
                "--constraint",
                str(constraints),
                f"{wheel.resolve()}[{extras}]",
            ],
            "resolve the robot's dependencies",
        )
        document = json.loads(report.read_text())
    resolution = {}
    for item in document.get("install", []):
        metadata = item["metadata"]
        resolution[canonical(metadata["name"])] = Resolved(
            str(metadata["version"]), tuple(metadata.get("requires_dist") or ())
        )
    return resolution


def _pip() -> list[str]:
    return [sys.executable, "-m", "pip", "--disable-pip-version-check"]


def _run(echo: Callable[[str], None]) -> Callable[..., subprocess.CompletedProcess[str]]:
    def run(argv: list[str], what: str) -> subprocess.CompletedProcess[str]:
        echo(f"wheelhouse: {what}")
        done = subprocess.run(argv, capture_output=True, text=True, check=False)  # noqa: S603
        if done.returncode != 0:
            tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-15:])
            raise WheelhouseError(f"{what} failed (pip exit {done.returncode}):\n{tail}")
        return done

    return run


def _parsed_wheel_name(path: Path) -> Any:
    """packaging's (name, version, build, tags) of a wheel's file name, or WheelhouseError
    naming the file (a stray or misnamed .whl must not end a push in a traceback)."""
    from packaging.utils import InvalidWheelFilename, parse_wheel_filename

    try:
        return parse_wheel_filename(path.name)
    except InvalidWheelFilename as exc:
        raise WheelhouseError(f"{path}: not a wheel's file name ({exc})") from None


def wheel_pin(path: Path) -> Pin:
    name, version, _build, _tags = _parsed_wheel_name(path)
    return Pin(str(name), str(version))


def is_pure(path: Path) -> bool:
    tags = _parsed_wheel_name(path)[3]
    return all(tag.abi == "none" and tag.platform == "any" for tag in tags)


def build_wheelhouse(
    wheel: Path,
    out: Path,
    constraints: Path,
    *,
    platforms: Sequence[str] = (),
    python_version: str | None = None,
    echo: Callable[[str], None] = print,
) -> list[Pin]:
    """Fill ``out`` with the robot's wheels and their LOCK_NAME; returns what it pinned."""
    if not constraints.is_file():
        raise WheelhouseError(f"no constraints file {constraints}")
    project = wheel_pin(wheel)
    run = _run(echo)
    _clear_for_rebuild(out, wheel)
    pins = robot_closure(pip_resolution(wheel, constraints, run), project.name)
    dependencies = [p for p in pins if p.name != project.name]
    # Wheels where the index has them, built here from an sdist (filterpy) where it has not.
    run(
        [
            *_pip(),
            "wheel",
            "--no-deps",
            "--quiet",
            "--wheel-dir",
            str(out),
            *(f"{p.name}=={p.version}" for p in dependencies),
        ],
        f"download or build {len(dependencies)} wheels",
    )
    if platforms or python_version:
        _retarget(out, platforms, python_version, run)
    shutil.copy2(wheel, out / wheel.name)
    write_lock(out, pins)
    echo(f"wheelhouse: {len(pins)} wheels pinned with their hashes in {out / LOCK_NAME}")
    return pins


def _clear_for_rebuild(out: Path, wheel: Path) -> None:
    """Make ``out`` an empty wheelhouse: it must be new, empty or an earlier wheelhouse
    (it has a lock), never a folder of other files, nor the one holding the release wheel."""
    if wheel.resolve().parent == out.resolve():
        raise WheelhouseError(f"--out {out} holds the release wheel: give another directory")
    if out.exists():
        if not out.is_dir():
            raise WheelhouseError(f"--out {out} is not a directory")
        if any(out.iterdir()) and not (out / LOCK_NAME).is_file():
            raise WheelhouseError(
                f"--out {out} holds other files: give an empty directory or an earlier "
                "wheelhouse (one with a robot.lock)"
            )
        for stale in (*out.glob("*.whl"), out / LOCK_NAME):
            stale.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)


def _retarget(
    out: Path,
    platforms: Sequence[str],
    python_version: str | None,
    run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    """Replace this machine's binary wheels by the target's, of the same versions."""
    binary = [path for path in out.glob("*.whl") if not is_pure(path)]
    for path in binary:
        path.unlink()
    if not binary:
        return
    target = [f"--platform={p}" for p in platforms]
    if python_version:
        target += [f"--python-version={python_version}", "--implementation=cp"]
    pins = [wheel_pin(path) for path in binary]
    run(
        [
            *_pip(),
            "download",
            "--no-deps",
            "--only-binary=:all:",
            "--quiet",
            "--dest",
            str(out),
            *target,
            *(f"{p.name}=={p.version}" for p in pins),
        ],
        f"download {len(pins)} binary wheels for {' '.join(platforms) or 'the target'}",
    )


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_lock(out: Path, pins: Sequence[Pin]) -> None:
    files: dict[Pin, list[Path]] = {}
    for path in sorted(out.glob("*.whl")):
        pin = wheel_pin(path)
        files.setdefault(Pin(canonical(pin.name), pin.version), []).append(path)
    lines = [
        f"# {LOCK_NAME}: every wheel a robot installs, by version and SHA-256 (generated by",
        "# `swarm deploy wheelhouse`; installed with --no-index --require-hashes --no-deps).",
    ]
    for pin in pins:
        found = files.get(pin)
        if not found:
            raise WheelhouseError(f"no wheel of {pin.name}=={pin.version} in {out}")
        hashes = " ".join(f"--hash=sha256:{sha256(path)}" for path in found)
        lines.append(f"{pin.name}=={pin.version} {hashes}")
    (out / LOCK_NAME).write_text("\n".join(lines) + "\n")


def locked_hashes(lock: Path) -> dict[str, tuple[str, set[str]]]:
    """name -> (version, SHA-256 hashes) from a lock this module wrote."""
    entries: dict[str, tuple[str, set[str]]] = {}
    for raw in lock.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        requirement, *options = line.split()
        name, _, version = requirement.partition("==")
        hashes = {o.removeprefix("--hash=sha256:") for o in options if o.startswith("--hash=")}
        if not version or not hashes:
            raise WheelhouseError(f"{lock}: {line!r} is not name==version --hash=sha256:...")
        entries[canonical(name)] = (version, hashes)
    return entries


def check_wheelhouse(wheelhouse: Path, wheel: Path) -> None:
    """Refuse a wheelhouse that was not built for this release wheel, or was altered."""
    lock = wheelhouse / LOCK_NAME
    if not lock.is_file():
        raise WheelhouseError(
            f"{wheelhouse} has no {LOCK_NAME}: build it with "
            f"`swarm deploy wheelhouse --wheel {wheel} --out {wheelhouse}`"
        )
    entries = locked_hashes(lock)
    project = wheel_pin(wheel)
    entry = entries.get(canonical(project.name))
    if entry is None or sha256(wheel) not in entry[1]:
        raise WheelhouseError(
            f"{wheelhouse} was built for another wheel than {wheel.name}: rebuild it with "
            f"`swarm deploy wheelhouse --wheel {wheel} --out {wheelhouse}`"
        )
    present: dict[str, set[str]] = {}
    for path in wheelhouse.glob("*.whl"):
        pin = wheel_pin(path)
        present.setdefault(canonical(pin.name), set()).add(sha256(path))
    for name, (version, hashes) in entries.items():
        if not hashes & present.get(name, set()):
            raise WheelhouseError(f"{wheelhouse}: no wheel of {name}=={version} with its hash")
