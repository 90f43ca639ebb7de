"""The default mission across machines: `swarm sitl --netlab` on a lab of three hosts.

`swarm netlab up` makes three network namespaces on this machine (the ground station's and
two robot hosts), joined by a network that delays every packet 50 ms ± 10 ms and drops 5 %
of them (sim_hil/netlab, docs/netlab.md). The run puts the runner, its Zenoh router and the
ground station on the first, r1 and r2 (each agent beside its SITL vehicle) on the second, r3
and r4 on the third: every pose, telemetry message and the go cross the impaired network,
through the router, as on robots that reach a ground station's router over Wi-Fi. The
mission must still succeed, every process must have run in its own host's namespace, and the
lab's counters must show that packets really were delayed and dropped on the way.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest
import yaml
from waiting import scaled

from sim_hil.netlab.lab import LabSpec, build_lab, namespaces_supported, remove_lab

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[tuple[LabSpec, Path]]:
    reason = namespaces_supported()
    if reason is not None:
        pytest.skip(f"no network namespaces here: {reason}")
    state = tmp_path / "lab"
    spec = build_lab(f"s{os.getpid() % 100000}", robot_hosts=2, state_dir=state)
    try:
        yield spec, state
    finally:
        remove_lab(state)


def netns_identity(path: str) -> tuple[int, int]:
    info = os.stat(path)
    return info.st_dev, info.st_ino


def host_of(pid: int, hosts: dict[tuple[int, int], str]) -> str | None:
    """The lab host whose namespace process ``pid`` runs in (None: another, or gone)."""
    with contextlib.suppress(OSError):
        return hosts.get(netns_identity(f"/proc/{pid}/ns/net"))
    return None


def test_the_default_mission_succeeds_across_three_hosts_over_a_lossy_network(
    lab: tuple[LabSpec, Path], tmp_path: Path
) -> None:
    spec, state = lab
    hosts = {
        netns_identity(f"/run/netns/{h.netns}"): h.netns
        for h in (spec.ground_station, *spec.robot_hosts)
    }
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "onboard.cli", "sitl", "--headless", "--netlab", str(state)]
    runner = subprocess.Popen(
        [*argv, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    placed: dict[str, str] = {}  # process name -> the host it was seen on
    seen: dict[int, psutil.Process] = {}
    try:
        deadline = time.monotonic() + scaled(400.0)
        while runner.poll() is None:
            assert time.monotonic() < deadline, "swarm sitl --netlab did not finish"
            with contextlib.suppress(psutil.NoSuchProcess):
                # Last seen: it starts here, then enters the ground station's namespace.
                placed["runner"] = host_of(runner.pid, hosts) or placed.get("runner", "?")
                for child in psutil.Process(runner.pid).children(recursive=True):
                    seen[child.pid] = child
                    with contextlib.suppress(psutil.Error):
                        words = " ".join(child.cmdline())
                        name = next(
                            (
                                n
                                for n in ("r1.yaml", "r2.yaml", "r3.yaml", "r4.yaml", " gcs ")
                                if n in words
                            ),
                            None,
                        )
                        if name is not None and "ip netns exec" not in words:
                            placed.setdefault(name.strip(), host_of(child.pid, hosts) or "?")
            time.sleep(0.2)
        _, err = runner.communicate(timeout=scaled(60.0))
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait()
        for child in seen.values():  # the run's own processes, by identity, if any is left
            with contextlib.suppress(psutil.Error):
                if child.is_running():
                    child.kill()
    assert runner.returncode == 0, err
    assert json.loads((out / "metrics.json").read_text())["success"] is True
    gcs_ns, (robots_a, robots_b) = spec.ground_station.netns, [h.netns for h in spec.robot_hosts]
    assert placed == {
        "runner": gcs_ns,
        "gcs": gcs_ns,
        "r1.yaml": robots_a,
        "r2.yaml": robots_a,
        "r3.yaml": robots_b,
        "r4.yaml": robots_b,
    }, placed
    # Each robot host ran its own vehicles, beside its agents.
    assert "SITL-READY system_id=1" in (out / "logs" / f"vehicles-{robots_a}.log").read_text()
    assert "SITL-READY system_id=3" in (out / "logs" / f"vehicles-{robots_b}.log").read_text()
    # Everyone reached the router at the ground station's address, with mutual TLS.
    agent = yaml.safe_load((out / "configs" / "r3.yaml").read_text())
    address = str(spec.ground_station.address)
    (endpoint,) = agent["zenoh"]["session"]["connect"]
    assert endpoint.startswith(f"tls/{address}:"), endpoint
    assert agent["zenoh"]["security"]["kind"] == "mtls"
    assert f"on {gcs_ns} ({address})" in err
    # The impaired network carried the run: packets between every robot host and the
    # ground station were dropped on the way, in both directions, and many more delivered.
    stats = json.loads(Path(spec.stats_file).read_text())
    for robots in (robots_a, robots_b):
        for source, target in ((robots, gcs_ns), (gcs_ns, robots)):
            link = stats["directions"][f"{source}->{target}"]
            assert link["dropped"] > 0, (source, target, link)
            assert link["delivered"] > 20 * link["dropped"] / 2, (source, target, link)
