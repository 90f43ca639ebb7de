"""Three agent processes, SITL vehicles and the ground station on 127.0.0.1; the station is
SIGKILLed mid-run. Issue 4, point 13, asserted from the recordings.

One flight, shared by the tests of this module: three blimps (simulated light sensors, SITL
vehicles over MAVLink, poses over Zenoh) seek a lamp that is about 20 s away at their top
speed, with no stopping rule, so every robot keeps moving and nothing but a fault can make
it hold. The processes are the
ones ``swarm sitl`` starts, from the same plan (sim_hil.sitl.plan) and supervisor
(sim_hil.sitl.processes), driven here step by step because the test must kill the ground
station in the middle, which the runner (rightly) treats as a failed run. The test process
holds the Zenoh rendezvous, as the runner does, and follows the poses as a monitor.

What is checked afterwards, from the files alone:
- the agents exchanged poses (each tick's neighbours are the two others) and moved, towards
  the lamp;
- the ground station's MCAP, SIGKILLed, is readable and holds every robot's pose and
  telemetry up to shortly before the kill;
- every robot's black box re-executes through onboard.reexecute with zero deviation;
- after the kill each agent's control loop ticks as it did before (rate, late ticks,
  overruns), with no stall from the kill and no hold, and its re-execution stays exact.

The machine is shared and loaded (3 agents, the vehicles and the station on 2 cores, with
other test runs), so timing is compared per robot with its own window before the kill; and
since poses go out DROP, a rare tick without a neighbour's pose is allowed for.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pytest
import yaml
from waiting import scaled, wait_for

from drivers.mcap_log.errors import TruncatedLogError
from drivers.mcap_log.reader import LoggedMessage, RecoveredLog, read_log
from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.session import open_session
from onboard.blackbox import CONFIG_TOPIC, TICK_TOPIC
from onboard.reexecute import reexecute
from sim_hil.scenario import Scenario, parse_scenario
from sim_hil.sitl.plan import agent_config_for, plan_swarm
from sim_hil.sitl.processes import Child, Supervisor, swarm_argv
from sim_hil.sitl.runner import (
    LiveSwarm,
    _start_vehicles,
    _wait_for_file,
    free_tcp_port,
    give_go,
)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(400)]

SWARM_ID = "proc"
CONTROL_HZ = 20.0
PERIOD_S = 1.0 / CONTROL_HZ
BEFORE_KILL_S = 10.0  # of flight with every robot moving, before the station is killed
AFTER_KILL_S = 10.0
KILL_EFFECT_S = 2.0  # after the kill, where its effect on the agents would show
SETTLED_S = 1.0  # after every robot is seen moving, before the windows compared start
# A BLOCK put waiting on the dead station would stall the loop for block_timeout_s (0.5 s,
# drivers.zenoh_link.config) before Zenoh closes the link: a gap this long is that stall.
STALL_S = 0.4
READY_TIMEOUT_S = scaled(120.0)  # three agents importing and compiling on a loaded machine
STOP_GRACE_S = scaled(30.0)
LAMP_M = (3.0, 2.5)
# blimp_room's first three blimps and its lamp moved 5.6 m away from them: at 0.3 m/s they
# are still on their way at the end, and without stop_below_z nothing makes them hold.
SCENARIO: dict[str, Any] = {
    "name": "three_blimps_gcs_killed",
    "description": "3 blimps head for a lamp while the ground station is killed",
    "seed": 11,
    "field": {
        "kind": "light",
        "source_m": list(LAMP_M),
        "power": 200.0,
        "height_m": 1.0,
        "ambient": 20.0,
    },
    "swarm": {
        "positions_m": [[-1.5, -0.7], [-1.3, -1.2], [-1.0, -1.6]],
        "initial_heading": [1.0, 0.0],
    },
    "graph": {"kind": "complete"},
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
    "sensing": {"light_noise_relative": 0.05, "dropout_probability": 0.2, "position_noise_m": 0.02},
    "run": {"dt_s": PERIOD_S, "duration_s": 60.0},
    "criteria": {"kind": "source_seeking", "goal_radius_m": 0.4},
    "process": {"control_rate_hz": CONTROL_HZ, "autopilot_profile": "ardupilot_copter"},
}


@dataclass
class Flight:
    out: Path
    robot_ids: list[str]
    moving_wall_s: float  # every robot seen moving on Zenoh
    kill_wall_s: float  # the ground station SIGKILLed
    stop_wall_s: float  # SIGTERM sent to every agent
    agents_exit_s: float  # from that SIGTERM until the last agent had exited
    exit_codes: dict[str, int | None]
    processes: list[psutil.Process]  # every process started, and theirs, seen mid-flight
    gcs_exit_code: int | None


@dataclass
class BlackBox:
    config: dict[str, Any]
    ticks: list[LoggedMessage]
    log: RecoveredLog

    def tick_docs(self) -> list[dict[str, Any]]:
        return [m.json() for m in self.ticks]


def fly_until(agents: list[Child], vehicles: Child, until_s: float) -> None:
    """Let the mission run until ``until_s`` (monotonic); fail if an agent or vehicle dies."""
    while time.monotonic() < until_s:
        for child in [*agents, vehicles]:
            code = child.returncode()
            if code is not None:
                pytest.fail(f"{child.name} exited with {code} mid-flight:\n{child.tail()}")
        time.sleep(0.1)


def wait_until_all_move(live: LiveSwarm, agents: list[Child], timeout_s: float) -> None:
    """Readiness: every robot is alive on Zenoh and moving at more than 5 cm/s."""
    deadline = time.monotonic() + timeout_s
    while True:
        live.drain()
        with live.lock:
            moving = bool(np.all(live.speeds > 0.05)) and len(live.alive) == len(live.index)
        if moving:
            return
        for child in agents:
            if child.returncode() is not None:
                pytest.fail(f"{child.name} exited:\n{child.tail()}")
        if time.monotonic() > deadline:
            pytest.fail(f"robots not all moving within {timeout_s} s: speeds {live.speeds}")
        time.sleep(0.1)


def write_yaml(path: Path, document: dict[str, Any]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(document))
    return path


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    out = tmp_path_factory.mktemp("swarm_processes")
    scenario: Scenario = parse_scenario(SCENARIO)
    rendezvous = free_tcp_port()
    plan = plan_swarm(
        scenario, swarm_id=SWARM_ID, zenoh_port=rendezvous, blackbox_dir=str(out / "blackbox")
    )
    zenoh_config = ZenohConfig.model_validate(
        {"swarm_id": SWARM_ID, "session": {"kind": "embedded", "rendezvous_port": rendezvous}}
    )
    zenoh_path = write_yaml(out / "zenoh.yaml", {"zenoh": zenoh_config.model_dump(mode="json")})
    live = LiveSwarm(plan.robot_ids)
    processes: list[psutil.Process] = []
    with open_session(zenoh_config) as session, Supervisor(out / "logs") as supervisor:
        subscribers = live.subscribe(session, SWARM_ID)
        try:
            ports = _start_vehicles(plan, out, supervisor, READY_TIMEOUT_S)
            assert ports is not None
            vehicles = supervisor.children[0]
            gcs = supervisor.start(
                "gcs",
                swarm_argv(
                    "gcs",
                    "--zenoh-config",
                    str(zenoh_path),
                    "--out",
                    str(out / "gcs"),
                    "--no-tui",
                    "--no-rerun",
                ),
            )
            _wait_for_file(out / "gcs", "*.mcap", gcs, READY_TIMEOUT_S)
            agents = []
            for document, port in zip(plan.agent_documents, ports, strict=True):
                config = agent_config_for(document, port)
                path = write_yaml(
                    out / "configs" / f"{config.robot_id}.yaml", config.model_dump(mode="json")
                )
                agents.append(
                    supervisor.start(
                        f"agent-{config.robot_id}", swarm_argv("agent", "--config", str(path))
                    )
                )
            for child in agents:
                child.wait_for(r"AGENT-READY", READY_TIMEOUT_S)
            give_go(agents, live, READY_TIMEOUT_S)
            wait_until_all_move(live, agents, READY_TIMEOUT_S)
            for pid in supervisor.pids():
                started = psutil.Process(pid)
                processes += [started, *started.children(recursive=True)]
            moving_wall_s = time.time()
            fly_until(agents, vehicles, time.monotonic() + BEFORE_KILL_S)

            assert gcs.pid is not None
            assert gcs.returncode() is None, "the ground station died before the kill"
            os.kill(gcs.pid, signal.SIGKILL)  # by PID: the station this test started
            kill_wall_s = time.time()
            assert gcs.process is not None
            gcs_exit_code = gcs.process.wait(timeout=scaled(10.0))

            fly_until(agents, vehicles, time.monotonic() + AFTER_KILL_S)
            # All agents at once, so none flies on without the others while they stop; then
            # everything else. Each hands its vehicle back on the way out.
            stop_wall_s = time.time()
            for child in agents:
                assert child.process is not None
                child.process.send_signal(signal.SIGTERM)
            exit_codes = {child.name: child.stop(grace_s=STOP_GRACE_S) for child in agents}
            agents_exit_s = time.time() - stop_wall_s
        finally:
            for subscriber in subscribers:
                subscriber.undeclare()
            supervisor.stop_all()
    return Flight(
        out,
        plan.robot_ids,
        moving_wall_s,
        kill_wall_s,
        stop_wall_s,
        agents_exit_s,
        exit_codes,
        processes,
        gcs_exit_code,
    )


@pytest.fixture(scope="module")
def black_boxes(flight: Flight) -> dict[str, BlackBox]:
    boxes = {}
    for robot_id in flight.robot_ids:
        files = sorted((flight.out / "blackbox").glob(f"blackbox-{robot_id}_*.mcap"))
        assert len(files) == 1, files  # far below the rotation size
        log = read_log(files[0])
        configs = [m for m in log.messages if m.topic == CONFIG_TOPIC]
        assert len(configs) == 1
        ticks = [m for m in log.messages if m.topic == TICK_TOPIC]
        boxes[robot_id] = BlackBox(configs[0].json(), ticks, log)
    return boxes


@pytest.fixture(scope="module")
def gcs_log(flight: Flight) -> RecoveredLog:
    files = sorted((flight.out / "gcs").glob("*.mcap"))
    assert len(files) == 1, files
    return read_log(files[0])


def ticks_between(box: BlackBox, start_wall_s: float, end_wall_s: float) -> list[dict[str, Any]]:
    """Tick records logged in [start, end) on the wall clock (agents and test share a host)."""
    return [m.json() for m in box.ticks if start_wall_s <= m.log_time_s < end_wall_s]


def before_kill(flight: Flight, box: BlackBox) -> list[dict[str, Any]]:
    return ticks_between(box, flight.moving_wall_s + SETTLED_S, flight.kill_wall_s)


def after_kill(flight: Flight, box: BlackBox) -> list[dict[str, Any]]:
    return ticks_between(box, flight.kill_wall_s, flight.stop_wall_s)


def periods_run(window: list[dict[str, Any]]) -> int:
    """Control periods the loop went through in ``window``: ticked, or skipped and counted.

    A late tick runs at once and the schedule skips the periods it missed, counting them as
    deadline overruns (onboard.agent), so a loaded but live loop accounts for every period;
    a loop that hung or ran without its schedule does not.
    """
    return len(window) + window[-1]["deadline_overruns"] - window[0]["deadline_overruns"]


def fully_informed(tick: dict[str, Any], others: list[str]) -> bool:
    """The tick commanded a velocity from both other robots' poses."""
    return (
        tick["sent"] == "velocity" and sorted(n["robot_id"] for n in tick["neighbours"]) == others
    )


