"""``swarm sweep --scheduler``: a real Dask scheduler and two workers on 127.0.0.1 run a
small sweep; its rows are those local workers give (the runs are deterministic)."""

from __future__ import annotations

import csv
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from waiting import scaled, wait_for

pytest.importorskip("distributed")
pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "configs" / "scenarios" / "sim1_left.yaml"
DASK = Path(sys.executable).parent / "dask"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def answers(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def stop(processes: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM each process by its PID, then SIGKILL what is left."""
    for process in processes:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGTERM)
    for process in processes:
        try:
            process.wait(timeout=scaled(10.0))
        except subprocess.TimeoutExpired:
            os.kill(process.pid, signal.SIGKILL)
            process.wait()


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """A scheduler and two single-threaded workers (no nanny: one PID each), all stopped
    by PID at teardown."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    logs = tmp_path / "dask-logs"
    logs.mkdir()
    processes: list[subprocess.Popen[bytes]] = []

    def start(name: str, *args: str) -> None:
        with (logs / f"{name}.log").open("wb") as log:
            processes.append(
                subprocess.Popen(
                    [str(DASK), *args], stdout=log, stderr=subprocess.STDOUT, cwd=tmp_path
                )
            )

    try:
        start(
            "scheduler", "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"
        )
        wait_for(
            lambda: answers(port) or processes[0].poll() is not None,
            60.0,
            "the Dask scheduler's port",
        )
        assert processes[0].poll() is None, (logs / "scheduler.log").read_text()
        for i in range(2):
            start(
                f"worker{i}",
                "worker",
                address,
                "--nthreads",
                "1",
                "--no-nanny",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
                "--name",
                f"w{i}",
                "--local-directory",
                str(tmp_path / f"w{i}"),
            )
        from distributed import Client

        with Client(address, timeout=scaled(30.0)) as client:
            wait_for(
                lambda: len(client.scheduler_info(n_workers=-1)["workers"]) == 2,
                90.0,
                "two Dask workers",
                last_seen=lambda: [p.poll() for p in processes],
            )
        yield address
    finally:
        stop(processes[1:])
        stop(processes[:1])


@pytest.mark.slow
def test_a_sweep_runs_on_a_dask_cluster(tmp_path: Path, dask_cluster: str) -> None:
    spec = tmp_path / "k1.yaml"
    spec.write_text(
        yaml.safe_dump(
            {
                "scenario": str(SIM1),
                "seeds": 2,
                "grid": {"controller.mission.k1": [0.5, 1.0]},
                "random": {"sensing.position_noise_m": {"low": 0.0, "high": 0.02}},
                "samples": 2,
                "set": {"run.duration_s": 2.0},
            }
        )
    )
    out = tmp_path / "out"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "onboard.cli",
            "sweep",
            str(spec),
            "--out",
            str(out),
            "--scheduler",
            dask_cluster,
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=scaled(180.0),
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert f"on Dask at {dask_cluster}" in done.stdout
    with (out / "results.csv").open(newline="") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 2 * 2 * 2
    assert len({row["run_id"] for row in rows}) == 8
    assert all(row["verdict"] and not row["error"] for row in rows)
    assert {row["controller.mission.k1"] for row in rows} == {"0.5", "1.0"}
    assert len({row["sensing.position_noise_m"] for row in rows}) == 2
    # The same run in this process gives the same metrics.
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import load_scenario

    row = rows[-1]
    scenario = load_scenario(
        SIM1,
        [
            "run.duration_s=2.0",
            "controller.mission.k1=1.0",
            f"sensing.position_noise_m={row['sensing.position_noise_m']}",
            f"seed={row['seed']}",
        ],
    )
    metrics = run_lockstep(scenario).metrics.to_json()
    assert row["final_center_distance"] == repr(metrics["final_center_distance"])


def test_an_unreachable_scheduler_is_refused(tmp_path: Path) -> None:
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({"scenario": str(SIM1), "seeds": 1}))
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "onboard.cli",
            "sweep",
            str(spec),
            "--out",
            str(tmp_path / "out"),
            "--scheduler",
            "not-an-address",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=False,
    )
    assert bad.returncode == 2
    assert "expected tcp://HOST:PORT" in bad.stderr
