"""The output folder a command writes to: created and proved writable before any work starts.

A run that finds out at the end that it cannot write its results has wasted the run (and a
SITL mission's minutes); so ``swarm sim``, ``swarm sitl`` and ``swarm gcs`` check their
``--out`` first and stop with ``cannot write DIR: reason`` and exit code 2.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


class OutputDirError(Exception):
    """The folder cannot be created or written; the message says which and why."""


def writable_directory(path: Path) -> Path:
    """Create ``path`` (with its parents) and write and remove a probe file in it."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        descriptor, probe = tempfile.mkstemp(prefix=".write-probe-", dir=path)
        os.close(descriptor)
        os.unlink(probe)
    except OSError as exc:
        raise OutputDirError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
