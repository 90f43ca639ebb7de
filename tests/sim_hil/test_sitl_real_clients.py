"""Ground software nobody here wrote accepts the SITL vehicle (issue 3 point 10, issue 13.6).

MAVProxy (PyPI, run headless) must detect the vehicle over UDP and TCP, show its mode (and a
mode change made by another peer on the same port, and PX4's refusal of OFFBOARD without a
setpoint and acceptance right after one), and fetch every parameter, which it only does after
the vehicle NAKs its MAVFTP request. MAVSDK 4.x (PyPI, the ctypes binding) must discover
the vehicle over UDP and TCP, arm it, enter offboard with its standard sequence (one setpoint,
then ``offboard.start()``) and fly velocity in the NED and body frames with the yaw it asks
for, so that the position, velocity, heading and landed state MAVSDK itself reports follow,
on PX4, ArduPilot Copter and Rover; and must fail to take offboard control of a Blimp, as it
does on the real one. MAVProxy's own MAVLink 2 signing must get through to a vehicle that
requires signing, and a wrong passphrase must not.

Everything runs on 127.0.0.1 on ports picked by the OS; MAVProxy is a child process killed
by PID in a finally block.
"""

from __future__ import annotations

import hashlib
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from waiting import holds_within, scaled, wait_for

from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

# MAVProxy loads dozens of modules before it opens its link: on a loaded machine that alone
# has taken over 20 s, so the waits below are sized for a machine several times slower.
pytestmark = pytest.mark.timeout(300)

MAVPROXY_INITIAL_MODE = {
    "ardupilot_rover": "MANUAL",
    "ardupilot_blimp": "MANUAL",
    "ardupilot_copter": "STABILIZE",
    "px4": "POSCTL",
}


def mavproxy_executable() -> str:
    script = Path(sys.executable).with_name("mavproxy.py")
    return str(script) if script.exists() else "mavproxy.py"


class LineReader:
    """Collects a child's output lines on a thread, so the test can wait for one."""

    def __init__(self, process: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._thread = threading.Thread(target=self._read, args=(process,), daemon=True)
        self._thread.start()

    def _read(self, process: subprocess.Popen[str]) -> None:
        assert process.stdout is not None
        for line in process.stdout:
            self._queue.put(line.rstrip("\n"))
        self._queue.put(None)

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """The first line matching ``pattern``; fails after the scaled ``timeout_s`` with
        every line seen so far."""
        regex = re.compile(pattern)
        for seen in self.lines:
            if match := regex.search(seen):
                return match
        timeout_s = scaled(timeout_s)
        deadline = time.monotonic() + timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                line = self._queue.get(timeout=remaining)
            except queue.Empty:
                break
            if line is None:
                break
            self.lines.append(line)
            if match := regex.search(line):
                return match
        output = "\n".join(self.lines)
        raise AssertionError(
            f"no line matching {pattern!r} within {timeout_s:.1f} s; seen:\n{output}"
        )


def start_mavproxy(
    port: int, state_dir: Path, env: dict[str, str], master: str | None = None
) -> subprocess.Popen[str]:
    """MAVProxy on the vehicle's UDP port, or on ``master`` (e.g. its tcp: URL)."""
    return subprocess.Popen(
        [
            mavproxy_executable(),
            f"--master={master or f'udpout:127.0.0.1:{port}'}",
            "--non-interactive",
            f"--state-basedir={state_dir}",
            "--nowait",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
        cwd=state_dir,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **env},
    )


def stop_mavproxy(process: subprocess.Popen[str]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


def send_mode_change(
    port: int, profile_name: str, mode: str, *, setpoint_first: bool = False
) -> None:
    """A second ground station on the same port asks for a mode change (after one velocity
    setpoint, on the same socket so that it arrives first, with ``setpoint_first``)."""
    from drivers.mavlink.profiles import VELOCITY_3D_TYPE_MASK, profile_by_name

    params = profile_by_name(profile_name).set_mode_params(mode)
    mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=190)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        if setpoint_first:
            setpoint = mavlink2.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, VELOCITY_3D_TYPE_MASK, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0
            )
            sock.sendto(setpoint.pack(mav), ("127.0.0.1", port))
        sock.sendto(
            mavlink2.MAVLink_command_long_message(1, 1, 176, 0, *params, 0, 0, 0, 0).pack(mav),
            ("127.0.0.1", port),
        )


