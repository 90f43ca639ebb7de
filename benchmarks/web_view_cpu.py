"""What the web view costs the ground station: CPU with and without it, in one run.

    python benchmarks/web_view_cpu.py [--robots 10] [--rate-hz 20] [--seconds 30]

The whole GroundStation (as ``swarm gcs`` runs it: recording, alarms, status lines) hears a
publisher process sending every robot's telemetry at the rate on 127.0.0.1 (the publisher of
benchmarks/gcs_ingest.py). Three rounds, each ``--seconds`` of publishing:
1. no rerun view at all;
2. the web view served (groundstation.web_view), no browser open;
3. the web view with one headless Chromium reading it (skipped without Chromium).
Printed: the station process's CPU time over the round as a share of one core, and each
round's extra over the first. The browser's own CPU is its machine's, not the station's, and
is not counted. Two cores here: the publisher and the browser share them with the station,
so the figures are an upper bound of what a quiet ground station pays.
"""

from __future__ import annotations

import argparse
import contextlib
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.session import open_session
from groundstation.recording import GcsRecording
from groundstation.rerun_view import SwarmRerunView, rerun_recording
from groundstation.station import GroundStation, StationSettings
from groundstation.web_view import WebViewOptions, free_port

SWARM_ID = "bench"  # the gcs_ingest publisher's
PUBLISHER = Path(__file__).with_name("gcs_ingest.py")
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)


@contextlib.contextmanager
def browser_on(url: str, profile: Path) -> Iterator[None]:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    assert chromium is not None
    child = subprocess.Popen(
        [chromium, *CHROMIUM_ARGS, f"--user-data-dir={profile}", url],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        yield
    finally:
        child.kill()
        child.wait()


def one_round(
    directory: Path, robots: int, rate_hz: float, seconds: float, *, web: bool, browser: bool
) -> float:
    """The station's CPU over the publishing window, as a share of one core."""
    port = free_port()
    config = ZenohConfig(
        swarm_id=SWARM_ID, session=PeerSession(listen=(f"tcp/127.0.0.1:{port}",), gossip=False)
    )
    out = directory / f"round-{web}-{browser}"
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(open_session(config))
        recording = stack.enter_context(GcsRecording.open(out))
        view = None
        if web:
            output = stack.enter_context(
                rerun_recording("bench", None, False, WebViewOptions(port=0))
            )
            view = SwarmRerunView(output.recording)
            if browser and output.web_url is not None:
                stack.enter_context(browser_on(output.web_url, out / "chromium"))
                time.sleep(20.0)  # the page loads and starts reading before the window opens
        station = GroundStation(
            StationSettings(swarm_id=SWARM_ID), session, recording, rerun_view=view
        )
        runner = threading.Thread(target=station.run, daemon=True)
        runner.start()
        station.ready.wait(30)
        child = subprocess.Popen(
            [
                sys.executable,
                str(PUBLISHER),
                "--publisher",
                str(port),
                str(robots),
                str(rate_hz),
                str(seconds),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None
            for line in child.stdout:
                if line.startswith("publishing"):
                    break
            cpu_start, wall_start = time.process_time(), time.monotonic()
            for line in child.stdout:
                if line.startswith("sent"):
                    break
            cpu = time.process_time() - cpu_start
            wall = time.monotonic() - wall_start
            child.wait(30)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
            station.stop()
            runner.join(30)
    return cpu / wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=10)
    parser.add_argument("--rate-hz", type=float, default=20.0)
    parser.add_argument("--seconds", type=float, default=30.0)
    args = parser.parse_args()
    have_browser = bool(shutil.which("chromium") or shutil.which("chromium-browser"))
    rounds = [("no rerun view", False, False), ("web view, no browser", True, False)]
    if have_browser:
        rounds.append(("web view, one browser reading", True, True))
    print(f"{args.robots} robots x {args.rate_hz:g} Hz telemetry, {args.seconds:g} s a round")
    with tempfile.TemporaryDirectory() as folder:
        base = None
        for name, web, browser in rounds:
            share = one_round(
                Path(folder), args.robots, args.rate_hz, args.seconds, web=web, browser=browser
            )
            base = share if base is None else base
            extra = (
                ""
                if share is base
                else (f", extra {100 * (share - base):+.1f} % of a core ({share / base:.2f}x)")
            )
            print(f"{name:32s} station CPU {100 * share:5.1f} % of a core{extra}", flush=True)
    if not have_browser:
        print("(no Chromium here: the round with a browser was skipped)")


if __name__ == "__main__":
    main()
