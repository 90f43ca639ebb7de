"""``swarm doctor`` against a healthy and a broken setup.

Everything runs on 127.0.0.1 in this process: SITL vehicles (sim_hil.sitl_vehicle.SitlFleet,
port 0), the register-level fake light chips (tests/drivers/fake_i2c*.py) handed in through
the doctor's LightProbe hook, another robot (its Presence token and a PosePublisher, with a
wall clock we can put off), and the real ground-station listener (groundstation.listener),
each on its own Zenoh session of an embedded swarm at a free rendezvous port.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml
from click.testing import CliRunner
from fake_i2c import FakeClock, FakeI2CBus
from fake_i2c_bh1750 import FakeBh1750
from waiting import scaled

from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.publish import PosePublisher, Presence
from drivers.zenoh_link.session import open_session
from groundstation.ingest import SwarmIngest
from groundstation.listener import SwarmListener
from groundstation.swarm_state import SwarmState
from onboard.agent_config import AgentConfig, parse_agent_config
from onboard.doctor import DoctorOptions, Verdict, run_doctor
from onboard.doctor.autopilot_check import AutopilotCheckOptions
from onboard.doctor.cli import doctor_command
from onboard.doctor.light_check import LightCheckOptions, LightProbe
from onboard.doctor.network_check import NetworkCheckOptions
from onboard.doctor.report import exit_code
from onboard.doctor.storage_check import check_blackbox
from onboard.interfaces import Pose2D
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicle, SitlVehicleConfig

SWARM = "doc"
StartSitl = Callable[..., SitlVehicle]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def sitl() -> Iterator[StartSitl]:
    fleets: list[SitlFleet] = []

    def start(profile: str, **options: Any) -> SitlVehicle:
        fleet = SitlFleet(
            SitlFleetConfig(
                vehicles=(SitlVehicleConfig.model_validate({"profile": profile, **options}),)
            )
        )
        fleets.append(fleet.start())
        return fleet.vehicles[0]

    yield start
    for fleet in fleets:
        fleet.stop()


@pytest.fixture
def zenoh_port() -> int:
    return free_port()


def zenoh_config(port: int) -> ZenohConfig:
    return ZenohConfig.model_validate(
        {
            "swarm_id": SWARM,
            "session": {"kind": "embedded", "rendezvous_port": port},
            "security": {"kind": "none"},
        }
    )


@dataclass
class OtherRobot:
    """Another robot's agent as the network sees it: liveliness token and poses at 20 Hz."""

    robot_id: str
    clock_offset_s: float = 0.0
    published: int = 0


@contextlib.contextmanager
def other_robot(port: int, robot: OtherRobot) -> Iterator[OtherRobot]:
    stop = threading.Event()
    with (
        open_session(zenoh_config(port)) as session,
        Presence(session, swarm_id=SWARM, robot_id=robot.robot_id),
        PosePublisher(
            session,
            swarm_id=SWARM,
            robot_id=robot.robot_id,
            frame_id="swarm",
            rate_hz=20.0,
            wall_clock=lambda: time.time() + robot.clock_offset_s,
        ) as poses,
    ):

        def publish() -> None:
            while not stop.wait(0.05):
                poses.publish(Pose2D(1.0, 2.0, 0.0, 0.0, time.monotonic()))
                robot.published += 1

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        try:
            yield robot
        finally:
            stop.set()
            thread.join(timeout=2.0)


@contextlib.contextmanager
def ground_station(port: int) -> Iterator[SwarmIngest]:
    """The real ground-station subscriptions (nothing recorded)."""
    with (
        open_session(zenoh_config(port)) as session,
        SwarmIngest(SwarmState(), None) as ingest,
        SwarmListener(session, SWARM, ingest),
    ):
        yield ingest