@pytest.mark.slow
@pytest.mark.parametrize(
    ("profile", "other_mode", "link"),
    [
        ("ardupilot_rover", "GUIDED", "udp"),
        ("ardupilot_copter", "GUIDED", "udp"),
        ("ardupilot_blimp", "VELOCITY", "udp"),
        ("px4", "OFFBOARD", "udp"),
        ("ardupilot_copter", "GUIDED", "tcp"),
        ("px4", "OFFBOARD", "tcp"),
    ],
)
def test_mavproxy_detects_vehicle_shows_mode_and_fetches_parameters(
    profile: str, other_mode: str, link: str, tmp_path: Path
) -> None:
    config = SitlFleetConfig(
        vehicles=(SitlVehicleConfig(profile=profile, tcp_port=0 if link == "tcp" else None),)
    )
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        master = vehicle.urls["tcp_url"] if link == "tcp" else None
        process = start_mavproxy(vehicle.port, tmp_path, {}, master)
        try:
            output = LineReader(process)
            output.wait_for(r"Detected vehicle 1:1", 90.0)
            output.wait_for(rf"Mode {MAVPROXY_INITIAL_MODE[profile]}\b", 30.0)
            received = output.wait_for(r"Received (\d+) parameters", 90.0)
            assert int(received.group(1)) == len(vehicle.params)
            assert vehicle.ftp_requests >= 1  # it tried MAVFTP first and fell back
            if link == "tcp":
                assert vehicle.peers, "MAVProxy is not connected over TCP"
            if profile == "px4":
                # PX4 refuses OFFBOARD without an offboard setpoint: MAVProxy must show the
                # refusal's STATUSTEXT, and the mode must not change; right after one
                # setpoint it accepts (offboardCheck.cpp: the setpoint is recent).
                send_mode_change(vehicle.port, profile, other_mode)
                output.wait_for(r"Switching to Offboard is currently not available", 30.0)
                assert vehicle.mode_name == "POSCTL"
                send_mode_change(vehicle.port, profile, other_mode, setpoint_first=True)
                output.wait_for(rf"Mode {other_mode}\b", 30.0)
            else:
                send_mode_change(vehicle.port, profile, other_mode)
                output.wait_for(rf"Mode {other_mode}\b", 30.0)
            assert not any("fence breach" in line for line in output.lines)
            saved = (tmp_path / "mav.parm").read_text()
            for name in vehicle.params.names():
                assert re.search(rf"^{name}\s", saved, re.MULTILINE), name
        finally:
            stop_mavproxy(process)


@pytest.mark.slow
@pytest.mark.parametrize(("passphrase", "right"), [("swarm-bench", True), ("not-it", False)])
def test_mavproxy_signing_key_is_required_by_a_signing_vehicle(
    passphrase: str, right: bool, tmp_path: Path
) -> None:
    """MAVProxy's own signing (a passphrase in ~/.mavproxy/signing.keys, key = SHA-256 of
    it) gets through to a vehicle that requires signing; the wrong passphrase does not."""
    key = hashlib.sha256(b"swarm-bench").digest()
    config = SitlFleetConfig(
        vehicles=(SitlVehicleConfig(profile="ardupilot_rover", signing_key_hex=key.hex()),)
    )
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        (tmp_path / ".mavproxy").mkdir()
        (tmp_path / ".mavproxy" / "signing.keys").write_text(
            f"127.0.0.1:{vehicle.port} {passphrase}\n"
        )
        process = start_mavproxy(vehicle.port, tmp_path, {"HOME": str(tmp_path)})
        try:
            output = LineReader(process)
            if right:
                received = output.wait_for(r"Received (\d+) parameters", 120.0)
                assert int(received.group(1)) == len(vehicle.params)
                assert vehicle.rejected_signature_count == 0
            else:
                wait_for(
                    lambda: vehicle.rejected_signature_count >= 5,
                    90.0,
                    "five frames with a wrong signature rejected",
                    last_seen=lambda: (vehicle.rejected_signature_count, output.lines),
                )
                assert vehicle.codec.counters.accepted == 0
                assert not any("parameters" in line for line in output.lines)
        finally:
            stop_mavproxy(process)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def angle_error_deg(a_deg: float, b_deg: float) -> float:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0)


