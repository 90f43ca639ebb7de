"""Suite-wide collection rules: heavy tests take turns, and time limits follow the time scale."""

from __future__ import annotations

import pytest
from waiting import scaled

# Tests that run whole swarms as processes, or real ground software (MAVProxy, MAVSDK) with
# time windows, or a real rsync push, share one pytest-xdist worker: at most one of them
# runs at a time, so none starves another's windows; the light tests (and the clean-venv
# install, which is long but has no time window) spread over the other worker.
HEAVY_MODULES = (
    "test_swarm_sitl.py",
    "test_swarm_processes.py",
    "test_swarm_security.py",
    "test_sitl_real_clients.py",
    "test_web_view_browser.py",
    "test_swarm_netlab.py",
)
HEAVY_TESTS = ("test_push_to_local_targets_and_roll_back",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    default_timeout_s = float(config.getoption("timeout", default=0) or 0)
    for item in items:
        if item.path.name in HEAVY_MODULES or getattr(item, "originalname", "") in HEAVY_TESTS:
            item.add_marker(pytest.mark.xdist_group("heavy"))
        # pytest-timeout's limit (the closest marker, else --timeout) stretched by the same
        # factor as every wait (tests/waiting.py); prepended, so it is the closest marker.
        marker = item.get_closest_marker("timeout")
        base_s = float(marker.args[0]) if marker is not None and marker.args else default_timeout_s
        if base_s > 0:
            item.add_marker(pytest.mark.timeout(scaled(base_s)), append=False)
