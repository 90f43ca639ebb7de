"""A lab: a swarm's machines as network namespaces on this one, joined by an impaired network.

``build_lab`` makes one namespace for the ground station (``<name>-gcs``, the subnet's .1)
and one per robot host (``<name>-robots-a``, ``-b``, ... at .2, .3, ...), then starts the
forwarder (sim_hil/netlab/forwarder.py): a detached process owning one TUN device per
namespace, which carries every IPv4 packet between them with netem's ``delay D J loss L%``
(docs/netlab.md says why in userspace). Nothing is routed off the machine: each namespace
has its loopback and its TUN, whose /24 is the only route it knows.

The lab is described by ``lab.json`` in its state directory (default
``/run/swarm-netlab/<name>``), written before anything is made, so ``remove_lab`` can take
down a half-built lab too. ``swarm sitl --netlab DIR`` reads it (``load_lab``).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import time
from dataclasses import dataclass
from ipaddress import IPv4Address, IPv4Network
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sim_hil.netlab.impairment import DEFAULT_IMPAIRMENT, Impairment

STATE_ROOT = Path("/run/swarm-netlab")
SPEC_FILE = "lab.json"
STATS_FILE = "stats.json"
LOG_FILE = "forwarder.log"
READY_LINE = "NETLAB-READY"
"""The forwarder's line on stdout once every namespace's link is up."""
FORWARDER_MODULE = "sim_hil.netlab.cli"
DEFAULT_SUBNET = "10.77.0.0/24"

# No '-' in a lab's name: it separates the name from the host's part of a namespace's name,
# so the namespaces of lab "swarm" can never be confused with those of a lab "swarm-x".
LAB_NAME = r"^[A-Za-z0-9][A-Za-z0-9_]{0,31}$"
NETNS_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

TUNSETIFF = 0x400454CA
IFF_TUN = 0x0001
IFF_NO_PI = 0x1000
IFNAMSIZ = 16


class LabError(Exception):
    """A lab cannot be made, read or removed; the message says what to do."""


class _LabModel(BaseModel):
    # onboard.config.StrictModel's rules, without importing the controller's config (numpy)
    # into the forwarder and the netlab commands.
    model_config = ConfigDict(extra="forbid", frozen=True)


class LabHost(_LabModel):
    """One machine of the swarm: a network namespace and its address on the lab's subnet."""

    netns: str = Field(pattern=NETNS_NAME, description="the network namespace (ip netns)")
    address: IPv4Address


class ImpairmentSpec(_LabModel):
    """The network's impairment, in netem's units (``delay D J loss L%``), one way."""

    delay_ms: float = Field(ge=0)
    jitter_ms: float = Field(ge=0)
    loss_percent: float = Field(ge=0, lt=100)
    backend: Literal["userspace"] = "userspace"

    @model_validator(mode="after")
    def _is_an_impairment(self) -> ImpairmentSpec:
        self.impairment()  # the same rules as the forwarder's, one place
        return self

    def impairment(self) -> Impairment:
        return Impairment.from_netem(self.delay_ms, self.jitter_ms, self.loss_percent)

    @classmethod
    def of(cls, impairment: Impairment) -> ImpairmentSpec:
        return cls(
            delay_ms=impairment.delay_s * 1000.0,
            jitter_ms=impairment.jitter_s * 1000.0,
            loss_percent=impairment.loss * 100.0,
        )


class LabSpec(_LabModel):
    """``lab.json``: what a lab is made of, and the forwarder carrying its traffic."""

    schema_version: Literal[1] = 1
    name: str = Field(pattern=LAB_NAME)
    subnet: IPv4Network
    ground_station: LabHost
    robot_hosts: tuple[LabHost, ...] = Field(min_length=1)
    impairment: ImpairmentSpec
    forwarder_pid: int = Field(0, ge=0, description="0 until the forwarder has started")
    stats_file: str

    @model_validator(mode="after")
    def _hosts_are_distinct_and_on_the_subnet(self) -> LabSpec:
        hosts = self.hosts
        for host in hosts:
            if host.address not in self.subnet or host.address in (
                self.subnet.network_address,
                self.subnet.broadcast_address,
            ):
                raise ValueError(f"{host.netns}: {host.address} is not a host of {self.subnet}")
        if len({host.address for host in hosts}) != len(hosts):
            raise ValueError("two hosts have the same address")
        if len({host.netns for host in hosts}) != len(hosts):
            raise ValueError("two hosts have the same network namespace")
        return self

    @property
    def hosts(self) -> tuple[LabHost, ...]:
        """Every host, the ground station first: the forwarder's TUN ``i`` is host ``i``'s."""
        return (self.ground_station, *self.robot_hosts)

    def tun_name(self, index: int) -> str:
        """Host ``index``'s TUN device, in its own namespace (at most 15 characters)."""
        return f"{self.name[:8]}t{index}"


