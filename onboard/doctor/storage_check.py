"""Doctor check: the black-box directory can be written and has room for the flight.

The agent creates the directory and rotates files of ``blackbox.max_file_mb``; what it cannot
survive is a read-only mount, a directory owned by another user (the service runs as its
own user) or a full card, where the writer fails mid-flight and the recording is lost. So
the check creates the directory as the agent would, writes and syncs a probe file, removes
it, and compares the free space with ``min_free_mb`` (default 512 MB: at the black box's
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
    try:
        directory.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(dir=directory, prefix=".doctor-probe-")
        try:
            os.write(handle, b"swarm doctor probe\n")
            os.fsync(handle)
        finally:
            os.close(handle)
            Path(probe).unlink(missing_ok=True)
    except OSError as exc:
        return failed(CHECK, f"{directory} is not writable: {exc.strerror or exc}",
                      f"create it and give it to the agent's user (`sudo install -d -o swarm "
                      f"{directory}`), or set blackbox.directory to a writable path")
    free_mb = shutil.disk_usage(directory).free / MB
    needed_mb = max(min_free_mb, config.blackbox.max_file_mb)
    summary = f"{directory}: writable, {free_mb:,.0f} MB free (need {needed_mb:,.0f} MB)"
    if free_mb < needed_mb:
        return failed(CHECK, summary, "free space on that disk (copy old black boxes off "
                      "with rsync, then delete them) or lower --min-free-mb")
    return passed(CHECK, summary)
