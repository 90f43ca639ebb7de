"""Runs a SITL swarm: vehicles, ground station and agents as processes, watched to the end.

Order: the runner joins the Zenoh network first (it holds the embedded rendezvous port, or
is the router with process.zenoh_mode router, so the network exists before anyone else),
starts the SITL fleet (one process, every vehicle on its own UDP port, one shared frame) and
waits for each vehicle's SITL-READY line, starts the ground station recording and waits
until it listens, then one ``swarm agent`` per robot (or per process.agents_per_process
robots, each still its own agent) and waits for each robot's AGENT-READY. The
agents run their loop but hold (start.trigger signal) until every robot is alive with a pose
on Zenoh; then the runner gives the go (SIGUSR1) to all at once, so the swarm starts
together, as in the lockstep simulator, however long each process took to start. The
mission clock starts at the go. While the mission runs the runner follows the swarm from the
poses on Zenoh (as any monitor would) to show progress and to stop at the criteria. Then it
stops the agents (they hand their vehicles back), the ground station (which closes its MCAP)
and the vehicles, computes the metrics from the recording, and exports the .rrd from it.

While it runs, another ground station can watch the same mission: the runner writes
``<out>/attach.yaml`` (the Zenoh session and the ground station's credential from the run's
PKI, the roster and the room's alarms) and says ``swarm gcs --attach <out>`` once the
ground station listens.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.keys import all_liveliness_key, all_poses_key, parse_topic_key
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.session import open_session
from onboard.arena import Arena
from sim_hil.fields import make_field
from sim_hil.metrics import MetricsAccumulator, MissionMetrics, closest_approach
from sim_hil.netlab.lab import current_netns_is
from sim_hil.plot import save_figure, trajectory_figure
from sim_hil.scenario import LevelCurveCriteria, NetworkHost, Scenario
from sim_hil.sitl.credentials import RunSecurity
from sim_hil.sitl.plan import (
    SwarmPlan,
    agent_config_for,
    agent_processes,
    fleets_by_host,
    plan_swarm,
    robot_ids,
    router_address,
    zenoh_sessions,
)
from sim_hil.sitl.processes import Child, ChildFailedError, Supervisor, swarm_argv
from sim_hil.sitl.recorded import (
    RecordedSwarm,
    metrics_from_recording,
    recording_incomplete,
    sample_recording,
)
from sim_hil.sitl.security_report import (
    OutputTap,
    SecurityReport,
    security_report,
    write_security_report,
)
from sim_hil.sitl_vehicle.config import HomeConfig

GOAL_GRACE_S = 2.0


def free_tcp_port(address: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((address, 0))
        return int(s.getsockname()[1])


@dataclass
class Progress:
    elapsed_s: float = 0.0
    alive: int = 0
    robots: int = 0
    center_distance_m: float | None = None
    level_error: float | None = None
    done: bool = False
    web_url: str | None = None  # the ground station's web view, with --web


@dataclass(frozen=True)
class WebView:
    """``swarm sitl --web``: where its ground station serves the web view (swarm gcs --web)."""

    bind: str = "127.0.0.1"
    port: int = 9090  # 0: a free one


@dataclass
class SitlResult:
    metrics: MissionMetrics | None
    stopped_because: str  # "criteria", "duration", "interrupted", "child_failed", ...
    out_dir: Path
    failure: ChildFailedError | None = None
    exit_codes: dict[str, int | None] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    security: SecurityReport | None = None
    web_url: str | None = None


class LiveSwarm:
    """The swarm as seen on Zenoh: latest pose per robot and who is alive. Monitor only.

    Poses arrive into a ring channel (in Zenoh, no Python per message) and are folded in by
    ``drain``, called at the monitor's own rate: with 20 robots at 20 Hz that is 400
    messages a second the runner would otherwise wake up for, on a machine the agents need.
    The ring keeps the newest ``RING_CAPACITY`` samples; older ones are superseded anyway.
    """

    RING_CAPACITY = 4096

    def __init__(self, robot_ids: list[str], arena: Arena | None = None) -> None:
        self.index = {rid: i for i, rid in enumerate(robot_ids)}
        self.positions = np.full((len(robot_ids), 2), np.nan)
        self.speeds = np.zeros(len(robot_ids))
        self.alive: set[str] = set()
        self.lock = threading.Lock()
        self._poses: Any = None
        # The same plausibility the agents apply, so that nobody else's pose steers the
        # run's own stop-at-goal: a pose outside the room (plus its margin) is skipped, and
        # each robot's first sender keeps its id (the real agents are all seen before the
        # go; an insider's second "r1" comes later and is skipped, as the agents refuse it).
        self.arena = arena
        self.sessions: dict[str, str | None] = {}
        self.skipped = 0

    def subscribe(self, session: Any, swarm_id: str) -> list[Any]:
        """Declare the pose and liveliness subscribers; the caller undeclares them."""
        import zenoh

        self._poses = session.declare_subscriber(
            all_poses_key(swarm_id), zenoh.handlers.RingChannel(self.RING_CAPACITY)
        )
        return [
            self._poses,
            session.liveliness().declare_subscriber(
                all_liveliness_key(swarm_id), self.on_liveliness, history=True
            ),
        ]

    def drain(self) -> None:
        """Fold every pose received since the last call into positions and speeds."""
        if self._poses is None:
            return
        while (sample := self._poses.try_recv()) is not None:
            self._fold_pose(sample)

    def _fold_pose(self, sample: object) -> None:
        try:
            key = parse_topic_key(str(sample.key_expr))  # type: ignore[attr-defined]
            # The one bounded, validated decoder every receiver uses (size, depth, finite).
            pose = PoseMessage.decode(bytes(sample.payload), str(sample.key_expr))  # type: ignore[attr-defined]
            i = self.index[key.robot_id]
            # Outside the room first: an implausible pose never pins a robot's session.
            if self.arena is not None and not self.arena.contains(pose.north_m, pose.east_m):
                self.skipped += 1
                return
            if pose.session_id != self.sessions.setdefault(key.robot_id, pose.session_id):
                self.skipped += 1
                return
            with self.lock:
                self.positions[i] = (pose.north_m, pose.east_m)
                self.speeds[i] = float(np.hypot(pose.vn_mps, pose.ve_mps))
        except (KeyError, ValueError, TypeError, AttributeError, WireError):
            return  # the recording counts bad messages; the monitor just skips them
        except Exception:  # any other failure on one sample must not end the run's monitor
            return

    def on_liveliness(self, sample: object) -> None:
        import zenoh

        robot_id = str(sample.key_expr).rsplit("/", 1)[-1]  # type: ignore[attr-defined]
        with self.lock:
            if sample.kind == zenoh.SampleKind.PUT:  # type: ignore[attr-defined]
                self.alive.add(robot_id)
            else:
                self.alive.discard(robot_id)

    def everyone_seen(self) -> bool:
        """Every robot alive and its pose received: the swarm is up."""
        self.drain()
        with self.lock:
            return set(self.index) <= self.alive and not np.isnan(self.positions).any()


def give_go(agents: list[Child], live: LiveSwarm, timeout_s: float) -> None:
    """The crew's go (SIGUSR1, start.trigger signal) to every agent at once, once all are up.

    Waits until every robot is alive with a pose on Zenoh (each agent then sees the others
    too); a swarm that is not complete by ``timeout_s`` is a failed start.
    """
    deadline = time.monotonic() + timeout_s
    while not live.everyone_seen():
        for child in agents:
            if child.returncode() is not None:
                raise ChildFailedError(
                    child.name, child.returncode(), child.tail(), "exited before the go"
                )
        if time.monotonic() > deadline:
            with live.lock:
                missing = sorted(set(live.index) - live.alive)
            raise ChildFailedError(
                "agents",
                None,
                "",
                f"not every robot on Zenoh after "
                f"{timeout_s:.0f} s (not alive: {', '.join(missing)})",
            )
        time.sleep(0.05)
    for child in agents:
        child.send_go()


def write_outputs(
    out: Path, scenario: Scenario, swarm: RecordedSwarm, metrics: MissionMetrics
) -> None:
    """metrics.json and plot.png of a run, from the swarm as the recording holds it."""
    field_model = make_field(scenario.field)
    if len(swarm.times_s) >= 2:
        level = isinstance(scenario.criteria, LevelCurveCriteria)
        bands = np.array(scenario.altitude_bands_m())
        save_figure(
            out / "plot.png",
            trajectory_figure(
                swarm.positions_m,
                n_hat=swarm.n_hat,
                source_m=field_model.source_m,
                field_z=field_model.z,
                title=f"{scenario.name} (process mode): {scenario.description}",
                z_desired=scenario.controller.z_desired if level else None,
                fence=scenario.arena.arena() if scenario.arena is not None else None,
                closest_approach=closest_approach(swarm.positions_m, bands),
                robot_ids=swarm.robot_ids,
                times_s=swarm.times_s,
                min_separation_m=scenario.safety.min_separation_m,
                altitude_bands_m=bands,
            ),
        )
    (out / "metrics.json").write_text(json.dumps(metrics.to_json(), indent=2) + "\n")


def gcs_safety_args(scenario: Scenario) -> list[str]:
    """The ground station's close-approach and fence alarms, from the scenario's room, and
    the source for its views (the ground station's, never the robots')."""
    args: list[str] = []
    if scenario.safety.min_separation_m is not None:
        args += ["--min-separation-m", str(scenario.safety.min_separation_m)]
    if scenario.arena is not None:
        args += ["--fence", fence_text(scenario.arena.polygon)]
    return [*args, "--source", source_text(scenario)]


def source_text(scenario: Scenario) -> str:
    """The field's source as ``swarm gcs --source`` takes it: 'N,E' [m]."""
    north, east = make_field(scenario.field).source_m
    return f"{north:g},{east:g}"


