"""An --out that cannot be written stops sim, sitl and gcs at once: a clear line, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from waiting import scaled

from onboard.output import OutputDirError, writable_directory

COMMANDS = {
    "sim": ["sim", "configs/scenarios/sim1_left.yaml"],
    "sitl": ["sitl", "--headless", "--duration", "1"],
    "gcs": ["gcs", "--no-tui", "--no-rerun", "--duration", "1"],
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_unwritable_out_is_refused_before_any_work(tmp_path: Path, command: str) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")  # a folder cannot be made under a file, even by root
    out = blocker / "run"
    result = subprocess.run(
        [sys.executable, "-m", "onboard.cli", *COMMANDS[command], "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )
    assert result.returncode == 2, result.stderr
    said = " ".join((result.stderr + result.stdout).split())
    assert f"cannot write {out}: Not a directory" in said
    assert "Traceback" not in result.stderr


def test_a_writable_folder_is_created_and_left_clean(tmp_path: Path) -> None:
    out = writable_directory(tmp_path / "a" / "b")
    assert out.is_dir()
    assert list(out.iterdir()) == []
    with pytest.raises(OutputDirError, match="cannot write"):
        writable_directory(Path("/proc/swarm-test"))
