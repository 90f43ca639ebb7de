"""Safe start and stop: the agent takes control only on its configured go, and on SIGTERM, on
a crash in the loop and on a normal stop it leaves the vehicle in the profile's defined state
(Rover HOLD, PX4 AUTO_LOITER, Blimp LOITER with the RC override released).

The SITL vehicle runs in this process (port 0 on 127.0.0.1) so its mode can be watched; the
agent runs as a real process for the signal and the normal stop, in-process (click's runner)
where it leaves through sys.exit (a crash: exit 3; a refused start: exit 2).
Its light is the simulated sensor and its Zenoh an embedded session at a free port. The
timeouts are generous upper bounds (waits end on the condition): on a loaded 2-core machine
an agent process can take tens of seconds to import and take control.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from waiting import scaled, wait_for

from drivers.mavlink.profiles import PROFILES
from onboard.agent import Agent
from onboard.agent_cli import agent_command
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicle, SitlVehicleConfig


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def sitl() -> Iterator[Callable[[str], SitlVehicle]]:
    fleets: list[SitlFleet] = []

    def start(profile: str) -> SitlVehicle:
        fleet = SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=profile),)))
        fleets.append(fleet.start())
        return fleet.vehicles[0]

    yield start
    for fleet in fleets:
        fleet.stop()


class ModeWatch:
    """Every mode the vehicle shows, polled on a thread (a mode lasts far longer than 10 ms)."""

    def __init__(self, vehicle: SitlVehicle) -> None:
        self.vehicle = vehicle
        self.seen: list[str] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            mode = self.vehicle.mode_name
            if not self.seen or self.seen[-1] != mode:
                self.seen.append(mode)

    def __enter__(self) -> ModeWatch:
        self._thread.start()
        return self

    def __exit__(self, *_: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def agent_config(tmp_path: Path, vehicle: SitlVehicle, trigger: str = "immediate") -> Path:
    document = {
        "robot_id": "r1",
        "autopilot": {
            "kind": "mavlink",
            "connection": f"udpout:127.0.0.1:{vehicle.port}",
            "profile": vehicle.config.profile,
            "timeouts": {"heartbeat_wait_s": 5.0, "command_ack_s": 0.5},
        },
        "light_sensor": {"kind": "simulated", "field": {"kind": "convex"}},
        "zenoh": {
            "swarm_id": "safe",
            "session": {"kind": "embedded", "rendezvous_port": free_port()},
            "security": {"kind": "none"},
        },
        "blackbox": {"directory": str(tmp_path / "blackbox")},
        "start": {"trigger": trigger},
    }
    path = tmp_path / "r1.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def handed_back(vehicle: SitlVehicle) -> bool:
    """The profile's defined state after a stop: its hold mode; Blimp: no override held."""
    profile = PROFILES[vehicle.config.profile]
    released = not vehicle.rules._rc_override_pwm
    return vehicle.mode_name == profile.hold_mode and released


@contextlib.contextmanager
def agent_process(config: Path, *extra: str) -> Iterator[subprocess.Popen[str]]:
    argv = [
        sys.executable,
        "-c",
        "from onboard.cli import main; main()",
        "agent",
        "--config",
        str(config),
        *extra,
    ]
    process = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=10)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    ("profile", "trigger", "extra"),
    [
        ("ardupilot_rover", "immediate", ()),
        ("ardupilot_blimp", "flag", ("--go",)),
    ],
)
def test_sigterm_hands_the_vehicle_back(profile, trigger, extra, sitl, tmp_path):
    vehicle = sitl(profile)
    velocity_mode = PROFILES[profile].velocity_mode
    with (
        ModeWatch(vehicle) as watch,
        agent_process(agent_config(tmp_path, vehicle, trigger), *extra) as agent,
    ):
        assert agent.stdout is not None
        ready = agent.stdout.readline()  # blocks until AGENT-READY (or the process ends)
        assert ready.startswith("AGENT-READY"), agent.stderr.read() if agent.stderr else ""
        wait_for(lambda: vehicle.mode_name == velocity_mode, 120.0, f"{velocity_mode}")
        agent.send_signal(signal.SIGTERM)
        assert agent.wait(timeout=scaled(120.0)) == 0
    assert handed_back(vehicle), watch.seen
    assert watch.seen[-2:] == [velocity_mode, PROFILES[profile].hold_mode]


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_normal_stop_hands_the_vehicle_back(sitl, tmp_path):
    # A process: after a clean stop `swarm agent` leaves with os._exit(0), which would end
    # an in-process caller (this test run) too.
    vehicle = sitl("px4")
    with (
        ModeWatch(vehicle) as watch,
        agent_process(agent_config(tmp_path, vehicle), "--duration", "12") as agent,
    ):
        stdout, stderr = agent.communicate(timeout=scaled(300.0))
        assert agent.returncode == 0, stderr
    assert "agent r1: " in stdout
    assert "OFFBOARD" in watch.seen, watch.seen
    assert handed_back(vehicle), watch.seen