@dataclass
class LoopTiming:
    """How a control loop ran over a window of consecutive ticks."""

    rate_hz: float
    late_per_s: float  # ticks at least two periods after the previous one (a skipped period)
    overruns_per_s: float

    @classmethod
    def of(cls, window: list[dict[str, Any]]) -> LoopTiming:
        times = np.array([t["t_s"] for t in window])
        span_s = float(times[-1] - times[0])
        gaps = np.diff(times)
        overruns = window[-1]["deadline_overruns"] - window[0]["deadline_overruns"]
        return cls(
            rate_hz=(len(times) - 1) / span_s,
            late_per_s=int(np.count_nonzero(gaps >= 2 * PERIOD_S)) / span_s,
            overruns_per_s=overruns / span_s,
        )


def test_every_process_stopped_cleanly_and_nothing_is_left(flight: Flight) -> None:
    assert flight.gcs_exit_code == -signal.SIGKILL
    assert flight.exit_codes == {f"agent-{rid}": 0 for rid in flight.robot_ids}
    assert len(flight.processes) >= 1 + 1 + len(flight.robot_ids)  # vehicles, gcs, agents

    def alive(process: psutil.Process) -> bool:
        # is_running() compares creation times too, so a recycled PID does not count.
        try:
            return process.is_running() and process.status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False

    def left() -> list[int]:
        return [p.pid for p in flight.processes if alive(p)]

    wait_for(
        lambda: not left(), 20.0, "every process started to have exited", last_seen=left, poll_s=0.1
    )


