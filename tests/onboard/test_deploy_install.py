"""The install as a robot gets it: the built wheel and its wheelhouse (``swarm deploy
wheelhouse``, within constraints.txt) pushed to a local directory target, the release script
making a clean venv from those wheels alone (``--no-index --require-hashes``), nothing of the
ground station's in it (no rerun, matplotlib, Foxglove or Dask), and the installed ``swarm``
(not the source tree's) answering ``--help`` and running ``swarm doctor`` against a SITL
vehicle on 127.0.0.1. Slow: it builds a wheel and fetches every dependency (from the pip
cache where it has them).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner
from waiting import scaled

from onboard.deploy.cli import deploy_command
from onboard.deploy.inventory import parse_inventory
from onboard.deploy.push import execute, plan_push
from onboard.deploy.wheelhouse import LOCK_NAME, canonical, locked_hashes
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def clean_env() -> dict[str, str]:
    """No PYTHONPATH or venv of ours leaks into the installed command."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.skipif(shutil.which("rsync") is None, reason="rsync is not installed")
def test_clean_venv_install_of_the_wheel_runs_help_and_doctor(tmp_path):
    # Built from a copy, so the build leaves nothing (build/, egg-info) in the work tree; with
    # its git history, which the version comes from.
    source = tmp_path / "source"
    shutil.copytree(
        REPO,
        source,
        ignore=shutil.ignore_patterns(
            "logs",
            "build",
            "dist",
            "*.egg-info",
            "__pycache__",
            ".venv",
            "tests",
            "benchmarks",
            ".mypy_cache",
            ".ruff_cache",
            ".pytest_cache",
        ),
    )
    dist = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-w", str(dist), "-q"],
        check=True,
        timeout=scaled(600.0),
        cwd=tmp_path,
    )
    (wheel,) = dist.glob("active_perception_swarm-*.whl")
    wheelhouse = tmp_path / "wheels"
    built = CliRunner().invoke(
        deploy_command,
        [
            "wheelhouse",
            "--wheel",
            str(wheel),
            "--out",
            str(wheelhouse),
            "--constraints",
            str(REPO / "constraints.txt"),
        ],
    )
    assert built.exit_code == 0, built.output
    locked = locked_hashes(wheelhouse / LOCK_NAME)
    for station_only in ("matplotlib", "rerun-sdk", "foxglove-sdk", "dask"):
        assert station_only not in locked
    assert {"numpy", "filterpy", "numba", "pymavlink", "eclipse-zenoh", "smbus2"} <= set(locked)
    robot_root = tmp_path / "robot"
    fleet = SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile="ardupilot_rover"),)))
    with fleet:
        vehicle = fleet.vehicles[0]
        inventory = parse_inventory(
            {
                "swarm_id": "inst",
                "security": {"kind": "mtls", "pki_dir": str(tmp_path / "pki")},
                # The rendered config names the robot's own /opt/swarm/current/etc/pki/mavlink.key,
                # which is under robot_root here, and this SITL vehicle has no key: signing is
                # provisioned and checked in test_deploy_signing.py and test_mavlink_signing*.py.
                "autopilot_signing": {"kind": "none"},
                "defaults": {
                    "zenoh": {"session": {"kind": "embedded", "rendezvous_port": free_port()}},
                    "blackbox": {"directory": str(tmp_path / "blackbox")},
                    "start": {"trigger": "armed"},
                },
                "robots": [
                    {
                        "robot_id": "r1",
                        "host": f"local:{robot_root}",
                        "autopilot": {
                            "profile": "ardupilot_rover",
                            "connection": f"udpout:127.0.0.1:{vehicle.port}",
                        },
                        "light_sensor": {"kind": "bh1750", "bus": 1},
                    }
                ],
            },
            "install-test",
        )
        log: list[str] = []
        report = execute(
            plan_push(
                inventory,
                wheel,
                tmp_path / "staging",
                source="install-test",
                wheelhouse=wheelhouse,
            ),
            log.append,
        )
        assert report.done == ["r1"], "\n".join(log)

        current = robot_root / "opt" / "swarm" / "current"
        swarm = current / "venv" / "bin" / "swarm"
        where = subprocess.run(
            [
                str(current / "venv" / "bin" / "python"),
                "-c",
                "import onboard, smbus2, serial, motioncapture; print(onboard.__file__)",
            ],
            capture_output=True,
            text=True,
            check=True,
            timeout=scaled(120.0),
            cwd=tmp_path,
            env=clean_env(),
        )
        assert where.stdout.strip().startswith(str(robot_root)), where.stdout  # not the repo
        installed = subprocess.run(
            [str(current / "venv" / "bin" / "python"), "-m", "pip", "list", "--format=freeze"],
            capture_output=True,
            text=True,
            check=True,
            timeout=scaled(120.0),
            env=clean_env(),
        ).stdout.lower()
        for station_only in ("matplotlib", "rerun-sdk", "foxglove-sdk", "dask"):
            assert f"{station_only}==" not in installed, installed
        # Exactly the lock, file for file: the robot took nothing from anywhere else.
        names = {canonical(line.split("==")[0]) for line in installed.split()}
        assert names - {"pip", "setuptools"} == set(locked), installed

        helped = subprocess.run(
            [str(swarm), "--help"],
            capture_output=True,
            text=True,
            timeout=scaled(300.0),
            cwd=tmp_path,
            env=clean_env(),
            check=False,
        )
        assert helped.returncode == 0, helped.stderr
        for command in ("agent", "doctor", "deploy", "fc-check", "calibrate"):
            assert f"  {command} " in helped.stdout

        config = robot_root / "etc" / "swarm" / "r1.yaml"
        assert yaml.safe_load(config.read_text())["robot_id"] == "r1"
        # No I2C bus and no other robots here: those checks are skipped; the rest must pass.
        doctor = subprocess.run(
            [
                str(swarm),
                "doctor",
                "--config",
                str(config),
                "--skip",
                "light_sensor",
                "--skip",
                "zenoh_robots",
                "--skip",
                "ground_station",
                "--skip",
                "clocks",
            ],
            capture_output=True,
            text=True,
            timeout=scaled(300.0),
            cwd=tmp_path,
            env=clean_env(),
            check=False,
        )
        assert doctor.returncode == 0, doctor.stdout + doctor.stderr
        for check in ("config", "blackbox", "flight_control", "setpoint_path"):
            assert f"PASS  {check}" in doctor.stdout, doctor.stdout
        assert vehicle.mode_name == "MANUAL"