def fence_text(polygon: Any) -> str:
    """The room as ``swarm gcs --fence`` takes it: 'N,E N,E ...' [m]."""
    return " ".join(f"{n:g},{e:g}" for n, e in polygon)


ATTACH_FILE = "attach.yaml"
# Every SITL vehicle of a run keeps the default home (plan.py sets none): the swarm frame's
# geodetic origin, which the ground station needs to put the robots on a map.
HOME = HomeConfig()


def write_attach_config(
    out: Path, gcs_zenoh: ZenohConfig, robots: list[str], scenario: Scenario
) -> Path:
    """``<out>/attach.yaml``: what ``swarm gcs --attach <out>`` (or ``--zenoh-config``)
    needs to join the running mission as a second ground station: the ground station's
    Zenoh session and credential (mutual TLS with the run's CA; the file names the key,
    it does not hold it) and, under ``station:``, the roster and the room's alarms the
    run's own ground station has (gcs_safety_args)."""
    station: dict[str, Any] = {
        "robots": list(robots),
        "min_separation_m": scenario.safety.min_separation_m,
        "fence": None,
        "source": source_text(scenario),
    }
    if scenario.arena is not None:
        station["fence"] = fence_text(scenario.arena.polygon)
    path = out / ATTACH_FILE
    path.write_text(
        yaml.safe_dump({"zenoh": gcs_zenoh.model_dump(mode="json"), "station": station})
    )
    return path


