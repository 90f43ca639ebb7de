"""Property-based fuzzing (hypothesis) of reading black-box and ground-station MCAP files.

Whatever a file holds (cut at any byte, bytes flipped anywhere, records with arbitrary
payloads), ``read_log`` returns what it could read and a LogReadError naming the problem,
never raises; re-execution (onboard.reexecute) of arbitrary tick records raises only its
own ReexecutionError, and never returns a non-finite deviation.
"""

from __future__ import annotations

import io
import json
import math
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.mcap_log.errors import LogReadError, NotMcapError, TruncatedLogError
from drivers.mcap_log.reader import MCAP_MAGIC, read_log
from drivers.mcap_log.writer import ChannelSchema, McapLogWriter
from onboard.blackbox import core_params_to_json
from onboard.core import CoreParams
from onboard.reexecute import ReexecutionError, reexecute

SCHEMA = ChannelSchema("swarm_seek.BlackBoxTick", b'{"type": "object"}')


def black_box(payloads: list[bytes], *, clean: bool = True) -> bytes:
    stream = io.BytesIO()
    writer = McapLogWriter(stream, flush_period_s=None, compression="none")
    writer.open()
    for i, payload in enumerate(payloads):
        writer.write("r1", "tick", SCHEMA, payload, log_time_ns=i, publish_time_ns=i)
        if i % 3 == 2:
            writer.flush()  # several chunks, so a cut can fall between or inside them
    if clean:
        writer.close()
    else:
        writer.flush()
    return stream.getvalue()


CLEAN = black_box([json.dumps({"seq": i}).encode() for i in range(12)])
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FUZZ
@given(cut=st.integers(min_value=0, max_value=len(CLEAN) - 1))
def test_a_file_cut_at_any_byte_is_truncated_or_not_mcap_never_a_crash(cut: int) -> None:
    log = read_log(io.BytesIO(CLEAN[:cut]))
    if cut < len(MCAP_MAGIC):
        assert isinstance(log.problem, NotMcapError)
    else:
        # A cut inside the summary leaves every message readable; anywhere else, a prefix.
        assert log.problem is None or isinstance(log.problem, LogReadError)
    assert [m.json()["seq"] for m in log.messages] == list(range(len(log.messages)))


@FUZZ
@given(cut=st.integers(min_value=len(MCAP_MAGIC), max_value=len(CLEAN) - 1))
def test_a_killed_writers_file_cut_anywhere_is_truncated(cut: int) -> None:
    data = black_box([json.dumps({"seq": i}).encode() for i in range(12)], clean=False)
    if cut >= len(data):
        return
    log = read_log(io.BytesIO(data[:cut]))
    assert isinstance(log.problem, TruncatedLogError), log.problem


@FUZZ
@given(
    flips=st.lists(
        st.tuples(
            st.integers(min_value=0, max_value=len(CLEAN) - 1),
            st.integers(min_value=1, max_value=255),
        ),
        min_size=1,
        max_size=8,
    )
)
def test_bytes_flipped_anywhere_give_a_named_problem_or_intact_data(
    flips: list[tuple[int, int]],
) -> None:
    data = bytearray(CLEAN)
    for offset, mask in flips:
        data[offset] ^= mask
    log = read_log(io.BytesIO(bytes(data)))  # must not raise
    assert log.problem is None or isinstance(log.problem, LogReadError)
    for message in log.messages:
        assert isinstance(message.data, bytes)


@FUZZ
@given(payloads=st.lists(st.binary(max_size=300), min_size=1, max_size=10))
def test_arbitrary_record_payloads_come_back_byte_for_byte(payloads: list[bytes]) -> None:
    log = read_log(io.BytesIO(black_box(payloads)))
    assert log.problem is None
    assert [m.data for m in log.messages] == payloads


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.text(max_size=8)
    | st.floats(allow_nan=True, allow_infinity=True),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=10,
)
CONFIG: dict[str, Any] = {
    "version": 1,
    "robot_id": "r1",
    "initial_heading": [1.0, 0.0],
    "core_params": core_params_to_json(CoreParams()),  # every key: an older record's gap fails
}
TICK: dict[str, Any] = {
    "t_s": 0.0,
    "dt_s": 0.05,
    "reading": {"lux": 1.0, "status": "ok", "timestamp_s": 0.0},
    "neighbours": [],
    "core": {"setpoint": [0.0, 0.0]},
}


@pytest.mark.slow
@FUZZ
@given(field=st.sampled_from(["t_s", "dt_s", "reading", "neighbours", "core"]), value=json_values)
def test_reexecution_of_a_mutated_tick_raises_only_its_own_error(field: str, value: Any) -> None:
    tick = {**TICK, field: value}
    try:
        result = reexecute("r1", CONFIG, [tick])
    except ReexecutionError:
        return
    assert math.isfinite(result.max_setpoint_deviation_mps)


@FUZZ
@given(bad=st.sampled_from([math.nan, math.inf, -math.inf]), axis=st.integers(0, 1))
def test_a_non_finite_logged_setpoint_is_refused_not_compared_as_exact(
    bad: float, axis: int
) -> None:
    setpoint = [0.0, 0.0]
    setpoint[axis] = bad
    tick = {**TICK, "core": {"setpoint": setpoint}}
    with pytest.raises(ReexecutionError, match="non-finite"):
        reexecute("r1", CONFIG, [tick])
