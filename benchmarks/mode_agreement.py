"""Mode agreement: process-mode time to goal against the lockstep simulator's, over many runs.

    python benchmarks/mode_agreement.py [--blimp-runs 5] [--ground-runs 3] [--out DIR]

Issue 5 point 6: for the same scenario, seed and vehicle model both modes succeed and their
times to goal agree within a tolerance that is measured, not guessed. This runs
configs/scenarios/blimp_room.yaml and ground_arena.yaml through the real process-mode
runner (sim_hil.sitl.runner.run_sitl, what ``swarm sitl`` runs) several times each, and
once through the lockstep simulator (run_lockstep, what ``swarm sim`` runs: deterministic, so
one run is every run), and prints per run and in summary: time to goal, its ratio to
lockstep, success, missed deadlines and the load average. "missed %" is over the whole run,
from the agents' exit lines (overruns / (ticks + overruns)); it includes the ~2 s the first
tick spends taking control of the vehicle (about 40 periods per agent), so a few % is the
floor of a one-minute run, not a loaded machine.

Process mode measures time from the recording, from the first instant every robot has been
heard (sim_hil.sitl.recorded). The agents start one after another but hold until the
runner's go, given to all at once when every robot is on Zenoh (start.trigger signal), so
that instant is about the go: "spread" is how long before it the first robot sent its first
velocity setpoint (from the black boxes; negative: after it, i.e. the time the autopilots
took to change mode), and "ttg+spread" the time to goal counted from that first setpoint.

Process-mode runs share one seed, so their light-sensor noise is drawn from the same
streams; run to run they differ only in timing (scheduling, MAVLink and Zenoh latency). For
scale, the lockstep time to goal is also given over other seeds (``--seeds``): the spread the
noise alone makes. Figures are wall-clock on a shared 2-core machine; the load average is
printed with every run.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import tempfile
from dataclasses import dataclass
from pathlib import Path

from drivers.mcap_log.reader import merge_by_log_time, read_log
from sim_hil.lockstep import run_lockstep
from sim_hil.scenario import Scenario, load_scenario
from sim_hil.sitl.runner import run_sitl

SCENARIOS = Path(__file__).resolve().parents[1] / "configs" / "scenarios"
SUMMARY = re.compile(r"agent (\S+): (\d+) ticks, (\d+) overruns")


@dataclass
class ProcessRun:
    index: int
    success: bool
    time_to_goal_s: float | None
    start_spread_s: float | None
    stopped_because: str
    ticks: int
    overruns: int
    load_start: float
    load_end: float


def first_complete_state_s(gcs_dir: Path, robot_ids: list[str]) -> float | None:
    """Wall time at which every robot has a recorded pose: t = 0 of the process metrics."""
    heard: set[str] = set()
    logs = [read_log(p) for p in sorted(gcs_dir.glob("*.mcap"))]
    for message in merge_by_log_time(logs):
        if message.topic == "pose" and message.robot_id in robot_ids:
            heard.add(message.robot_id)
            if len(heard) == len(robot_ids):
                return message.log_time_s
    return None


def first_velocity_s(blackbox_dir: Path) -> float | None:
    """Wall time of the first velocity setpoint any robot sent (black-box tick log time)."""
    first: float | None = None
    for path in blackbox_dir.glob("blackbox-*.mcap"):
        for message in read_log(path).messages:
            if message.topic == "tick" and message.json()["sent"] == "velocity":
                t = message.log_time_s
                first = t if first is None else min(first, t)
                break  # ticks are in time order within one robot's file
    return first


def process_run(scenario: Scenario, index: int, out: Path) -> ProcessRun:
    load_start = os.getloadavg()[0]
    result = run_sitl(scenario, out, ready_timeout_s=120.0)
    load_end = os.getloadavg()[0]
    ticks = overruns = 0
    for log in (out / "logs").glob("agent-*.log"):
        for _, t, o in SUMMARY.findall(log.read_text(errors="replace")):
            ticks, overruns = ticks + int(t), overruns + int(o)
    m = result.metrics
    spread = None
    robot_ids = [f"r{i + 1}" for i in range(scenario.swarm.count)]
    complete = first_complete_state_s(out / "gcs", robot_ids)
    commanded = first_velocity_s(out / "blackbox")
    if complete is not None and commanded is not None:
        spread = complete - commanded
    return ProcessRun(
        index=index,
        success=bool(m and m.success),
        time_to_goal_s=None if m is None else m.time_to_goal_s,
        start_spread_s=spread,
        stopped_because=result.stopped_because
        + ("" if result.failure is None else f" ({result.failure.name})"),
        ticks=ticks,
        overruns=overruns,
        load_start=load_start,
        load_end=load_end,
    )


def fmt(value: float | None, spec: str = "6.2f") -> str:
    return f"{'n/a':>6}" if value is None else format(value, spec)


def agreement(path: Path, runs: int, seeds: int, base: Path) -> None:
    scenario = load_scenario(path)
    lockstep = run_lockstep(scenario).metrics
    ref = lockstep.time_to_goal_s
    print(
        f"\n== {scenario.name} ({path.name}): {scenario.swarm.count} robots, seed "
        f"{scenario.seed}, {scenario.vehicle.kind}, control {scenario.process.control_rate_hz:g}"
        f" Hz; lockstep dt {scenario.run.dt_s:g} s"
    )
    print(f"lockstep (swarm sim): success {lockstep.success}, time to goal {fmt(ref)} s")
    if seeds:
        others = [
            run_lockstep(scenario.model_copy(update={"seed": s})).metrics.time_to_goal_s
            for s in range(seeds)
        ]
        reached = [t for t in others if t is not None]
        if reached:
            print(
                f"lockstep over seeds 0..{seeds - 1} (noise only): mean "
                f"{statistics.mean(reached):.2f} s, min {min(reached):.2f}, max "
                f"{max(reached):.2f}, {len(reached)}/{seeds} reached the goal"
            )
    print(
        f"{'run':>3} {'success':>7} {'ttg s':>6} {'ratio':>6} {'spread s':>8} "
        f"{'ttg+spread':>10} {'missed %':>8} {'stopped':>12} {'load1 s/e':>11}",
        flush=True,
    )
    rows = []
    for k in range(runs):
        run = process_run(scenario, k + 1, base / f"{scenario.name}-{k + 1}")
        rows.append(run)
        ratio = None if run.time_to_goal_s is None or not ref else run.time_to_goal_s / ref
        with_spread = (
            None
            if run.time_to_goal_s is None or run.start_spread_s is None
            else run.time_to_goal_s + run.start_spread_s
        )
        missed = 100.0 * run.overruns / max(1, run.ticks + run.overruns)
        print(
            f"{run.index:>3} {run.success!s:>7} {fmt(run.time_to_goal_s)} {fmt(ratio, '6.3f')} "
            f"{fmt(run.start_spread_s, '8.2f')} {fmt(with_spread, '10.2f')} {missed:>8.2f} "
            f"{run.stopped_because:>12} {run.load_start:>5.2f}/{run.load_end:<5.2f}"
            + (
                "  the runner saw the goal live, the recording did not"
                if run.stopped_because == "criteria" and not run.success
                else ""
            ),
            flush=True,
        )
    times = [r.time_to_goal_s for r in rows if r.time_to_goal_s is not None]
    succeeded = sum(r.success for r in rows)
    if not times or not ref:
        print(f"summary: {succeeded}/{runs} succeeded; no time to goal to compare")
        return
    mean = statistics.mean(times)
    sd = statistics.stdev(times) if len(times) > 1 else 0.0
    print(
        f"summary: {succeeded}/{runs} succeeded; process time to goal mean {mean:.2f} s "
        f"(sd {sd:.2f}), min {min(times):.2f}, max {max(times):.2f}; lockstep {ref:.2f} s"
    )
    print(
        f"ratio process/lockstep: mean {mean / ref:.3f}, min {min(times) / ref:.3f}, "
        f"max {max(times) / ref:.3f}"
    )
    spreads = [r.start_spread_s for r in rows if r.start_spread_s is not None]
    if spreads:
        print(
            f"start spread (first setpoint before every robot was heard): mean "
            f"{statistics.mean(spreads):.2f} s, max {max(spreads):.2f} s"
        )


def code_version() -> str:
    """HEAD and how many tracked files differ from it: the tree measured, on a shared checkout."""
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args],
            capture_output=True,
            text=True,
            check=False,
            cwd=Path(__file__).resolve().parents[1],
        ).stdout.strip()

    dirty = [
        line for line in git("status", "--porcelain", "--untracked-files=no").splitlines() if line
    ]
    return f"{git('rev-parse', '--short', 'HEAD')} + {len(dirty)} modified files"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blimp-runs", type=int, default=5)
    parser.add_argument("--ground-runs", type=int, default=3)
    parser.add_argument(
        "--seeds",
        type=int,
        default=10,
        help="lockstep over seeds 0..N-1, for the noise-only spread (0: skip)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="keep each run's directory here (default: a temporary one)",
    )
    args = parser.parse_args()
    print(
        f"mode agreement; {os.cpu_count()} CPUs, load average "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; code {code_version()}"
    )
    with tempfile.TemporaryDirectory(prefix="mode_agreement_") as scratch:
        base = args.out or Path(scratch)
        if args.blimp_runs:
            agreement(SCENARIOS / "blimp_room.yaml", args.blimp_runs, args.seeds, base)
        if args.ground_runs:
            agreement(SCENARIOS / "ground_arena.yaml", args.ground_runs, args.seeds, base)
    print(f"\nload average at end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