@dataclass(frozen=True)
class RemovedLab:
    """What ``remove_lab`` took down."""

    namespaces: tuple[str, ...]
    forwarder_pid: int | None
    """The forwarder it stopped; None when none was running."""


# The forwarders this process started, so it reaps them (no zombie, no ResourceWarning).
_children: dict[int, subprocess.Popen[bytes]] = {}


# ---------------------------------------------------------------- namespaces
def netns_exec(netns: str) -> list[str]:
    """The argv prefix that runs a command inside ``netns`` (on one of the lab's hosts)."""
    return ["ip", "netns", "exec", netns]


def current_netns_is(netns: str) -> bool:
    """Whether this process already runs inside the named network namespace."""
    try:
        here = os.stat("/proc/self/ns/net")
        there = os.stat(Path("/run/netns", netns))
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def run_ip(*args: str) -> str:
    """Run ``ip ARGS`` (no shell); its stdout, or LabError with its stderr."""
    try:
        done = subprocess.run(  # noqa: S603 - a fixed program and our own arguments
            ["ip", *args],  # noqa: S607 - iproute2 is wherever the system keeps it
            capture_output=True,
            text=True,
            check=False,
            timeout=30.0,
        )
    except FileNotFoundError:
        raise LabError("`ip` (iproute2) is not installed") from None
    except subprocess.TimeoutExpired:
        raise LabError(f"`ip {' '.join(args)}` did not answer in 30 s") from None
    if done.returncode != 0:
        raise LabError(f"`ip {' '.join(args)}` failed: {done.stderr.strip()}")
    return done.stdout


def list_namespaces() -> list[str]:
    """Every named network namespace (``ip netns list``)."""
    # "NAME (id: N)" once the namespace has a peer id, else just "NAME"
    return [line.split()[0] for line in run_ip("netns", "list").splitlines() if line.strip()]


def lab_namespaces(name: str) -> list[str]:
    """The namespaces that exist now and belong to the lab called ``name``."""
    pattern = re.compile(rf"^{re.escape(name)}-(gcs|robots-[a-z]+)$")
    return [netns for netns in list_namespaces() if pattern.match(netns)]


def robot_host_suffix(index: int) -> str:
    """a, b, ..., z, aa, ab, ...: robot host ``index``'s part of its namespace's name."""
    letters = ""
    index += 1
    while index:
        index, rest = divmod(index - 1, 26)
        letters = chr(ord("a") + rest) + letters
    return letters


def open_tun(template: str) -> tuple[int, str]:
    """Create a TUN device (IPv4 packets as they are, no packet-info header) in this
    process's namespace; its fd and the name the kernel gave it (``%d`` in ``template`` is
    the first free number). Closing the fd deletes the device, wherever it was moved."""
    fd = os.open("/dev/net/tun", os.O_RDWR | os.O_CLOEXEC)
    try:
        request = struct.pack(f"{IFNAMSIZ}sH", template.encode(), IFF_TUN | IFF_NO_PI)
        answer = fcntl.ioctl(fd, TUNSETIFF, request)
    except OSError:
        os.close(fd)
        raise
    return fd, answer[:IFNAMSIZ].split(b"\0", 1)[0].decode()


def namespaces_supported() -> str | None:
    """None when this process can make a lab here, else why not (for a test to skip with).

    Makes and deletes a throwaway namespace and a TUN device moved into it, as a lab does.
    """
    if sys.platform != "linux":
        return f"network namespaces are Linux's (this is {sys.platform})"
    if os.geteuid() != 0:
        return "making network namespaces needs root"
    if shutil.which("ip") is None:
        return "`ip` (iproute2) is not installed"
    probe = f"swarm-netlab-probe-{os.getpid()}"
    try:
        run_ip("netns", "add", probe)
    except LabError as exc:
        return f"the kernel refused a network namespace: {exc}"
    try:
        return _tun_problem(probe)
    finally:
        _delete_namespace(probe)


def _tun_problem(netns: str) -> str | None:
    try:
        fd, tun = open_tun("nlprobe%d")
    except OSError as exc:
        return f"cannot create a TUN device (/dev/net/tun): {exc}"
    try:
        run_ip("link", "set", "dev", tun, "netns", netns)
    except LabError as exc:
        return f"cannot move a TUN device into a namespace: {exc}"
    finally:
        os.close(fd)
    return None


def _delete_namespace(netns: str) -> bool:
    """``ip netns del``; False when it was already gone."""
    try:
        run_ip("netns", "del", netns)
    except LabError:
        if Path("/run/netns", netns).exists():
            raise
        return False
    return True


