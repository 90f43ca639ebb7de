"""The ingest thread: every message decoded and recorded, failures counted, never fatal."""

from __future__ import annotations

from typing import Any

from waiting import wait_for

from drivers.mcap_log.errors import LogWriteError
from drivers.zenoh_link.keys import liveliness_key, telemetry_key
from drivers.zenoh_link.messages import TelemetryMessage, WireMessage
from groundstation.ingest import SwarmIngest
from groundstation.listener import SwarmListener
from groundstation.swarm_state import SwarmState


def payload(seq: int, robot_id: str = "b1") -> bytes:
    return TelemetryMessage(
        robot_id=robot_id, seq=seq, timestamp_s=seq, wall_time_s=1.8e9, loop_rate_hz=50.0
    ).encode()


class ListRecorder:
    """Keeps what it is given; fails on the seqs it is told to, the way it is told to."""

    def __init__(self, fail_on: dict[int, Exception] | None = None) -> None:
        self.recorded: list[tuple[int, int]] = []
        self.fail_on = fail_on or {}

    def record(self, message: WireMessage, payload: bytes, log_time_ns: int) -> None:
        if message.seq in self.fail_on:
            raise self.fail_on[message.seq]
        self.recorded.append((message.seq, log_time_ns))


def test_messages_are_recorded_in_arrival_order_with_the_receipt_time() -> None:
    recorder = ListRecorder()
    clock = iter(range(1000))
    ingest = SwarmIngest(
        SwarmState(), recorder, monotonic=lambda: 5.0, wall_time_ns=lambda: next(clock)
    )
    with ingest:
        for seq in range(100):
            ingest.submit_sample(telemetry_key("s", "b1"), payload(seq))
    assert recorder.recorded == [(seq, seq) for seq in range(100)]
    assert ingest.counters.received == ingest.counters.recorded == 100


def test_a_failing_recorder_is_counted_and_the_ingest_goes_on() -> None:
    recorder = ListRecorder({3: LogWriteError("disk full"), 5: RuntimeError("a bug")})
    ingest = SwarmIngest(SwarmState(), recorder)
    with ingest:
        for seq in range(10):
            ingest.submit_sample(telemetry_key("s", "b1"), payload(seq))
    assert [seq for seq, _ in recorder.recorded] == [0, 1, 2, 4, 6, 7, 8, 9]
    assert ingest.counters.record_failures == 1
    assert ingest.counters.last_record_failure == "LogWriteError: disk full"
    assert ingest.counters.bad_by_kind["IngestError"] == 1
    # The state saw every valid message, recorded or not.
    assert ingest.state.snapshot(0.0)[0].messages_received == 10


def test_bad_keys_and_payloads_are_counted_with_their_reason() -> None:
    ingest = SwarmIngest(SwarmState(), ListRecorder())
    with ingest:
        ingest.submit_sample("swarm/s/b1/telemetry", b"\xff\xfe")
        ingest.submit_sample("swarm/s/b1/nonsense", payload(0))
        ingest.submit_sample(telemetry_key("s", "b2"), payload(0, robot_id="b1"))
        ingest.submit_liveliness("swarm/s/elsewhere/b1", alive=True)
    assert ingest.counters.bad == 4
    assert set(ingest.counters.bad_by_kind) == {
        "MalformedMessageError",
        "KeyExprError",
        "IdentityMismatchError",
    }
    assert any("b2" in text for text in ingest.counters.last_bad)


def test_robots_already_alive_when_the_station_starts_are_seen(
    peer_pair: tuple[Any, Any],
) -> None:
    gcs_session, robot_session = peer_pair
    token = robot_session.liveliness().declare_token(liveliness_key("test", "early"))
    try:
        state = SwarmState()
        ingest = SwarmIngest(state, None)
        with ingest, SwarmListener(gcs_session, "test", ingest):
            wait_for(
                lambda: [s for s in state.snapshot(0.0) if s.alive], 10.0, "the early robot's token"
            )
    finally:
        token.undeclare()
    assert [s.robot_id for s in state.snapshot(0.0)] == ["early"]