def run_security(scenario: Scenario, out: Path, swarm_id: str) -> RunSecurity:
    """The run's credentials: a fresh CA under ``out/pki`` unless process.security is none."""
    ids = robot_ids(scenario.swarm.count)
    if scenario.process.security == "none":
        return RunSecurity.open_network(ids)
    directory = out / "pki"
    if directory.exists():
        shutil.rmtree(directory)  # a re-used output folder: never a previous run's CA
    hosts = scenario.process.hosts
    return RunSecurity.provision(
        directory,
        swarm_id,
        ids,
        runner_routes=scenario.process.zenoh_mode == "router",
        runner_hosts=() if hosts is None else (str(hosts.ground_station.address),),
    )


READY_TIMEOUT_S = 60.0
READY_TIMEOUT_PER_ROBOT_S = 5.0


def default_ready_timeout_s(robots: int) -> float:
    """Each start phase's bound: agents start in parallel and each imports and loads the
    compiled core (seconds of CPU), so a large swarm on two cores needs longer."""
    return READY_TIMEOUT_S + READY_TIMEOUT_PER_ROBOT_S * robots


def run_sitl(
    scenario: Scenario,
    out: Path,
    *,
    duration_s: float | None = None,
    stop_at_goal: bool = True,
    on_progress: Callable[[Progress], None] | None = None,
    stop_event: threading.Event | None = None,
    ready_timeout_s: float | None = None,
    on_status: Callable[[str], None] | None = None,
    web: WebView | None = None,
) -> SitlResult:
    """Run the scenario as processes; always leaves nothing running behind.

    ``ready_timeout_s`` (else the scenario's ``process.ready_timeout_s``, else
    :func:`default_ready_timeout_s`) bounds each start phase. ``on_status`` hears each start
    phase as it begins (a start takes seconds per process: it must not look hung). ``web``
    has the ground station serve its read-only web view (``swarm gcs --web``); its URL is
    said, and carried by every Progress.
    """
    say = on_status or (lambda _line: None)
    hosts = scenario.process.hosts
    if hosts is not None and not current_netns_is(hosts.ground_station.netns):
        raise ValueError(  # the CLI enters it first (sim_hil.sitl.cli)
            f"process.hosts: the runner must run on the ground station's host, in network "
            f"namespace {hosts.ground_station.netns}"
        )
    out.mkdir(parents=True, exist_ok=True)
    if ready_timeout_s is None:
        ready_timeout_s = scenario.process.ready_timeout_s or default_ready_timeout_s(
            scenario.swarm.count
        )
    stop_event = stop_event or threading.Event()
    duration = duration_s if duration_s is not None else scenario.run.duration_s
    zenoh_port = scenario.process.base_port or free_tcp_port(router_address(scenario))
    swarm_id = "sitl"
    security = run_security(scenario, out, swarm_id)
    plan = plan_swarm(
        scenario,
        swarm_id=swarm_id,
        zenoh_port=zenoh_port,
        blackbox_dir=str(out / "blackbox"),
        security=security,
    )
    field_model = make_field(scenario.field)
    (out / "scenario.yaml").write_text(yaml.safe_dump(scenario.model_dump(mode="json")))
    own_session, their_session = zenoh_sessions(scenario, zenoh_port)
    zenoh_cfg = ZenohConfig.model_validate(
        {"swarm_id": swarm_id, "session": own_session, "security": security.monitor}
    )
    gcs_zenoh = ZenohConfig.model_validate(
        {"swarm_id": swarm_id, "session": their_session, "security": security.gcs}
    )
    (out / "zenoh.yaml").write_text(yaml.safe_dump({"zenoh": gcs_zenoh.model_dump(mode="json")}))
    write_attach_config(out, gcs_zenoh, plan.robot_ids, scenario)
    live = LiveSwarm(plan.robot_ids, plan.arena.arena())
    result = SitlResult(None, "", out)
    # The outsiders' TLS handshakes fail at this process first (rendezvous or router):
    # Zenoh says so on stdout, which the tap counts on its way through.
    with OutputTap() as tap:
        try:
            session_cm = open_session(zenoh_cfg)
        except ZenohLinkError as exc:  # e.g. process.base_port already taken
            result.failure = ChildFailedError("zenoh", None, "", str(exc))
            result.stopped_because = "child_failed"
            return result
        with session_cm as session, Supervisor(out / "logs") as supervisor:
            subs = live.subscribe(session, swarm_id)
            try:
                result.web_url = _start_swarm(
                    plan, scenario, out, supervisor, live, ready_timeout_s, say, web
                )
                result.stopped_because = _follow(
                    scenario=scenario,
                    live=live,
                    field_model=field_model,
                    duration_s=duration,
                    stop_at_goal=stop_at_goal,
                    supervisor=supervisor,
                    stop_event=stop_event,
                    on_progress=on_progress,
                    result=result,
                )
            except ChildFailedError as exc:
                result.failure = exc
                result.stopped_because = "child_failed"
            finally:
                for sub in subs:
                    sub.undeclare()
                result.exit_codes = supervisor.stop_all()
    if result.failure is None:
        judge_recording(scenario, plan.robot_ids, field_model, result)
    result.security = security_report(
        out, scenario.process.security, plan.robot_ids, runner_refusals=tap.tls_refusals
    )
    write_security_report(out, result.security)
    return result


