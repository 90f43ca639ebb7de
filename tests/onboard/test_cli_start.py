"""`swarm --help` and every `swarm X --help` answer without the heavy libraries.

Not a timing test (the machine may be busy): it asserts which modules a fresh interpreter
has loaded after the help, which is what made `swarm --help` take 5 s (numba compiling or
loading the core, scipy through filterpy, matplotlib, rerun, zenoh). benchmarks/cli_start.py
prints the times.
"""

from __future__ import annotations

import json
import subprocess
import sys

import click
import pytest
from waiting import scaled

from onboard.cli import COMMAND_SUMMARIES, main

HEAVY = ("numba", "scipy", "matplotlib", "rerun", "zenoh", "filterpy")
PROBE = """
import json, sys
from click.testing import CliRunner
from onboard.cli import main
result = CliRunner().invoke(main, sys.argv[1:])
print(json.dumps({"exit": result.exit_code, "output": result.output,
                  "loaded": sorted({m.split(".")[0] for m in sys.modules})}))
"""
COMMANDS = sorted(COMMAND_SUMMARIES)


def help_of(*args: str) -> dict[str, object]:
    done = subprocess.run(
        [sys.executable, "-c", PROBE, *args],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "args", [("--help",), *((name, "--help") for name in COMMANDS)], ids=" ".join
)
def test_help_loads_none_of_the_heavy_libraries(args: tuple[str, ...]) -> None:
    probe = help_of(*args)
    assert probe["exit"] == 0, probe["output"]
    assert set(HEAVY).isdisjoint(probe["loaded"]), sorted(set(HEAVY) & set(probe["loaded"]))


def test_the_listing_says_what_each_command_says_of_itself() -> None:
    ctx = click.Context(main)
    assert set(main.list_commands(ctx)) == set(COMMAND_SUMMARIES)
    for name, summary in COMMAND_SUMMARIES.items():
        command = main.get_command(ctx, name)
        assert command is not None
        assert command.get_short_help_str(10_000) == summary, name


def test_a_missing_station_module_on_a_robot_names_the_extra_to_install() -> None:
    # A robot installs the agent's dependencies only: `swarm sitl` or `swarm gcs` there must
    # say which extra brings rerun or matplotlib, not end in a traceback.
    from onboard.extras import missing_extra_message

    message = missing_extra_message(ModuleNotFoundError("No module named 'rerun'", name="rerun"))
    assert message == (
        "rerun is not installed: it comes with the 'station' extra "
        "(in a checkout: pip install -e '.[station]')"
    )
    assert "'robot' extra" in str(missing_extra_message(ImportError(name="smbus2")))
    assert missing_extra_message(ImportError(name="numpy")) is None  # a broken install: raise


def test_a_command_refuses_before_any_work_when_its_extra_is_missing(
    tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A robot's install has no matplotlib: `swarm sim` once simulated the whole mission and
    # then lost it, failing to import the plotting module; now it refuses first, exit 2.
    import importlib.util

    from click.testing import CliRunner

    from sim_hil.cli import sim_command

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util,
        "find_spec",
        lambda name, *a: None if name == "matplotlib" else real_find_spec(name, *a),
    )
    result = CliRunner().invoke(
        sim_command, ["configs/scenarios/blimp_room.yaml", "--out", str(tmp_path / "run")]
    )
    assert result.exit_code == 2, result.output
    assert "swarm sim cannot run here: matplotlib is not installed" in result.output
    assert "'station' extra" in result.output
    assert not (tmp_path / "run").exists()
