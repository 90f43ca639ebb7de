"""The sweep spec: how it expands into runs, how a bad one is refused (naming the key path,
before anything runs), the Wilson interval the report uses, and the documented examples."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from onboard.config import ConfigError, apply_overrides, validate_document
from sim_hil.scenario import Scenario
from sim_hil.sweep.journal import Journal, columns
from sim_hil.sweep.report import wilson_interval
from sim_hil.sweep.run import RunOutcome
from sim_hil.sweep.runner import plan_sweep
from sim_hil.sweep.spec import SweepSpec, expand_runs, yaml_text

ROOT = Path(__file__).resolve().parents[2]
SIM1 = ROOT / "configs" / "scenarios" / "sim1_left.yaml"


def spec_file(tmp_path: Path, body: dict[str, object], name: str = "spec.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"scenario": str(SIM1), **body}))
    return path


def test_the_issue_example_expands_to_six_runs_in_grid_then_seed_order(tmp_path: Path) -> None:
    plan = plan_sweep(
        spec_file(tmp_path, {"seeds": 3, "grid": {"controller.mission.k1": [0.5, 1.0]}})
    )
    assert [r.run_id for r in plan.runs] == ["g0-s0", "g0-s1", "g0-s2", "g1-s0", "g1-s1", "g1-s2"]
    assert [dict(r.values) for r in plan.runs[2:4]] == [
        {"controller.mission.k1": 0.5},
        {"controller.mission.k1": 1.0},
    ]
    assert plan.runs[4].overrides({}) == ["controller.mission.k1=1.0", "seed=1"]


def test_each_run_is_the_scenario_with_its_overrides_as_swarm_sim_set(tmp_path: Path) -> None:
    plan = plan_sweep(
        spec_file(
            tmp_path,
            {
                "seeds": [4, 9],
                "grid": {"graph": [{"kind": "ring"}, {"kind": "knn", "k": 2}]},
                "set": {"run.duration_s": 1.5},
            },
        )
    )
    run = plan.runs[3]
    scenario = validate_document(
        Scenario, apply_overrides(plan.document, run.overrides(plan.spec.fixed)), "x"
    )
    assert (scenario.graph.kind, scenario.seed, scenario.run.duration_s) == ("knn", 9, 1.5)


def test_random_draws_are_seeded_in_range_and_shared_by_every_grid_point() -> None:
    spec = SweepSpec.model_validate(
        {
            "scenario": str(SIM1),
            "seeds": 2,
            "grid": {"controller.mission.k1": [0.5, 1.0]},
            "random": {"sensing.light_noise_relative": {"low": 0.01, "high": 0.2}},
            "samples": 3,
            "sampling_seed": 7,
        }
    )
    runs = expand_runs(spec)
    assert len(runs) == 2 * 3 * 2
    assert runs[2].run_id == "g0-r1-s0"
    drawn = [dict(r.values)["sensing.light_noise_relative"] for r in runs]
    assert all(0.01 <= v <= 0.2 for v in drawn)
    assert drawn[:6] == drawn[6:]  # the same draws at each grid point
    assert len(set(drawn)) == 3
    assert drawn == [dict(r.values)["sensing.light_noise_relative"] for r in expand_runs(spec)]
    other = spec.model_copy(update={"sampling_seed": 8})
    assert drawn != [dict(r.values)["sensing.light_noise_relative"] for r in expand_runs(other)]


@pytest.mark.parametrize(
    ("body", "named"),
    [
        ({"seeds": 2, "grid": {"controller.mision.k1": [1.0]}}, "controller.mision"),
        ({"seeds": 2, "grid": {"controller.mission.k1": [1.0, -1.0]}}, "controller.mission.k1"),
        (
            {"seeds": 2, "random": {"controller.mission.k9": {"low": 1, "high": 2}}, "samples": 2},
            "controller.mission.k9",
        ),
        ({"seeds": 2, "grid": {"controller.mission.k1": 1.0}}, "grid: controller.mission.k1"),
        ({"seeds": 2, "grid": {"seed": [1, 2]}}, "grid.seed"),
        ({"seeds": 0}, "seeds"),
        ({"seeds": [1, 1]}, "seeds"),
        (
            {
                "seeds": 2,
                "random": {"sensing.light_noise_relative": {"low": 0.1, "high": 0.0}},
                "samples": 2,
            },
            "random.sensing.light_noise_relative",
        ),
        (
            {"seeds": 2, "random": {"sensing.light_noise_relative": {"low": 0.0, "high": 0.1}}},
            "samples",
        ),
        (
            {
                "seeds": 2,
                "grid": {"controller.mission": [{"k1": 1.0}]},
                "set": {"controller.mission.k1": 2.0},
            },
            "controller.mission and controller.mission.k1",
        ),
        ({"seeds": 2, "grid": {"controller..k1": [1.0]}}, "grid.controller..k1"),
        ({"seeds": 2, "grdi": {}}, "grdi"),
    ],
)
def test_a_bad_spec_is_refused_naming_the_key_path(
    tmp_path: Path, body: dict[str, object], named: str
) -> None:
    with pytest.raises(ConfigError) as caught:
        plan_sweep(spec_file(tmp_path, body))
    assert any(named in problem for problem in caught.value.problems), caught.value.problems


def test_a_missing_scenario_is_named(tmp_path: Path) -> None:
    path = tmp_path / "spec.yaml"
    path.write_text("scenario: nowhere/none.yaml\nseeds: 1\n")
    with pytest.raises(ConfigError) as caught:
        plan_sweep(path)
    assert caught.value.problems[0].startswith("scenario: cannot read")


@pytest.mark.parametrize(
    ("successes", "runs", "low", "high"),
    [
        # by hand: centre (p + z²/2n)/(1 + z²/n), half z/(1 + z²/n)·sqrt(p(1−p)/n + z²/4n²)
        (0, 3, 0.0, 0.5615),
        (3, 3, 0.4385, 1.0),
        (5, 10, 0.2366, 0.7634),
        (1, 20, 0.0089, 0.2361),
    ],
)
def test_wilson_interval_matches_worked_values(
    successes: int, runs: int, low: float, high: float
) -> None:
    assert wilson_interval(successes, runs) == pytest.approx((low, high), abs=1e-4)


@pytest.mark.parametrize("runs", range(1, 41))
def test_wilson_interval_holds_the_rate_at_none_and_all(runs: int) -> None:
    # 0/7 and 10/10 came out 1e-17 beyond the rate, which made the report's error bars
    # negative and matplotlib refuse the figure of a finished sweep.
    for successes in (0, runs):
        low, high = wilson_interval(successes, runs)
        assert low <= successes / runs <= high


def test_wilson_interval_refuses_impossible_counts() -> None:
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(4, 3)


@pytest.mark.parametrize(
    "value", [0.5, 1e-5, 3, "ring", None, True, [1.0, 2.0], {"kind": "knn", "k": 2}, "1.0"]
)
def test_values_reach_the_scenario_as_they_were_written(value: object) -> None:
    assert yaml.safe_load(yaml_text(value)) == value


def test_a_row_half_written_by_a_kill_is_cut_and_its_run_runs_again(tmp_path: Path) -> None:
    spec = SweepSpec.model_validate({"scenario": str(SIM1), "seeds": 3})
    runs = expand_runs(spec)
    digest = {"spec_sha256": "a", "scenario_sha256": "b"}
    metrics = {"success": True, "time_to_goal_s": 1.0}
    with Journal(tmp_path, spec, digest, runs) as journal:
        assert journal.open() == set()
        journal.append(RunOutcome(runs[0], metrics, None, 0.1, 0.1))
    with (tmp_path / "results.csv").open("a") as stream:
        stream.write("g0-s1,0,1,Tru")  # the kill came mid-row
    with Journal(tmp_path, spec, digest, runs) as journal:
        assert journal.open() == {"g0-s0"}
        journal.append(RunOutcome(runs[1], metrics, None, 0.1, 0.1))
        rows = journal.finish()
    assert [row["run_id"] for row in rows] == ["g0-s0", "g0-s1"]
    assert list(rows[0]) == columns(spec)


def documented_specs() -> list[str]:
    text = (ROOT / "docs" / "sweeps.md").read_text()
    blocks = re.findall(r"```yaml\n(.*?)```", text, flags=re.DOTALL)
    return [b for b in blocks if b.lstrip().startswith("scenario:")]


def test_the_documented_specs_are_valid_sweeps(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)  # their scenario paths are relative to the repository
    specs = documented_specs()
    assert len(specs) >= 2
    for i, block in enumerate(specs):
        path = tmp_path / f"doc{i}.yaml"
        path.write_text(block)
        assert plan_sweep(path).runs