def test_agents_exchange_poses_and_move_towards_the_lamp(
    flight: Flight, black_boxes: dict[str, BlackBox]
) -> None:
    centre_start, centre_end = [], []
    for robot_id, box in black_boxes.items():
        flying = before_kill(flight, box) + after_kill(flight, box)
        # The loop ran the whole flight (late ticks under load skip periods, counted).
        expected = (BEFORE_KILL_S + AFTER_KILL_S - SETTLED_S) * CONTROL_HZ
        assert periods_run(flying) >= 0.98 * expected, (robot_id, periods_run(flying))
        others = sorted(set(flight.robot_ids) - {robot_id})
        # The ticks commanded a velocity from both other robots' poses: all of them but the
        # rare one where a neighbour's poses were late or dropped (DROP) for max_pose_age_s.
        informed = sum(fully_informed(t, others) for t in flying)
        assert informed >= 0.99 * len(flying), (robot_id, informed, len(flying))
        track = np.array([(t["own_pose"]["north_m"], t["own_pose"]["east_m"]) for t in flying])
        path_m = float(np.linalg.norm(np.diff(track, axis=0), axis=1).sum())
        assert path_m > 3.0, (robot_id, path_m)  # 0.2-0.3 m/s for 19 s: measured 4.3-4.9 m
        centre_start.append(track[0])
        centre_end.append(track[-1])
    # The swarm meanders while its body frame turns (lockstep does too), but it gains on the
    # lamp: measured 1.5 m and 2.3 m closer in 19 s.
    lamp = np.array(LAMP_M)
    closer_m = np.linalg.norm(np.mean(centre_start, axis=0) - lamp) - np.linalg.norm(
        np.mean(centre_end, axis=0) - lamp
    )
    assert closer_m > 0.5, closer_m


