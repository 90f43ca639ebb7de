"""What an agent reports about the poses it refused and about its own black box.

The recorder (onboard/wiring.py) puts the neighbour source's refusal counters in every
telemetry message, raises an error event when two senders claim a robot id, and, when the
black box stops (disk full), says so once as an event and as a telemetry flag from then on,
without ever raising into the control loop.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from tick_records import plain_tick

from drivers.mcap_log.errors import McapLogError
from onboard.interfaces import LightReading
from onboard.wiring import BLACKBOX_FLAG, DUPLICATE_FLAG, AgentRecorder


class FakeMonitoring:
    def __init__(self) -> None:
        self.telemetry_sent: list[dict[str, Any]] = []
        self.events_sent: list[tuple[str, str]] = []

    def telemetry(self, *, timestamp_s: float, **fields: Any) -> Any:
        self.telemetry_sent.append(fields)
        return Message()

    def event(self, *, timestamp_s: float, severity: str, code: str, text: str) -> Any:
        self.events_sent.append((severity, code))
        return Message()


class Message:
    wall_time_s = 0.0


class FakeBlackBox:
    def __init__(self) -> None:
        self.full = False
        self.written = 0

    def write(self, *args: Any, **kwargs: Any) -> None:
        if self.full:
            raise McapLogError("No space left on device")
        self.written += 1

    def write_message(self, *args: Any, **kwargs: Any) -> None:
        self.write()


class FakeNeighbours:
    def __init__(self) -> None:
        self.duplicates: frozenset[str] = frozenset()
        self.refusals: dict[str, int] = {}

    def refusal_counts(self) -> dict[str, int]:
        return dict(self.refusals)

    def duplicate_ids(self, now_s: float) -> frozenset[str]:
        return self.duplicates


def recorder() -> tuple[AgentRecorder, FakeMonitoring, FakeBlackBox, FakeNeighbours]:
    monitoring, blackbox, neighbours = FakeMonitoring(), FakeBlackBox(), FakeNeighbours()
    rec = AgentRecorder(
        "r1",
        poses=None,
        monitoring=monitoring,  # type: ignore[arg-type]
        blackbox=blackbox,
        telemetry_hz=1000.0,
    )  # type: ignore[arg-type]
    rec.neighbour_health = neighbours
    return rec, monitoring, blackbox, neighbours


def test_refusals_travel_in_telemetry_and_a_duplicate_id_is_an_event_once() -> None:
    rec, monitoring, _, neighbours = recorder()
    rec.tick(plain_tick(0.0))
    assert monitoring.telemetry_sent[-1]["pose_refusals"] == {}
    neighbours.refusals = {"outside_arena": 7}
    neighbours.duplicates = frozenset({"r3"})
    for k in range(1, 4):
        rec.tick(plain_tick(k * 0.01))
    assert monitoring.telemetry_sent[-1]["pose_refusals"] == {"outside_arena": 7}
    assert DUPLICATE_FLAG in monitoring.telemetry_sent[-1]["flags"]
    assert monitoring.events_sent == [("error", DUPLICATE_FLAG)]  # once, not every tick
    neighbours.duplicates = frozenset()
    rec.tick(plain_tick(0.1))
    assert DUPLICATE_FLAG not in monitoring.telemetry_sent[-1]["flags"]


def test_a_full_disk_is_an_event_and_a_flag_and_never_stops_the_loop() -> None:
    rec, monitoring, blackbox, _ = recorder()
    rec.tick(plain_tick(0.0))
    assert BLACKBOX_FLAG not in monitoring.telemetry_sent[-1]["flags"]
    blackbox.full = True
    for k in range(1, 50):
        rec.tick(plain_tick(k * 0.01))  # raises nothing
    assert monitoring.events_sent == [("error", BLACKBOX_FLAG)]
    assert BLACKBOX_FLAG in monitoring.telemetry_sent[-1]["flags"]
    assert rec.blackbox_lost is not None
    assert "No space left on device" in rec.blackbox_lost
    assert rec.failures["black box"] == 49


def test_z_filtered_is_null_until_the_filter_has_an_estimate() -> None:
    from onboard.blackbox import tick_record
    from onboard.core import ActivePerception, CoreParams, FilterParams

    core = ActivePerception(1, CoreParams(filter=FilterParams()), np.array([1.0, 0.0]))
    offsets, valid = np.array([[[1.0, 0.0]]]), np.array([[True]])
    rec, monitoring, _, _ = recorder()
    z_filtered, z_estimate = [], []
    for k, reading in enumerate((np.nan, np.nan, 0.5, 0.5)):  # no sample yet, then z = 0.5
        light = LightReading(reading, "error" if np.isnan(reading) else "ok", k * 0.05)
        record = dataclasses.replace(
            plain_tick(k * 0.05),
            reading=light,
            output=core.step(np.array([reading]), offsets, valid, 0.05),
        )
        rec.tick(record)
        z_filtered.append(monitoring.telemetry_sent[-1]["z_filtered"])
        z_estimate.append(tick_record("r1", record)["core"]["z_estimate"])
    assert z_filtered[:2] == [None, None]  # not 0.0: there is no estimate to report
    assert z_estimate[:2] == [None, None]
    assert z_filtered[2:] == z_estimate[2:]
    assert all(z == pytest.approx(0.5) for z in z_filtered[2:])
