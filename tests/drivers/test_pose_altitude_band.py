"""A pose's altitude band: on the wire, optional and nullable, carried to the safety filter.

A robot says in every pose the band of heights it occupies, so that the others keep no
separation from a robot that passes over or under them. Poses from senders that predate the
field still decode: their band is unknown, and unknown keeps the separation.
"""

from __future__ import annotations

import json

import jsonschema
import pytest

from drivers.zenoh_link.errors import FieldError
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.neighbours import PoseBook
from onboard.interfaces import NeighbourOffset, Pose2D

BAND = (0.8, 2.5)


def pose(**overrides: object) -> PoseMessage:
    values: dict[str, object] = {
        "robot_id": "b1",
        "seq": 3,
        "timestamp_s": 1.0,
        "wall_time_s": 1.8e9,
        "frame_id": "ned",
        "north_m": 1.0,
        "east_m": -0.5,
        "vn_mps": 0.1,
        "ve_mps": 0.0,
    }
    values.update(overrides)
    return PoseMessage(**values)  # type: ignore[arg-type]


def test_the_band_round_trips_through_the_wire() -> None:
    sent = pose(altitude_band_m=BAND)
    document = json.loads(sent.encode())
    assert document["altitude_band_m"] == [0.8, 2.5]
    received = PoseMessage.decode(sent.encode(), "swarm/lab/b1/pose")
    assert received == sent
    assert received.altitude_band_m == BAND
    jsonschema.validate(document, PoseMessage.json_schema())


def test_a_pose_from_before_the_field_decodes_with_the_band_unknown() -> None:
    old = json.loads(pose().encode())
    del old["altitude_band_m"]  # what an agent of the previous release sends
    received = PoseMessage.decode(json.dumps(old))
    assert received.altitude_band_m is None
    jsonschema.validate(old, PoseMessage.json_schema())  # and the recording schema accepts it
    assert "altitude_band_m" not in PoseMessage.json_schema()["required"]


def test_a_null_band_is_unknown() -> None:
    assert json.loads(pose().encode())["altitude_band_m"] is None
    assert PoseMessage.decode(pose().encode()).altitude_band_m is None


@pytest.mark.parametrize("band", [[2.5, 0.8], [1.0], [0.0, "high"], [0.0, 1e9], "low-high"])
def test_a_bad_band_is_refused_naming_the_field(band: object) -> None:
    document = json.loads(pose().encode()) | {"altitude_band_m": band}
    with pytest.raises(FieldError) as caught:
        PoseMessage.decode(json.dumps(document))
    assert caught.value.field == "altitude_band_m"


def test_the_published_pose_carries_the_band_of_the_pose_it_is_made_from() -> None:
    own = Pose2D(1.0, -0.5, 0.1, 0.0, 1.0, altitude_band_m=BAND)
    message = PoseMessage.from_pose2d(own, robot_id="b1", seq=0, wall_time_s=1.8e9, frame_id="ned")
    assert message.altitude_band_m == BAND
    assert message.to_pose2d() == own
    plain = PoseMessage.from_pose2d(
        Pose2D(1.0, -0.5, 0.1, 0.0, 1.0), robot_id="b1", seq=0, wall_time_s=1.8e9, frame_id="ned"
    )
    assert plain.altitude_band_m is None


def test_a_neighbours_band_reaches_its_offset() -> None:
    book = PoseBook(own_robot_id="me", frame_id="ned", max_pose_age_s=1.0, require_liveliness=False)
    book.offer(pose(robot_id="b1", altitude_band_m=BAND), 0.0)
    book.offer(pose(robot_id="g1"), 0.0)
    b1, g1 = book.offsets_from(Pose2D(0.0, 0.0, 0.0, 0.0, 0.0), now_s=0.1)
    assert b1.altitude_band_m == BAND
    assert g1.altitude_band_m is None  # unknown: the safety filter keeps it apart
    assert NeighbourOffset("x", 0.0, 0.0, 0.0).altitude_band_m is None
