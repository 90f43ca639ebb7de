"""What a run refused, for ``<out>/security.json`` and the console: the attack surface, counted.

Two layers, counted where they act:

- the transport: every TLS handshake a process of the run refused (a peer without a
  certificate, with one from another CA, expired, revoked ...). Zenoh reports each as a
  WARN line of its ``zenoh_link_tls`` module on the process's stdout (drivers/zenoh_link/
  session.py turns Zenoh's log on), which the supervisor keeps in ``logs/<process>.log``
  and the runner counts for itself (OutputTap);
- the plausibility checks: every neighbour pose an agent refused, by reason, as its last
  telemetry message in the ground station's recording says (``pose_refusals``).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.mcap_log.reader import read_log

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
_TLS_REFUSAL = re.compile(r"\bWARN\b.*\bzenoh_link_tls\b")


@dataclass
class SecurityReport:
    security: str  # "mtls" or "none"
    transport_refusals: dict[str, int] = field(default_factory=dict)  # process -> handshakes
    pose_refusals: dict[str, dict[str, int]] = field(default_factory=dict)  # robot -> reason

    @property
    def transport_total(self) -> int:
        return sum(self.transport_refusals.values())

    def pose_totals(self) -> Counter[str]:
        totals: Counter[str] = Counter()
        for counts in self.pose_refusals.values():
            totals.update(counts)
        return totals

    def to_json(self) -> dict[str, Any]:
        return {
            "security": self.security,
            "transport_refusals": self.transport_refusals,
            "transport_refusals_total": self.transport_total,
            "pose_refusals": self.pose_refusals,
            "pose_refusals_total": dict(sorted(self.pose_totals().items())),
        }

    def summary(self) -> str:
        poses = self.pose_totals()
        by_reason = ", ".join(f"{reason} {count}" for reason, count in poses.most_common())
        return (
            f"{self.transport_total} connections refused at the transport (TLS); "
            f"{sum(poses.values())} neighbour poses refused"
            + (f" ({by_reason})" if by_reason else "")
        )


def tls_refusals(log: Path) -> int:
    """Handshakes this process's Zenoh refused, from its log (a missing log counts 0)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return 0
    return sum(1 for line in text.splitlines() if _TLS_REFUSAL.search(_ANSI.sub("", line)))


def last_pose_refusals(recordings: list[Path], robot_ids: list[str]) -> dict[str, dict[str, int]]:
    """Each robot's cumulative pose refusals, from its last telemetry in the recording."""
    kept = set(robot_ids)
    last: dict[str, dict[str, int]] = {}
    for path in recordings:
        for message in read_log(path).messages:
            if message.topic != "telemetry" or message.robot_id not in kept:
                continue
            try:
                counts = message.json().get("pose_refusals")
            except ValueError:
                continue
            if isinstance(counts, dict):
                last[str(message.robot_id)] = {str(k): int(v) for k, v in counts.items()}
    return dict(sorted(last.items()))


def security_report(
    out: Path, security: str, robot_ids: list[str], runner_refusals: int = 0
) -> SecurityReport:
    logs = sorted((out / "logs").glob("*.log"))
    transport = {log.stem: n for log in logs if (n := tls_refusals(log))}
    if runner_refusals:
        transport["runner"] = runner_refusals
    poses = last_pose_refusals(sorted((out / "gcs").glob("*.mcap")), robot_ids)
    return SecurityReport(security, transport, poses)


def write_security_report(out: Path, report: SecurityReport) -> None:
    (out / "security.json").write_text(json.dumps(report.to_json(), indent=2) + "\n")


class OutputTap:
    """One of this process's standard streams (a file descriptor), teed through a pipe, so
    that the TLS refusals Zenoh's native code writes there are counted: its log goes to
    stdout (tracing's default writer). The runner holds the rendezvous or is the router, so
    outsiders knock at its door first. Everything still reaches the real stream.

    Children started inside get their own streams (the supervisor's log files), so the
    pipe ends with the ``with``.
    """

    def __init__(self, fd: int = 1) -> None:
        self.fd = fd
        self.tls_refusals = 0
        self._saved: int | None = None
        self._read_end: int | None = None
        self._thread: threading.Thread | None = None

    def __enter__(self) -> OutputTap:
        _flush_python_streams()
        self._saved = os.dup(self.fd)
        read_end, write_end = os.pipe()
        os.dup2(write_end, self.fd)
        os.close(write_end)
        self._read_end = read_end
        self._thread = threading.Thread(target=self._pump, name="output-tap", daemon=True)
        self._thread.start()
        return self

    def _pump(self) -> None:
        assert self._read_end is not None
        assert self._saved is not None
        pending = b""
        while chunk := os.read(self._read_end, 65536):
            view = memoryview(chunk)
            while view:
                view = view[os.write(self._saved, view) :]
            pending += chunk
            *lines, pending = pending.split(b"\n")
            self.tls_refusals += sum(
                1
                for line in lines
                if _TLS_REFUSAL.search(_ANSI.sub("", line.decode("utf-8", "replace")))
            )

    def __exit__(self, *exc: object) -> None:
        _flush_python_streams()
        if self._saved is not None:
            os.dup2(self._saved, self.fd)  # the pipe's last write end closes: EOF
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for fd in (self._read_end, self._saved):
            if fd is not None:
                os.close(fd)


def _flush_python_streams() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