def _start_swarm(  # noqa: PLR0917
    plan: SwarmPlan,
    scenario: Scenario,
    out: Path,
    supervisor: Supervisor,
    live: LiveSwarm,
    ready_timeout_s: float,
    say: Callable[[str], None],
    web: WebView | None,
) -> str | None:
    """Vehicles, then the ground station, then the agents; the go once all are up.
    Returns the ground station's web view URL, if it serves one."""
    say(f"starting the SITL vehicles ({len(plan.robot_ids)})...")
    ports = _start_vehicles(plan, out, supervisor, ready_timeout_s)
    say("starting the ground station...")
    gcs_dir = out / "gcs"
    gcs = supervisor.start(
        "gcs",
        swarm_argv(
            "gcs",
            "--zenoh-config",
            str(out / "zenoh.yaml"),
            "--out",
            str(gcs_dir),
            "--robots",
            ",".join(plan.robot_ids),
            *gcs_safety_args(scenario),
            # The SITL vehicles' home is the swarm frame's origin: robots on the Foxglove map.
            "--origin",
            f"{HOME.latitude_deg!r},{HOME.longitude_deg!r}",
            "--no-tui",
            "--no-rerun",
            *gcs_web_args(web),
        ),
    )
    web_url = None
    if web is not None:
        # Printed before it listens: the view is up from the first message.
        web_url = gcs.wait_for(r"gcs: web view at (\S+)", ready_timeout_s)[1]
        say(f"web view: {web_url}")
    # Its first status line comes once it is subscribed (the file exists a moment
    # before): from then on nothing the agents publish is missed.
    gcs.wait_for(r"gcs: listening", ready_timeout_s)
    say(f"to watch with another ground station: swarm gcs --attach {out}")
    say(f"starting the agents ({len(plan.robot_ids)})...")
    agents = _start_agents(plan, ports, out, supervisor)
    ready = 0
    for child, hosted in agents:
        for robot_id in hosted:
            child.wait_for(rf"AGENT-READY robot_id={re.escape(robot_id)}\b", ready_timeout_s)
            ready += 1
            say(f"agents ready {ready}/{len(plan.robot_ids)}")
    say("waiting for every robot's pose on Zenoh, then the go...")
    give_go([child for child, _ in agents], live, ready_timeout_s)
    return web_url


