"""A wheelhouse for a stand-in release wheel: the wheel itself and its robot.lock, so that a
push can be planned and staged without building or downloading anything."""

from __future__ import annotations

import shutil
from pathlib import Path

from onboard.deploy.wheelhouse import wheel_pin, write_lock


def wheelhouse_for(wheel: Path, directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    shutil.copy2(wheel, directory / wheel.name)
    write_lock(directory, [wheel_pin(wheel)])
    return directory