# ---------------------------------------------------------------- lab.json
def load_lab(path: Path | str) -> LabSpec:
    """Read a lab's ``lab.json`` (or the state directory holding it)."""
    path = Path(path)
    if path.is_dir():
        path = path / SPEC_FILE
    try:
        text = path.read_text()
    except OSError as exc:
        raise LabError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return LabSpec.model_validate_json(text)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(part) for part in error['loc']) or '(top)'}: {error['msg']}"
            for error in exc.errors()
        )
        raise LabError(f"{path} is not a lab description: {problems}") from None


def save_lab(spec: LabSpec, path: Path) -> None:
    """Write ``lab.json`` atomically: a reader sees the old file or the new, never half."""
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_text(spec.model_dump_json(indent=2) + "\n")
    os.replace(temporary, path)


def default_state_dir(name: str) -> Path:
    return STATE_ROOT / name


# ---------------------------------------------------------------- up and down
def build_lab(
    name: str = "swarm",
    robot_hosts: int = 2,
    impairment: Impairment = DEFAULT_IMPAIRMENT,
    state_dir: Path | None = None,
    subnet: str = DEFAULT_SUBNET,
    *,
    ready_timeout_s: float = 30.0,
) -> LabSpec:
    """Make the namespaces, start the forwarder, wait until every link is up.

    On any failure, whatever was made is removed again and LabError says why (with the
    forwarder's last log lines when it was the forwarder that failed).
    """
    if not re.fullmatch(LAB_NAME, name):
        raise LabError(
            f"lab name {name!r}: letters, digits and '_', at most 32, starting with a "
            "letter or digit"
        )
    if robot_hosts < 1:
        raise LabError(f"robot hosts: {robot_hosts}; a lab needs at least one")
    try:
        network = IPv4Network(subnet)
    except ValueError as exc:
        raise LabError(f"subnet {subnet!r}: {exc}") from None
    # .0 is the network's and the last its broadcast: the hosts are .1, .2, ...
    if network.num_addresses - 2 < robot_hosts + 1:
        raise LabError(f"subnet {network} has no room for {robot_hosts + 1} hosts")
    addresses = [network.network_address + 1 + i for i in range(robot_hosts + 1)]
    state_dir = (state_dir or default_state_dir(name)).absolute()
    spec_path = state_dir / SPEC_FILE
    down = f"swarm netlab down --name {name}"
    if state_dir != default_state_dir(name).absolute():
        down = f"swarm netlab down --state-dir {state_dir}"
    existing = lab_namespaces(name)
    if existing:
        raise LabError(
            f"lab {name!r} already has namespaces ({', '.join(existing)}): run "
            f"`swarm netlab down --name {name}` first"
        )
    if spec_path.exists():
        raise LabError(f"{spec_path} already describes a lab: run `{down}` first")

    spec = LabSpec(
        name=name,
        subnet=network,
        ground_station=LabHost(netns=f"{name}-gcs", address=addresses[0]),
        robot_hosts=tuple(
            LabHost(netns=f"{name}-robots-{robot_host_suffix(i)}", address=addresses[i + 1])
            for i in range(robot_hosts)
        ),
        impairment=ImpairmentSpec.of(impairment),
        stats_file=str(state_dir / STATS_FILE),
    )
    try:
        state_dir.mkdir(parents=True, exist_ok=True)
        # Written first, so that even a lab that fails halfway can be found and removed.
        save_lab(spec, spec_path)
        for host in spec.hosts:
            run_ip("netns", "add", host.netns)
        spec = _start_forwarder(spec, spec_path, ready_timeout_s)
    except BaseException as exc:
        try:
            remove_lab(state_dir)
        except LabError as cleanup:
            exc.add_note(f"and removing the half-built lab failed: {cleanup}")
        if isinstance(exc, OSError):
            raise LabError(f"cannot make lab {name!r}: {exc}") from exc
        raise
    return spec


def _start_forwarder(spec: LabSpec, spec_path: Path, timeout_s: float) -> LabSpec:
    log_path = spec_path.with_name(LOG_FILE)
    # The forwarder runs this very sim_hil, installed or not.
    package_root = str(Path(__file__).resolve().parents[2])
    pythonpath = os.pathsep.join(filter(None, [package_root, os.environ.get("PYTHONPATH")]))
    with log_path.open("wb") as log:
        process = subprocess.Popen(  # noqa: S603 - this interpreter, our own module
            forwarder_argv(spec_path),
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            # Its own session: it outlives `swarm netlab up` and a Ctrl-C in that terminal.
            start_new_session=True,
            env={**os.environ, "PYTHONPATH": pythonpath},
        )
    _children[process.pid] = process
    spec = spec.model_copy(update={"forwarder_pid": process.pid})
    save_lab(spec, spec_path)  # before waiting: a failed start is removed by this PID
    deadline = time.monotonic() + timeout_s
    while not _log_has_ready_line(log_path):
        code = process.poll()
        if code is not None:
            raise LabError(
                f"the forwarder exited (code {code}) before its links were up; "
                f"its log ({log_path}):\n{_tail(log_path)}"
            )
        if time.monotonic() > deadline:
            raise LabError(
                f"the forwarder's links were not up after {timeout_s:g} s; "
                f"its log ({log_path}):\n{_tail(log_path)}"
            )
        time.sleep(0.02)
    return spec