def gcs_web_args(web: WebView | None) -> list[str]:
    if web is None:
        return []
    return ["--web", "--web-port", str(web.port), "--web-bind", web.bind]


def judge_recording(
    scenario: Scenario, robot_ids: list[str], field_model: Any, result: SitlResult
) -> None:
    """The run's metrics, outputs and .rrd from the ground station's recording, if any.

    The verdict is only as good as the recording: one that lost data is no success."""
    out = result.out_dir
    gcs_files = sorted((out / "gcs").glob("*.mcap"))
    if not gcs_files:
        return
    swarm = sample_recording(gcs_files, robot_ids, period_s=0.1)
    incomplete = recording_incomplete(out / "gcs", result.exit_codes.get("gcs"), swarm)
    result.metrics = metrics_from_recording(scenario, swarm, field_model).with_recording(incomplete)
    if result.stopped_because == "interrupted":
        result.metrics = result.metrics.interrupted_run()
    result.problems = swarm.problems
    if incomplete:
        result.problems.insert(
            0,
            "recording INCOMPLETE, so the run cannot count as a success: " + "; ".join(incomplete),
        )
    write_outputs(out, scenario, swarm, result.metrics)
    problem = export_rrd(gcs_files, out / "swarm.rrd", out / "logs" / "rrd-export.log")
    if problem is not None:
        result.problems.append(problem)


