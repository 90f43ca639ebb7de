"""A second ground station attaches to a running ``swarm sitl`` mission (issue 13 point 6).

The run writes ``<out>/attach.yaml`` (runner.write_attach_config); ``swarm gcs --attach
<out>`` reads it (groundstation.cli.resolve_attach). Checked at unit level on real Zenoh
sessions on 127.0.0.1 with the run's own PKI (mutual TLS, access rules): the attached
session joins the swarm and receives a robot's pose; the roster and the room's alarms come
with it; a directory without the file is refused.
"""

from __future__ import annotations

import socket
from pathlib import Path

import pytest
from click.testing import CliRunner
from waiting import wait_for

from drivers.zenoh_link.config import ZenohConfig
from drivers.zenoh_link.keys import all_poses_key, pose_key
from drivers.zenoh_link.session import open_session
from groundstation.cli import gcs_command, load_zenoh_config, parse_fence, resolve_attach
from sim_hil.scenario import load_scenario
from sim_hil.sitl.credentials import RunSecurity
from sim_hil.sitl.plan import robot_ids, zenoh_sessions
from sim_hil.sitl.runner import write_attach_config

pytestmark = pytest.mark.timeout(120)
SCENARIO = Path(__file__).resolve().parents[2] / "configs" / "scenarios" / "blimp_room.yaml"


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def test_attach_file_joins_the_secured_swarm_and_sees_its_poses(tmp_path: Path) -> None:
    scenario = load_scenario(SCENARIO)
    ids = robot_ids(scenario.swarm.count)
    security = RunSecurity.provision(tmp_path / "pki", "sitl", ids)
    _, theirs = zenoh_sessions(scenario, free_port())

    def config(document: dict[str, object]) -> ZenohConfig:
        return ZenohConfig.model_validate(
            {"swarm_id": "sitl", "session": theirs, "security": document}
        )

    write_attach_config(tmp_path, config(security.gcs), ids, scenario)
    attached = resolve_attach(tmp_path)
    assert attached.robots == ",".join(ids)
    assert attached.min_separation_m == scenario.safety.min_separation_m
    assert attached.fence_text is not None
    assert scenario.arena is not None
    assert parse_fence(attached.fence_text).vertices == tuple(
        tuple(v) for v in scenario.arena.polygon
    )
    assert attached.out_dir.parent == tmp_path
    gcs_config = load_zenoh_config(attached.zenoh_config_path, None)
    assert gcs_config.secured  # mutual TLS with the run's CA, not an open network

    received: list[bytes] = []
    with (
        open_session(config(security.robots[ids[0]])) as robot,
        open_session(gcs_config) as station,
    ):
        subscriber = station.declare_subscriber(
            all_poses_key("sitl"), lambda sample: received.append(bytes(sample.payload))
        )
        try:

            def delivered() -> bool:
                robot.put(pose_key("sitl", ids[0]), b"pose")
                return bool(received)

            wait_for(delivered, 30.0, "the attached station to receive a robot's pose", poll_s=0.1)
        finally:
            subscriber.undeclare()
    assert received[0] == b"pose"


def test_attach_refuses_a_directory_that_is_no_running_mission(tmp_path: Path) -> None:
    result = CliRunner().invoke(gcs_command, ["--attach", str(tmp_path), "--no-tui"])
    assert result.exit_code == 2
    assert "no attach file" in result.output
    both = CliRunner().invoke(
        gcs_command, ["--attach", str(tmp_path), "--zenoh-config", str(tmp_path / "z.yaml")]
    )
    assert both.exit_code == 2
    assert "exclude each other" in both.output