def test_ground_station_recorded_every_robot_until_it_was_killed(
    flight: Flight, gcs_log: RecoveredLog
) -> None:
    assert isinstance(gcs_log.problem, TruncatedLogError)  # no summary: it was killed
    for robot_id in flight.robot_ids:
        for topic in ("pose", "telemetry"):
            times = [
                m.log_time_s
                for m in gcs_log.messages
                if m.robot_id == robot_id and m.topic == topic
            ]
            assert len(times) >= BEFORE_KILL_S * 5, (robot_id, topic)
            assert max(times) < flight.kill_wall_s
            # Bounded loss: the recording reaches to near the SIGKILL. The writer closes
            # chunks by age (0.3 s, flusher 0.1 s; measured 0.05 s here unloaded); the bound
            # leaves a starved station room. Without the age flush the station loses
            # everything since its last full 256 KiB chunk: at this swarm's ~30 kB/s one
            # fills every ~8 s, and 3 s were lost in the run measured.
            assert flight.kill_wall_s - max(times) < 2.0, (robot_id, topic)
    poses = [m.json() for m in gcs_log.messages if m.topic == "pose" and m.robot_id == "r1"]
    assert (
        math.hypot(
            poses[-1]["north_m"] - poses[0]["north_m"], poses[-1]["east_m"] - poses[0]["east_m"]
        )
        > 1.0
    )


