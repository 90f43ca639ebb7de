"""Plausibility of neighbours' poses, with exact times: arena, speed, sequence, senders.

Whatever the transport lets through, a pose that no robot in the room could have sent is
refused and counted: outside the arena, an impossible jump, a poisoned sequence number, a
second process claiming a robot id (an alarm). A restarted robot (new session) is accepted.
"""

from __future__ import annotations

import logging
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from drivers.zenoh_link.messages import PoseMessage, TelemetryMessage
from drivers.zenoh_link.neighbours import REFUSAL_LOG_PERIOD_S, Plausibility, PoseBook
from onboard.arena import Arena
from onboard.config import ArenaConfig

ROOM = Arena.box((-2.0, 2.0), (-2.0, 2.0), margin_m=1.0)


def pose(
    robot_id: str = "b1",
    seq: int = 0,
    north_m: float = 0.0,
    east_m: float = 0.0,
    session_id: str | None = "s1",
) -> PoseMessage:
    return PoseMessage(
        robot_id=robot_id,
        seq=seq,
        timestamp_s=0.0,
        wall_time_s=0.0,
        frame_id="ned",
        north_m=north_m,
        east_m=east_m,
        vn_mps=0.0,
        ve_mps=0.0,
        session_id=session_id,
    )


def book(**plausibility: float) -> PoseBook:
    return PoseBook(
        own_robot_id="me",
        frame_id="ned",
        max_pose_age_s=0.5,
        require_liveliness=False,
        plausibility=Plausibility(arena=ROOM, **plausibility),
    )


# -- the arena ------------------------------------------------------------------------------
def test_a_pose_outside_the_arena_plus_its_margin_is_refused() -> None:
    b = book()
    assert b.offer(pose(north_m=2.9), 0.0)  # past the wall, within the 1 m margin
    assert not b.offer(pose("b2", north_m=1e5, east_m=1e5), 0.0)  # the attack: 100 km away
    assert not b.offer(pose("b3", north_m=3.1), 0.0)
    assert b.refusals["outside_arena"] == 2
    assert [held.message.robot_id for held in b.visible(0.1)] == ["b1"]


def test_an_l_shaped_arena_refuses_the_missing_corner() -> None:
    arena = Arena(((0.0, 0.0), (4.0, 0.0), (4.0, 2.0), (2.0, 2.0), (2.0, 4.0), (0.0, 4.0)))
    assert arena.contains(1.0, 3.0)
    assert arena.contains(3.0, 1.0)
    assert not arena.contains(3.0, 3.0)
    assert not arena.contains(math.nan, 1.0)
    assert Arena(arena.vertices, margin_m=1.5).contains(3.0, 3.0)  # 1 m from both edges


@pytest.mark.parametrize(
    "polygon",
    [
        [[0, 0], [1, 1]],  # two vertices
        [[0, 0], [1, 1], [2, 2]],  # no area
        [[0, 0], [1, 0], [1, float("nan")]],
    ],
)
def test_a_degenerate_arena_is_refused_at_load(polygon: list[list[float]]) -> None:
    with pytest.raises(ValidationError):
        ArenaConfig.model_validate({"polygon": polygon})


@given(st.floats(-50, 50), st.floats(-50, 50))
@settings(max_examples=300, deadline=None)
def test_box_membership_is_the_box_grown_by_its_margin(north: float, east: float) -> None:
    inside_core = -2.0 <= north <= 2.0 and -2.0 <= east <= 2.0
    dn = max(0.0, abs(north) - 2.0)
    de = max(0.0, abs(east) - 2.0)
    if inside_core or math.hypot(dn, de) < 0.999:
        assert ROOM.contains(north, east)
    elif math.hypot(dn, de) > 1.001:
        assert not ROOM.contains(north, east)


# -- speed ----------------------------------------------------------------------------------
def test_a_jump_no_robot_could_make_is_refused_and_the_held_pose_kept() -> None:
    b = book(max_speed_mps=1.0, position_jitter_m=0.1, latency_allowance_s=0.1)
    assert b.offer(pose(seq=1), 0.0)
    # 0.1 s later: reachable 1.0 * (0.1 + 0.1) + 0.1 = 0.3 m.
    assert b.offer(pose(seq=2, north_m=0.29), 0.1)
    assert not b.offer(pose(seq=3, north_m=1.5), 0.2)
    assert b.refusals["implausible_speed"] == 1
    assert b.visible(0.25)[0].message.north_m == 0.29


def test_after_a_real_jump_the_robot_is_back_once_the_held_pose_is_stale() -> None:
    """A relocalised robot (EKF reset, mocap re-acquired) disappears for max_pose_age_s, then
    comes back at its new place: refusing it for good would be worse than the jump."""
    b = book(max_speed_mps=1.0, position_jitter_m=0.1, latency_allowance_s=0.1)
    assert b.offer(pose(seq=1), 0.0)
    assert not b.offer(pose(seq=2, north_m=1.5), 0.3)
    assert b.offer(pose(seq=3, north_m=1.5), 0.51)


