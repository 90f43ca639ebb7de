"""Every agent records its MAVLink traffic as a .tlog beside its black box, on by default.

The config (``blackbox.tlog``) is validated at load time and on in every path a robot is
started by: its example configs, ``swarm deploy render`` and ``swarm sitl``'s plan. The
recorder reports a stopped .tlog as the black box's failure is reported. And a real agent
process, SIGKILLed mid-run against the SITL vehicle (in this process, on 127.0.0.1), leaves
a .tlog that pymavlink reads up to the bound the black box keeps (0.6 s with the defaults),
which ``swarm replay`` lists.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from tick_records import plain_tick
from waiting import scaled, wait_for

from drivers.mavlink import wire
from drivers.mavlink.tlog import LINK_SENT, TlogWriteError, summarise_tlog, tlog_parts
from groundstation.replay.cli import replay_command
from onboard.agent_config import load_agent_config, parse_agent_config
from onboard.config import ConfigError
from onboard.deploy.cli import deploy_command
from onboard.wiring import TLOG_FLAG, AgentRecorder
from sim_hil.scenario import load_scenario
from sim_hil.sitl.plan import agent_config_for, plan_swarm
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicle, SitlVehicleConfig

REPO = Path(__file__).resolve().parents[2]
LOSS_BOUND_S = 1.0
"""As tests/drivers/test_mcap_kill.py: the writer's 0.6 s (max_age_s 0.5 + flusher 0.1 s)
with room for a loaded machine's scheduling."""


def minimal_document(**blackbox: Any) -> dict[str, Any]:
    return {
        "robot_id": "r1",
        "autopilot": {
            "kind": "mavlink",
            "connection": "udpout:127.0.0.1:14550",
            "profile": "ardupilot_rover",
        },
        "light_sensor": {"kind": "simulated", "field": {"kind": "convex"}},
        "zenoh": {"swarm_id": "t", "security": {"kind": "none"}},
        "blackbox": {"directory": "/var/log/swarm/blackbox", **blackbox},
    }


# -- configuration --------------------------------------------------------------------------


def test_the_tlog_is_on_by_default_beside_the_black_box() -> None:
    config = parse_agent_config(minimal_document())
    assert config.blackbox.tlog.record
    assert config.blackbox.tlog_directory == Path("/var/log/swarm/blackbox")


@pytest.mark.parametrize(
    ("tlog", "directory"),
    [
        ({"record": False}, None),
        (False, None),
        ({"directory": "/data/tlog"}, Path("/data/tlog")),
        ("/data/tlog", Path("/data/tlog")),
        ({"record": False, "directory": "/data/tlog"}, None),
    ],
)
def test_the_tlog_can_be_turned_off_or_put_elsewhere(tlog: Any, directory: Path | None) -> None:
    config = parse_agent_config(minimal_document(tlog=tlog))
    assert config.blackbox.tlog_directory == directory


@pytest.mark.parametrize(
    ("tlog", "named"),
    [
        ({"directory": ""}, "blackbox.tlog.directory"),
        ({"record": "sometimes"}, "blackbox.tlog.record"),
        ({"recrod": False}, "blackbox.tlog.recrod"),
        (3, "blackbox.tlog"),
    ],
)
def test_a_bad_tlog_setting_names_the_key(tlog: Any, named: str) -> None:
    with pytest.raises(ConfigError) as error:
        parse_agent_config(minimal_document(tlog=tlog))
    assert any(problem.startswith(named + ":") for problem in error.value.problems), (
        error.value.problems
    )


@pytest.mark.parametrize(
    "path", sorted((REPO / "configs" / "agents").glob("*.yaml")), ids=lambda p: p.name
)
def test_every_example_robot_config_records_its_tlog(path: Path) -> None:
    config = load_agent_config(path)
    assert config.blackbox.tlog_directory == config.blackbox.directory