def mavsdk_url(link: str, vehicle: Any, gcs_port: int) -> str:
    return {
        "udpin": f"udpin://127.0.0.1:{gcs_port}",  # the vehicle streams to MAVSDK (udpout)
        "udpout": f"udpout://127.0.0.1:{vehicle.port}",
        "tcp": f"tcpout://127.0.0.1:{vehicle.tcp_port}",
    }[link]


@pytest.mark.slow
@pytest.mark.parametrize(
    ("profile", "link"),
    [
        ("px4", "udpin"),
        ("px4", "tcp"),
        ("ardupilot_copter", "udpin"),
        ("ardupilot_copter", "tcp"),
        ("ardupilot_rover", "udpout"),
        ("ardupilot_rover", "tcp"),
    ],
)
def test_mavsdk_standard_offboard_start_then_velocity_ned_body_and_yaw(
    profile: str, link: str
) -> None:
    """MAVSDK's own sequence, unchanged: arm, one set_velocity_ned, offboard.start() (no
    waiting: PX4 enters OFFBOARD on one recent setpoint, offboardCheck.cpp), then velocity
    NED with a yaw, a yaw alone, velocity in the body frame and a yaw rate, each judged by
    what MAVSDK itself reports (position, velocity, ATTITUDE yaw, GLOBAL_POSITION_INT
    heading, landed state and relative altitude), never by this thread's clock."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, VelocityBodyYawspeed, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    gcs_port = free_udp_port()
    udpout = (f"127.0.0.1:{gcs_port}",) if link == "udpin" else ()
    config = SitlFleetConfig(
        vehicles=(
            SitlVehicleConfig(
                profile=profile,
                udpout=udpout,
                tcp_port=0 if link == "tcp" else None,
                start_position_m=(2.0, -1.0),
            ),
        )
    )
    aerial = profile != "ardupilot_rover"
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            sdk.add_any_connection(mavsdk_url(link, vehicle, gcs_port))
            system = sdk.first_autopilot(scaled(60.0))
            assert system is not None, "MAVSDK did not discover the vehicle"
            action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
            for set_rate in (
                telemetry.set_rate_position_velocity_ned,
                telemetry.set_rate_attitude_euler,
                telemetry.set_rate_position,
                telemetry.set_rate_landed_state,
            ):
                set_rate(20.0)
            assert not telemetry.in_air()
            action.arm()
            assert vehicle.armed

            # Velocity NED with the yaw of its direction (the heading a Rover drives on).
            velocity = (0.5, 0.2)
            yaw_deg = math.degrees(math.atan2(velocity[1], velocity[0]))
            offboard.set_velocity_ned(VelocityNedYaw(*velocity, 0.0, yaw_deg))
            offboard.start()  # right after the one setpoint: MAVSDK's standard sequence
            assert vehicle.mode_name == vehicle.profile.velocity_mode
            start = telemetry.position_velocity_ned().position

            def reported_velocity(expected: tuple[float, float]) -> Any:
                v = telemetry.position_velocity_ned().velocity
                near = (v.north_m_s, v.east_m_s) == pytest.approx(expected, abs=0.02)
                return v if near and abs(v.down_m_s) < 0.02 else None

            wait_for(
                lambda: reported_velocity(velocity),
                30.0,
                f"MAVSDK to report the commanded velocity {velocity}",
                last_seen=lambda: telemetry.position_velocity_ned().velocity,
            )

            def displacement() -> tuple[float, float]:
                end = telemetry.position_velocity_ned().position
                return (end.north_m - start.north_m, end.east_m - start.east_m)

            moved = wait_for(
                lambda: (d := displacement())[0] >= 0.5 and d,
                60.0,
                "MAVSDK's position to move 0.5 m north",
                last_seen=displacement,
            )
            assert moved[1] / moved[0] == pytest.approx(velocity[1] / velocity[0], abs=0.08)
            end = telemetry.position_velocity_ned().position
            assert end.north_m > 2.0  # positions are in the shared frame, from the start pose
            assert end.east_m > -1.0

            def heading_is(expected_deg: float) -> bool:
                attitude = telemetry.attitude_euler().yaw_deg
                heading = telemetry.heading().heading_deg
                return (
                    angle_error_deg(attitude, expected_deg) < 1.0
                    and angle_error_deg(heading, expected_deg) < 1.0
                )

            def headings() -> tuple[float, float]:
                return telemetry.attitude_euler().yaw_deg, telemetry.heading().heading_deg

            wait_for(
                lambda: heading_is(yaw_deg), 30.0, f"heading {yaw_deg:.1f} deg", last_seen=headings
            )
            # Flying, truthfully: in the air at the hold altitude (1 m), a rover on the ground.
            wait_for(
                lambda: telemetry.in_air() == aerial,
                30.0,
                f"in_air() == {aerial}",
                last_seen=telemetry.landed_state,
            )
            wait_for(
                lambda: (
                    telemetry.position().relative_altitude_m
                    == pytest.approx(1.0 if aerial else 0.0, abs=0.01)
                ),
                30.0,
                "the hold altitude in relative_alt",
                last_seen=lambda: telemetry.position().relative_altitude_m,
            )

            # A yaw alone: the vehicle stops and turns to face east.
            offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
            wait_for(lambda: heading_is(90.0), 30.0, "heading 90 deg", last_seen=headings)
            wait_for(
                lambda: reported_velocity((0.0, 0.0)),
                30.0,
                "the vehicle at rest",
                last_seen=lambda: telemetry.position_velocity_ned().velocity,
            )

            # Body frame: forward, facing east, is east.
            offboard.set_velocity_body(VelocityBodyYawspeed(0.4, 0.0, 0.0, 0.0))
            wait_for(
                lambda: reported_velocity((0.0, 0.4)),
                30.0,
                "forward at 0.4 m/s while facing east to be east",
                last_seen=lambda: telemetry.position_velocity_ned().velocity,
            )
            assert heading_is(90.0)  # a yaw rate of 0 holds the heading

            # A yaw rate turns the vehicle: counter-clockwise at 30 deg/s, on the spot.
            offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, -30.0))
            wait_for(
                lambda: (
                    angle_error_deg(telemetry.heading().heading_deg, 90.0) > 20.0
                    and angle_error_deg(telemetry.heading().heading_deg, 50.0) < 20.0
                ),
                30.0,
                "the heading to turn from 90 towards 50 deg",
                last_seen=headings,
            )
            assert telemetry.attitude_angular_velocity_body().yaw_rad_s == pytest.approx(
                math.radians(-30.0), abs=0.01
            )

            offboard.stop()
            action.disarm()
            assert not vehicle.armed
            wait_for(
                lambda: not telemetry.in_air(),
                30.0,
                "on the ground once disarmed",
                last_seen=telemetry.landed_state,
            )
        finally:
            sdk.destroy()


def test_mavsdk_discovers_and_arms_a_blimp_but_cannot_fly_it_offboard() -> None:
    """ArduPilot Blimp has no GUIDED mode and no SET_POSITION_TARGET handler, and MAVSDK
    knows no offboard mode for MAV_TYPE_AIRSHIP: offboard must fail, as on the real blimp,
    which is why the driver flies blimps through RC override instead."""
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.offboard import Offboard, OffboardError, VelocityNedYaw
    from mavsdk.plugins.telemetry import Telemetry

    config = SitlFleetConfig(
        vehicles=(
            SitlVehicleConfig(
                profile="ardupilot_blimp", initial_mode="VELOCITY", start_position_m=(1.0, 2.0)
            ),
        )
    )
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            sdk.add_any_connection(f"udpout://127.0.0.1:{vehicle.port}")
            system = sdk.first_autopilot(scaled(60.0))
            assert system is not None, "MAVSDK did not discover the vehicle"
            action, offboard, telemetry = Action(system), Offboard(system), Telemetry(system)
            action.arm()
            assert vehicle.armed

            # MAVSDK reports NaN until its first LOCAL_POSITION_NED.
            def first_position() -> Any:
                position = telemetry.position_velocity_ned().position
                return None if math.isnan(position.north_m) else position

            position = wait_for(first_position, 30.0, "MAVSDK's first position")
            assert (position.north_m, position.east_m) == pytest.approx((1.0, 2.0))
            offboard.set_velocity_ned(VelocityNedYaw(0.5, 0.0, 0.0, 0.0))
            with pytest.raises(OffboardError):
                offboard.start()
            assert vehicle.mode_name == "VELOCITY"
            # MAVSDK streams the setpoint anyway; the Blimp drops every one of them.
            assert holds_within(lambda: vehicle.rules.targets_dropped > 0, 30.0)
            assert vehicle.velocity_ned_mps[:2] == (0.0, 0.0)
        finally:
            sdk.destroy()


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["ardupilot_rover", "ardupilot_copter"])
def test_mavproxy_fence_list_shows_the_fence_our_driver_uploaded(
    profile: str, tmp_path: Path
) -> None:
    """Our driver uploads the fence; MAVProxy's own fence module (`fence list`, typed on its
    console after it has connected) downloads and prints the same vertices, and reads the
    SYS_STATUS geofence bits as a present, enabled, unbreached fence."""
    from drivers.mavlink.config import MavlinkConfig
    from drivers.mavlink.driver import MavlinkDriver

    config = SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=profile),))
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        driver_config = MavlinkConfig.model_validate(
            {"connection": f"udpout:127.0.0.1:{vehicle.port}", "profile": profile}
        )
        with MavlinkDriver(driver_config) as driver:
            verified = driver.upload_fence([(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)])
        # Interactive (commands on stdin), unlike start_mavproxy: `--cmd` runs before the
        # vehicle is detected, and MAVProxy drops that early fence listing.
        process = subprocess.Popen(
            [
                mavproxy_executable(),
                f"--master=udpout:127.0.0.1:{vehicle.port}",
                f"--state-basedir={tmp_path}",
                "--nowait",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.PIPE,
            text=True,
            cwd=tmp_path,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
        try:
            output = LineReader(process)
            output.wait_for(r"Detected vehicle 1:1", 90.0)
            output.wait_for(r"fence enabled", 30.0)
            output.wait_for(r"Received \d+ parameters", 90.0)
            assert process.stdin is not None
            process.stdin.write("fence list\n")
            process.stdin.flush()
            output.wait_for(r"Saved 4 fence items", 30.0)
            listed = [
                (float(m.group(1)), float(m.group(2)))
                for line in output.lines
                if (m := re.match(r"^5001 0 (-?[\d.]+) (-?[\d.]+) .*p1=4\.0", line))
            ]
            assert listed == [
                pytest.approx((v.latitude_deg, v.longitude_deg), abs=1e-9)
                for v in verified.vertices
            ]
            assert not any("fence breach" in line for line in output.lines)
        finally:
            stop_mavproxy(process)
