"""A real headless browser for the web view's tests: Debian's Chromium driven by Playwright.

Playwright drives the system's Chromium (it downloads no browser of its own). What the page
has received is read through the rerun web viewer's own API: the page keeps its handle as
``window._handle``, whose ``save_recording()`` encodes the active recording as an .rrd, which
rerun's own reader then decodes here. So a test sees what the viewer holds, not only what
the server sent.

No browser on the machine: the tests skip with the reason, unless SWARM_REQUIRE_BROWSER=1
(.ci/run sets it, after installing Chromium), where a missing browser fails them.
"""

from __future__ import annotations

import base64
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from waiting import scaled

# The probe's flags: headless, no sandbox (root), no GPU (SwiftShader renders), and none of
# Chromium's own calls home, which this machine's closed network refuses.
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
SAVE_RECORDING_JS = """() => {
    if (window._handle === undefined) { return null; }
    let bytes;
    try { bytes = window._handle.save_recording(); } catch (e) { return null; }
    let text = '';
    for (let i = 0; i < bytes.length; i += 0x8000) {
        text += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    }
    return btoa(text);
}"""


def chromium_path() -> str | None:
    return (
        os.environ.get("SWARM_TEST_BROWSER")
        or shutil.which("chromium")
        or shutil.which("chromium-browser")
    )


def require_browser() -> str:
    path = chromium_path()
    if path is None:
        reason = "no Chromium on this machine (Debian: apt-get install chromium)"
        if os.environ.get("SWARM_REQUIRE_BROWSER") == "1":
            pytest.fail(reason + "; SWARM_REQUIRE_BROWSER=1 needs it")
        pytest.skip(reason)
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.fail("playwright is missing: pip install -e '.[dev]'")
    return path


@dataclass
class ViewerContents:
    """What the viewer's active recording holds."""

    application_id: str | None = None
    entity_paths: set[str] = field(default_factory=set)
    labels: dict[str, set[str]] = field(default_factory=dict)  # entity path -> labels
    time_range_s: tuple[float, float] | None = None


def decode_rrd(data: bytes) -> ViewerContents:
    from rerun.chunk import RrdReader

    contents = ViewerContents()
    with tempfile.TemporaryDirectory() as folder, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = Path(folder) / "viewer.rrd"
        path.write_bytes(data)
        reader = RrdReader(path)
        recordings = reader.recordings()
        if recordings:
            contents.application_id = recordings[0].application_id
        low, high = float("inf"), float("-inf")
        for chunk in reader.stream():
            entity = str(chunk.entity_path)
            contents.entity_paths.add(entity)
            batch = chunk.to_record_batch()
            for name in batch.schema.names:
                if name.endswith(":labels"):
                    found = contents.labels.setdefault(entity, set())
                    for row in batch.column(name).to_pylist():
                        found.update(row or ())
                elif name == "time":  # the timeline: a duration in nanoseconds
                    values = [
                        v / 1e9
                        for v in batch.column(name).cast("int64").to_pylist()
                        if v is not None
                    ]
                    if values:
                        low, high = min(low, *values), max(high, *values)
        if high >= low:
            contents.time_range_s = (low, high)
    return contents


class Browser:
    """One headless Chromium; ``open`` loads a page."""

    def __init__(self, browser: Any) -> None:
        self._browser = browser

    def open(self, url: str) -> Page:
        page = self._browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url, timeout=scaled(60.0) * 1000)
        return Page(page)


class Page:
    def __init__(self, page: Any) -> None:
        self._page = page

    def viewer_contents(self) -> ViewerContents | None:
        """The active recording now, or None before the viewer has started or received any."""
        encoded = self._page.evaluate(SAVE_RECORDING_JS)
        return None if encoded is None else decode_rrd(base64.b64decode(encoded))

    def screenshot(self, path: Path) -> bytes:
        data: bytes = self._page.screenshot(path=str(path))
        return data

    def close(self) -> None:
        self._page.close()


@contextmanager
def headless_chromium() -> Iterator[Browser]:
    from playwright.sync_api import sync_playwright

    executable = require_browser()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=executable, headless=True, args=list(CHROMIUM_ARGS)
        )
        try:
            yield Browser(browser)
        finally:
            browser.close()
