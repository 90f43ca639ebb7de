"""`swarm sitl` end to end: real agent processes, SITL vehicles, Zenoh, the ground station.

Each test starts `swarm sitl` itself on 127.0.0.1, snapshots the process tree it spawned, and
checks that none of it outlives the run, however it stops.
"""

import contextlib
import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import psutil
import pytest
import yaml
from waiting import scaled, wait_for

from drivers.mcap_log.reader import read_log
from onboard.blackbox import TICK_TOPIC
from sim_hil.lockstep import run_lockstep
from sim_hil.scenario import load_scenario

pytestmark = pytest.mark.slow


def sitl(*args: str) -> list[str]:
    return [sys.executable, "-m", "onboard.cli", "sitl", "--headless", *args]


# A whole swarm's start is import- and compile-bound (every agent a fresh interpreter): on a
# loaded 2-core machine it has taken minutes for 20 robots, so deadlines grow with the swarm.
RUN_TIMEOUT_S = 240.0
RUN_TIMEOUT_PER_ROBOT_S = 12.0


def flying(out: Path, robots: int) -> Callable[[], bool]:
    """True once every robot's agent has opened its black box: the swarm is up and flying."""
    return lambda: len(list((out / "blackbox").glob("blackbox-r*_0000.mcap"))) >= robots


def run_and_watch(
    argv: list[str],
    *,
    timeout_s: float = RUN_TIMEOUT_S,
    stop_when: Callable[[], bool] | None = None,
    stop_after_s: float = 0.0,
    stop_signal: int = signal.SIGINT,
    kill_child: str | None = None,
    kill_when: Callable[[], bool] = lambda: True,
) -> tuple[int, str, set[psutil.Process]]:
    """Run to the end; returns exit code, stderr, and every descendant PID ever seen.

    ``stop_when``: send ``stop_signal`` ``stop_after_s`` after the condition first holds.
    ``kill_child``: SIGKILL the first child whose command line names it, once ``kill_when``.
    ``timeout_s`` is scaled for a slow machine (tests/waiting.py).
    """
    timeout_s = scaled(timeout_s)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, psutil.Process] = {}
    start = time.monotonic()
    stop_at_s: float | None = None
    try:
        while proc.poll() is None:
            try:
                children = psutil.Process(proc.pid).children(recursive=True)
            except psutil.NoSuchProcess:
                break
            seen.update((c.pid, c) for c in children)
            now_s = time.monotonic()
            if kill_child is not None and kill_when():
                victim = next(
                    (c for c in children if any(kill_child in part for part in _cmdline(c))), None
                )
                if victim is not None:
                    victim.kill()
                    kill_child = None
            if stop_when is not None and stop_when():
                stop_at_s, stop_when = now_s + stop_after_s, None
            if stop_at_s is not None and now_s >= stop_at_s:
                proc.send_signal(stop_signal)
                stop_at_s = None
            if now_s - start > timeout_s:
                raise AssertionError(
                    f"swarm sitl did not finish within {timeout_s:.0f} s; "
                    f"children then: {[_cmdline(c)[-3:] for c in children]}"
                )
            time.sleep(0.2)
        _, err = proc.communicate(timeout=scaled(60.0))
    finally:
        if proc.poll() is None:  # the test failed mid-run: end what it started, by identity
            proc.kill()
            proc.wait()
            for child in seen.values():
                with contextlib.suppress(psutil.NoSuchProcess):
                    child.kill()
    return proc.returncode, err, set(seen.values())


def _cmdline(process: psutil.Process) -> list[str]:
    try:
        return process.cmdline()
    except (psutil.NoSuchProcess, psutil.ZombieProcess, psutil.AccessDenied):
        return []


def running(process: psutil.Process) -> bool:
    """Still alive: the same process (psutil checks its start time, so a recycled PID is not
    mistaken for it) and not a zombie."""
    try:
        return process.is_running() and process.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def assert_nothing_left(processes: set[psutil.Process]) -> None:
    def alive() -> list[int]:
        return [p.pid for p in processes if running(p)]

    wait_for(
        lambda: not alive(),
        20.0,
        "every process of the run to have exited",
        last_seen=alive,
        poll_s=0.2,
    )


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, str, set[psutil.Process], Path]:
    out = tmp_path_factory.mktemp("demo")
    code, err, pids = run_and_watch(sitl("--out", str(out)))
    return code, err, pids, out


