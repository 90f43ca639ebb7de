"""How long the `swarm` command takes to answer: `--help` and every `swarm X --help`.

    python benchmarks/cli_start.py [--runs 5]

Each in a fresh interpreter (what a user types), median of --runs wall times, next to the
interpreter's own start (`python -c pass`) measured in the same run. Issue 12: it took
4.8-5.7 s when the dispatcher imported every subcommand and, through them, numba, scipy
and matplotlib; tests/onboard/test_cli_start.py asserts which modules a help loads.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from onboard.cli import COMMAND_SUMMARIES


def wall_s(argv: list[str], runs: int) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(argv, capture_output=True, check=True)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    python = wall_s([sys.executable, "-c", "pass"], args.runs)
    print(f"python -c pass          {python * 1000:7.0f} ms")
    swarm = [sys.executable, "-m", "onboard.cli"]
    for extra in (["--help"], *([name, "--help"] for name in sorted(COMMAND_SUMMARIES))):
        seconds = wall_s([*swarm, *extra], args.runs)
        print(
            f"swarm {' '.join(extra):<18} {seconds * 1000:7.0f} ms  ({seconds / python:.1f}x "
            "python's start)"
        )


if __name__ == "__main__":
    main()
