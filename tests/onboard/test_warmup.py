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
    for title in ("the strategy's core", "the safety filter", "the simulator"):
        assert f"compiling {title} (numba; first run only" in first.stdout
    assert any(tmp_path.rglob("*.nbi"))  # the cache went where it was asked to
    # Every compiled function was exercised: the next start finds nothing cold.
    second = warmup(tmp_path)
    assert second.returncode == 0, second.stderr
    assert "compiling" not in second.stdout.replace("without compiling", ""), second.stdout
    assert "3 units ready (0 compiled now)" in second.stdout


def test_every_package_registers_its_compiled_code() -> None:
    units = registered()
    assert set(units) >= {"core", "safety", "simulator"}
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
