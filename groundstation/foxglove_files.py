"""Naming of the Foxglove view's recording (importing it loads nothing heavy).

``swarm gcs`` writes ``foxglove/foxglove_<UTC time>.mcap`` in its recording directory (a
folder of its own, so readers of the typed ``<out>/*.mcap`` never meet it): the same
swarm drawn with Foxglove's well-known schemas, for the Foxglove app. It is a rendering, not
a record: ``swarm replay`` reads the typed files and leaves these out.
"""

from __future__ import annotations

from pathlib import Path

FOXGLOVE_DIR = "foxglove"
FOXGLOVE_FILE_PREFIX = "foxglove_"


def is_foxglove_recording(path: Path) -> bool:
    """A file the Foxglove view wrote (not a typed recording)."""
    return path.name.startswith(FOXGLOVE_FILE_PREFIX) and path.suffix == ".mcap"
