"""The first `swarm sitl` on a new install against the next one: cold and warm numba cache.

    python benchmarks/first_run.py [--scenario configs/scenarios/blimp_room.yaml]

Issue 12 point 2. Runs ``swarm sitl --headless --duration 8 --no-stop-at-goal`` twice with
a fresh, empty ``NUMBA_CACHE_DIR`` (the first run finds the cache cold, as on a new install;
the second finds what the first compiled), and prints for each, from the command's start:

- when the first line appeared (the user is told something at once);
- when the warm-up ended (what was compiled, and how long it took);
- when every agent was ready and when the mission's first progress line came (the swarm
  flying), and the longest silence between two lines of output before that.

A third figure, `swarm warmup` alone on a cold cache, is what an install step costs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def timed_lines(argv: list[str], env: dict[str, str]) -> list[tuple[float, str]]:
    start = time.monotonic()
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=REPO
    )
    lines: list[tuple[float, str]] = []
    assert proc.stdout is not None
    for line in proc.stdout:
        lines.append((time.monotonic() - start, line.rstrip()))
    proc.wait()
    lines.append((time.monotonic() - start, f"(exit {proc.returncode})"))
    return lines


def first(lines: list[tuple[float, str]], text: str) -> float | None:
    return next((t for t, line in lines if text in line), None)


def summarise(label: str, lines: list[tuple[float, str]]) -> None:
    flying = first(lines, "robots alive")
    before = [t for t, _ in lines if flying is None or t <= flying]
    gaps = [b - a for a, b in zip([0.0, *before], before, strict=False)]
    compiled = [line for _, line in lines if ": compiled in" in line]

    def show(value: float | None) -> str:
        return "-" if value is None else f"{value:6.1f} s"

    print(f"{label}:")
    print(f"  first line          {show(lines[0][0] if lines else None)}")
    print(
        f"  warm-up done        {show(first(lines, 'starting the SITL vehicles'))}"
        f"   {'; '.join(compiled) or 'nothing compiled'}"
    )
    print(f"  agents ready        {show(first(lines, 'agents ready'))} (first) ")
    print(f"  swarm flying        {show(flying)}")
    print(f"  longest silence     {show(max(gaps) if gaps else None)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="configs/scenarios/blimp_room.yaml")
    args = parser.parse_args()
    swarm = [sys.executable, "-m", "onboard.cli"]
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold cache (first run)", "warm cache (next run)"):
            run = [
                *swarm,
                "sitl",
                "--headless",
                args.scenario,
                "--duration",
                "8",
                "--no-stop-at-goal",
                "--out",
                str(Path(out) / label.split()[0]),
            ]
            summarise(label, timed_lines(run, env))
    with tempfile.TemporaryDirectory() as cache:
        lines = timed_lines([*swarm, "warmup"], dict(os.environ, NUMBA_CACHE_DIR=cache))
        print(f"swarm warmup on a cold cache: {lines[-1][0]:.1f} s")
        for _, line in lines[:-1]:
            print(f"  {line}")


if __name__ == "__main__":
    main()