def test_every_black_box_reexecutes_with_zero_deviation(
    flight: Flight, black_boxes: dict[str, BlackBox]
) -> None:
    for robot_id, box in black_boxes.items():
        assert box.log.complete, box.log.problem  # the agent closed it on its way out
        result = reexecute(robot_id, box.config, box.tick_docs())
        # All of the run, the flight and more (counting the periods late ticks skipped).
        assert result.ticks == len(box.ticks)
        assert periods_run(box.tick_docs()) > (BEFORE_KILL_S + AFTER_KILL_S) * CONTROL_HZ
        assert result.exact, (
            robot_id,
            result.max_setpoint_deviation_mps,
            result.first_deviation_t_s,
        )


def test_killing_the_ground_station_does_not_disturb_the_control_loops(
    flight: Flight, black_boxes: dict[str, BlackBox]
) -> None:
    for robot_id, box in black_boxes.items():
        before, after = before_kill(flight, box), after_kill(flight, box)
        # The loop ran on to the end (late ticks skip periods, counted).
        assert periods_run(after) >= 0.98 * AFTER_KILL_S * CONTROL_HZ, robot_id
        # No new hold: the ticks after the kill commanded velocities from both neighbours, as
        # before (bar the rare tick where a neighbour's DROP-delivered poses were all late).
        others = sorted(set(flight.robot_ids) - {robot_id})
        informed = sum(fully_informed(t, others) for t in after)
        assert informed >= 0.99 * len(after), (robot_id, informed, len(after))
        # Timing, against this robot's own before the kill: on 2 loaded cores shared with
        # other test runs a loop runs late now and then, before the kill as after it, so
        # only a change is the kill's. From the last tick before the kill, so that a stall
        # of the tick running at the kill counts too.
        was = LoopTiming.of(before)
        since = [before[-1], *after]
        times = np.array([t["t_s"] for t in since])
        # Whatever a dead ground station could do to an agent (a link to time out, a BLOCK
        # publication to wait up to block_timeout_s) would show within KILL_EFFECT_S, as one
        # stall far longer than load gives (5 runs at a load of 11-18 gave gaps of at most
        # 0.11 s). Gaps starting there, so a stall running past its end counts too.
        gaps, starts = np.diff(times), times[:-1]
        early_gap_s = float(gaps[starts < times[0] + KILL_EFFECT_S].max())
        assert early_gap_s < STALL_S, (robot_id, early_gap_s)
        # And after it, the same rate, no more late ticks or overruns than before, give or
        # take what load gives: half a hertz of rate, one late tick or overrun per second.
        now = LoopTiming.of(since)
        assert now.rate_hz >= was.rate_hz - 0.5, (robot_id, was, now)
        assert now.late_per_s <= was.late_per_s + 1.0, (robot_id, was, now)
        assert now.overruns_per_s <= was.overruns_per_s + 1.0, (robot_id, was, now)
        # And what it sent after the kill is still exactly what its logged inputs give.
        kill_index = next(i for i, m in enumerate(box.ticks) if m.log_time_s >= flight.kill_wall_s)
        through_kill = reexecute(robot_id, box.config, box.tick_docs()[: kill_index + len(after)])
        assert through_kill.exact, (robot_id, through_kill)


def test_replay_summarises_the_killed_recording_and_the_black_boxes(flight: Flight) -> None:
    files = [
        *sorted((flight.out / "gcs").glob("*.mcap")),
        *sorted((flight.out / "blackbox").glob("*.mcap")),
    ]
    result = subprocess.run(
        swarm_argv("replay", *map(str, files), "--summary"),
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )
    assert result.returncode == 1, result.stderr  # 1: a damaged file, the rest still used
    summary = result.stdout + result.stderr
    assert all(robot_id in summary for robot_id in flight.robot_ids), summary
