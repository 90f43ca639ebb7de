"""The web view in a real headless browser, on a running `swarm sitl` mission.

One mission (`swarm sitl --web`, its own ground station serving a web view) and a second
ground station attached to it (`swarm gcs --attach RUN --web`), each page opened in
Chromium; then the recording replayed (`swarm replay RUN --web`). Each check reads what the
viewer itself holds (tests/browser.py), and the screenshots are kept in the test's folder.
An outside rerun client that tries to write into the view through its port gets nowhere.
Every process is started here on 127.0.0.1 and ended by its PID.
"""

from __future__ import annotations

import contextlib
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from browser import Browser, ViewerContents, headless_chromium, require_browser
from waiting import scaled, wait_for

pytestmark = pytest.mark.slow

WEB_URL = re.compile(r"web view(?: at|:)? (http://\S+)")


def swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "onboard.cli", *args]


class Started:
    """A child process writing to a log file, ended by its PID whatever happens."""

    def __init__(self, argv: list[str], log: Path) -> None:
        self.log = log
        self._file = log.open("w")
        self.process = subprocess.Popen(
            argv, stdout=self._file, stderr=subprocess.STDOUT, text=True
        )

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for_line(self, pattern: re.Pattern[str], timeout_s: float, what: str) -> str:
        def found() -> str | None:
            match = pattern.search(self.text())
            if match is None and self.process.poll() is not None:
                raise AssertionError(
                    f"{what}: the process exited {self.process.returncode}:\n{self.text()[-3000:]}"
                )
            return match[1] if match else None

        return wait_for(found, timeout_s, what, last_seen=lambda: self.text()[-800:], poll_s=0.2)

    def stop(self, timeout_s: float = 60.0) -> int:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=scaled(timeout_s))
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._file.close()
        return self.process.returncode

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        self._file.close()


@contextlib.contextmanager
def started(argv: list[str], log: Path) -> Iterator[Started]:
    child = Started(argv, log)
    try:
        yield child
    finally:
        child.kill()  # a no-op after a clean stop


def received(
    browser: Browser, url: str, robots: list[str], screenshot: Path, *, timeout_s: float = 120.0
) -> ViewerContents:
    """Open ``url``; wait until the viewer holds every robot's entities; screenshot it."""
    page = browser.open(url)
    wanted = {
        "/swarm/robots",
        "/swarm/graph",
        "/swarm/fence",
        "/swarm/source",
        *(f"/robots/{r}/z" for r in robots),
    }
    last: list[ViewerContents | None] = [None]

    def holds_all() -> ViewerContents | None:
        contents = last[0] = page.viewer_contents()
        if contents is None or not wanted <= contents.entity_paths:
            return None
        if set(robots) - contents.labels.get("/swarm/robots", set()):
            return None
        return contents

    contents = wait_for(
        holds_all,
        timeout_s,
        f"the viewer at {url} to hold every robot",
        last_seen=lambda: last[0] and sorted(last[0].entity_paths),
        poll_s=0.5,
    )
    png = page.screenshot(screenshot)
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    assert len(png) > 20_000, "a blank screenshot"  # the loading page alone is about 10 kB
    page.close()
    return contents


def try_to_write(url: str) -> None:
    """An outside rerun client logs a ghost robot to the view's one port."""
    import rerun as rr

    port = int(re.search(r"127\.0\.0\.1:(\d+)", url)[1])  # type: ignore[index]
    ghost = rr.RecordingStream("intruder")
    with contextlib.suppress(Exception):
        ghost.connect_grpc(f"rerun+http://127.0.0.1:{port}/proxy")
        ghost.log("swarm/robots", rr.Points2D([[0.0, 0.0]], labels=["ghost"]))
        ghost.flush(timeout_sec=5.0)
    ghost.disconnect()


def test_live_and_replayed_web_views_in_a_real_browser(tmp_path: Path) -> None:
    require_browser()
    out = tmp_path / "run"
    with contextlib.ExitStack() as stack:
        browser = stack.enter_context(headless_chromium())
        mission = stack.enter_context(
            started(
                swarm(
                    "sitl",
                    "--headless",
                    "--out",
                    str(out),
                    "--no-stop-at-goal",
                    "--duration",
                    "600",
                    "--web",
                    "--web-port",
                    "0",
                ),
                tmp_path / "sitl.log",
            )
        )
        sitl_url = mission.wait_for_line(WEB_URL, 300.0, "swarm sitl's web view URL")
        mission.wait_for_line(re.compile(r"(swarm gcs --attach \S+)"), 300.0, "the attach hint")
        robots = yaml.safe_load((out / "attach.yaml").read_text())["station"]["robots"]
        attached = stack.enter_context(
            started(
                swarm(
                    "gcs",
                    "--attach",
                    str(out),
                    "--web",
                    "--web-port",
                    "0",
                    "--no-tui",
                    "--no-rerun",
                    "--no-foxglove-mcap",
                    "--out",
                    str(tmp_path / "gcs2"),
                ),
                tmp_path / "gcs.log",
            )
        )
        gcs_url = attached.wait_for_line(WEB_URL, 120.0, "swarm gcs's web view URL")
        assert gcs_url.startswith("http://127.0.0.1:"), "bound to loopback by default"
        # The progress line carries the URL, once the robots fly.
        mission.wait_for_line(
            re.compile(r"robots alive \d+/\d+ .*web view (http://\S+)"),
            300.0,
            "a progress line with the web view",
        )

        try_to_write(gcs_url)
        live = received(browser, gcs_url, robots, tmp_path / "gcs_web_view.png")
        assert live.application_id == "swarm-gcs"
        assert "ghost" not in live.labels["/swarm/robots"], "the web view took a write"
        received(browser, sitl_url, robots, tmp_path / "sitl_web_view.png")

        assert attached.stop() == 0, attached.text()[-2000:]
        # The replay below must show more than the first seconds: stop once the mission has
        # flown that long (on a fast machine the checks above take less).
        mission.wait_for_line(
            re.compile(r"t =\s+((?:[6-9]|\d{2,})\.\d) s"), 120.0, "six seconds of flight"
        )
        mission.stop()
        assert (out / "gcs").is_dir()

        replay = stack.enter_context(
            started(swarm("replay", str(out), "--web", "--web-port", "0"), tmp_path / "replay.log")
        )
        replay_url = replay.wait_for_line(
            re.compile(r"replay: web view at (\S+)"), 180.0, "swarm replay's web view URL"
        )
        replayed = received(browser, replay_url, robots, tmp_path / "replay_web_view.png")
        assert replayed.application_id == "swarm-replay"
        # The whole run, on its timeline: more than the first seconds.
        assert replayed.time_range_s is not None
        assert replayed.time_range_s[1] - replayed.time_range_s[0] > 5.0, replayed.time_range_s
        assert replay.stop() == 0, replay.text()[-2000:]