def robot_config(
    tmp_path: Path, vehicle_port: int, zenoh_port: int, profile: str, **extra: Any
) -> Path:
    document: dict[str, Any] = {
        "robot_id": "b1",
        "autopilot": {
            "kind": "mavlink",
            "connection": f"udpout:127.0.0.1:{vehicle_port}",
            "profile": profile,
            "timeouts": {"heartbeat_wait_s": scaled(5.0), "command_ack_s": scaled(0.5)},
        },
        "light_sensor": {"kind": "bh1750", "bus": 1, "address": 0x23},
        "controller": {"filter": {"kind": "kalman", "relative_noise": 0.05}},
        "arena": {"polygon": [[-2, -2], [2, -2], [2, 2], [-2, 2]], "margin_m": 1.0},
        "safety": {"min_separation_m": 0.4, "response_time_s": 1.5},
        "zenoh": zenoh_config(zenoh_port).model_dump(mode="json"),
        "blackbox": {"directory": str(tmp_path / "blackbox")},
    }
    for key, value in extra.items():
        document[key] = value
    path = tmp_path / "b1.yaml"
    path.write_text(yaml.safe_dump(document))
    return path


def fake_light(lux: float, noise: float = 0.01) -> tuple[LightProbe, FakeBh1750]:
    clock = FakeClock()
    chip = FakeBh1750(clock, lux=lux, seed=3)
    chip.relative_noise = noise
    return LightProbe(bus=FakeI2CBus({0x23: chip}), clock=clock, sleep=clock.advance), chip


def options(probe: LightProbe, **network: Any) -> DoctorOptions:
    return DoctorOptions(
        light_probe=probe,
        light=LightCheckOptions(samples=5),
        autopilot=AutopilotCheckOptions(stream_s=0.5),
        # Generous: the listen ends as soon as everything expected is in.
        network=NetworkCheckOptions(**{"timeout_s": scaled(20.0), **network}),
        min_free_mb=1.0,
    )


def verdicts(results: list[Any]) -> dict[str, Verdict]:
    return {r.check: r.verdict for r in results}


@pytest.mark.slow
@pytest.mark.parametrize(
    "profile", ["ardupilot_rover", "ardupilot_copter", "px4", "ardupilot_blimp"]
)
def test_healthy_robot_passes_every_check_and_the_vehicle_keeps_its_mode(
    profile: str,
    sitl: StartSitl,
    zenoh_port: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    vehicle = sitl(profile)
    mode_before = vehicle.mode_name
    probe, _chip = fake_light(300.0)
    config = robot_config(tmp_path, vehicle.port, zenoh_port, profile)
    with other_robot(zenoh_port, OtherRobot("b2")), ground_station(zenoh_port):
        # b2 shares our clock, so d_min is latency only; but the doctor stops at 5 poses, and
        # on a loaded machine all 5 may arrive behind one stalled callback. 200 ms allows
        # that; a real offset (seconds, or the broken setup's 500 ms) still fails.
        results = run_doctor(config, options(probe, expected_robots=("b2",), clock_tolerance_s=0.2))
    out = capsys.readouterr().out
    assert all(v is Verdict.PASS for v in verdicts(results).values()), out
    assert exit_code(results) == 0
    assert vehicle.mode_name == mode_before  # the pilot's mode is restored
    assert not vehicle.armed  # the doctor never arms
    assert f"modes of {profile}" in out
    assert "b2: d_min" in out


@pytest.mark.slow
def test_broken_setup_fails_each_check_with_its_fix(
    sitl: StartSitl, zenoh_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # No vehicle answers at the port; the sensor reads darkness; b2's clock is 0.5 s ahead;
    # b3 is expected but absent; no ground station; the black-box path is a file.
    silent_port = free_port()
    probe, _chip = fake_light(0.0, noise=0.0)
    (tmp_path / "not-a-dir").write_text("")
    config = robot_config(
        tmp_path,
        silent_port,
        zenoh_port,
        "ardupilot_rover",
        blackbox={"directory": str(tmp_path / "not-a-dir" / "bb")},
    )
    with other_robot(zenoh_port, OtherRobot("b2", clock_offset_s=-0.5)):
        results = run_doctor(config, options(probe, expected_robots=("b2", "b3"), timeout_s=6.0))
    out = capsys.readouterr().out
    assert verdicts(results) == {
        "config": Verdict.PASS,
        "safety_filter": Verdict.PASS,
        "light_sensor": Verdict.FAIL,
        "blackbox": Verdict.FAIL,
        "flight_control": Verdict.FAIL,
        "setpoint_path": Verdict.SKIP,
        "zenoh_robots": Verdict.FAIL,
        "ground_station": Verdict.FAIL,
        "clocks": Verdict.FAIL,
    }, out
    assert exit_code(results) == 1
    assert "only dark readings" in out
    assert "no vehicle heartbeat" in out
    assert "missing b3" in out
    # The offset is measured as receipt time minus send time: 500 ms plus the transport's
    # latency, a few ms on a loaded loopback.
    offset = re.search(r"b2 \+(\d+) ms", out)
    assert offset is not None, out
    assert 500 <= int(offset.group(1)) <= 550
    assert out.count("fix: ") == 6


@pytest.mark.slow
def test_wrong_profile_and_a_blimp_that_ignores_our_override_fail_flight_control(
    sitl: StartSitl, zenoh_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copter = sitl("ardupilot_copter")
    probe, _ = fake_light(300.0)
    config = robot_config(tmp_path, copter.port, zenoh_port, "ardupilot_rover")
    only_fc = frozenset({"light_sensor", "blackbox", "zenoh_robots", "ground_station", "clocks"})
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=only_fc))
    assert verdicts(results)["flight_control"] is Verdict.FAIL
    assert "autopilot.profile" in capsys.readouterr().out

    blimp = sitl("ardupilot_blimp", gcs_system_id=200)
    config = robot_config(tmp_path, blimp.port, zenoh_port, "ardupilot_blimp")
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=only_fc))
    out = capsys.readouterr().out
    assert verdicts(results)["flight_control"] is Verdict.FAIL, out
    assert "MAV_GCS_SYSID is 200" in out
    assert blimp.mode_name == "MANUAL"