def forwarder_argv(spec_path: Path) -> list[str]:
    """How the forwarder of the lab described by ``spec_path`` is started (and recognised)."""
    return [sys.executable, "-m", FORWARDER_MODULE, "forward", "--spec", str(spec_path)]


def remove_lab(lab: Path | str, *, timeout_s: float = 10.0) -> RemovedLab:
    """Take a lab down: its forwarder, its namespaces, its state directory's files.

    ``lab`` is its state directory (a Path) or its name (a str, state directory
    ``/run/swarm-netlab/<name>``). Idempotent: a lab half built, half removed or never made
    is removed as far as it exists, without error.
    """
    if isinstance(lab, Path):
        state_dir = lab.absolute()
        name: str | None = None
    else:
        if not re.fullmatch(LAB_NAME, lab):
            raise LabError(f"lab name {lab!r}: not a lab's name")
        state_dir, name = default_state_dir(lab), lab
    spec_path = state_dir / SPEC_FILE
    spec: LabSpec | None = None
    if spec_path.exists():
        spec = load_lab(spec_path)
        name = spec.name
    stopped: int | None = None
    if spec is not None and spec.forwarder_pid > 0:
        stopped = _stop_forwarder(spec.forwarder_pid, spec_path, timeout_s)
    wanted = {host.netns for host in spec.hosts} if spec is not None else set()
    if name is not None:
        wanted.update(lab_namespaces(name))
    removed = tuple(sorted(netns for netns in wanted if _delete_namespace(netns)))
    # Only the lab's own files: a state directory given by hand may hold other things.
    for path in [spec_path, state_dir / STATS_FILE, state_dir / LOG_FILE]:
        path.unlink(missing_ok=True)
    for leftover in (SPEC_FILE, STATS_FILE):  # of an atomic write that was interrupted
        for path in state_dir.glob(f".{leftover}.*.tmp") if state_dir.is_dir() else []:
            path.unlink(missing_ok=True)
    with contextlib.suppress(OSError):  # not empty, or never made
        state_dir.rmdir()
    return RemovedLab(namespaces=removed, forwarder_pid=stopped)


# ---------------------------------------------------------------- the forwarder's process
def is_forwarder(pid: int, spec_path: Path) -> bool:
    """Whether ``pid`` is (still) the forwarder of the lab at ``spec_path``: a recorded PID
    may have been reused by any other process since."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return False
    words = [word.decode(errors="replace") for word in argv]
    if FORWARDER_MODULE not in words or "forward" not in words or "--spec" not in words:
        return False
    given = words[words.index("--spec") + 1 : words.index("--spec") + 2]
    # Compared as files: `down` may name the state directory by another path than `up` did.
    return bool(given) and Path(given[0]).resolve() == spec_path.resolve()


def _exited(pid: int) -> bool:
    process = _children.get(pid)
    if process is not None:
        return process.poll() is not None
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[-1].split()[0] in ("Z", "X")  # dead, not yet reaped


def _stop_forwarder(pid: int, spec_path: Path, timeout_s: float) -> int | None:
    """SIGTERM, a grace period, SIGKILL; the PID when it was running, else None."""
    if not is_forwarder(pid, spec_path):
        _reap(pid)
        return None
    for sig, grace_s in ((signal.SIGTERM, timeout_s), (signal.SIGKILL, 5.0)):
        if not is_forwarder(pid, spec_path):  # checked again: never signal a reused PID
            break
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, sig)
        deadline = time.monotonic() + grace_s
        while not _exited(pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        if _exited(pid):
            break
    else:
        raise LabError(f"the forwarder (PID {pid}) did not exit after SIGKILL")
    _reap(pid)
    return pid


def _reap(pid: int) -> None:
    process = _children.pop(pid, None)
    if process is not None:
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=1.0)


def _log_has_ready_line(path: Path) -> bool:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return False
    return READY_LINE in text.splitlines()


def _tail(path: Path, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.splitlines()[-lines:]) or "(empty)"
