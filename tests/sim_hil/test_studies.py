"""The shipped studies (configs/studies/, docs/studies/README.md): every spec is a valid sweep
of its scenario, says how to run it into logs/studies/<its name>, and every start it draws can
be placed, so none rots while the scenarios change."""

from __future__ import annotations

from pathlib import Path

import pytest

from onboard.config import apply_overrides, validate_document
from sim_hil.lockstep import LockstepSimulation
from sim_hil.scenario import Scenario
from sim_hil.sweep.runner import plan_sweep

ROOT = Path(__file__).resolve().parents[2]
STUDIES = sorted((ROOT / "configs" / "studies").glob("*.yaml"))


def test_there_are_studies() -> None:
    assert len(STUDIES) >= 5


@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_a_study_is_a_valid_sweep_named_after_its_file_with_its_command(
    path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)  # scenario paths are relative to the repository, as documented
    plan = plan_sweep(path.relative_to(ROOT))  # validates every run against the scenario
    assert plan.title == path.stem
    command = f"swarm sweep configs/studies/{path.name} --out logs/studies/{path.stem}"
    assert command in path.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("path", STUDIES, ids=lambda p: p.stem)
def test_every_start_a_study_draws_can_be_placed(
    path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(ROOT)
    plan = plan_sweep(path.relative_to(ROOT))
    starts: dict[tuple[str, ...], list[str]] = {}
    for run in plan.runs:  # the start depends on the swarm keys and the seed only
        overrides = run.overrides(plan.spec.fixed)
        key = tuple(o for o in overrides if o.startswith(("swarm", "seed=")))
        starts.setdefault(key, overrides)
    for overrides in starts.values():
        scenario = validate_document(Scenario, apply_overrides(plan.document, overrides), "run")
        LockstepSimulation(scenario)  # raises where a random placement is impossible