def test_the_demo_recording_carries_foxglove_channels(
    demo: tuple[int, str, set[psutil.Process], Path],
) -> None:
    """The ground station records the Foxglove view beside its typed MCAP by default: its
    channels use Foxglove's well-known schemas, and the scene holds every robot."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    _, _, _, out = demo
    (path,) = sorted((out / "gcs" / "foxglove").glob("foxglove_*.mcap"))
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
        assert schemas["/swarm/scene"] == "foxglove.SceneUpdate"
        assert schemas["/tf"] == "foxglove.FrameTransforms"
        assert schemas["/swarm/log"] == "foxglove.Log"
        # The SITL home is the swarm frame's origin: every robot is on the map too.
        assert all(schemas[f"/robots/r{i}/location"] == "foxglove.LocationFix" for i in range(1, 5))
        seen: set[str] = set()
        for schema, _, message in reader.iter_messages(topics=["/swarm/scene"]):
            files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
            pool = descriptor_pool.DescriptorPool()
            for file in files.file:
                pool.Add(file)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            scene = cls.FromString(message.data)
            seen |= {e.id for e in scene.entities}
    assert {f"robot/r{i}" for i in range(1, 5)} <= seen
    assert "fence" in seen  # the room, from the scenario


def test_default_demo_succeeds_end_to_end(demo: tuple[int, str, set[psutil.Process], Path]) -> None:
    code, err, pids, out = demo
    assert code == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] is True
    assert metrics["max_speed"] <= 0.3 + 0.02  # the blimps' limit, as reported over MAVLink
    assert len(list((out / "blackbox").glob("blackbox-r*_0000.mcap"))) == 4
    assert list((out / "gcs").glob("*.mcap"))
    for name in ("plot.png", "swarm.rrd", "logs/vehicles.log", "logs/gcs.log", "logs/agent-r1.log"):
        assert (out / name).stat().st_size > 0, name
    assert len(pids) >= 6  # fleet, gcs and four agents really were separate processes
    assert_nothing_left(pids)
    # Secure by default: a CA made for the run, every agent on mutual TLS with the roster.
    assert (out / "pki" / "ca.pem").is_file()
    assert (out / "pki" / "ca.key").stat().st_mode & 0o777 == 0o600
    agent = yaml.safe_load((out / "configs" / "r1.yaml").read_text())
    assert agent["zenoh"]["security"]["kind"] == "mtls"
    assert sorted(agent["zenoh"]["security"]["roster"]["robots"]) == ["r1", "r2", "r3", "r4"]
    assert "mutual TLS as robot.r1.g1" in (out / "logs" / "agent-r1.log").read_text()
    # ... and MAVLink 2 signed between each agent and its vehicle, a key per robot (a vehicle
    # that requires signing drops every unsigned frame: the mission flew, so they signed).
    fleet = yaml.safe_load((out / "configs" / "fleet.yaml").read_text())
    keys = [v["signing_key_hex"] for v in fleet["vehicles"]]
    assert all(keys)
    assert len(set(keys)) == 4
    assert agent["autopilot"]["signing"]["key_file"] == str(out / "pki" / "mavlink-r1.key")
    assert (out / "configs" / "fleet.yaml").stat().st_mode & 0o777 == 0o600
    assert "security: mutual TLS" in err


def test_process_and_lockstep_modes_agree(demo: tuple[int, str, set[psutil.Process], Path]) -> None:
    """Same scenario, seed and vehicle model: both succeed, times to goal within 30 %.

    Both run the core at dt = 0.05 s (20 Hz); process mode adds what lockstep leaves out: the
    MAVLink round trip, pose exchange latency, the vehicle's own 100 Hz physics and real-time
    jitter. Measured on this 2-core machine: see the tolerance in the issue notes; 30 % keeps
    the test meaningful (a broken path fails it by far) without flaking on a loaded machine.
    """
    _, _, _, out = demo
    process = json.loads((out / "metrics.json").read_text())
    lockstep = run_lockstep(load_scenario("configs/scenarios/blimp_room.yaml")).metrics
    assert process["success"]
    assert lockstep.success
    assert lockstep.time_to_goal_s is not None
    ratio = process["time_to_goal_s"] / lockstep.time_to_goal_s
    assert 0.7 <= ratio <= 1.3, (process["time_to_goal_s"], lockstep.time_to_goal_s)


def test_ground_robot_scenario_succeeds(tmp_path: Path) -> None:
    code, err, pids = run_and_watch(
        sitl("configs/scenarios/ground_arena.yaml", "--out", str(tmp_path))
    )
    assert code == 0, err
    assert json.loads((tmp_path / "metrics.json").read_text())["success"]
    assert_nothing_left(pids)


def test_level_curve_scenario_keeps_its_error_under_threshold(tmp_path: Path) -> None:
    path = "configs/scenarios/ground_level_curve.yaml"
    code, err, pids = run_and_watch(sitl(path, "--out", str(tmp_path), "--duration", "40"))
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    criteria = load_scenario(path).criteria
    threshold = criteria.max_level_curve_mae  # type: ignore[union-attr]
    assert metrics["level_curve_mae"] is not None
    assert metrics["level_curve_mae"] < threshold, metrics
    assert code == 0, err
    assert_nothing_left(pids)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_teardown_on_signal_leaves_nothing(tmp_path: Path, sig: int) -> None:
    # Stopped 4 s into the flight: after every agent is up, before the goal (about 25 s).
    code, err, pids = run_and_watch(
        sitl("--out", str(tmp_path)),
        stop_when=flying(tmp_path, 4),
        stop_after_s=4.0,
        stop_signal=sig,
    )
    assert code == 128 + sig, err  # 130 for Ctrl-C, 143 for SIGTERM: no criteria verdict
    assert "INTERRUPTED" in err, err
    assert "criteria FAILED" not in err, err
    # metrics of the part that ran, interrupted before the goal
    assert json.loads((tmp_path / "metrics.json").read_text())["verdict"] == "interrupted"
    assert len(pids) >= 6
    assert_nothing_left(pids)


def test_crashed_child_is_reported_with_its_log_and_everything_stops(tmp_path: Path) -> None:
    code, err, pids = run_and_watch(
        sitl("--out", str(tmp_path)), kill_child="r2.yaml", kill_when=flying(tmp_path, 4)
    )
    assert code == 2
    assert "agent-r2" in err, err
    assert "exit code -9" in err, err
    assert "last lines of its log" in err
    assert_nothing_left(pids)


def test_bad_scenario_fails_with_a_clear_message(tmp_path: Path) -> None:
    result = subprocess.run(
        sitl(
            "configs/scenarios/blimp_room.yaml",
            "--out",
            str(tmp_path),
            "--set",
            "process.control_rate_hz=-5",
        ),
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=False,
    )
    assert result.returncode == 2
    assert "process.control_rate_hz" in result.stderr
    assert "Traceback" not in result.stderr


def test_a_base_port_too_high_for_the_swarm_is_a_bad_scenario(tmp_path: Path) -> None:
    result = subprocess.run(
        sitl("--out", str(tmp_path), "--set", "process.base_port=65533"),
        capture_output=True,
        text=True,
        timeout=scaled(60.0),
        check=False,
    )
    assert result.returncode == 2
    assert "process.base_port" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    ("path", "until_goal"),
    [
        # Five robots' agents to a process (process.agents_per_process): the 20 then start
        # as 4 interpreters, as a hundred robots fit on one machine.
        (
            Path("configs/scenarios/sim2_right.yaml"),
            ["--no-stop-at-goal", "--set", "process.agents_per_process=5"],
        ),
        (Path("configs/scenarios/mixed_room.yaml"), []),
    ],
    ids=["sim2_right", "mixed_room"],
)
def test_the_largest_and_the_mixed_swarm_run_in_process_mode(
    tmp_path: Path, path: Path, until_goal: list[str]
) -> None:
    """A short process-mode run records every robot: the largest shipped swarm (20), five
    agents to a process, and blimps beside ground robots. Every scenario's process-mode plan
    is checked, without running it, by test_sitl_plan.py. The mixed swarm's 6 s are also the
    timeout: it reaches its goal after about 27 s, so the run ends at its duration with the
    criteria failed (exit 1), and leaves nothing behind."""
    count = load_scenario(path).swarm.count
    code, err, pids = run_and_watch(
        sitl(str(path), "--out", str(tmp_path), "--duration", "6", *until_goal),
        timeout_s=RUN_TIMEOUT_S + RUN_TIMEOUT_PER_ROBOT_S * count,
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    if until_goal:
        assert code in (0, 1), err  # success is only required of the realistic ones (above)
        # Hosted together, each robot is still its own agent: its own Zenoh identity (its
        # certificate), its own black box, its own ticks.
        logs = sorted(p.name for p in (tmp_path / "logs").glob("agent-*.log"))
        assert logs == [f"agent-r{i}..r{i + 4}.log" for i in (1, 11, 16, 6)], logs
        hosted = "".join((tmp_path / "logs" / name).read_text() for name in logs)
        for i in range(1, count + 1):
            assert f"mutual TLS as robot.r{i}.g1," in hosted
            assert f"agent r{i}: " in hosted  # its own loop's final stats
    else:
        assert code == 1, err
        assert metrics["success"] is False
        assert "criteria FAILED (stopped: duration)" in err, err
    assert metrics["steps"] > 10
    assert len(list((tmp_path / "blackbox").glob("blackbox-r*_0000.mcap"))) == count
    assert_nothing_left(pids)


def test_external_vehicles_only_the_light_sensors_are_simulated(tmp_path: Path) -> None:
    """Vehicles started elsewhere (here: our own SITL fleet, as a stand-in for an ArduPilot
    SITL or a HIL rig): `swarm sitl` starts none, connects the agents to the named endpoints
    and simulates only the light sensors from the positions those vehicles report."""
    import re

    import yaml

    from sim_hil.sitl.plan import plan_swarm

    scenario = load_scenario("configs/scenarios/blimp_room.yaml")
    fleet = plan_swarm(scenario, swarm_id="x", zenoh_port=1, blackbox_dir="x").fleet
    assert fleet is not None
    fleet_path = tmp_path / "fleet.yaml"
    fleet_path.write_text(yaml.safe_dump(fleet.model_dump(mode="json")))
    log_path = tmp_path / "external.log"
    with log_path.open("wb") as log:
        vehicles = subprocess.Popen(
            [sys.executable, "-m", "onboard.cli", "sitl-vehicle", "--config", str(fleet_path)],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:

        def ready_ports() -> list[str]:
            assert vehicles.poll() is None, log_path.read_text()
            return re.findall(r"SITL-READY system_id=\d+ port=(\d+)", log_path.read_text())

        ports = wait_for(
            lambda: len(p := ready_ports()) >= scenario.swarm.count and p,
            60.0,
            "every external vehicle's READY line",
            last_seen=log_path.read_text,
            poll_s=0.1,
        )
        endpoints = "[" + ",".join(f"udpout:127.0.0.1:{p}" for p in ports) + "]"
        out = tmp_path / "run"
        code, err, pids = run_and_watch(
            sitl(
                "configs/scenarios/blimp_room.yaml",
                "--out",
                str(out),
                "--set",
                f"process.external_vehicles={endpoints}",
            )
        )
        assert code == 0, err
        assert not (out / "configs" / "fleet.yaml").exists()  # no vehicle of its own
        assert json.loads((out / "metrics.json").read_text())["success"]
        assert_nothing_left(pids)
        assert vehicles.poll() is None  # the external vehicles are not the runner's to stop
    finally:
        vehicles.terminate()
        vehicles.wait(timeout=scaled(20.0))


# The ground robots of ground_arena, set down 0.2 m apart in a line with a formation that pulls
# them to 0.08 m (closer than the 0.12 m limit), seeking a source beyond the north edge: the
# strategy drives them together and into the fence; only the safety filter keeps them apart and
# inside.
FORCED = (
    "field.source_m=[3.0, 0.4]",
    "controller.formation.spacing_m=0.08",
    "swarm.positions_m=[[-0.6, -0.3], [-0.6, -0.1], [-0.6, 0.1], [-0.6, 0.3]]",
    "swarm.initial_heading=[1.0, 0.0]",
)


def test_the_safety_filter_acts_in_process_mode_and_the_recording_shows_it(tmp_path: Path) -> None:
    overrides = [arg for o in FORCED for arg in ("--set", o)]
    code, err, pids = run_and_watch(
        sitl(
            "configs/scenarios/ground_arena.yaml",
            "--out",
            str(tmp_path),
            "--duration",
            "40",
            "--no-stop-at-goal",
            *overrides,
        )
    )
    assert code in (0, 1), err  # the source is out of reach: the criteria fail, nothing else
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["recording_complete"], metrics
    assert metrics["separation_violations"] == 0, metrics
    assert metrics["fence_violations"] == 0, metrics
    assert metrics["min_separation_m"] >= 0.12
    flags: dict[str, int] = {}
    north = -1e9
    for path in sorted((tmp_path / "blackbox").glob("blackbox-r*_0000.mcap")):
        for message in read_log(path).messages:
            if message.topic != TICK_TOPIC:
                continue
            tick = message.json()
            for name in (tick["safety"] or {}).get("flags", []):
                flags[name] = flags.get(name, 0) + 1
            if tick["own_pose"] is not None:
                north = max(north, tick["own_pose"]["north_m"])
    assert flags.get("separation_active", 0) > 20, flags
    assert flags.get("fence_active", 0) > 20, flags
    assert 1.0 < north < 1.5, north  # it went to the fence, and no further
    assert_nothing_left(pids)