@pytest.mark.slow
def test_a_vehicle_without_position_telemetry_fails_flight_control(
    sitl: StartSitl, zenoh_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # No LOCAL_POSITION_NED streamed (no EKF origin, SRn_ rates off) and none requested.
    vehicle = sitl("ardupilot_rover", telemetry={"local_position_ned_hz": 0.0})
    probe, _ = fake_light(300.0)
    config = robot_config(tmp_path, vehicle.port, zenoh_port, "ardupilot_rover")
    document = yaml.safe_load(config.read_text())
    document["autopilot"]["message_rates_hz"] = {}
    config.write_text(yaml.safe_dump(document))
    skip = frozenset({"light_sensor", "blackbox", "zenoh_robots", "ground_station", "clocks"})
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=skip))
    out = capsys.readouterr().out
    assert verdicts(results)["flight_control"] is Verdict.FAIL, out
    assert "pose source local_position_ned arrives at 0.0 Hz" in out
    assert verdicts(results)["setpoint_path"] is Verdict.SKIP


@pytest.mark.slow
def test_an_armed_vehicle_is_not_commanded(
    sitl: StartSitl, zenoh_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    vehicle = sitl("ardupilot_rover")
    vehicle.rules.armed = True
    probe, _ = fake_light(300.0)
    config = robot_config(tmp_path, vehicle.port, zenoh_port, "ardupilot_rover")
    skip = frozenset({"light_sensor", "blackbox", "zenoh_robots", "ground_station", "clocks"})
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=skip))
    assert verdicts(results)["setpoint_path"] is Verdict.WARN, capsys.readouterr().out
    assert vehicle.mode_name == "MANUAL"


