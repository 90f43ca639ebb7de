"""The files of a recorded run, as ``swarm replay`` is given them: MCAP to merge, .tlog to list.

A run's directory (``swarm sitl``'s ``logs/<time>-<scenario>/``, a robot's black-box folder)
stands for every recording under it, at any depth:

- MCAP files (``*.mcap``: the ground station's parts, the robots' black boxes), merged by
  time (recording.RecordingSet);
- the robots' MAVLink traffic logs (``*.tlog``, drivers.mavlink.tlog), listed one by one:
  packets each way, duration, what is wrong with the file. They are not merged: they hold
  the autopilot's protocol, not the swarm's messages, and every MAVLink tool reads them.

A file named on the command line is taken as it is: a ``.tlog`` is listed, anything else is
read as MCAP (so a foreign or missing file is reported by the reader, as before).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from drivers.mavlink.tlog import TLOG_SUFFIX, TlogSummary, robot_of_tlog, summarise_tlog
from groundstation.foxglove_files import is_foxglove_recording

MCAP_SUFFIX = ".mcap"


@dataclass(frozen=True)
class RunFiles:
    mcap: tuple[Path, ...]
    tlogs: tuple[Path, ...]
    empty_directories: tuple[Path, ...] = ()
    """Directories given that hold neither kind of file (said, not silently dropped)."""


def run_files(paths: Iterable[Path]) -> RunFiles:
    """Sort the given paths into MCAP and .tlog files, directories expanded (in name order,
    the Foxglove view's recordings left out: groundstation.foxglove_files)."""
    mcap: list[Path] = []
    tlogs: list[Path] = []
    empty: list[Path] = []
    for path in paths:
        if path.is_dir():
            # The Foxglove view's file draws the same swarm for the Foxglove app: not read.
            found_mcap = sorted(
                p
                for p in path.rglob(f"*{MCAP_SUFFIX}")
                if p.is_file() and not is_foxglove_recording(p)
            )
            found_tlogs = sorted(p for p in path.rglob(f"*{TLOG_SUFFIX}") if p.is_file())
            if not found_mcap and not found_tlogs:
                empty.append(path)
            mcap += found_mcap
            tlogs += found_tlogs
        elif path.suffix.lower() == TLOG_SUFFIX:
            tlogs.append(path)
        else:
            mcap.append(path)
    return RunFiles(tuple(dict.fromkeys(mcap)), tuple(dict.fromkeys(tlogs)), tuple(empty))


@dataclass(frozen=True)
class TlogListing:
    """One .tlog as the replay lists it."""

    robot_id: str | None
    summary: TlogSummary


def list_tlogs(paths: Iterable[Path]) -> list[TlogListing]:
    """Each file read with pymavlink (drivers.mavlink.tlog.summarise_tlog), never raising."""
    return [TlogListing(robot_of_tlog(path), summarise_tlog(path)) for path in paths]
