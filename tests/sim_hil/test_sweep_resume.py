"""A sweep killed with SIGKILL resumes where it stopped: no finished run runs again, none is
missing, and its worker processes do not outlive it."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
import yaml
from waiting import scaled, wait_for

pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "configs" / "scenarios" / "sim1_left.yaml"
RUNS = 2 * 40


def finished_rows(results: Path) -> list[list[str]]:
    """The complete rows (ending in a newline) of a results.csv being written."""
    if not results.exists():
        return []
    text = results.read_text()
    complete = text[: text.rfind("\n") + 1]
    return list(csv.reader(complete.splitlines()))[1:]


@pytest.mark.slow
def test_a_killed_sweep_resumes_without_repeating_or_missing_a_run(tmp_path: Path) -> None:
    spec = tmp_path / "long.yaml"
    spec.write_text(
        yaml.safe_dump(
            {
                "scenario": str(SIM1),
                "seeds": 40,
                "grid": {"controller.mission.k1": [0.5, 1.0]},
                "set": {"run.duration_s": 4.0},
            }
        )
    )
    out = tmp_path / "out"
    results = out / "results.csv"
    command = [
        sys.executable,
        "-m",
        "onboard.cli",
        "sweep",
        str(spec),
        "--out",
        str(out),
        "--workers",
        "2",
    ]
    sweep = subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    workers: list[psutil.Process] = []
    try:
        wait_for(
            lambda: len(finished_rows(results)) >= 4,
            120.0,
            "4 finished rows",
            last_seen=lambda: (sweep.poll(), len(finished_rows(results))),
        )
        workers = psutil.Process(sweep.pid).children(recursive=True)
        os.kill(sweep.pid, signal.SIGKILL)
        sweep.wait(timeout=scaled(10.0))
    finally:
        if sweep.poll() is None:
            os.kill(sweep.pid, signal.SIGKILL)
            sweep.wait()
        if sweep.stdout is not None:
            sweep.stdout.close()
        if sweep.stderr is not None:
            sweep.stderr.close()
    before = {row[0]: row for row in finished_rows(results)}
    assert 4 <= len(before) < RUNS, "the sweep ended before the kill: make it longer"
    assert workers, "the sweep had no worker processes"

    def alive() -> list[int]:
        return [w.pid for w in workers if w.is_running() and w.status() != psutil.STATUS_ZOMBIE]

    try:
        wait_for(lambda: not alive(), 30.0, "the killed sweep's workers to exit", last_seen=alive)
    finally:
        for pid in alive():
            os.kill(pid, signal.SIGKILL)

    again = subprocess.run(
        command, cwd=ROOT, capture_output=True, text=True, timeout=scaled(200.0), check=False
    )
    assert again.returncode == 0, again.stderr
    with results.open(newline="") as stream:
        after = list(csv.DictReader(stream))
    ids = [row["run_id"] for row in after]
    assert len(ids) == len(set(ids)) == RUNS
    assert set(ids) == {f"g{g}-s{s}" for g in (0, 1) for s in range(40)}
    assert f"({RUNS - len(before)} now, {len(before)} resumed)" in again.stdout
    # The rows finished before the kill are kept as they were: their runs did not run again
    # (sim_s, each run's own wall time, would differ).
    header = list(after[0])
    for row in after:
        if row["run_id"] in before:
            assert list(row.values()) == before[row["run_id"]], row["run_id"]
    assert header[:4] == ["run_id", "point", "seed", "controller.mission.k1"]
