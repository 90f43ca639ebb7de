"""Fixtures for the ground station tests: loopback Zenoh peers and the TypeScript MCAP reader.

Everything runs on 127.0.0.1 with ports picked free by the kernel, scouting off, so tests
run side by side and never talk to a real swarm.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from waiting import scaled, wait_for

from drivers.zenoh_link.config import PeerSession, ZenohConfig
from drivers.zenoh_link.session import open_session

HERE = Path(__file__).parent
TS_READER = HERE / "mcap_ts_reader.mjs"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def listener_config(port: int, swarm_id: str = "test") -> ZenohConfig:
    return ZenohConfig(
        swarm_id=swarm_id,
        session=PeerSession(listen=(f"tcp/127.0.0.1:{port}",), gossip=False),
    )


def connector_config(port: int, swarm_id: str = "test") -> ZenohConfig:
    return ZenohConfig(
        swarm_id=swarm_id,
        session=PeerSession(connect=(f"tcp/127.0.0.1:{port}",), gossip=False),
    )


class Loopback:
    """Free ports and Zenoh configs on 127.0.0.1, for tests to build their own topologies."""

    free_port = staticmethod(free_port)
    listener = staticmethod(listener_config)
    connector = staticmethod(connector_config)

    @staticmethod
    def wait_for_subscriber(session: Any, key_expr: str, timeout_s: float = 10.0) -> None:
        """Block until some subscriber matches ``key_expr`` as seen from ``session``.

        Publishing before the subscriber's declaration has reached the publisher would
        drop messages by design; this is the readiness signal Zenoh offers for it.
        """
        publisher = session.declare_publisher(key_expr)
        try:
            wait_for(
                lambda: publisher.matching_status.matching,
                timeout_s,
                f"a subscriber to match {key_expr}",
            )
        finally:
            publisher.undeclare()

    @staticmethod
    def yaml(config: ZenohConfig) -> str:
        """The config as the YAML a ``--zenoh-config`` file holds."""
        return json.dumps(config.model_dump(mode="json"))


@pytest.fixture(scope="session")
def loopback() -> type[Loopback]:
    return Loopback


@pytest.fixture
def zenoh_port() -> int:
    return free_port()


@pytest.fixture
def peer_pair(zenoh_port: int) -> Iterator[tuple[Any, Any]]:
    """(ground station session listening, robot-side session connected to it)."""
    with (
        open_session(listener_config(zenoh_port)) as gcs_session,
        open_session(connector_config(zenoh_port)) as robot_session,
    ):
        yield gcs_session, robot_session


@pytest.fixture(scope="session")
def ts_mcap_reader(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A function reading an MCAP file with @mcap/core (npm), indexed and streaming.

    Skipped only when npm itself is missing; a failed install is an error, not a skip.
    """
    npm = shutil.which("npm")
    node = shutil.which("node")
    if npm is None or node is None:
        pytest.skip("npm/node not installed: cannot check the files with @mcap/core")
    directory = tmp_path_factory.mktemp("mcap_ts")
    (directory / "package.json").write_text('{"name": "mcap-check", "private": true}')
    # wasm-zstd and lz4js: node 20 has no zstd, and MCAP chunks may use either compression.
    subprocess.run(
        [
            npm,
            "install",
            "--silent",
            "--no-audit",
            "--no-fund",
            "@mcap/core",
            "@foxglove/wasm-zstd",
            "lz4js",
        ],
        cwd=directory,
        check=True,
        timeout=scaled(240.0),
    )
    modules = directory / "node_modules"

    def read(path: Path) -> dict[str, Any]:
        done = subprocess.run(
            [node, str(TS_READER), str(modules), str(path)],
            capture_output=True,
            text=True,
            check=True,
            timeout=scaled(60.0),
        )
        return dict(json.loads(done.stdout))

    return read