@pytest.mark.slow
def test_a_crash_in_the_loop_hands_the_vehicle_back(sitl, tmp_path, monkeypatch):
    vehicle = sitl("ardupilot_blimp")
    tick = Agent.tick

    def crashing_tick(self: Agent, now_s: float) -> Any:
        record = tick(self, now_s)
        if record.autopilot.in_control and self.stats.ticks > 10:
            raise RuntimeError("injected fault in the loop")
        return record

    monkeypatch.setattr(Agent, "tick", crashing_tick)
    with ModeWatch(vehicle) as watch:
        result = CliRunner().invoke(
            agent_command, ["--config", str(agent_config(tmp_path, vehicle)), "--duration", "120"]
        )
    assert result.exit_code == 3, result.output
    assert "RuntimeError: injected fault in the loop" in result.output
    assert "VELOCITY" in watch.seen, watch.seen
    assert handed_back(vehicle), watch.seen


def test_the_flag_trigger_needs_go_and_go_needs_the_flag_trigger(sitl, tmp_path):
    vehicle = sitl("ardupilot_rover")
    with ModeWatch(vehicle) as watch:
        no_go = CliRunner().invoke(
            agent_command, ["--config", str(agent_config(tmp_path, vehicle, "flag"))]
        )
        stray_go = CliRunner().invoke(
            agent_command, ["--config", str(agent_config(tmp_path, vehicle, "armed")), "--go"]
        )
    assert no_go.exit_code == 2
    assert "--go missing" in no_go.output
    assert stray_go.exit_code == 2
    assert "--go given" in stray_go.output
    assert set(watch.seen) <= {"MANUAL"}  # nothing was commanded
    assert vehicle.mode_name == "MANUAL"


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_signal_trigger_waits_for_sigusr1_then_takes_control(sitl, tmp_path):
    # The swarm-wide go: agents started one by one all wait, running their loop, until the
    # crew's SIGUSR1 (swarm sitl sends it once every agent is up).
    vehicle = sitl("ardupilot_rover")
    velocity_mode = PROFILES["ardupilot_rover"].velocity_mode
    with (
        ModeWatch(vehicle) as watch,
        agent_process(agent_config(tmp_path, vehicle, "signal"), "--duration", "300") as agent,
    ):
        assert agent.stdout is not None
        ready = agent.stdout.readline()
        assert ready.startswith("AGENT-READY"), agent.stderr.read() if agent.stderr else ""
        time.sleep(3.0)  # a running loop at 20 Hz: 60 ticks without the go
        assert vehicle.mode_name == "MANUAL", watch.seen
        assert agent.poll() is None
        agent.send_signal(signal.SIGUSR1)
        wait_for(lambda: vehicle.mode_name == velocity_mode, 120.0, velocity_mode)
        agent.send_signal(signal.SIGTERM)
        assert agent.wait(timeout=scaled(120.0)) == 0
    assert set(watch.seen[:1]) == {"MANUAL"}
    assert handed_back(vehicle), watch.seen


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_hosted_agents_one_that_fails_stops_the_others_which_hand_back(sitl, tmp_path):
    """Two simulated robots' agents in one process (SITL's process.agents_per_process): r2's
    vehicle never answers, so r2 cannot start; r1, already flying, is stopped with it and
    hands its vehicle back, and the process exits 3 naming r2, as r2's own process would."""
    vehicle = sitl("ardupilot_rover")
    velocity_mode = PROFILES["ardupilot_rover"].velocity_mode
    (tmp_path / "r1").mkdir()
    r1 = agent_config(tmp_path / "r1", vehicle)
    document = yaml.safe_load(r1.read_text())
    document["robot_id"] = "r2"
    document["autopilot"]["connection"] = f"udpout:127.0.0.1:{free_port()}"  # nobody there
    document["autopilot"]["timeouts"]["heartbeat_wait_s"] = 8.0
    document["blackbox"]["directory"] = str(tmp_path / "r2" / "blackbox")
    r2 = tmp_path / "r2.yaml"
    r2.write_text(yaml.safe_dump(document))
    with (
        ModeWatch(vehicle) as watch,
        agent_process(r1, "--config", str(r2), "--duration", "300") as agent,
    ):
        stdout, stderr = agent.communicate(timeout=scaled(300.0))
    assert agent.returncode == 3, stderr
    assert "AGENT-READY robot_id=r1" in stdout
    assert "AGENT-READY robot_id=r2" not in stdout
    assert "error: agent r2 could not run: HeartbeatTimeoutError" in stderr
    assert " r1-mavlink-io drivers.mavlink " in stderr  # the shared log names the robot
    assert "agent r1: " in stdout  # its loop ran and stopped cleanly
    assert velocity_mode in watch.seen, watch.seen  # r1 flew before r2 gave up
    assert handed_back(vehicle), watch.seen