RRD_EXPORT_TIMEOUT_S = 600.0


def export_rrd(recordings: list[Path], rrd: Path, log: Path) -> str | None:
    """The .rrd of the run, drawn from the ground station's MCAP by ``swarm replay --rrd``.

    After the run, not live in the ground station: drawing the rerun view at 10 Hz was a
    third of the station's CPU while the swarm needs the machine, and the recording already
    holds everything the view shows. Returns a problem to report, or None.
    """
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("wb") as output:
        try:
            code = subprocess.run(  # noqa: S603 - argv built by swarm_argv
                swarm_argv("replay", *map(str, recordings), "--rrd", str(rrd)),
                stdout=output,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                timeout=RRD_EXPORT_TIMEOUT_S,
                check=False,
            ).returncode
        except subprocess.TimeoutExpired:  # run() has killed it
            return f"no swarm.rrd: the export took over {RRD_EXPORT_TIMEOUT_S:.0f} s (see {log})"
    if code != 0 or not rrd.is_file():
        return f"no swarm.rrd: swarm replay --rrd exited {code} (see {log})"
    return None


def on_host(host: NetworkHost | None, argv: list[str]) -> list[str]:
    """``argv`` run on ``host`` (in its network namespace: ``ip netns exec`` execs the
    command, so the child's PID, signals and process group are the command's own)."""
    return argv if host is None else ["ip", "netns", "exec", host.netns, *argv]


def _start_agents(
    plan: SwarmPlan, ports: list[int] | None, out: Path, supervisor: Supervisor
) -> list[tuple[Child, list[str]]]:
    """One ``swarm agent`` per robot, or per process.agents_per_process robots (one
    ``--config`` each); every process with the robot ids it hosts."""
    paths, ids = [], []
    for i, document in enumerate(plan.agent_documents):
        config = agent_config_for(document, None if ports is None else ports[i])
        path = out / "configs" / f"{config.robot_id}.yaml"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(yaml.safe_dump(config.model_dump(mode="json")))
        paths.append(path)
        ids.append(config.robot_id)
    agents = []
    for host, members in agent_processes(plan.scenario):
        configs = [arg for i in members for arg in ("--config", str(paths[i]))]
        argv = on_host(host, swarm_argv("agent", *configs))
        hosted = [ids[i] for i in members]
        # "agent-" names every agent process (Supervisor.stop_all stops those first).
        name = f"agent-{hosted[0]}" if len(hosted) == 1 else f"agent-{hosted[0]}..{hosted[-1]}"
        agents.append((supervisor.start(name, argv), hosted))
    return agents


