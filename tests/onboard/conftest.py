"""Fixtures shared by the deployment tests."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "configs" / "inventory" / "example.yaml"


@pytest.fixture
def example(tmp_path: Path) -> Path:
    """The example inventory in a folder of its own: its swarm CA (pki/) is made there."""
    path = tmp_path / "inventory" / "swarm.yaml"
    path.parent.mkdir()
    shutil.copy(EXAMPLE, path)
    return path