def test_deploy_renders_configs_that_record_the_tlog(tmp_path: Path, example: Path) -> None:
    out = tmp_path / "configs"
    result = CliRunner().invoke(
        deploy_command, ["render", "--inventory", str(example), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    configs = [load_agent_config(p) for p in sorted(out.glob("*.yaml"))]
    assert configs
    assert all(c.blackbox.tlog_directory == c.blackbox.directory for c in configs)


def test_every_agent_of_a_sitl_run_records_a_tlog_in_the_runs_blackbox(tmp_path: Path) -> None:
    scenario = load_scenario(REPO / "configs" / "scenarios" / "blimp_room.yaml")
    blackbox = tmp_path / "run" / "blackbox"
    plan = plan_swarm(scenario, swarm_id="sitl", zenoh_port=7447, blackbox_dir=str(blackbox))
    configs = [agent_config_for(d, 14550 + i) for i, d in enumerate(plan.agent_documents)]
    assert len(configs) == scenario.swarm.count
    assert all(c.blackbox.tlog_directory == blackbox for c in configs)


# -- the recorder reports a stopped tlog ----------------------------------------------------


class FakeMonitoring:
    def __init__(self) -> None:
        self.flags: list[tuple[str, ...]] = []
        self.events: list[tuple[str, str]] = []

    def telemetry(self, *, timestamp_s: float, flags: tuple[str, ...], **_: Any) -> Any:
        self.flags.append(flags)
        return Message()

    def event(self, *, timestamp_s: float, severity: str, code: str, text: str) -> Any:
        self.events.append((severity, code))
        return Message()


class Message:
    wall_time_s = 0.0


class FakeBlackBox:
    def write(self, *args: Any, **kwargs: Any) -> None:
        pass

    def write_message(self, *args: Any, **kwargs: Any) -> None:
        pass


class FakeTlog:
    failure: TlogWriteError | None = None


def test_a_stopped_tlog_is_an_event_once_and_a_flag_from_then_on() -> None:
    monitoring, tlog = FakeMonitoring(), FakeTlog()
    recorder = AgentRecorder(
        "r1",
        poses=None,
        monitoring=monitoring,  # type: ignore[arg-type]
        blackbox=FakeBlackBox(),
        telemetry_hz=1000.0,
    )  # type: ignore[arg-type]
    recorder.tlog = tlog
    recorder.tick(plain_tick(0.0))
    assert TLOG_FLAG not in monitoring.flags[-1]
    tlog.failure = TlogWriteError(
        "OSError: [Errno 28] No space left on device", packets_written=10, packets_lost=3
    )
    for k in range(1, 20):
        recorder.tick(plain_tick(k * 0.01))
    assert monitoring.events == [("error", TLOG_FLAG)]
    assert TLOG_FLAG in monitoring.flags[-1]
    assert recorder.tlog_lost is not None
    assert "No space left on device" in recorder.tlog_lost


# -- a real agent process, killed --------------------------------------------------------


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def rover() -> Iterator[SitlVehicle]:
    fleet = SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile="ardupilot_rover"),)))
    fleet.start()
    try:
        yield fleet.vehicles[0]
    finally:
        fleet.stop()


@contextlib.contextmanager
def agent_process(config: Path, stderr: Path) -> Iterator[subprocess.Popen[str]]:
    argv = [
        sys.executable,
        "-c",
        "from onboard.cli import main; main()",
        "agent",
        "--config",
        str(config),
    ]
    with stderr.open("w") as errors:
        process = subprocess.Popen(
            argv,
            stdout=subprocess.PIPE,
            stderr=errors,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    try:
        yield process
    finally:
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=10)


def setpoints_span_s(vehicle: SitlVehicle) -> float:
    applied = vehicle.applied_setpoints
    return applied[-1].received_s - applied[0].received_s if applied else 0.0


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_a_sigkilled_agent_leaves_a_tlog_readable_up_to_the_loss_bound(
    rover: SitlVehicle, tmp_path: Path
) -> None:
    document = minimal_document()
    document["autopilot"] = {
        "kind": "mavlink",
        "connection": f"udpout:127.0.0.1:{rover.port}",
        "profile": "ardupilot_rover",
        "timeouts": {"heartbeat_wait_s": 5.0, "command_ack_s": 0.5},
    }
    document["zenoh"]["session"] = {"kind": "embedded", "rendezvous_port": free_port()}
    document["blackbox"] = {"directory": str(tmp_path / "blackbox")}
    config = tmp_path / "r1.yaml"
    config.write_text(yaml.safe_dump(document))
    stderr = tmp_path / "agent.stderr"
    with agent_process(config, stderr) as agent:
        assert agent.stdout is not None
        assert agent.stdout.readline().startswith("AGENT-READY"), stderr.read_text()[-2000:]
        # Streaming for a few seconds: several flushes' worth, and more than any buffer of a
        # writer that flushed only when full would hold back.
        wait_for(lambda: setpoints_span_s(rover) >= 4.0, 120.0, "4 s of setpoints")
        killed_s = time.time()
        os.kill(agent.pid, signal.SIGKILL)
        assert agent.wait(timeout=scaled(10.0)) == -signal.SIGKILL
    # The agent's last setpoint, as the vehicle received it (monotonic, the same clock in
    # both processes), on the wall clock the .tlog is stamped with. A starved agent sends
    # nothing either, so this, not the kill, is what the bound counts from.
    wall_minus_monotonic_s = time.time() - time.monotonic()
    last_sent_s = rover.applied_setpoints[-1].received_s + wall_minus_monotonic_s

    (path,) = tlog_parts(tmp_path / "blackbox", "mavlink-r1")
    summary = summarise_tlog(path)
    assert summary.problem is None or "torn record" in summary.problem, summary.problem
    log = wire.mavutil().mavlink_connection(str(path))
    sent_setpoint_times: list[float] = []
    times: list[float] = []
    while (message := log.recv_match()) is not None:
        times.append(message._timestamp)
        if message._link == LINK_SENT and message.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
            sent_setpoint_times.append(message._timestamp)
    log.close()
    assert times == sorted(times)
    assert sent_setpoint_times, "no setpoint in the .tlog"
    newest_s = sent_setpoint_times[-1]
    print(
        f"newest setpoint in the .tlog {last_sent_s - newest_s:.3f} s before the last one "
        f"the vehicle received; {summary.packets} packets over {summary.duration_s:.1f} s"
    )
    assert newest_s >= last_sent_s - LOSS_BOUND_S
    assert times[-1] <= killed_s  # stamped when it passed, not when it was flushed

    # `swarm replay` on the robot's folder lists it beside the (killed) black box.
    result = CliRunner().invoke(replay_command, [str(tmp_path / "blackbox")])
    assert result.exit_code in (0, 1), result.output
    assert "MAVLink logs (1 .tlog)" in result.output
    assert path.name in result.output