def _start_vehicles(
    plan: SwarmPlan, out: Path, supervisor: Supervisor, timeout_s: float
) -> list[int] | None:
    """One fleet process per host (one in all without process.hosts); every vehicle's port."""
    if plan.fleet is None:
        return None
    fleets = []
    for host, fleet_config in fleets_by_host(plan):
        name = "vehicles" if host is None else f"vehicles-{host.netns}"
        path = out / "configs" / ("fleet.yaml" if host is None else f"fleet-{host.netns}.yaml")
        path.parent.mkdir(parents=True, exist_ok=True)
        # 0600 from the first byte: it holds the vehicles' MAVLink signing keys on a secured
        # run.
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w") as fleet_file:
            fleet_file.write(yaml.safe_dump(fleet_config.model_dump(mode="json")))
        argv = on_host(host, swarm_argv("sitl-vehicle", "--config", str(path)))
        fleets.append((supervisor.start(name, argv), len(fleet_config.vehicles)))
    ports: dict[int, int] = {}
    deadline = time.monotonic() + timeout_s
    for fleet, count in fleets:
        mine: dict[int, int] = {}
        while len(mine) < count:
            fleet.wait_for(r"SITL-READY", max(0.1, deadline - time.monotonic()))
            for sysid, port in re.findall(
                r"SITL-READY system_id=(\d+) port=(\d+)", fleet.log_text()
            ):
                mine[int(sysid)] = int(port)
            if len(mine) < count:
                if time.monotonic() > deadline:
                    raise ChildFailedError(
                        fleet.name,
                        fleet.returncode(),
                        fleet.tail(),
                        "not every vehicle became ready",
                    )
                time.sleep(0.05)
        ports |= mine
    return [ports[i + 1] for i in range(len(plan.robot_ids))]


def _wait_for_file(directory: Path, pattern: str, child: object, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not list(directory.glob(pattern)):
        code = child.returncode()  # type: ignore[attr-defined]
        if code is not None:
            raise ChildFailedError(
                child.name,  # type: ignore[attr-defined]
                code,
                child.tail(),  # type: ignore[attr-defined]
                "exited before it was recording",
            )
        if time.monotonic() > deadline:
            raise ChildFailedError(
                child.name,  # type: ignore[attr-defined]
                None,
                child.tail(),  # type: ignore[attr-defined]
                "did not start recording",
            )
        time.sleep(0.05)


def goal_ends_run(scenario: Scenario, stop_at_goal: bool = True) -> bool:
    """Whether meeting the criteria ends the run before its duration.

    It does by default: the run has shown what it was for. It does not when the caller says
    so (``--no-stop-at-goal``: ``stop_at_goal`` false) or the scenario does
    (``run.stop_at_goal: false``, e.g. to watch the swarm hold at the source), nor for a
    level curve, whose criteria judge the whole run.
    """
    return (
        stop_at_goal
        and scenario.run.stop_at_goal is not False
        and not isinstance(scenario.criteria, LevelCurveCriteria)
    )


def _follow(
    *,
    scenario: Scenario,
    live: LiveSwarm,
    field_model: object,
    duration_s: float,
    stop_at_goal: bool,
    supervisor: Supervisor,
    stop_event: threading.Event,
    on_progress: Callable[[Progress], None] | None,
    result: SitlResult,
) -> str:
    source = field_model.source_m  # type: ignore[attr-defined]
    metrics = MetricsAccumulator.for_scenario(scenario, source)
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
        live.drain()
        with live.lock:
            positions = live.positions.copy()
            speeds = live.speeds.copy()
            alive = len(live.alive & set(live.index))
        progress = Progress(
            elapsed_s=now, alive=alive, robots=len(live.index), web_url=result.web_url
        )
        if not np.isnan(positions).any():
            z = field_model.z(positions)  # type: ignore[attr-defined]
            metrics.add(now, positions, z, speeds)
            progress.center_distance_m = float(np.hypot(*(positions.mean(axis=0) - source)))
            if isinstance(scenario.criteria, LevelCurveCriteria):
                progress.level_error = float(np.abs(z - scenario.controller.z_desired).mean())
        if on_progress is not None:
            on_progress(progress)
        if goal_ends_run(scenario, stop_at_goal) and metrics.success_now():
            # The verdict is the recording's (a different sampling of the same poses): run on
            # a little, so what was seen live is surely in the file too.
            goal_seen_s = now if goal_seen_s is None else goal_seen_s
            if now - goal_seen_s >= GOAL_GRACE_S:
                return "criteria"
        if now >= duration_s:
            return "duration"
        time.sleep(0.1)
