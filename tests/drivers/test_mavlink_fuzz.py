"""Property-based fuzzing (hypothesis) of the MAVLink driver's input: whatever arrives on the
link, nothing raises out of the fold into the vehicle state, and nothing non-finite reaches
what the agent reads.

Everything goes through ``link_io.fold_datagram``, the very function the driver's I/O thread
calls on each read, with pymavlink's MAVLink 2 parser (robust mode) as the driver builds it.
The state is already locked onto vehicle 1 (its heartbeat folded first), so forged and
mutated frames from system 1 reach the telemetry decoders rather than being refused as
another system's.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.mavlink import wire
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.link_io import fold_datagram
from drivers.mavlink.profiles import PROFILES
from drivers.mavlink.vehicle_state import VehicleState

LOG = logging.getLogger("test.mavlink.fuzz")
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

any_float = st.floats(width=32, allow_nan=True, allow_infinity=True)
u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
i16 = st.integers(-0x8000, 0x7FFF)
u32 = st.integers(0, 0xFFFFFFFF)
i32 = st.integers(-0x80000000, 0x7FFFFFFF)


def _locked_state() -> tuple[VehicleState, wire.Codec, CommandTracker]:
    commands = CommandTracker(lambda: 0.0)
    state = VehicleState(
        PROFILES["ardupilot_rover"],
        commands,
        LOG,
        connection="fuzz",
        target_system=None,
        target_component=1,
        loss_heartbeats=3,
    )
    receiver, _sink = wire.new_codec(255, 191)
    vehicle, _sink = wire.new_codec(1, 1)
    heartbeat = bytes(vehicle.heartbeat_encode(10, 3, 0x81, 15, 4).pack(vehicle))
    assert fold_datagram(receiver.parse_buffer, state, heartbeat, 1.0, LOG)
    return state, receiver, commands


def _assert_only_finite(state: VehicleState, commands: CommandTracker) -> None:
    snapshot = state.telemetry
    for field in dataclasses.fields(snapshot):
        value = getattr(snapshot, field.name)
        if value is None:
            continue
        for name, number in dataclasses.asdict(value).items():
            if isinstance(number, float):
                assert math.isfinite(number), f"{field.name}.{name} is {number}"
    for name, (value, _received_s) in commands._parameters.items():
        assert math.isfinite(value), f"parameter {name} is {value}"


def _fold(state: VehicleState, receiver: wire.Codec, data: bytes) -> None:
    fold_datagram(receiver.parse_buffer, state, data, 2.0, LOG)


def _message(draw: st.DrawFn, codec: wire.Codec) -> object:
    """One message of a type the driver folds, every field drawn over its whole range."""
    floats = [draw(any_float) for _ in range(6)]
    builders = {
        "LOCAL_POSITION_NED": lambda: codec.local_position_ned_encode(draw(u32), *floats),
        "ATTITUDE": lambda: codec.attitude_encode(draw(u32), *floats),
        "GLOBAL_POSITION_INT": lambda: codec.global_position_int_encode(
            draw(u32),
            draw(i32),
            draw(i32),
            draw(i32),
            draw(i32),
            draw(i16),
            draw(i16),
            draw(i16),
            draw(u16),
        ),
        "SYS_STATUS": lambda: codec.sys_status_encode(
            draw(u32),
            draw(u32),
            draw(u32),
            draw(u16),
            draw(u16),
            draw(i16),
            draw(st.integers(-128, 127)),
            draw(u16),
            draw(u16),
            draw(u16),
            draw(u16),
            draw(u16),
            draw(u16),
        ),
        "HEARTBEAT": lambda: codec.heartbeat_encode(
            draw(u8), draw(u8), draw(u8), draw(u32), draw(u8)
        ),
        "PARAM_VALUE": lambda: codec.param_value_encode(
            draw(st.text(st.characters(codec="ascii"), max_size=16)).encode(),
            floats[0],
            draw(u8),
            draw(u16),
            draw(u16),
        ),
        "COMMAND_ACK": lambda: codec.command_ack_encode(draw(u16), draw(u8)),
        "STATUSTEXT": lambda: codec.statustext_encode(draw(u8), draw(st.binary(max_size=50))),
    }
    return builders[draw(st.sampled_from(sorted(builders)))]()


@st.composite
def mavlink_frames(draw: st.DrawFn) -> tuple[bytes, bool]:
    """Valid frames from vehicle 1, then perhaps mutated; and whether they were mutated."""
    codec, _sink = wire.new_codec(1, draw(st.sampled_from([1, 1, 1, 100])))
    frames = b"".join(
        bytes(_message(draw, codec).pack(codec)) for _ in range(draw(st.integers(1, 4)))
    )
    mutation = draw(st.sampled_from(["none", "flip", "truncate", "splice"]))
    if mutation == "flip":
        data = bytearray(frames)
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] ^= draw(st.integers(1, 255))
        frames = bytes(data)
    elif mutation == "truncate":
        frames = frames[: draw(st.integers(0, len(frames) - 1))]
    elif mutation == "splice":
        cut = draw(st.integers(0, len(frames)))
        frames = frames[:cut] + draw(st.binary(max_size=64)) + frames[cut:]
    return frames, mutation != "none"


@FUZZ
@given(st.binary(max_size=1024))
def test_arbitrary_bytes_never_raise_and_leave_the_state_finite(data: bytes) -> None:
    state, receiver, commands = _locked_state()
    _fold(state, receiver, data)
    _assert_only_finite(state, commands)


@pytest.mark.slow
@FUZZ
@given(mavlink_frames())
def test_mutated_mavlink_never_raises_and_never_reaches_the_state_non_finite(
    case: tuple[bytes, bool],
) -> None:
    frames, _mutated = case
    state, receiver, commands = _locked_state()
    _fold(state, receiver, frames)
    _assert_only_finite(state, commands)


@settings(max_examples=60, deadline=None)
@given(
    st.sampled_from(["LOCAL_POSITION_NED", "ATTITUDE", "PARAM_VALUE"]),
    st.sampled_from([math.nan, math.inf, -math.inf]),
    st.integers(0, 5),
)
def test_a_non_finite_field_refuses_the_message_and_counts_it(
    kind: str,
    bad: float,
    field_index: int,
) -> None:
    state, receiver, commands = _locked_state()
    codec, _sink = wire.new_codec(1, 1)
    values = [1.0] * 6
    values[field_index] = bad
    if kind == "LOCAL_POSITION_NED":
        message = codec.local_position_ned_encode(10, *values)
    elif kind == "ATTITUDE":
        message = codec.attitude_encode(10, *values)
    else:
        message = codec.param_value_encode(b"LOIT_MAX_VELX", bad, 9, 1, 0)
    _fold(state, receiver, bytes(message.pack(codec)))
    assert state.counts["telemetry"] == 1
    assert state.telemetry.local_position is None
    assert state.telemetry.attitude is None
    assert commands._parameters == {}
