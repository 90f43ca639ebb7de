"""Waiting in tests: on a condition, never a fixed sleep, one deadline factor for slow machines.

Every deadline in the suite goes through :func:`scaled`, so a machine several times slower
than the one the suite was timed on (a loaded CI runner, a Raspberry Pi, the whole suite pinned
to one core) can raise one documented factor instead of each test growing its own slack:

    SWARM_TEST_TIME_SCALE=3 python -m pytest -q

The factor multiplies deadlines and pytest-timeout's per-test limits (tests/conftest.py); it
never shortens anything, and it does not stretch the windows in which a test asserts that
something does *not* happen (those only get stricter when longer). A wait that passes returns
as soon as its condition holds, so a large factor costs time only when a test fails.

A failed wait says what it waited for and what it last saw, so a timeout on a loaded machine
can be told from a real defect from the message alone.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from typing import Any, TypeVar

TIME_SCALE_ENV = "SWARM_TEST_TIME_SCALE"
_T = TypeVar("_T")


def _time_scale() -> float:
    text = os.environ.get(TIME_SCALE_ENV, "").strip()
    if not text:
        return 1.0
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"{TIME_SCALE_ENV}={text!r}: not a number") from None
    if not math.isfinite(value) or value < 1.0:
        raise ValueError(f"{TIME_SCALE_ENV}={text!r}: must be a finite number >= 1")
    return value


TIME_SCALE = _time_scale()


def scaled(timeout_s: float) -> float:
    """A deadline for this machine: ``timeout_s`` times the suite's time scale."""
    return timeout_s * TIME_SCALE


def wait_for(
    condition: Callable[[], _T],
    timeout_s: float,
    what: str,
    *,
    last_seen: Callable[[], object] | None = None,
    poll_s: float = 0.01,
) -> _T:
    """Poll ``condition`` until it returns something truthy and return that.

    On timeout, fail naming ``what`` and the last thing seen: ``last_seen()`` when given,
    else the condition's last value.
    """
    limit_s = scaled(timeout_s)
    deadline = time.monotonic() + limit_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            seen: Any = last_seen() if last_seen is not None else value
            raise AssertionError(
                f"timed out after {limit_s:.1f} s waiting for {what}; last seen: {seen!r}"
            )
        time.sleep(poll_s)


def holds_within(condition: Callable[[], object], timeout_s: float, poll_s: float = 0.01) -> bool:
    """True as soon as ``condition`` holds, False if it never did within the scaled deadline
    (for tests that go on to report something more specific than a timeout)."""
    deadline = time.monotonic() + scaled(timeout_s)
    while not condition():
        if time.monotonic() > deadline:
            return bool(condition())
        time.sleep(poll_s)
    return True
