"""``swarm sitl-vehicle`` runs vehicles as a process, and fleet configs are checked at load.

The process tests start the command on free ports, wait for its SITL-READY lines (the
readiness signal the package docstring promises), talk MAVLink to it, and stop it with
SIGTERM, killing it by PID in a finally block if it does not go.
"""

from __future__ import annotations

import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from waiting import scaled

from onboard.config import ConfigError
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig, load_fleet_config

pytestmark = pytest.mark.timeout(60)
READY = re.compile(r"SITL-READY system_id=(\d+) port=(\d+) profile=(\w+)")
URLS = re.compile(
    r"url=udpout:(127\.0\.0\.1):(\d+)(?: tcp_port=(\d+) tcp_url=tcp:(127\.0\.0\.1):(\d+))?$"
)


def swarm_executable() -> str:
    script = Path(sys.executable).with_name("swarm")
    found = str(script) if script.exists() else shutil.which("swarm")
    assert found, "the swarm command is not installed (pip install -e .)"
    return found


def start(*args: str) -> tuple[subprocess.Popen[str], list[tuple[int, int, str]]]:
    process = subprocess.Popen(
        [swarm_executable(), "sitl-vehicle", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return process, []


def wait_ready(process: subprocess.Popen[str], count: int) -> list[tuple[int, int, str]]:
    return [
        (int(m.group(1)), int(m.group(2)), m.group(3))
        for m in (READY.search(line) for line in wait_ready_lines(process, count))
        if m is not None
    ]


def wait_ready_lines(process: subprocess.Popen[str], count: int) -> list[str]:
    assert process.stdout is not None
    lines: list[str] = []
    while len(lines) < count:
        line = process.stdout.readline()  # the test's timeout bounds a hung child
        if not line:
            _, err = process.communicate(timeout=5)
            raise AssertionError(f"sitl-vehicle exited before ready: {err}")
        if READY.search(line):
            lines.append(line.rstrip("\n"))
    return lines


def stop(process: subprocess.Popen[str], timeout_s: float = 15.0) -> int:
    """SIGTERM, then its exit code; raises TimeoutExpired (after a kill) if it hangs. The
    bound is generous (and scaled): a loaded machine may take seconds to schedule the
    child's shutdown."""
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
        try:
            return process.wait(timeout=scaled(timeout_s))
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=5)
            raise
    return process.returncode


def heartbeats(port: int, duration_s: float, until_count: int | None = None) -> list[Any]:
    """The HEARTBEATs received within duration_s (returning early at until_count, and then
    duration_s is a deadline, scaled for a slow machine)."""
    if until_count is not None:
        duration_s = scaled(duration_s)
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.sendto(
            mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav), ("127.0.0.1", port)
        )
        found = []
        deadline = time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            sock.settimeout(remaining)
            try:
                datagram = sock.recv(65535)
            except TimeoutError:
                break
            found += [m for m in mav.parse_buffer(datagram) or () if m.get_type() == "HEARTBEAT"]
            if until_count is not None and len(found) >= until_count:
                break
        return found


def falls_quiet(port: int, quiet_s: float, timeout_s: float) -> bool:
    """Whether, within timeout_s, a whole quiet_s passes with no datagram at all from the
    vehicle (which streams LOCAL_POSITION_NED at 10 Hz while its link is up). The socket
    timeout runs in the kernel, so a descheduled test thread cannot fake the quiet."""
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.sendto(
            mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav), ("127.0.0.1", port)
        )
        sock.settimeout(quiet_s)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                sock.recv(65535)
            except TimeoutError:
                return True
        return False


@pytest.mark.slow
def test_process_serves_several_vehicles_and_stops_cleanly_on_sigterm() -> None:
    process, _ = start("--profile", "ardupilot_blimp", "--count", "2", "--system-id", "5")
    try:
        ready = wait_ready(process, 2)
        assert [r[0] for r in ready] == [5, 6]
        assert {r[2] for r in ready} == {"ardupilot_blimp"}
        for system_id, port, _ in ready:
            beats = heartbeats(port, 10.0, until_count=1)  # 1 Hz: the first may take a while
            assert beats, f"no HEARTBEAT from system {system_id}"
            assert beats[0].get_srcSystem() == system_id
            assert beats[0].type == 7  # MAV_TYPE_AIRSHIP
        assert stop(process) == 0  # a clean exit on SIGTERM, within stop()'s bound
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=5)


@pytest.mark.slow
def test_process_ready_lines_give_pasteable_udp_and_tcp_urls() -> None:
    """``--tcp-port 0 --bind 127.0.0.1``: each READY line ends with the URLs a client pastes
    (MAVProxy --master, pymavlink), the old prefix unchanged; both answer with MAVLink 2."""
    process, _ = start(
        "--profile", "ardupilot_copter", "--count", "2", "--tcp-port", "0", "--bind", "127.0.0.1"
    )
    try:
        lines = wait_ready_lines(process, 2)
        for line in lines:
            ready, urls = READY.search(line), URLS.search(line)
            assert ready is not None, line
            assert urls is not None, line
            assert urls.group(2) == ready.group(2)  # url= is the UDP port
            assert urls.group(3) == urls.group(5)  # tcp_url= is the TCP port
            assert heartbeats(int(urls.group(2)), 10.0, until_count=1)
            mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
            with socket.create_connection(
                (urls.group(4), int(urls.group(5))), timeout=scaled(10.0)
            ) as tcp:
                found: list[Any] = []
                while not found:
                    found = [
                        m
                        for m in mav.parse_buffer(tcp.recv(65535)) or ()
                        if m.get_type() == "HEARTBEAT"
                    ]
                assert found[0].get_srcSystem() == int(ready.group(1))
        assert stop(process) == 0
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=5)


