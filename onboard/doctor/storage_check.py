"""Doctor check: the black-box directory can be written and has room for the flight.

The agent creates the directory and rotates files of ``blackbox.max_file_mb``; what it cannot
survive is a read-only mount, a directory owned by another user (the service runs as its
own user) or a full card, where the writer fails mid-flight and the recording is lost.

A check only looks: it never creates the directory (a doctor run must leave the robot as it
found it; ``/var/log/swarm`` made by root would even be the wrong owner's). So, when the
directory exists, the check writes and syncs a probe file in it and removes it; when it does
not yet, it finds the nearest existing parent, the directory the agent would create it in,
and checks that this is a directory this user may write to and enter. Either way the free
space of that disk is compared with ``min_free_mb`` (default 512 MB: at the black box's
measured 20-100 kB/s, hours of flight) and with one rotation file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from onboard.agent_config import AgentConfig
from onboard.doctor.report import CheckResult, failed, passed

CHECK = "blackbox"
MB = 1024 * 1024


def check_blackbox(config: AgentConfig, min_free_mb: float = 512.0) -> CheckResult:
    directory = Path(config.blackbox.directory)
    fix = (
        f"create it and give it to the agent's user (`sudo install -d -o swarm "
        f"{directory}`), or set blackbox.directory to a writable path"
    )
    if directory.is_dir():
        try:
            handle, probe = tempfile.mkstemp(dir=directory, prefix=".doctor-probe-")
            try:
                os.write(handle, b"swarm doctor probe\n")
                os.fsync(handle)
            finally:
                os.close(handle)
                Path(probe).unlink(missing_ok=True)
        except OSError as exc:
            return failed(CHECK, f"{directory} is not writable: {exc.strerror or exc}", fix)
        found, disk = f"{directory}: writable", directory
    else:
        parent = nearest_existing(directory)
        if not parent.is_dir():
            return failed(CHECK, f"{directory} cannot be created: {parent} is not a directory", fix)
        if not os.access(parent, os.W_OK | os.X_OK):
            return failed(
                CHECK,
                f"{directory} does not exist, and this user cannot create "
                f"it in {parent} (not writable)",
                fix,
            )
        found = f"{directory}: does not exist yet; the agent can create it in {parent}"
        disk = parent
    free_mb = shutil.disk_usage(disk).free / MB
    needed_mb = max(min_free_mb, config.blackbox.max_file_mb)
    summary = f"{found}, {free_mb:,.0f} MB free (need {needed_mb:,.0f} MB)"
    if free_mb < needed_mb:
        return failed(
            CHECK,
            summary,
            "free space on that disk (copy old black boxes off "
            "with rsync, then delete them) or lower --min-free-mb",
        )
    return passed(CHECK, summary)


def nearest_existing(path: Path) -> Path:
    """``path`` itself or its nearest ancestor that exists (a file, possibly): where the
    missing part of ``path`` would be created."""
    path = path.absolute()
    while not path.exists() and path.parent != path:
        path = path.parent
    return path
