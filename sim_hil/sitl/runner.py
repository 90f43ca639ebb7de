"""Runs a SITL swarm: vehicles, ground station and agents as processes, watched to the end.

Order: the runner joins the Zenoh network first (it holds the embedded rendezvous port, so
the network exists before anyone else), starts the SITL fleet (one process, every vehicle on
its own UDP port, one shared frame) and waits for each vehicle's SITL-READY line, starts the
ground station recording and waits for its recording file, then one ``swarm agent`` per
robot and waits for each AGENT-READY. While the mission runs it follows the swarm from the
poses on Zenoh (as any monitor would) to show progress and to stop at the criteria. Then it
stops the agents (they hand their vehicles back), the ground station (which closes its MCAP)
and the vehicles, and computes the metrics from the recording.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.keys import all_liveliness_key, all_poses_key, parse_topic_key
from drivers.zenoh_link.session import open_session
from sim_hil.fields import make_field
from sim_hil.metrics import MetricsAccumulator, MissionMetrics
from sim_hil.plot import plot_trajectories
from sim_hil.scenario import LevelCurveCriteria, Scenario
from sim_hil.sitl.plan import SwarmPlan, agent_config_for, plan_swarm
from sim_hil.sitl.processes import ChildFailedError, Supervisor, swarm_argv
from sim_hil.sitl.recorded import RecordedSwarm, metrics_from_recording, sample_recording

GOAL_GRACE_S = 2.0


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Progress:
    elapsed_s: float = 0.0
    alive: int = 0
    robots: int = 0
    center_distance_m: float | None = None
    level_error: float | None = None
    done: bool = False


@dataclass
class SitlResult:
    metrics: MissionMetrics | None
    stopped_because: str  # "criteria", "duration", "interrupted", "child_failed", ...
    out_dir: Path
    failure: ChildFailedError | None = None
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)


class LiveSwarm:
    """The swarm as seen on Zenoh: latest pose per robot and who is alive. Monitor only."""

    def __init__(self, robot_ids: list[str]) -> None:
        self.index = {rid: i for i, rid in enumerate(robot_ids)}
        self.positions = np.full((len(robot_ids), 2), np.nan)
        self.speeds = np.zeros(len(robot_ids))
        self.alive: set[str] = set()
        self.lock = threading.Lock()

    def on_pose(self, sample: object) -> None:
        try:
            key = parse_topic_key(str(sample.key_expr))  # type: ignore[attr-defined]
            doc = json.loads(bytes(sample.payload))  # type: ignore[attr-defined]
            i = self.index[key.robot_id]
            with self.lock:
                self.positions[i] = (float(doc["north_m"]), float(doc["east_m"]))
                self.speeds[i] = float(np.hypot(doc["vn_mps"], doc["ve_mps"]))
        except (KeyError, ValueError, TypeError):
            return  # the recording counts bad messages; the monitor just skips them

    def on_liveliness(self, sample: object) -> None:
        import zenoh

        robot_id = str(sample.key_expr).rsplit("/", 1)[-1]  # type: ignore[attr-defined]
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:  # type: ignore[attr-defined]
                self.alive.add(robot_id)
            else:
                self.alive.discard(robot_id)


def write_outputs(out: Path, scenario: Scenario, swarm: RecordedSwarm,
                  metrics: MissionMetrics) -> None:
    """metrics.json and plot.png of a run, from the swarm as the recording holds it."""
    field_model = make_field(scenario.field)
    if len(swarm.times_s) >= 2:
        level = isinstance(scenario.criteria, LevelCurveCriteria)
        plot_trajectories(out / "plot.png", swarm.positions_m, n_hat=swarm.n_hat,
                          source_m=field_model.source_m, field_z=field_model.z,
                          title=f"{scenario.name} (process mode): {scenario.description}"[:90],
                          z_desired=scenario.controller.z_desired if level else None)
    (out / "metrics.json").write_text(json.dumps(metrics.to_json(), indent=2) + "\n")


def run_sitl(scenario: Scenario, out: Path, *, duration_s: float | None = None,
             stop_at_goal: bool = True, on_progress: Callable[[Progress], None] | None = None,
             stop_event: threading.Event | None = None, ready_timeout_s: float = 60.0,
             ) -> SitlResult:
    """Run the scenario as processes; always leaves nothing running behind."""
    out.mkdir(parents=True, exist_ok=True)
    stop_event = stop_event or threading.Event()
    duration = duration_s if duration_s is not None else scenario.run.duration_s
    rendezvous = free_tcp_port()
    swarm_id = "sitl"
    plan = plan_swarm(scenario, swarm_id=swarm_id, rendezvous_port=rendezvous,
                      blackbox_dir=str(out / "blackbox"))
    field_model = make_field(scenario.field)
    (out / "scenario.yaml").write_text(yaml.safe_dump(scenario.model_dump(mode="json")))
    zenoh_cfg = ZenohConfig.model_validate(
        {"swarm_id": swarm_id, "session": {"kind": "embedded", "rendezvous_port": rendezvous}})
    (out / "zenoh.yaml").write_text(yaml.safe_dump({"zenoh": zenoh_cfg.model_dump(mode="json")}))
    live = LiveSwarm(plan.robot_ids)
    result = SitlResult(None, "", out)
    with open_session(zenoh_cfg) as session, Supervisor(out / "logs") as supervisor:
        subs = [session.declare_subscriber(all_poses_key(swarm_id), live.on_pose),
                session.liveliness().declare_subscriber(all_liveliness_key(swarm_id),
                                                        live.on_liveliness, history=True)]
        try:
            ports = _start_vehicles(plan, out, supervisor, ready_timeout_s)
            gcs_dir = out / "gcs"
            gcs = supervisor.start("gcs", swarm_argv(
                "gcs", "--zenoh-config", str(out / "zenoh.yaml"), "--out", str(gcs_dir),
                "--no-tui", "--no-rerun", "--rrd", str(out / "swarm.rrd")))
            # Its first status line comes once it is subscribed (the file exists a moment
            # before): from then on nothing the agents publish is missed.
            gcs.wait_for(r"gcs: listening", ready_timeout_s)
            agents = []
            for i, document in enumerate(plan.agent_documents):
                config = agent_config_for(document, None if ports is None else ports[i])
                path = out / "configs" / f"{config.robot_id}.yaml"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(yaml.safe_dump(config.model_dump(mode="json")))
                agents.append(supervisor.start(f"agent-{config.robot_id}",
                                               swarm_argv("agent", "--config", str(path))))
            for child in agents:
                child.wait_for(r"AGENT-READY", ready_timeout_s)
            result.stopped_because = _follow(
                scenario=scenario, live=live, field_model=field_model, duration_s=duration,
                stop_at_goal=stop_at_goal, supervisor=supervisor, stop_event=stop_event,
                on_progress=on_progress, result=result)
        except ChildFailedError as exc:
            result.failure = exc
            result.stopped_because = "child_failed"
        finally:
            for sub in subs:
                sub.undeclare()
            result.exit_codes = supervisor.stop_all()
    gcs_files = sorted((out / "gcs").glob("*.mcap"))
    if gcs_files and result.failure is None:
        swarm = sample_recording(gcs_files, plan.robot_ids, period_s=0.1)
        result.metrics = metrics_from_recording(scenario, swarm, field_model)
        result.problems = swarm.problems
        write_outputs(out, scenario, swarm, result.metrics)
    return result


def _start_vehicles(plan: SwarmPlan, out: Path, supervisor: Supervisor,
                    timeout_s: float) -> list[int] | None:
    if plan.fleet is None:
        return None
    path = out / "configs" / "fleet.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(plan.fleet.model_dump(mode="json")))
    fleet = supervisor.start("vehicles", swarm_argv("sitl-vehicle", "--config", str(path)))
    ports: dict[int, int] = {}
    deadline = time.monotonic() + timeout_s
    import re

    while len(ports) < len(plan.robot_ids):
        fleet.wait_for(r"SITL-READY", max(0.1, deadline - time.monotonic()))
        for sysid, port in re.findall(r"SITL-READY system_id=(\d+) port=(\d+)", fleet.log_text()):
            ports[int(sysid)] = int(port)
        if len(ports) < len(plan.robot_ids):
            if time.monotonic() > deadline:
                raise ChildFailedError("vehicles", fleet.returncode(), fleet.tail(),
                                       "not every vehicle became ready")
            time.sleep(0.05)
    return [ports[i + 1] for i in range(len(plan.robot_ids))]


def _wait_for_file(directory: Path, pattern: str, child: object, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not list(directory.glob(pattern)):
        code = child.returncode()  # type: ignore[attr-defined]
        if code is not None:
            raise ChildFailedError(child.name, code, child.tail(),  # type: ignore[attr-defined]
                                   "exited before it was recording")
        if time.monotonic() > deadline:
            raise ChildFailedError(child.name, None, child.tail(),  # type: ignore[attr-defined]
                                   "did not start recording")
        time.sleep(0.05)


def _follow(*, scenario: Scenario, live: LiveSwarm, field_model: object, duration_s: float,
            stop_at_goal: bool, supervisor: Supervisor, stop_event: threading.Event,
            on_progress: Callable[[Progress], None] | None, result: SitlResult) -> str:
    source = field_model.source_m  # type: ignore[attr-defined]
    metrics = MetricsAccumulator(scenario.criteria, source, scenario.controller.z_desired)
    start = time.monotonic()
    goal_seen_s: float | None = None
    while True:
        now = time.monotonic() - start
        if stop_event.is_set():
            return "interrupted"
        failure = supervisor.first_failure()
        if failure is not None:
            result.failure = failure
            return "child_failed"
        with live.lock:
            positions = live.positions.copy()
            speeds = live.speeds.copy()
            alive = len(live.alive & set(live.index))
        progress = Progress(elapsed_s=now, alive=alive, robots=len(live.index))
        if not np.isnan(positions).any():
            z = field_model.z(positions)  # type: ignore[attr-defined]
            metrics.add(now, positions, z, speeds)
            progress.center_distance_m = float(np.hypot(*(positions.mean(axis=0) - source)))
            if isinstance(scenario.criteria, LevelCurveCriteria):
                progress.level_error = float(np.abs(z - scenario.controller.z_desired).mean())
        if on_progress is not None:
            on_progress(progress)
        if stop_at_goal and not isinstance(scenario.criteria, LevelCurveCriteria) and (
            metrics.success_now()
        ):
            # The verdict is the recording's (a different sampling of the same poses): run on
            # a little, so what was seen live is surely in the file too.
            goal_seen_s = now if goal_seen_s is None else goal_seen_s
            if now - goal_seen_s >= GOAL_GRACE_S:
                return "criteria"
        if now >= duration_s:
            return "duration"
        time.sleep(0.1)
