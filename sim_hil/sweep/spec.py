"""A sweep spec: one base scenario, the key paths to vary, and the seeds of every point.

    name: k1_sim1                        # optional: the report's title (default: file stem)
    scenario: configs/scenarios/sim1_left.yaml   # relative to the current directory
    seeds: 3                             # seeds 0..2 for every point (or a list: [4, 7, 9])
    grid:                                # every combination of these values
      controller.mission.k1: [0.5, 1.0]
    random:                              # uniform draws, the same K for every grid point
      sensing.light_noise_relative: {low: 0.0, high: 0.1}
    samples: 4                           # K, required with random:
    sampling_seed: 0                     # seeds the draws of random: (not the runs' seeds)
    set:                                 # fixed for every run, as `swarm sim --set`
      run.duration_s: 5.0

A key path is exactly what ``swarm sim --set KEY.PATH=VALUE`` takes: each run is the base
scenario with its grid values, its random draws and ``seed=<seed>`` applied as ``--set``
overrides by the same code (onboard.config.apply_overrides), so every row of a sweep can be
rerun alone with ``swarm sim`` and the overrides `SweepRun.overrides` lists. Runs are
ordered grid point by grid point (the grid's keys varying as in ``itertools.product``, the
last fastest), then sample, then seed.

``check_against_scenario`` validates every grid point and random draw against the scenario's
schema before anything runs, naming the key path, its value and what the schema says.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pydantic import Field, field_validator, model_validator

from onboard.config import (
    ConfigError,
    StrictModel,
    apply_overrides,
    load_yaml_mapping,
    validate_document,
)

KEY_PATH = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*")
SEED_KEY = "seed"  # the scenario's key each run's seed is written to
SPEC_FORMAT = "swarm-sweep/1"  # part of the spec hash: a change of expansion changes it


class UniformRange(StrictModel):
    """A key drawn uniformly in [low, high] for each sample."""

    low: float
    high: float

    @model_validator(mode="after")
    def _ordered(self) -> UniformRange:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError("low and high must be finite numbers")
        if self.low > self.high:
            raise ValueError(f"low {self.low} is above high {self.high}")
        return self


class SweepSpec(StrictModel):
    name: str | None = Field(None, min_length=1, description="the report's title")
    scenario: Path = Field(
        description="the base scenario YAML (relative: to the current "
        "directory, as swarm sim's argument)"
    )
    seeds: int | tuple[int, ...] = Field(
        description="N: seeds 0..N-1 for every point; or the list of seeds"
    )
    grid: dict[str, tuple[Any, ...]] = Field(
        default_factory=dict, description="key path -> the values it takes"
    )
    random: dict[str, UniformRange] = Field(
        default_factory=dict, description="key path -> a uniform range, drawn samples times"
    )
    samples: int | None = Field(None, ge=1, description="draws of random: (required with it)")
    sampling_seed: int = Field(0, ge=0, description="seeds the draws of random:")
    fixed: dict[str, Any] = Field(
        default_factory=dict, alias="set", description="key path -> value for every run"
    )

    @field_validator("grid", mode="before")
    @classmethod
    def _lists(cls, grid: Any) -> Any:
        if isinstance(grid, dict):
            for key, values in grid.items():
                if not isinstance(values, list | tuple):
                    raise ValueError(
                        f"{key}: give the list of values it takes, e.g. [{yaml_text(values)}]"
                    )
        return grid

    @model_validator(mode="after")
    def _consistent(self) -> SweepSpec:
        problems = [*self._seed_problems(), *self._key_problems()]
        for key, values in self.grid.items():
            if not values:
                problems.append(f"grid.{key}: give at least one value")
        if self.random and self.samples is None:
            problems.append("samples: required with random: (how many draws)")
        if self.samples is not None and not self.random:
            problems.append("samples: only means something with random:")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def _seed_problems(self) -> list[str]:
        if isinstance(self.seeds, int):
            return [] if self.seeds >= 1 else [f"seeds: {self.seeds}: give at least one seed"]
        if not self.seeds:
            return ["seeds: the list is empty"]
        if any(s < 0 for s in self.seeds) or len(set(self.seeds)) != len(self.seeds):
            return [f"seeds: {list(self.seeds)}: seeds must be distinct and >= 0"]
        return []

    def _key_problems(self) -> list[str]:
        problems = []
        sections = (
            ("grid", list(self.grid)),
            ("random", list(self.random)),
            ("set", list(self.fixed)),
        )
        for section, names in sections:
            for key in names:
                if not KEY_PATH.fullmatch(key):
                    problems.append(
                        f"{section}.{key}: not a key path (names joined by dots, "
                        "as swarm sim --set takes)"
                    )
                elif key == SEED_KEY:
                    problems.append(f"{section}.{key}: each run's seed comes from seeds:")
        every = [key for _, names in sections for key in names]
        for a, b in itertools.combinations(every, 2):
            if a == b or a.startswith(b + ".") or b.startswith(a + "."):
                problems.append(
                    f"{a} and {b}: the same key, or one inside the other; give "
                    "each key path in one section only"
                )
        return problems

    @property
    def seed_list(self) -> tuple[int, ...]:
        return tuple(range(self.seeds)) if isinstance(self.seeds, int) else self.seeds

    @property
    def varied_keys(self) -> tuple[str, ...]:
        """The results' parameter columns: the grid's keys, then the random ones."""
        return (*self.grid, *self.random)


@dataclass(frozen=True)
class SweepRun:
    """One lockstep run: a grid point, a random sample (or none) and a seed."""

    run_id: str
    point: int
    sample: int | None
    seed: int
    values: tuple[tuple[str, Any], ...]  # (key path, value) of every varied key

    def overrides(self, fixed: dict[str, Any]) -> list[str]:
        """The ``--set`` overrides that make this run from the base scenario."""
        items = [*fixed.items(), *self.values, (SEED_KEY, self.seed)]
        return [f"{key}={yaml_text(value)}" for key, value in items]


def yaml_text(value: Any) -> str:
    """``value`` as YAML text that reads back as the same value (``--set`` parses YAML)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=2**31)
    text = text.removesuffix("\n...\n").rstrip("\n")
    if yaml.safe_load(text) != value:
        raise ValueError(f"{value!r} does not survive YAML")
    return text


