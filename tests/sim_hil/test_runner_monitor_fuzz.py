"""Property-based fuzzing (hypothesis) of ``swarm sitl``'s live monitor (LiveSwarm._fold_pose).

Whatever sample arrives on the pose key (any key, any payload, a key or payload object that
misbehaves), folding it never raises, never touches another robot's row, and never puts a
non-finite position or speed into the monitor.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sim_hil.sitl.runner import LiveSwarm

ROBOTS = ["r1", "r2"]
VALID = {
    "schema_version": 1,
    "robot_id": "r1",
    "seq": 3,
    "timestamp_s": 1.0,
    "wall_time_s": 2.0,
    "frame_id": "swarm",
    "north_m": 1.0,
    "east_m": -2.0,
    "vn_mps": 0.1,
    "ve_mps": 0.0,
}
FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@dataclass
class Sample:
    key_expr: Any
    payload: Any


def folded(sample: object) -> LiveSwarm:
    live = LiveSwarm(ROBOTS)
    live._fold_pose(sample)
    positions, speeds = live.positions, live.speeds
    for row in range(len(ROBOTS)):
        # A row is either untouched (NaN, never heard) or a finite pose.
        assert np.isnan(positions[row]).all() or np.isfinite(positions[row]).all()
        assert math.isfinite(speeds[row])
    return live


@FUZZ
@given(key=st.text(max_size=40), payload=st.binary(max_size=300))
def test_arbitrary_keys_and_bytes_never_raise(key: str, payload: bytes) -> None:
    folded(Sample(key, payload))


@FUZZ
@given(
    field=st.sampled_from(sorted(VALID)),
    value=st.none()
    | st.booleans()
    | st.integers()
    | st.text(max_size=5)
    | st.floats(allow_nan=True, allow_infinity=True),
)
def test_a_valid_pose_with_one_field_mutated_is_folded_or_skipped(field: str, value: Any) -> None:
    document = {**VALID, field: value}
    payload = json.dumps(document).encode()  # NaN and Infinity spelt the JSON-ish way too
    live = folded(Sample("swarm/sitl/r1/pose", payload))
    assert np.isnan(live.positions[1]).all()  # r2's row never touched by r1's sample


@FUZZ
@given(robot=st.text(max_size=8))
def test_a_pose_for_a_robot_not_in_the_run_is_skipped(robot: str) -> None:
    live = folded(Sample(f"swarm/sitl/{robot}/pose", json.dumps(VALID).encode()))
    if robot not in ROBOTS:
        assert np.isnan(live.positions).all()


class Broken:
    def __str__(self) -> str:
        raise RuntimeError("a key that cannot be printed")

    def __bytes__(self) -> bytes:
        raise RuntimeError("a payload that cannot be read")


@given(
    st.sampled_from(
        [
            Sample(Broken(), b"{}"),
            Sample("swarm/sitl/r1/pose", Broken()),
            object(),
            Sample(None, None),
        ]
    )
)
def test_a_sample_that_misbehaves_is_skipped(sample: object) -> None:
    folded(sample)


def test_nobody_else_moves_a_robot_in_the_runners_view() -> None:
    # The run's stop-at-goal reads this view: an insider's second "r1" (another session,
    # after the real one) and a pose outside the room are skipped, as the agents refuse
    # them, so neither can end the run early nor keep it from its goal (a forged pose
    # 100 km away once kept a successful mission flying to its full duration).
    from onboard.arena import Arena

    live = LiveSwarm(ROBOTS, Arena(((-2.0, -2.0), (2.0, -2.0), (2.0, 2.0), (-2.0, 2.0)), 0.5))
    key = "swarm/sitl/r1/pose"

    def fold(**fields: Any) -> None:
        live._fold_pose(Sample(key, json.dumps(VALID | fields).encode()))

    fold(session_id="real", north_m=1.0, east_m=1.0)
    fold(session_id="insider", north_m=-1.9, east_m=-1.9, seq=99)
    fold(session_id="real", north_m=1e5, east_m=1e5, seq=4)
    assert live.positions[0].tolist() == [1.0, 1.0]
    assert live.skipped == 2
    fold(session_id="real", north_m=1.2, east_m=1.1, seq=5)
    assert live.positions[0].tolist() == [1.2, 1.1]