@pytest.mark.parametrize(
    ("lux", "noise", "fail_always", "verdict", "words"),
    [
        (300.0, 0.01, False, Verdict.PASS, "noise"),
        (0.0, 0.0, False, Verdict.FAIL, "only dark"),
        (1e6, 0.0, False, Verdict.FAIL, "only saturated"),
        (300.0, 0.0, True, Verdict.FAIL, "does not respond"),
        (300.0, 0.4, False, Verdict.WARN, "noise"),
    ],
)
def test_light_sensor_plausibility(  # noqa: PLR0917 - parametrized
    lux: float,
    noise: float,
    fail_always: bool,
    verdict: Verdict,
    words: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    probe, chip = fake_light(lux, noise)
    chip.fail_always(fail_always)
    config = robot_config(tmp_path, 1, 1, "ardupilot_rover")
    skip = frozenset(
        {"blackbox", "flight_control", "setpoint_path", "zenoh_robots", "ground_station", "clocks"}
    )
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=skip))
    out = capsys.readouterr().out
    assert verdicts(results)["light_sensor"] is verdict, out
    assert words in out


def test_a_bad_config_names_the_key_and_exits_1(tmp_path: Path) -> None:
    # Inconsistent (start.mode not a Rover mode): named, and the other checks still run.
    config = robot_config(
        tmp_path, 1, 1, "ardupilot_rover", start={"trigger": "mode", "mode": "VELOCITY"}
    )
    skip = [
        f"--skip={name}"
        for name in (
            "light_sensor",
            "flight_control",
            "setpoint_path",
            "zenoh_robots",
            "ground_station",
            "clocks",
        )
    ]
    result = CliRunner().invoke(doctor_command, ["--config", str(config), *skip])
    assert result.exit_code == 1
    assert "FAIL  config" in result.output
    assert "start.mode: 'VELOCITY' is not a ardupilot_rover mode" in result.output
    assert "PASS  blackbox" in result.output
    # Invalid: the schema names the key, and nothing else can run.
    document = yaml.safe_load(config.read_text())
    document["autopilot"]["max_speed_mps"] = -1
    config.write_text(yaml.safe_dump(document))
    result = CliRunner().invoke(doctor_command, ["--config", str(config)])
    assert result.exit_code == 1
    assert "autopilot.max_speed_mps" in result.output
    assert "SKIP  flight_control   the config does not load" in result.output


def test_clock_method_uses_the_smallest_delay() -> None:
    from onboard.doctor.network_check import _clock_result

    opts = NetworkCheckOptions(clock_tolerance_s=0.02)
    # Delays of a robot 5 ms behind us, with 1-40 ms of queueing: d_min is 6 ms.
    ok = _clock_result({"b2": [0.006, 0.045, 0.020]}, {"b2"}, opts)
    assert ok.verdict is Verdict.PASS
    assert "b2: d_min +6.0 ms over 3 poses" in ok.details
    off = _clock_result({"b2": [0.031, 0.2]}, {"b2", "b3"}, opts)
    assert off.verdict is Verdict.FAIL
    assert "b3: alive but no pose heard" in off.details
    assert _clock_result({}, {"b2"}, opts).verdict is Verdict.WARN


def test_the_inventory_gives_the_robots_to_expect() -> None:
    from onboard.doctor.cli import _expected_robots

    example = Path(__file__).resolve().parents[2] / "configs" / "inventory" / "example.yaml"
    assert _expected_robots(("x9", "blimp1"), example) == (
        "x9",
        "blimp1",
        "blimp2",
        "blimp3",
        "blimp4",
    )


