"""`swarm replay --reexecute`: a black box re-executes exactly; a doctored one is caught."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from waiting import scaled

from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from onboard.agent import Agent, AutopilotStatus, TickRecord
from onboard.blackbox import CONFIG_SCHEMA, TICK_SCHEMA, config_record, schema_bytes, tick_record
from onboard.core import CoreParams, FilterParams
from onboard.interfaces import LightReading, NeighbourOffset, Pose2D

PARAMS = CoreParams(
    k1=2.0,
    filter=FilterParams(),
    formation_gain=0.3,
    measurement="inverse_intensity",
    max_speed_mps=0.3,
    speed_limit_profile="tanh",
)


class Parts:
    """Just enough of a robot to make an agent tick: a lamp that drifts, two neighbours."""

    def __init__(self) -> None:
        self.k = 0
        self.records: list[TickRecord] = []

    def read(self) -> LightReading:
        self.k += 1
        lux = 50.0 + 5.0 * np.sin(0.3 * self.k) if self.k % 5 else float("nan")
        return LightReading(lux, "ok" if self.k % 5 else "error", 0.05 * (self.k // 2))

    def close(self) -> None: ...

    def latest_pose(self) -> Pose2D:
        return Pose2D(0.0, 0.0, 0.0, 0.0, 0.0)

    def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
        return [
            NeighbourOffset("b", 1.0 + 0.01 * self.k, 0.2, 0.0),
            NeighbourOffset("c", -0.8, 0.5 - 0.01 * self.k, 0.0),
        ]

    def status(self) -> AutopilotStatus:
        return AutopilotStatus("connected", 0.1, "GUIDED", True, True)

    def take_control(self) -> None: ...
    def release_control(self) -> None: ...
    def send_velocity(self, vn: float, ve: float) -> None: ...
    def hold(self) -> None: ...
    def monotonic(self) -> float:
        return 0.0

    def sleep_until(self, deadline_s: float) -> None: ...
    def pose(self, pose: Pose2D, now_s: float) -> None: ...
    def event(self, severity: str, code: str, text: str, now_s: float) -> None: ...

    def tick(self, record: TickRecord) -> None:
        self.records.append(record)


def write_blackbox(path: Path, *, doctor: bool = False) -> None:
    parts = Parts()
    agent = Agent(
        robot_id="a",
        params=PARAMS,
        initial_heading=(1.0, 0.0),
        control_hz=20.0,
        light=parts,
        own_pose=parts,
        neighbours=parts,
        autopilot=parts,
        clock=parts,
        outputs=parts,
    )
    for k in range(200):
        agent.tick(0.05 * k + 0.003 * (k % 4))
    ticks = [tick_record("a", r) for r in parts.records]
    if doctor:
        ticks[120]["core"]["setpoint"][0] += 1e-9  # not what the core computed
    with path.open("wb") as stream, McapLogWriter(stream, flush_period_s=None) as writer:
        config = config_record("a", PARAMS, (1.0, 0.0), 20.0)
        writer.write(
            "a",
            "config",
            ChannelSchema("swarm_seek.BlackBoxConfig", schema_bytes(CONFIG_SCHEMA)),
            json.dumps(config).encode(),
            log_time_ns=1,
            publish_time_ns=1,
        )
        schema = ChannelSchema("swarm_seek.BlackBoxTick", schema_bytes(TICK_SCHEMA))
        for k, tick in enumerate(ticks):
            writer.write(
                "a",
                "tick",
                schema,
                json.dumps(tick).encode(),
                log_time_ns=2 + k,
                publish_time_ns=2 + k,
            )


def replay(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "onboard.cli", "replay", *args],
        capture_output=True,
        text=True,
        timeout=scaled(120.0),
        check=False,
    )


@pytest.mark.slow
def test_reexecution_is_exact_and_a_doctored_log_is_caught(tmp_path: Path) -> None:
    good, bad = tmp_path / "good.mcap", tmp_path / "bad.mcap"
    write_blackbox(good)
    write_blackbox(bad, doctor=True)
    ok = replay(str(good), "--reexecute")
    assert ok.returncode == 0, ok.stderr
    assert "re-execution a: 200 ticks, largest setpoint deviation 0 m/s" in ok.stdout
    assert "(exact)" in ok.stdout
    caught = replay(str(bad), "--reexecute")
    assert caught.returncode == 3
    assert "largest setpoint deviation 1e-09 m/s" in caught.stdout


@pytest.mark.slow
def test_reexecute_without_black_box_says_so(tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    with empty.open("wb") as stream, McapLogWriter(stream, flush_period_s=None) as writer:
        writer.write(
            "a", "other", ChannelSchema("x", b"{}"), b"{}", log_time_ns=1, publish_time_ns=1
        )
    result = replay(str(empty), "--reexecute")
    assert result.returncode != 0
