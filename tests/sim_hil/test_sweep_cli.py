"""``swarm sweep`` end to end on local workers: the issue's 2 x 3 example, its outputs, the
exit codes, and a bad spec or a foreign --out refused before anything runs."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from waiting import scaled

pytestmark = pytest.mark.timeout(180)
ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "configs" / "scenarios" / "sim1_left.yaml"


def sweep(*args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "onboard.cli", "sweep", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=scaled(150.0),
        check=False,
        cwd=ROOT,
    )


def write_spec(path: Path, body: dict[str, object]) -> Path:
    path.write_text(yaml.safe_dump({"scenario": str(SIM1), **body}))
    return path


def rows(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open(newline="") as stream:
        return list(csv.DictReader(stream))


@pytest.mark.slow
def test_the_2x3_example_gives_six_rows_a_report_and_exit_0(tmp_path: Path) -> None:
    spec = write_spec(
        tmp_path / "k1.yaml", {"seeds": 3, "grid": {"controller.mission.k1": [0.5, 1.0]}}
    )
    out = tmp_path / "out"
    done = sweep(spec, "--out", out, "--workers", "2", "--set", "run.duration_s=4.0")
    assert done.returncode == 0, done.stderr
    table = rows(out)
    assert len(table) == 6
    assert [r["run_id"] for r in table] == ["g0-s0", "g0-s1", "g0-s2", "g1-s0", "g1-s1", "g1-s2"]
    assert [r["controller.mission.k1"] for r in table] == ["0.5"] * 3 + ["1.0"] * 3
    assert [r["seed"] for r in table] == ["0", "1", "2"] * 2
    assert {r["success"] for r in table} <= {"True", "False"}
    assert all(r["steps"] and r["verdict"] and not r["error"] for r in table)
    # metrics.json's fields, each a column, in metrics.json's order
    from sim_hil.lockstep import run_lockstep
    from sim_hil.scenario import load_scenario

    reference = run_lockstep(
        load_scenario(SIM1, ["run.duration_s=4.0", "controller.mission.k1=1.0", "seed=2"])
    ).metrics.to_json()
    header = list(table[0])
    assert header[header.index("success") : header.index("success") + len(reference)] == list(
        reference
    )
    assert table[5]["time_to_goal_s"] == repr(reference["time_to_goal_s"])
    assert table[5]["final_center_distance"] == repr(reference["final_center_distance"])
    report = (out / "report.md").read_text()
    assert "Wilson" in report
    assert "controller.mission.k1=0.5" in report
    for figure in ("success_rate.png", "time_to_goal.png"):
        assert (out / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"({figure})" in report
    assert "6 runs (6 now, 0 resumed)" in done.stdout
    # Not a terminal: no progress bar, only the summary line.
    assert done.stderr.strip() == "" or "compiling" in done.stderr


@pytest.mark.slow
def test_a_finished_sweep_run_again_runs_nothing(tmp_path: Path) -> None:
    spec = write_spec(tmp_path / "s.yaml", {"seeds": 2, "set": {"run.duration_s": 1.0}})
    out = tmp_path / "out"
    assert sweep(spec, "--out", out, "--workers", "1").returncode == 0
    first = (out / "results.csv").read_text()
    again = sweep(spec, "--out", out, "--workers", "1")
    assert again.returncode == 0, again.stderr
    assert "(0 now, 2 resumed)" in again.stdout
    assert (out / "results.csv").read_text() == first


@pytest.mark.parametrize(
    ("body", "named"),
    [
        ({"seeds": 2, "grid": {"controller.mission.k1": [1.0, 0.0]}}, "controller.mission.k1"),
        ({"seeds": 2, "grid": {"controler.mission.k1": [1.0]}}, "controler"),
    ],
)
def test_a_bad_spec_exits_2_naming_the_path_and_runs_nothing(
    tmp_path: Path, body: dict[str, object], named: str
) -> None:
    out = tmp_path / "out"
    done = sweep(write_spec(tmp_path / "bad.yaml", body), "--out", out)
    assert done.returncode == 2
    assert "error: bad sweep" in done.stderr
    assert named in done.stderr
    assert not out.exists()


@pytest.mark.slow
def test_an_out_holding_another_sweep_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "out"
    first = write_spec(tmp_path / "a.yaml", {"seeds": 1, "set": {"run.duration_s": 1.0}})
    assert sweep(first, "--out", out, "--workers", "1").returncode == 0
    before = (out / "results.csv").read_text()
    other = write_spec(tmp_path / "b.yaml", {"seeds": 2, "set": {"run.duration_s": 1.0}})
    done = sweep(other, "--out", out, "--workers", "1")
    assert done.returncode == 2
    assert "different sweep spec" in done.stderr
    changed_scenario = sweep(first, "--out", out, "--workers", "1", "--set", "seed=3")
    assert changed_scenario.returncode == 2
    assert "different base scenario" in changed_scenario.stderr
    assert (out / "results.csv").read_text() == before
    assert json.loads((out / "sweep.json").read_text())["runs"] == 1


@pytest.mark.slow
def test_a_run_that_cannot_run_is_a_row_with_its_error_and_exit_1(tmp_path: Path) -> None:
    # Eight agents 1 m apart in a disc of radius 0.5 m: the random placement cannot succeed.
    spec = write_spec(
        tmp_path / "tight.yaml",
        {
            "seeds": 1,
            "set": {
                "run.duration_s": 1.0,
                "swarm.positions_m": None,
                "swarm.random": {"count": 8, "radius_m": 0.5, "min_separation_m": 1.0},
            },
        },
    )
    out = tmp_path / "out"
    done = sweep(spec, "--out", out, "--workers", "1")
    assert done.returncode == 1, done.stderr
    (row,) = rows(out)
    assert "could not place 8 agents" in row["error"]
    assert row["success"] == ""
    assert "1 could not run" in done.stdout