def load_spec(path: Path) -> SweepSpec:
    """Read and validate a spec file; ConfigError names each bad key."""
    return validate_document(SweepSpec, load_yaml_mapping(path), str(path))


def expand_runs(spec: SweepSpec) -> list[SweepRun]:
    """Every run of the spec, in its fixed order (grid point, sample, seed)."""
    import numpy as np

    draws: list[tuple[tuple[str, Any], ...]] = [()]
    if spec.random:
        assert spec.samples is not None
        rng = np.random.default_rng(spec.sampling_seed)
        draws = [
            tuple((key, float(rng.uniform(r.low, r.high))) for key, r in spec.random.items())
            for _ in range(spec.samples)
        ]
    grid_points = itertools.product(*spec.grid.values())
    runs: list[SweepRun] = []
    for point, combination in enumerate(grid_points):
        grid_values = tuple(zip(spec.grid, combination, strict=True))
        for sample, drawn in enumerate(draws):
            for seed in spec.seed_list:
                sampled = sample if spec.random else None
                tag = f"g{point}" + ("" if sampled is None else f"-r{sample}") + f"-s{seed}"
                runs.append(SweepRun(tag, point, sampled, seed, grid_values + drawn))
    return runs


def base_document(spec: SweepSpec, extra_overrides: list[str] | None = None) -> dict[str, Any]:
    """The base scenario as loaded, with the CLI's ``--set`` overrides (not yet validated)."""
    try:
        document = load_yaml_mapping(spec.scenario)
    except ConfigError as exc:
        raise ConfigError(exc.source, [f"scenario: {p}" for p in exc.problems]) from exc
    return apply_overrides(document, extra_overrides) if extra_overrides else document


def check_against_scenario(spec: SweepSpec, document: dict[str, Any], runs: list[SweepRun]) -> None:
    """Validate each distinct point (grid values and draws) and each seed against the
    scenario schema; ConfigError lists the problems, each naming the run's key paths."""
    from sim_hil.scenario import Scenario

    problems: list[str] = []
    seen: set[str] = set()
    checked: set[tuple[int, int | None]] = set()
    seeds_checked: set[int] = set()
    for run in runs:
        key = (run.point, run.sample)
        if key in checked and run.seed in seeds_checked:
            continue
        checked.add(key)
        seeds_checked.add(run.seed)
        try:
            validate_document(
                Scenario, apply_overrides(document, run.overrides(spec.fixed)), str(spec.scenario)
            )
        except ConfigError as exc:
            where = ", ".join(f"{k}={yaml_text(v)}" for k, v in run.values) or "the base"
            # A key the scenario lacks fails every run alike: say each problem once.
            fresh = [p for p in exc.problems if p not in seen]
            seen.update(fresh)
            problems.extend(f"{where} (run {run.run_id}): {p}" for p in fresh)
        if len(problems) >= 20:  # a bad key fails every point: the first ones say it
            problems.append("... (further points not checked)")
            break
    if problems:
        raise ConfigError(str(spec.scenario), problems)


def spec_digest(spec: SweepSpec, document: dict[str, Any]) -> dict[str, str]:
    """Hashes that tell whether an output folder holds this sweep's results: of the spec
    (what runs) and of the scenario document with the CLI's overrides (what each run is)."""
    spec_json = spec.model_dump(mode="json", by_alias=True, exclude={"scenario", "name"})
    return {
        "spec_sha256": _sha256({"format": SPEC_FORMAT, "spec": spec_json}),
        "scenario_sha256": _sha256(document),
    }


def _sha256(value: Any) -> str:
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()