@pytest.mark.slow
def test_process_link_fault_flag_silences_the_vehicle_for_a_while() -> None:
    # The silence starts just after the READY line (the process's main loop cuts the link on
    # its first pass), so the vehicle may still talk briefly as this test connects; on a
    # loaded machine that can be a second. What must happen: within the 5 s window, a whole
    # second with nothing at all, where the link being up would show ten LOCAL_POSITION_NED.
    silence_s = scaled(5.0)
    process, _ = start("--profile", "px4", "--silent-after", "0", "--silent-for", str(silence_s))
    try:
        ((_, port, _),) = wait_ready(process, 1)
        assert falls_quiet(port, quiet_s=1.0, timeout_s=silence_s - 1.0)
        assert heartbeats(port, 10.0, until_count=1)  # back after the fault
    finally:
        stop(process)


def test_process_reports_a_bad_config_naming_the_key(tmp_path: Path) -> None:
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump({"vehicles": [{"profile": "px4", "max_speed": 1.0}]}))
    result = subprocess.run(
        [swarm_executable(), "sitl-vehicle", "--config", str(path)],
        capture_output=True,
        text=True,
        timeout=scaled(30.0),
        check=False,
    )
    assert result.returncode != 0
    assert "vehicles.0.max_speed" in result.stderr


def test_fleet_file_loads_with_overrides(tmp_path: Path) -> None:
    path = tmp_path / "fleet.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "home": {"latitude_deg": 52.0, "longitude_deg": 4.37, "altitude_amsl_m": 0.0},
                "vehicles": [
                    {
                        "profile": "ardupilot_blimp",
                        "system_id": 1,
                        "model": {"kind": "blimp"},
                        "parameters": {"LOIT_MAX_VELX": 0.3},
                    },
                    {"profile": "ardupilot_blimp", "system_id": 2, "start_position_m": [2, 0]},
                ],
            }
        )
    )
    config = load_fleet_config(path, ["home.latitude_deg=51.5"])
    assert config.home.latitude_deg == 51.5
    assert config.vehicles[0].parameters == {"LOIT_MAX_VELX": 0.3}
    assert config.vehicles[1].start_position_m == (2.0, 0.0)


@pytest.mark.parametrize(
    ("document", "key"),
    [
        ({"vehicles": [{"profile": "px4", "parameters": {"GUID_TIMEOUT": 1}}]}, "parameters.GUID"),
        (
            {"vehicles": [{"profile": "ardupilot_copter", "parameters": {"GUID_TIMEOUT": 50}}]},
            "GUID_TIMEOUT",
        ),
        ({"vehicles": [{"profile": "px4", "initial_mode": "GUIDED"}]}, "initial_mode"),
        ({"vehicles": [{"profile": "px4"}, {"profile": "px4"}]}, "system_id"),
        ({"vehicles": [{"profile": "px4", "signing_key_hex": "abc"}]}, "signing_key_hex"),
        ({"vehicles": [{"profile": "px4", "udpout": ["localhost"]}]}, "udpout"),
        ({"vehicles": [{"profile": "apm"}]}, "vehicles.0.profile"),
    ],
)
def test_invalid_fleet_configs_are_refused_naming_the_key(
    document: dict[str, object], key: str, tmp_path: Path
) -> None:
    path = tmp_path / "fleet.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigError) as caught:
        load_fleet_config(path)
    assert key in str(caught.value)


def test_fleet_releases_its_ports_on_exit() -> None:
    fleet = SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile="px4"),)))
    with fleet:
        port = fleet.vehicles[0].port
        assert fleet.running
    assert not fleet.running
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", port))  # free again


def test_process_refusal_flag_refuses_arming_with_the_reason() -> None:
    process, _ = start("--profile", "ardupilot_rover", "--fail-prearm", "Battery below minimum")
    try:
        ((_, port, _),) = wait_ready(process, 1)
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            arm = mavlink2.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            sock.sendto(arm.pack(mav), ("127.0.0.1", port))
            replies: dict[str, Any] = {}
            sock.settimeout(10.0)
            while len(replies) < 2:
                for message in mav.parse_buffer(sock.recv(65535)) or ():
                    if message.get_type() in ("COMMAND_ACK", "STATUSTEXT"):
                        replies[message.get_type()] = message
        assert replies["COMMAND_ACK"].result == mavlink2.MAV_RESULT_FAILED
        assert replies["STATUSTEXT"].text == "PreArm: Battery below minimum"
    finally:
        stop(process)
