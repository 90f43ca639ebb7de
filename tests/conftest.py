"""Suite-wide collection rules."""

from __future__ import annotations

import pytest

# The multi-robot process tests each run a whole swarm in real time and use most of the
# machine: with pytest-xdist they share one worker (one at a time), the rest spread out.
SWARM_MODULES = ("test_swarm_sitl.py", "test_swarm_processes.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in SWARM_MODULES:
            item.add_marker(pytest.mark.xdist_group("swarm"))
