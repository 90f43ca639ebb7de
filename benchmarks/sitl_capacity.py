"""SITL capacity: how many robots run in real time at 20 Hz with under 1 % missed deadlines.

    python benchmarks/sitl_capacity.py [--counts 4,8,12,16,20,24] [--steady-s 35]
                                       [--warmup-s 8] [--graph knn|complete] [--out DIR]
                                       [--pose-hz 20] [--zenoh-mode peer|router]
                                       [--security mtls|none] [--agents-per-process K]
                                       [--target N]

Issue 5 point 9. For each swarm size N it runs the real process-mode runner
(sim_hil.sitl.runner.run_sitl: one SITL fleet process, one ``swarm gcs``, one ``swarm agent``
per robot, all on 127.0.0.1) with a generated scenario, and measures over the steady part of
the run, a window that starts ``--warmup-s`` after every agent is ready and lasts
``--steady-s``:

- missed deadlines, from each robot's black box (topic ``tick``): the agent counts a period
  as missed when its tick starts a whole period late (LoopStats.overruns, onboard/agent.py),
  so over the window  missed = Δoverruns / (Δticks + Δoverruns),  the fraction of scheduled
  periods that had no tick. The swarm's figure pools every robot; the worst robot's is shown
  too. "late %" is a stricter, independent figure from the tick times: intervals longer than
  1.5 periods (a tick that ran late but within the period is not an overrun to the agent);
- loop rate p50/p5: the agent's own smoothed rate (``loop_rate_hz``), every tick of every
  robot in the window;
- CPU: psutil CPU time (user + system, all threads) of each child process over the window per
  wall second, in % of one core: per agent (mean), the fleet process, the ground station, and
  this process (the runner's Zenoh monitor); "machine" is the whole machine's busy CPU over the
  window in % of one core (200 = both cores), "others" what is not ours (other users' runs);
- memory: RSS per agent (mean) and USS (memory unique to the process, what one more robot
  really costs; RSS counts shared libraries in every process).

The scenario: a light field (z = 1/I, as blimp_room) with the lamp 6 m from the swarm so the
swarm is seeking for the whole run and nobody stops at the goal; blimps (1.5 s velocity time
constant, 0.3 m/s) on ArduPilot Copter SITL; noisy light with dropouts, 2 cm position noise,
Kalman filter and formation terms on, as blimp_room. The graph is the paper's 20-agent one
(Fig. Sim2 right): each robot's 4 nearest (``--graph knn``); a complete graph at 20+ robots is
not what a real swarm senses. Either way every agent receives every other robot's pose over
Zenoh (the tracker subscribes to all poses and then selects), so the graph changes only the
core's neighbour count, not the traffic; ``--graph complete`` measures that worst case.

``--agents-per-process K`` hosts K robots' agents in each agent process
(process.agents_per_process: each its own Agent, driver, Zenoh session and credentials, one
interpreter); the per-agent CPU and memory are then the agent processes' totals over N.

``--pose-hz`` sets process.pose_rate_hz, the rate each robot sends its pose to the others:
every agent receives every other robot's pose, so that traffic grows as N², and it is most of
what a robot costs here beyond its control loop (the own pose is read from the autopilot at
the control rate whatever this is). ``--zenoh-mode router`` runs the same through a router.

The machine is shared (2 cores, other engineers' tests): the load average is printed with
every row, and the figures to trust are ratios within one run. Exit code 0 when the target
(``--target``, default 30 robots, under 1 % missed) is met.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

from drivers.mcap_log.reader import read_log
from sim_hil.scenario import Scenario, parse_scenario
from sim_hil.sitl.runner import Progress, run_sitl

CONTROL_HZ = 20.0
MISSED_LIMIT = 0.01
TARGET_ROBOTS = 30


def capacity_scenario(
    count: int,
    graph: str,
    pose_hz: float = CONTROL_HZ,
    zenoh_mode: str = "peer",
    security: str = "mtls",
    *,
    agents_per_process: int = 1,
) -> Scenario:
    """N blimps seeking a lamp 6 m away: seeking throughout, never stopping at the goal."""
    return parse_scenario(
        {
            "name": f"capacity_{count}",
            "description": f"{count} blimps, light field, {graph} graph (sitl_capacity benchmark)",
            "seed": 5,
            "field": {
                "kind": "light",
                "source_m": [6.0, 0.0],
                "power": 200.0,
                "height_m": 1.0,
                "ambient": 20.0,
            },
            "swarm": {
                "random": {
                    "count": count,
                    "center_m": [0.0, 0.0],
                    "radius_m": 0.45 * math.sqrt(count),
                    "min_separation_m": 0.3,
                },
                "initial_heading": [1.0, 0.0],
            },
            # 4 nearest of 4 robots would be everyone: the complete graph is the same thing
            "graph": {"kind": "knn", "k": 4}
            if graph == "knn" and count > 4
            else {"kind": "complete"},
            "vehicle": {
                "kind": "blimp",
                "time_constant_s": 1.5,
                "max_speed_mps": 0.3,
                "max_accel_mps2": 0.2,
            },
            "controller": {
                "mission": {"kind": "source_seeking", "k1": 12.0},
                "perception": {"epsilon": 0.01},
                "measurement": {"kind": "inverse_intensity", "saturation": 60000.0},
                "filter": {
                    "kind": "kalman",
                    "process_accel_std": 0.002,
                    "relative_noise": 0.05,
                    "noise_floor": 0.0001,
                    "max_prediction_s": 1.0,
                },
                "speed_limit": {"max_speed_mps": 0.3, "profile": "tanh"},
                "formation": {"gain": 0.3, "spacing_m": 0.6, "axes": ["q", "n"]},
            },
            "sensing": {
                "light_noise_relative": 0.05,
                "dropout_probability": 0.2,
                "position_noise_m": 0.02,
            },
            "run": {"dt_s": 1.0 / CONTROL_HZ, "duration_s": 600.0},
            "criteria": {"kind": "source_seeking", "goal_radius_m": 0.4},
            "process": {
                "control_rate_hz": CONTROL_HZ,
                "pose_rate_hz": pose_hz,
                "zenoh_mode": zenoh_mode,
                "autopilot_profile": "ardupilot_copter",
                "security": security,
                "agents_per_process": agents_per_process,
            },
        }
    )


# ---------------------------------------------------------------- CPU and memory of the children
def role_of(process: psutil.Process) -> str:
    """'vehicles', 'gcs', 'agent-rK' or 'agent-rK..rM' (the robots an agent process hosts,
    as the runner names it), from the command line the runner gave the child."""
    argv = process.cmdline()
    if "sitl-vehicle" in argv:
        return "vehicles"
    if "gcs" in argv:
        return "gcs"
    if "agent" in argv:
        robots = [Path(argv[i + 1]).stem for i, arg in enumerate(argv) if arg == "--config"]
        return "agent-" + (robots[0] if len(robots) == 1 else f"{robots[0]}..{robots[-1]}")
    return "other:" + " ".join(argv[:4])


def is_agent_process(role: str) -> bool:
    return role.startswith("agent-")


def hosts_first_robot(role: str) -> bool:
    """The agent process that runs r1 (its threads are the ones broken down)."""
    return role == "agent-r1" or role.startswith("agent-r1..")


def cpu_seconds(process: psutil.Process) -> float:
    """User + system CPU time of a process and its descendants [s]."""
    total = 0.0
    for p in [process, *process.children(recursive=True)]:
        try:
            times = p.cpu_times()
            total += times.user + times.system
        except psutil.NoSuchProcess:
            pass
    return total


CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
THREAD_ROLES = ("agent-r1", "vehicles", "gcs")
"""The processes whose threads are broken down; agent-r1 is the one that hosts r1."""


def thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU time per thread [s], from /proc: 'main', Zenoh's named threads (tx-0, rx-1, ...),
    and the other Python threads by id ('py-<tid>'; Python 3.11 does not name OS threads)."""
    times = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            comm = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        tid = int(task.name)
        label = "main" if tid == pid else comm if not comm.startswith("python") else f"py-{tid}"
        times[label] = (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S
    return times


def machine_busy_s() -> float:
    times = psutil.cpu_times()
    return sum(times) - times.idle - getattr(times, "iowait", 0.0)


@dataclass
class Snapshot:
    wall_s: float
    monotonic_s: float
    cpu_s: dict[str, float]
    machine_busy_s: float
    loadavg: tuple[float, float, float]
    threads_s: dict[str, dict[str, float]]


@dataclass
class Sampler:
    """Called with the runner's progress; snapshots the children at the window's two ends."""

    warmup_s: float
    steady_s: float
    start: Snapshot | None = None
    end: Snapshot | None = None
    rss_mb: dict[str, float] = field(default_factory=dict)
    uss_mb: dict[str, float] = field(default_factory=dict)

    def __call__(self, progress: Progress) -> None:
        if self.start is None and progress.elapsed_s >= self.warmup_s:
            self.start = self.snapshot()
        elif (
            self.start is not None
            and self.end is None
            and progress.elapsed_s >= self.warmup_s + self.steady_s
        ):
            self.end = self.snapshot()
            for child in psutil.Process().children():
                try:  # a child that died is skipped here; the runner reports it
                    role, memory = role_of(child), child.memory_full_info()
                except psutil.Error:
                    continue
                self.rss_mb[role] = memory.rss / 2**20
                self.uss_mb[role] = memory.uss / 2**20

    @staticmethod
    def snapshot() -> Snapshot:
        cpu, threads = {}, {}
        for child in psutil.Process().children():
            try:
                role = role_of(child)
                cpu[role] = cpu_seconds(child)
                if hosts_first_robot(role):
                    threads["agent-r1"] = thread_cpu_s(child.pid)
                elif role in THREAD_ROLES:
                    threads[role] = thread_cpu_s(child.pid)
            except (psutil.Error, FileNotFoundError):
                continue
        me = psutil.Process().cpu_times()
        cpu["runner"] = me.user + me.system
        return Snapshot(
            time.time(), time.monotonic(), cpu, machine_busy_s(), os.getloadavg(), threads
        )

    def thread_breakdown(self, role: str, top: int = 6) -> str:
        """The busiest threads of one process over the window, in % of one core."""
        assert self.start is not None
        assert self.end is not None
        wall = self.end.monotonic_s - self.start.monotonic_s
        before = self.start.threads_s.get(role, {})
        used = {
            label: 100.0 * (t - before.get(label, 0.0)) / wall
            for label, t in self.end.threads_s.get(role, {}).items()
        }
        busiest = sorted(used.items(), key=lambda kv: -kv[1])[:top]
        return ", ".join(f"{label} {pct:.1f}" for label, pct in busiest)

    def cpu_percent(self, role: str) -> float:
        assert self.start is not None
        assert self.end is not None
        wall = self.end.monotonic_s - self.start.monotonic_s
        used = self.end.cpu_s.get(role, math.nan) - self.start.cpu_s.get(role, math.nan)
        return 100.0 * used / wall


# ---------------------------------------------------------------- deadlines from the black boxes
@dataclass
class RobotDeadlines:
    robot_id: str
    ticks: int
    missed: int
    late: int
    rates_hz: list[float]

    @property
    def missed_fraction(self) -> float:
        return self.missed / max(1, self.ticks + self.missed)


def robot_deadlines(blackbox_dir: Path, robot_id: str, t0_s: float, t1_s: float) -> RobotDeadlines:
    """The robot's ticks whose start (agent monotonic clock = ours) lies in [t0, t1]."""
    records = []
    for path in sorted(blackbox_dir.glob(f"blackbox-{robot_id}_*.mcap")):
        for message in read_log(path).messages:
            if message.topic == "tick":
                doc = message.json()
                if t0_s <= doc["t_s"] <= t1_s:
                    records.append(doc)
    records.sort(key=lambda d: d["t_s"])
    if len(records) < 2:
        return RobotDeadlines(robot_id, 0, 0, 0, [])
    times = np.array([d["t_s"] for d in records])
    late = int(np.count_nonzero(np.diff(times) > 1.5 / CONTROL_HZ))
    missed = records[-1]["deadline_overruns"] - records[0]["deadline_overruns"]
    return RobotDeadlines(
        robot_id, len(records) - 1, missed, late, [d["loop_rate_hz"] for d in records]
    )


# ---------------------------------------------------------------- one swarm size
@dataclass
class Row:
    count: int
    missed_pct: float
    worst_pct: float
    worst_robot: str
    late_pct: float
    rate_p50_hz: float
    rate_p5_hz: float
    agent_cpu_pct: float
    agent_rss_mb: float
    agent_uss_mb: float
    fleet_cpu_pct: float
    gcs_cpu_pct: float
    runner_cpu_pct: float
    machine_cpu_pct: float
    others_cpu_pct: float
    load_start: float
    load_end: float
    note: str = ""
    threads: dict[str, str] = field(default_factory=dict)


def measure(
    count: int,
    graph: str,
    warmup_s: float,
    steady_s: float,
    out: Path,
    *,
    pose_hz: float = CONTROL_HZ,
    zenoh_mode: str = "peer",
    security: str = "mtls",
    agents_per_process: int = 1,
) -> Row:
    scenario = capacity_scenario(
        count, graph, pose_hz, zenoh_mode, security, agents_per_process=agents_per_process
    )
    sampler = Sampler(warmup_s, steady_s)
    result = run_sitl(
        scenario,
        out,
        duration_s=warmup_s + steady_s + 1.0,
        stop_at_goal=False,
        on_progress=sampler,
        ready_timeout_s=240.0,
    )
    nan = math.nan
    if result.failure is not None or sampler.start is None or sampler.end is None:
        why = result.stopped_because
        if result.failure is not None:
            last = (result.failure.log_tail.strip().splitlines() or [""])[-1]
            why = f"{result.failure.name} exit {result.failure.returncode}: {last[-160:]}"
        return Row(
            count,
            nan,
            nan,
            "-",
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            nan,
            load_start=nan,
            load_end=os.getloadavg()[0],
            note=f"FAILED: {why}",
        )
    start, end = sampler.start, sampler.end
    robots = [
        robot_deadlines(out / "blackbox", f"r{i + 1}", start.monotonic_s, end.monotonic_s)
        for i in range(count)
    ]
    ticks = sum(r.ticks for r in robots)
    missed = sum(r.missed for r in robots)
    worst = max(robots, key=lambda r: r.missed_fraction)
    rates = np.concatenate([r.rates_hz for r in robots])
    agents = [role for role in start.cpu_s if is_agent_process(role)]
    ours = sum(sampler.cpu_percent(role) for role in start.cpu_s)
    wall = end.monotonic_s - start.monotonic_s
    machine = 100.0 * (end.machine_busy_s - start.machine_busy_s) / wall
    silent = [r.robot_id for r in robots if r.ticks == 0]
    return Row(
        count=count,
        missed_pct=100.0 * missed / max(1, ticks + missed),
        worst_pct=100.0 * worst.missed_fraction,
        worst_robot=worst.robot_id,
        late_pct=100.0 * sum(r.late for r in robots) / max(1, ticks),
        rate_p50_hz=float(np.percentile(rates, 50)),
        rate_p5_hz=float(np.percentile(rates, 5)),
        # Per robot: the agent processes' totals over the robots they host.
        agent_cpu_pct=sum(sampler.cpu_percent(a) for a in agents) / count,
        agent_rss_mb=sum(sampler.rss_mb.get(a, nan) for a in agents) / count,
        agent_uss_mb=sum(sampler.uss_mb.get(a, nan) for a in agents) / count,
        fleet_cpu_pct=sampler.cpu_percent("vehicles"),
        gcs_cpu_pct=sampler.cpu_percent("gcs"),
        runner_cpu_pct=sampler.cpu_percent("runner"),
        machine_cpu_pct=machine,
        others_cpu_pct=machine - ours,
        load_start=start.loadavg[0],
        load_end=end.loadavg[0],
        note=f"no ticks from {silent}" if silent else "",
        threads={role: sampler.thread_breakdown(role) for role in THREAD_ROLES},
    )


# ---------------------------------------------------------------- profiling one agent
# Written into a scratch folder put on the children's PYTHONPATH: Python imports
# sitecustomize at start-up, before ``swarm agent`` runs, so the one agent whose command line
# names the robot's config profiles its main thread (the control loop) with cProfile and
# writes the stats when it exits; every other process is untouched.
SITECUSTOMIZE = """
import os
_robot = os.environ.get("SITL_CAPACITY_PROFILE_ROBOT")
_argv = open("/proc/self/cmdline", "rb").read().split(b"\\0")
if _robot and b"agent" in _argv and any(a.endswith(f"/{_robot}.yaml".encode()) for a in _argv):
    import atexit, cProfile
    _profile = cProfile.Profile()
    _profile.enable()
    def _dump():
        _profile.disable()
        _profile.dump_stats(os.environ["SITL_CAPACITY_PROFILE_OUT"])
    atexit.register(_dump)
    _os_exit = os._exit
    def _dump_then_exit(code):  # swarm agent leaves with os._exit, which skips atexit
        _dump()
        _os_exit(code)
    os._exit = _dump_then_exit
"""


def enable_profile(robot_id: str, scratch: Path) -> Path:
    """Make the children profile ``robot_id``'s agent; returns where its stats will be
    (``python -m pstats`` reads them)."""
    folder = scratch / "profile_hook"
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "sitecustomize.py").write_text(SITECUSTOMIZE)
    stats = scratch / f"agent-{robot_id}.prof"
    stats.unlink(missing_ok=True)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        [str(folder), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    os.environ["SITL_CAPACITY_PROFILE_ROBOT"] = robot_id
    os.environ["SITL_CAPACITY_PROFILE_OUT"] = str(stats)
    return stats


def print_profile(stats_path: Path, top: int) -> None:
    """Where the control loop's time goes: Agent.tick's callees, two levels, per tick."""
    import pstats

    if not stats_path.exists():
        print(f"no profile written at {stats_path}")
        return
    table = pstats.Stats(str(stats_path)).stats  # type: ignore[attr-defined]
    ticks = [key for key in table if key[2] == "tick" and key[0].endswith("onboard/agent.py")]
    if not ticks:
        print("the profile has no Agent.tick")
        return
    tick = ticks[0]
    calls, cumulative = table[tick][1], table[tick][3]

    def callees(caller: tuple[str, int, str]) -> list[tuple[float, tuple[str, int, str]]]:
        found = [(entry[4][caller][3], key) for key, entry in table.items() if caller in entry[4]]
        return sorted(found, reverse=True)

    def name(key: tuple[str, int, str]) -> str:
        where = key[0].split("/work/main/")[-1].split("site-packages/")[-1]
        return f"{key[2]} ({where}:{key[1]})" if key[0] != "~" else key[2]

    print(
        f"Agent.tick under cProfile: {calls} ticks, {1e3 * cumulative / calls:.3f} ms each "
        f"(cProfile inflates Python-heavy code; compare the shares)"
    )
    for seconds, key in callees(tick)[:top]:
        print(f"  {1e3 * seconds / calls:7.3f} ms {100 * seconds / cumulative:5.1f} %  {name(key)}")
        for inner, sub in callees(key)[:3]:
            print(f"      {1e3 * inner / calls:7.3f} ms  {name(sub)}")


def print_cpu_budget(rows: list[Row]) -> None:
    """Our CPU (all processes of the run) against N, and the N where it alone fills 2 cores.

    On a shared machine the missed-deadline crossing depends on what the others run; this
    is the part that does not. Only the rows that ran in real time (under 1 % missed) got all
    the CPU they asked for; once the machine is saturated our CPU is capped and the agents
    skip ticks, so those rows say nothing about demand. A straight line through the
    real-time rows, solved for the machine's 200 %, is an upper bound on an idle machine's
    capacity: deadlines are missed before a machine is 100 % busy."""
    good = [r for r in rows if math.isfinite(r.machine_cpu_pct)]
    for row in good:
        ours = row.machine_cpu_pct - row.others_cpu_pct
        print(
            f"  N = {row.count:>2}: our CPU {ours:6.1f} % of one core, "
            f"{ours / row.count:5.2f} % per robot (agent {row.agent_cpu_pct:.2f} + shares "
            f"of fleet, gcs, runner {(ours / row.count) - row.agent_cpu_pct:.2f})"
            + ("" if row.missed_pct < 100 * MISSED_LIMIT else "  (not real time: capped)")
        )
    real_time = [r for r in good if r.missed_pct < 100 * MISSED_LIMIT]
    if len({r.count for r in real_time}) < 2:
        return
    counts = np.array([r.count for r in real_time], dtype=float)
    demand = np.array([r.machine_cpu_pct - r.others_cpu_pct for r in real_time])
    slope, intercept = (float(c) for c in np.polyfit(counts, demand, 1))
    print(
        f"real-time rows: our CPU ≈ {intercept:.1f} + {slope:.2f} N % of one core; "
        f"it alone fills both cores (200 %) at N ≈ {(200.0 - intercept) / slope:.1f}"
    )


def crossing(rows: list[Row], value: str) -> tuple[int, int | None]:
    """The largest N before the first one at or over 1 % (NaN = failed counts as over)."""
    under = 0
    for row in sorted(rows, key=lambda r: r.count):
        figure = getattr(row, value)
        if not figure < 100 * MISSED_LIMIT:
            return under, row.count
        under = row.count
    return under, None


HEADER = (
    f"{'N':>3} {'missed%':>8} {'worst%':>12} {'late%':>6} {'rate p50/p5 Hz':>15} "
    f"{'CPU%/agent':>10} {'RSS MB/ag':>9} {'USS MB/ag':>9} {'fleet CPU%':>10} "
    f"{'gcs CPU%':>8} {'runner%':>7} {'machine%':>8} {'others%':>7} {'load1 s/e':>11}"
)


def format_row(row: Row) -> str:
    return (
        f"{row.count:>3} {row.missed_pct:>8.2f} {row.worst_pct:>6.2f} {row.worst_robot:>5} "
        f"{row.late_pct:>6.2f} {row.rate_p50_hz:>7.2f}/{row.rate_p5_hz:<7.2f} "
        f"{row.agent_cpu_pct:>10.1f} {row.agent_rss_mb:>9.1f} {row.agent_uss_mb:>9.1f} "
        f"{row.fleet_cpu_pct:>10.1f} {row.gcs_cpu_pct:>8.1f} {row.runner_cpu_pct:>7.1f} "
        f"{row.machine_cpu_pct:>8.0f} {row.others_cpu_pct:>7.0f} "
        f"{row.load_start:>5.2f}/{row.load_end:<5.2f} {row.note}"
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
    parser.add_argument("--counts", default="4,8,12,16,20,24", help="swarm sizes, comma-separated")
    parser.add_argument(
        "--warmup-s",
        type=float,
        default=8.0,
        help="after every agent is ready, before the window [s]",
    )
    parser.add_argument("--steady-s", type=float, default=35.0, help="measured window [s]")
    parser.add_argument("--graph", choices=["knn", "complete"], default="knn")
    parser.add_argument(
        "--pose-hz",
        type=float,
        default=CONTROL_HZ,
        help="rate each robot publishes its pose to the others (the N² "
        "traffic; the own pose is read every control tick regardless)",
    )
    parser.add_argument(
        "--zenoh-mode",
        choices=["peer", "router"],
        default="peer",
        help="process.zenoh_mode: the embedded peer mesh, or a router in the "
        "runner with every process its client",
    )
    parser.add_argument(
        "--security",
        choices=["mtls", "none"],
        default="mtls",
        help="process.security: mutual TLS and access control (the default, "
        "as deployed), or the open network, to see what security costs",
    )
    parser.add_argument(
        "--agents-per-process",
        type=int,
        default=1,
        help="process.agents_per_process: robots' agents hosted in each agent process",
    )
    parser.add_argument(
        "--target",
        type=int,
        default=TARGET_ROBOTS,
        help="the swarm size that must run under 1 %% missed for exit code 0",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="keep each run's directory here (default: a temporary one)",
    )
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    parser.add_argument(
        "--profile-robot",
        default=None,
        metavar="ROBOT_ID",
        help="profile this robot's control loop with cProfile (e.g. r1) and "
        "print where its tick time goes; use with one --counts value",
    )
    args = parser.parse_args()
    counts = [int(c) for c in args.counts.split(",")]
    graph = "4-nearest" if args.graph == "knn" else "complete"
    print(
        f"SITL capacity at {CONTROL_HZ:.0f} Hz control, poses exchanged at "
        f"{min(args.pose_hz, CONTROL_HZ):g} Hz over Zenoh {args.zenoh_mode} "
        f"({'mutual TLS' if args.security == 'mtls' else 'OPEN network'}), {graph} graph, "
        "blimps on "
        f"ardupilot_copter SITL, light field; window {args.steady_s:.0f} s after "
        f"{args.warmup_s:.0f} s warm-up; {args.agents_per_process} agent(s) per process; "
        f"{psutil.cpu_count()} CPUs, load average at start "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; code {code_version()}"
    )
    print("CPU in % of one core (machine = 200 when both cores are busy); memory in MiB")
    print(HEADER, flush=True)
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="sitl_capacity_") as scratch:
        base = args.out or Path(scratch)
        base.mkdir(parents=True, exist_ok=True)
        profile = None if args.profile_robot is None else enable_profile(args.profile_robot, base)
        for count in counts:
            row = measure(
                count,
                args.graph,
                args.warmup_s,
                args.steady_s,
                base / f"n{count:02d}-{args.graph}",
                pose_hz=args.pose_hz,
                zenoh_mode=args.zenoh_mode,
                security=args.security,
                agents_per_process=args.agents_per_process,
            )
            rows.append(row)
            print(format_row(row), flush=True)
        print(
            "busiest threads over the window, % of one core (main = the agent's control "
            "loop; tx/rx/net/acc/app = Zenoh; py-<tid> = other Python threads):"
        )
        for row in rows:
            for role, text in row.threads.items():
                print(f"  N = {row.count:>2} {role:>9}: {text}")
        if profile is not None:
            print_profile(profile, top=12)
    if args.json is not None:
        args.json.write_text(json.dumps([row.__dict__ for row in rows], indent=2) + "\n")
    largest = 0
    for label, value in (("swarm", "missed_pct"), ("worst robot", "worst_pct")):
        under, crossed = crossing(rows, value)
        where = (
            "not crossed up to the largest N measured"
            if crossed is None
            else f"crosses 1 % between N = {under} and N = {crossed}"
        )
        print(f"missed deadlines ({label}): under 1 % up to N = {under}; {where}")
        largest = under if label == "swarm" else largest
    print_cpu_budget(rows)
    print(
        f"target {args.target} robots under 1 % (swarm): "
        f"{'met' if largest >= args.target else 'MISSED'}; load average at end "
        f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}"
    )
    raise SystemExit(0 if largest >= args.target else 1)


if __name__ == "__main__":
    main()