# -- sequence numbers and senders ------------------------------------------------------------
def test_a_poisoned_sequence_number_from_another_sender_does_not_lock_out_the_robot() -> None:
    b = book()
    assert b.offer(pose(seq=10, session_id="honest"), 0.0)
    assert not b.offer(pose(seq=2**62, session_id="forger"), 0.05)
    assert b.offer(pose(seq=11, session_id="honest"), 0.1)  # the real robot goes on
    assert b.refusals["other_source"] == 1
    assert b.visible(0.15)[0].message.seq == 11


def test_a_restarted_robot_starts_its_sequence_afresh() -> None:
    b = book()
    assert b.offer(pose(seq=5000, session_id="before"), 0.0)
    # The old process is gone; the new one counts from 0 under a new session.
    assert not b.offer(pose(seq=0, session_id="after"), 0.2)  # the old pose is still live
    assert b.offer(pose(seq=1, session_id="after"), 0.6)  # ... and now stale: taken over
    assert b.offer(pose(seq=2, session_id="after"), 0.65)
    assert b.duplicate_ids(0.7) == frozenset()  # a restart is not two senders


def test_a_robot_whose_token_went_restarts_at_once() -> None:
    b = book()
    assert b.offer(pose(seq=5000, session_id="before"), 0.0)
    b.disappeared("b1")
    assert b.offer(pose(seq=0, session_id="after"), 0.1)


def test_two_senders_for_one_id_raise_the_duplicate_alarm_and_the_first_keeps_it() -> None:
    b = book()
    t = 0.0
    while t < 2.0:  # both send at 20 Hz
        assert b.offer(pose(seq=int(t * 100), north_m=0.0, session_id="first"), t)
        b.offer(pose(seq=int(t * 100), north_m=1.0, session_id="second"), t + 0.01)
        t += 0.05
    assert b.duplicate_ids(t) == frozenset({"b1"})
    assert b.refusals["duplicate_source"] > 0
    assert {held.message.session_id for held in b.visible(t)} == {"first"}
    assert b.duplicate_ids(t + 1.5) == frozenset()  # the alarm clears once the second stops


def test_refusals_are_logged_once_then_summed_at_a_bounded_rate(
    caplog: pytest.LogCaptureFixture,
) -> None:
    b = book()
    with caplog.at_level(logging.WARNING, logger="drivers.zenoh_link.neighbours"):
        for k in range(10_000):  # a flood: 1000 per second for 10 s
            b.offer(pose(f"x{k % 50}", north_m=1e5), k * 0.001)
        b.offer(pose("y", north_m=1e5), REFUSAL_LOG_PERIOD_S + 0.5)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert "outside the arena" in lines[0]
    assert lines[1].startswith("10000 neighbour poses refused (outside_arena)")
    assert b.refusal_counts() == {"outside_arena": 10_001}


# -- on the wire ------------------------------------------------------------------------------
def test_refusal_counters_travel_in_the_telemetry() -> None:
    message = TelemetryMessage(
        robot_id="b1",
        seq=0,
        timestamp_s=0.0,
        wall_time_s=0.0,
        neighbour_ids=(),
        flags=(),
        loop_rate_hz=20.0,
        deadline_overruns=0,
        autopilot_link_state="ok",
        pose_refusals={"outside_arena": 3, "duplicate_source": 1},
    )
    decoded = TelemetryMessage.decode(message.encode(), "swarm/lab/b1/telemetry")
    assert decoded.pose_refusals == {"duplicate_source": 1, "outside_arena": 3}
    schema = TelemetryMessage.json_schema()["properties"]["pose_refusals"]
    assert schema["anyOf"][0]["type"] == "object"


@pytest.mark.parametrize(
    "bad",
    [
        {"x": -1},
        {"x": 1.5},
        {"x": True},
        {"not an id!": 1},
        [1, 2],
        {f"r{i}": 1 for i in range(33)},
    ],
)
def test_bad_refusal_counters_are_a_wire_error(bad: object) -> None:
    from drivers.zenoh_link.errors import WireError

    document = TelemetryMessage(
        robot_id="b1",
        seq=0,
        timestamp_s=0.0,
        wall_time_s=0.0,
        neighbour_ids=(),
        flags=(),
        loop_rate_hz=20.0,
        deadline_overruns=0,
        autopilot_link_state="ok",
    ).to_json_dict()
    document["pose_refusals"] = bad
    with pytest.raises(WireError):
        TelemetryMessage.from_json_dict(document)


def test_the_session_id_travels_and_an_old_pose_without_one_still_decodes() -> None:
    message = pose(session_id="a1b2c3d4e5f60708")
    assert PoseMessage.decode(message.encode()).session_id == "a1b2c3d4e5f60708"
    document = message.to_json_dict()
    del document["session_id"]
    assert PoseMessage.from_json_dict(document).session_id is None