@pytest.mark.slow
def test_a_vehicle_that_requires_signing_fails_flight_control_without_the_key(
    sitl: StartSitl, zenoh_port: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Telemetry flows (signed frames parse without a key), but every command is dropped.
    vehicle = sitl("ardupilot_rover", signing_key_hex="cd" * 32)
    probe, _ = fake_light(300.0)
    config = robot_config(tmp_path, vehicle.port, zenoh_port, "ardupilot_rover")
    document = yaml.safe_load(config.read_text())
    document["autopilot"]["message_rates_hz"] = {"SYS_STATUS": 1.0}
    config.write_text(yaml.safe_dump(document))
    skip = frozenset({"light_sensor", "blackbox", "zenoh_robots", "ground_station", "clocks"})
    results = run_doctor(config, DoctorOptions(light_probe=probe, skip=skip))
    out = capsys.readouterr().out
    assert verdicts(results)["flight_control"] is Verdict.FAIL, out
    assert "no COMMAND_ACK for SET_MESSAGE_INTERVAL SYS_STATUS" in out
    assert "requires MAVLink 2 signing" in out
    assert exit_code(results) == 1


def test_the_safety_filter_check_names_every_gap(tmp_path: Path) -> None:
    from onboard.agent_config import load_agent_config
    from onboard.doctor.safety_check import check_safety

    bare = robot_config(tmp_path, 1, 2, "ardupilot_blimp", safety={}, arena=None)
    result = check_safety(load_agent_config(bare))
    assert result.verdict is Verdict.WARN
    assert any("min_separation_m" in line for line in result.details)
    assert any("no arena" in line for line in result.details)
    assert any("response_time_s" in line for line in result.details)
    off = robot_config(tmp_path, 1, 2, "ardupilot_blimp", safety={"filter": False})
    assert "safety filter off" in check_safety(load_agent_config(off)).summary
    whole = robot_config(tmp_path, 1, 2, "ardupilot_blimp")
    assert check_safety(load_agent_config(whole)).verdict is Verdict.PASS


def blackbox_config(directory: Path) -> AgentConfig:
    return parse_agent_config(
        {
            "robot_id": "b1",
            "autopilot": {
                "kind": "mavlink",
                "connection": "udpout:127.0.0.1:14550",
                "profile": "ardupilot_rover",
            },
            "light_sensor": {"kind": "bh1750", "bus": 1},
            "zenoh": {"security": {"kind": "none"}},
            "blackbox": {"directory": str(directory)},
        }
    )


def test_the_blackbox_check_does_not_create_the_directory(tmp_path: Path) -> None:
    # /var/log/swarm/blackbox before the first flight: the agent makes it, the doctor must
    # not; it says whether the agent will be able to.
    directory = tmp_path / "var" / "log" / "swarm" / "blackbox"
    result = check_blackbox(blackbox_config(directory), min_free_mb=1.0)
    assert result.verdict is Verdict.PASS, result
    assert not (tmp_path / "var").exists()
    assert f"{directory}: does not exist yet; the agent can create it in {tmp_path}" in (
        result.summary
    )


def test_the_blackbox_check_of_an_existing_directory_leaves_it_as_it_was(tmp_path: Path) -> None:
    (tmp_path / "blackbox-b1_0000.mcap").write_bytes(b"")
    result = check_blackbox(blackbox_config(tmp_path), min_free_mb=1.0)
    assert result.verdict is Verdict.PASS, result
    assert result.summary.startswith(f"{tmp_path}: writable")
    assert [p.name for p in tmp_path.iterdir()] == ["blackbox-b1_0000.mcap"]


def test_the_blackbox_check_fails_where_the_directory_cannot_be_created(tmp_path: Path) -> None:
    (tmp_path / "a-file").write_text("")
    directory = tmp_path / "a-file" / "blackbox"
    result = check_blackbox(blackbox_config(directory), min_free_mb=1.0)
    assert result.verdict is Verdict.FAIL, result
    assert f"{tmp_path / 'a-file'} is not a directory" in result.summary


def test_the_blackbox_check_fails_under_a_parent_it_may_not_write(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    parent = tmp_path / "var-log"
    parent.mkdir(mode=0o555)
    if os.geteuid() == 0:  # root may write anywhere: the parent as a service user sees it
        real_access = os.access
        monkeypatch.setattr(
            os,
            "access",
            lambda path, mode, **kw: Path(path) != parent and real_access(path, mode, **kw),
        )
    try:
        result = check_blackbox(blackbox_config(parent / "swarm"), min_free_mb=1.0)
    finally:
        parent.chmod(0o755)
    assert result.verdict is Verdict.FAIL, result
    assert not (parent / "swarm").exists()
    assert f"cannot create it in {parent}" in result.summary
    assert "sudo install -d" in (result.fix or "")
