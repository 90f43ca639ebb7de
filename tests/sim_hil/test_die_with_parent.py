"""A run's children die with it, even when the runner is SIGKILLed (PR_SET_PDEATHSIG)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
from waiting import wait_for

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="Linux prctl")

PARENT = textwrap.dedent("""
    import os, subprocess, sys, time
    from onboard.cli import DIE_WITH_PARENT_ENV
    child = subprocess.Popen(
        [sys.executable, "-c", "from onboard.cli import die_with_parent; "
         "die_with_parent(); import time; time.sleep(120)"],
        env=dict(os.environ, **{DIE_WITH_PARENT_ENV: str(os.getpid())}))
    print(child.pid, flush=True)
    time.sleep(120)
""")


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie (dead, not yet reaped by its new parent) counts as gone.
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().split(")")[-1].split()[0] != "Z"


def test_a_child_does_not_outlive_a_killed_parent() -> None:
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    assert parent.stdout is not None
    child = int(parent.stdout.readline())
    try:
        assert alive(child)
        parent.kill()
        parent.wait()
        wait_for(lambda: not alive(child), 10.0, "the orphaned child to get SIGTERM")
    finally:
        if alive(child):
            os.kill(child, 9)
