"""Counting what a run refused: TLS handshakes from the processes' logs (Zenoh's own lines)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from sim_hil.sitl.security_report import (
    OutputTap,
    SecurityReport,
    security_report,
    tls_refusals,
)

# What eclipse-zenoh 1.10.2 writes to stdout when it refuses a handshake (ANSI as it prints).
REFUSED = (
    "\x1b[2m2026-12-17T09:09:01.045902Z\x1b[0m \x1b[33m WARN\x1b[0m acc-0 ThreadId(06) "
    "\x1b[2mzenoh_link_tls::unicast\x1b[0m\x1b[2m:\x1b[0m peer sent no certificates."
)
OTHER = (
    "2026-12-17T09:09:01Z  WARN ThreadId(01) zenoh::net::runtime::orchestrator: Scouting "
    "delay elapsed before start conditions are met."
)


def test_tls_refusals_are_counted_per_process_log(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "agent-r1.log").write_text("\n".join([REFUSED, OTHER, "an agent line", REFUSED]))
    (logs / "gcs.log").write_text(OTHER + "\n")
    assert tls_refusals(logs / "agent-r1.log") == 2
    assert tls_refusals(logs / "missing.log") == 0
    report = security_report(tmp_path, "mtls", ["r1"])
    assert report.transport_refusals == {"agent-r1": 2}
    assert report.to_json()["transport_refusals_total"] == 2


def test_the_summary_names_the_reasons() -> None:
    report = SecurityReport(
        "mtls",
        {"agent-r1": 3},
        {"r1": {"outside_arena": 5}, "r2": {"outside_arena": 1, "duplicate_source": 2}},
    )
    assert report.summary() == (
        "3 connections refused at the transport (TLS); 8 neighbour "
        "poses refused (outside_arena 6, duplicate_source 2)"
    )


def test_the_output_tap_counts_native_writes_and_passes_everything_on(
    capfd: pytest.CaptureFixture[str],
) -> None:
    with OutputTap() as tap:
        os.write(1, (REFUSED + "\n" + OTHER + "\n").encode())  # as Zenoh's native code does
        print("a Python line", flush=True)
        os.write(1, (REFUSED + "\n").encode())
    assert tap.tls_refusals == 2
    out = capfd.readouterr().out
    assert out.count("peer sent no certificates") == 2
    assert "a Python line" in out
    os.write(1, b"after the tap\n")
    assert "after the tap" in capfd.readouterr().out
