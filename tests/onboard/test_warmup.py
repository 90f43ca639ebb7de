"""swarm warmup: a cold numba cache is compiled once and said; a warm one is not (issue 12)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from onboard.warmup import ONBOARD_UNITS, cache_state, registered


def warmup(cache: Path, *args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    return subprocess.run(
        [sys.executable, "-m", "onboard.cli", "warmup", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


@pytest.mark.slow
def test_a_cold_cache_is_compiled_and_said_then_found_warm(tmp_path: Path) -> None:
    first = warmup(tmp_path)
    assert first.returncode == 0, first.stderr
    for title in (
        "the strategy's core",
        "the safety filter",
        "the simulator",
        "the simulator's threaded loops (swarms of hundreds)",  # on demand: named by warmup
    ):
        assert f"compiling {title} (numba; first run only" in first.stdout
    assert any(tmp_path.rglob("*.nbi"))  # the cache went where it was asked to
    # Every compiled function was exercised: the next start finds nothing cold.
    second = warmup(tmp_path)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stdout.replace("without compiling", ""), second.stdout
    assert "4 units ready (0 compiled now)" in second.stdout


def test_a_plain_warm_up_leaves_the_units_compiled_on_demand(monkeypatch: pytest.MonkeyPatch):
    """The threaded simulator's ~15 s of compiling is for large swarms: swarm sitl's and a
    small swarm's first run (a plain warm_up) skip it; naming it, as swarm warmup and a large
    swarm's swarm sim do, compiles it."""
    import onboard.warmup as warmup_module
    from onboard.warmup import CompiledCode, warm_up

    ran: list[str] = []
    units = {
        "always": CompiledCode("always", ("onboard.arena",), lambda: ran.append("always")),
        "large": CompiledCode(
            "large", ("onboard.arena",), lambda: ran.append("large"), on_demand=True
        ),
    }
    monkeypatch.setattr(
        warmup_module,
        "registered",
        lambda names=None: {k: u for k, u in units.items() if names is None or k in names},
    )
    assert [r.name for r in warm_up(report=lambda _line: None)] == ["always"]
    assert [r.name for r in warm_up(["always", "large"], report=lambda _line: None)] == [
        "always",
        "large",
    ]
    assert ran == ["always", "always", "large"]


def test_every_package_registers_its_compiled_code() -> None:
    units = registered()
    assert set(units) >= {"core", "safety", "simulator", "threaded"}
    assert units["threaded"].on_demand
    assert not units["simulator"].on_demand
    assert set(ONBOARD_UNITS) <= set(units)
    for unit in units.values():
        # Each unit names modules that hold cached compiled code: the state can be read.
        assert cache_state(unit.modules) in ("warm", "cold"), unit.title


def test_an_unknown_unit_is_a_usage_error() -> None:
    from onboard.warmup_cli import warmup_command

    result = CliRunner().invoke(warmup_command, ["--only", "nope"])
    assert result.exit_code == 2
    assert "unknown unit(s) nope" in result.output


@pytest.mark.parametrize("module", ["onboard.safety.compiled"])
def test_cache_state_reads_the_modules_numba_index(module: str) -> None:
    assert cache_state([module]) in ("warm", "cold")
    assert cache_state(["onboard.arena"]) == "unknown"  # nothing compiled there
