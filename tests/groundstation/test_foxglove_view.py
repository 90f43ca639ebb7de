"""The Foxglove view: what it records in MCAP and what it serves live decodes as Foxglove's
well-known schemas, with the swarm where it is (x = east, y = north), its events and fixes.

Messages are decoded with the schema each channel carries (a protobuf FileDescriptorSet), as
the Foxglove app does, never with the SDK's own classes: what is checked is what a viewer
would read. The live test speaks the Foxglove WebSocket protocol itself, on loopback.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from waiting import scaled, wait_for

from drivers.mavlink.geodesy import GeodeticOrigin, local_ne_to_geodetic
from drivers.zenoh_link.messages import EventMessage
from groundstation.alarms import Alarm, AlarmKind
from groundstation.foxglove_view import (
    LAYOUT_PATH,
    LOG_TOPIC,
    SCENE_TOPIC,
    TRANSFORMS_TOPIC,
    Z_TOPIC,
    FoxgloveView,
    foxglove_sinks,
    to_enu,
    yaw_enu_rad,
)
from groundstation.rerun_view import SwarmFrame
from onboard.arena import Arena

ORIGIN = GeodeticOrigin(52.0, 4.0)
FENCE = Arena.box((-5.0, 5.0), (-5.0, 5.0))
SOURCE_M = (4.0, -3.0)
TIME_ORIGIN_S = 1_700_000_000.0
# The SDK's server (0.30) speaks the Foxglove WebSocket protocol under this subprotocol name;
# it refuses the older "foxglove.websocket.v1" at the handshake.
SUBPROTOCOL = "foxglove.sdk.v1"


def frame(time_s: float = 1.0, robot_ids: tuple[str, ...] = ("b1", "b2")) -> SwarmFrame:
    """Two robots at (north, east) = (1, 2) and (3, -4), neighbours of each other."""
    positions = {"b1": (1.0, 2.0), "b2": (3.0, -4.0)}
    count = len(robot_ids)
    return SwarmFrame(
        time_s=time_s,
        robot_ids=robot_ids,
        positions_m=np.array([positions[r] for r in robot_ids]).reshape(-1, 2),
        n_hat=np.tile([1.0, 0.0], (count, 1)),  # north
        q_hat=np.tile([0.0, 1.0], (count, 1)),  # east
        z=np.array([0.5, 2.0][:count]),
        edges=((0, 1),) if count == 2 else (),
        trails_m=tuple(np.array([[0.0, 0.0], positions[r]]) for r in robot_ids),
    )


def message_class(schema_name: str, file_descriptor_set: bytes) -> Any:
    """The message class of ``schema_name`` built from the channel's own schema bytes."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = list(descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set).file)
    pool = descriptor_pool.DescriptorPool()
    added: set[str] = set()
    while files:  # a file can be added only after the files it imports
        ready = [f for f in files if set(f.dependency) <= added]
        assert ready, f"unresolvable imports in the schema of {schema_name}"
        for f in ready:
            pool.Add(f)
            added.add(f.name)
            files.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def read_mcap(path: Path) -> dict[str, list[tuple[str, int, Any]]]:
    """Per topic, (schema name, log time, decoded message) in the order written."""
    from mcap.reader import make_reader

    decoded: dict[str, list[tuple[str, int, Any]]] = {}
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            assert schema is not None
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                value = message_class(schema.name, schema.data).FromString(message.data)
            else:
                assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
                value = json.loads(message.data)
            decoded.setdefault(channel.topic, []).append((schema.name, message.log_time, value))
    return decoded


@pytest.fixture
def recorded(tmp_path: Path) -> dict[str, list[tuple[str, int, Any]]]:
    path = tmp_path / "fox" / "swarm.mcap"
    with foxglove_sinks(path, serve=False) as sinks:
        view = FoxgloveView(
            sinks.context,
            origin=ORIGIN,
            fence=FENCE,
            source_m=SOURCE_M,
            time_origin_s=TIME_ORIGIN_S,
        )
        view.log_frame(frame(1.0))
        view.log_event(1.5, "b1", "warning", "sensor reads dark", code="light_dark")
        view.log_alarm(2.0, Alarm(AlarmKind.SILENT, "b2", "nothing heard for 2.0 s"))
        view.log_event_message(
            2.5,
            EventMessage(
                robot_id="b1",
                seq=3,
                timestamp_s=12.0,
                wall_time_s=TIME_ORIGIN_S + 2.4,
                severity="critical",
                code="autopilot_link_lost",
                text="no heartbeat for 3 s",
            ),
        )
        view.log_frame(frame(2.0, robot_ids=("b1",)))
    return read_mcap(path)


def entities(scene_update: Any) -> dict[str, Any]:
    return {entity.id: entity for entity in scene_update.entities}


def test_every_channel_uses_a_foxglove_well_known_schema(
    recorded: dict[str, list[tuple[str, int, Any]]],
) -> None:
    schemas = {topic: {name for name, _, _ in rows} for topic, rows in recorded.items()}
    assert schemas == {
        SCENE_TOPIC: {"foxglove.SceneUpdate"},
        TRANSFORMS_TOPIC: {"foxglove.FrameTransforms"},
        LOG_TOPIC: {"foxglove.Log"},
        "/robots/b1/location": {"foxglove.LocationFix"},
        "/robots/b2/location": {"foxglove.LocationFix"},
        Z_TOPIC: {"swarm_seek.SwarmZ"},
    }


def test_scene_places_each_robot_east_north_with_label_arrows_trail_and_graph(
    recorded: dict[str, list[tuple[str, int, Any]]],
) -> None:
    _, log_time_ns, first = recorded[SCENE_TOPIC][0]
    assert log_time_ns == round((TIME_ORIGIN_S + 1.0) * 1e9)
    drawn = entities(first)
    assert {"robot/b1", "robot/b2", "trail/b1", "trail/b2", "graph", "fence", "source"} <= set(
        drawn
    )
    for robot_id, (east, north) in (("b1", (2.0, 1.0)), ("b2", (-4.0, 3.0))):
        robot = drawn[f"robot/{robot_id}"]
        assert robot.frame_id == "world"
        position = robot.spheres[0].pose.position
        assert (position.x, position.y, position.z) == pytest.approx((east, north, 0.0))
        assert [text.text for text in robot.texts] == [robot_id]
        n_arrow, q_arrow = robot.arrows
        assert (n_arrow.color.r, n_arrow.color.b) == pytest.approx((230 / 255, 60 / 255))
        assert (q_arrow.color.r, q_arrow.color.b) == pytest.approx((60 / 255, 230 / 255))
        # n̂ points north (+y, yaw 90°), q̂ east (+x, yaw 0).
        assert n_arrow.pose.orientation.z == pytest.approx(math.sin(math.pi / 4))
        assert q_arrow.pose.orientation.z == pytest.approx(0.0)
        trail = drawn[f"trail/{robot_id}"].lines[0]
        assert [(p.x, p.y) for p in trail.points] == [(0.0, 0.0), (east, north)]
    graph = drawn["graph"].lines[0]
    assert graph.type == 2  # LINE_LIST: one segment per neighbour pair
    assert [(p.x, p.y) for p in graph.points] == [(2.0, 1.0), (-4.0, 3.0)]
    fence = drawn["fence"].lines[0]
    assert fence.type == 1  # LINE_LOOP
    assert len(fence.points) == 4
    source = drawn["source"].cubes[0].pose.position
    assert (source.x, source.y) == (-3.0, 4.0)
    # The z colour scale: b1 (the lowest z) and b2 (the highest) at the two ends of viridis.
    assert drawn["robot/b1"].spheres[0].color != drawn["robot/b2"].spheres[0].color


def test_a_robot_that_leaves_the_frame_is_deleted_from_the_scene(
    recorded: dict[str, list[tuple[str, int, Any]]],
) -> None:
    _, _, second = recorded[SCENE_TOPIC][1]
    assert {d.id for d in second.deletions} == {"robot/b2", "trail/b2"}
    assert "robot/b2" not in entities(second)
    # Trails go out every trail_every_frames (10) frames, so not on the second one.
    assert "trail/b1" not in entities(second)


def test_events_and_alarms_are_logs_named_by_robot(
    recorded: dict[str, list[tuple[str, int, Any]]],
) -> None:
    (_, event_time_ns, event), (_, _, alarm), (_, _, published) = recorded[LOG_TOPIC]
    assert (event.name, event.message, event.level) == (
        "b1",
        "light_dark: sensor reads dark",
        3,
    )  # WARNING
    assert event_time_ns == round((TIME_ORIGIN_S + 1.5) * 1e9)
    assert (event.timestamp.seconds, event.timestamp.nanos) == (1_700_000_001, 500_000_000)
    assert (alarm.name, alarm.message) == ("b2", "silent: nothing heard for 2.0 s")
    assert (published.name, published.message, published.level) == (
        "b1",
        "autopilot_link_lost: no heartbeat for 3 s",
        5,
    )  # FATAL


def test_fixes_transforms_and_z_summary(recorded: dict[str, list[tuple[str, int, Any]]]) -> None:
    _, _, fix = recorded["/robots/b2/location"][0]
    latitude_deg, longitude_deg = local_ne_to_geodetic(3.0, -4.0, ORIGIN)
    assert (fix.latitude, fix.longitude) == pytest.approx((latitude_deg, longitude_deg))
    assert fix.frame_id == "b2"
    _, _, transforms = recorded[TRANSFORMS_TOPIC][0]
    by_child = {t.child_frame_id: t for t in transforms.transforms}
    assert set(by_child) == {"b1", "b2"}
    assert by_child["b1"].parent_frame_id == "world"
    assert (by_child["b1"].translation.x, by_child["b1"].translation.y) == (2.0, 1.0)
    summaries = [value for _, _, value in recorded[Z_TOPIC]]
    assert summaries == [
        {"robots": 2, "z_min": 0.5, "z_median": 1.25, "z_max": 2.0},
        {"robots": 1, "z_min": 0.5, "z_median": 0.5, "z_max": 0.5},
    ]


def test_without_an_origin_there_are_no_location_fixes(tmp_path: Path) -> None:
    path = tmp_path / "swarm.mcap"
    with foxglove_sinks(path, serve=False) as sinks:
        FoxgloveView(sinks.context).log_frame(frame())
    topics = set(read_mcap(path))
    assert topics == {SCENE_TOPIC, TRANSFORMS_TOPIC, Z_TOPIC}


def test_frame_mapping_is_east_north_up() -> None:
    assert to_enu(np.array([[1.0, 2.0]])).tolist() == [[2.0, 1.0]]
    assert yaw_enu_rad(np.array([1.0, 0.0])) == pytest.approx(math.pi / 2)  # north
    assert yaw_enu_rad(np.array([0.0, 1.0])) == pytest.approx(0.0)  # east


def test_sinks_need_a_file_or_a_server() -> None:
    with (
        pytest.raises(ValueError, match="MCAP path, a live server"),
        foxglove_sinks(None, serve=False),
    ):
        pass


def layout_leaves(node: Any) -> Iterator[str]:
    if isinstance(node, str):
        yield node
    else:
        yield from layout_leaves(node["first"])
        yield from layout_leaves(node["second"])


def test_layout_shows_the_topics_the_view_publishes() -> None:
    layout = json.loads(LAYOUT_PATH.read_text())
    panels = layout["configById"]
    assert sorted(layout_leaves(layout["layout"])) == sorted(panels)
    assert {key.split("!")[0] for key in panels} == {"3D", "map", "Plot", "RosOut"}
    assert SCENE_TOPIC in panels["3D!swarm"]["topics"]
    assert panels["RosOut!events"]["topicToRender"] == LOG_TOPIC
    from groundstation.foxglove_view import Z_SCHEMA

    plotted = {path["value"] for path in panels["Plot!z"]["paths"]}
    assert plotted == {f"{Z_TOPIC}.{name}" for name in Z_SCHEMA["properties"]} - {
        f"{Z_TOPIC}.robots"
    }


# ------------------------------------------------------------------------------ live


def receive(ws: Any, timeout_s: float) -> str | bytes | None:
    try:
        return ws.recv(timeout=timeout_s)
    except TimeoutError:
        return None


def test_a_websocket_client_receives_the_scene_live() -> None:
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    with foxglove_sinks(None, serve=True, port=0) as sinks:
        assert sinks.port
        view = FoxgloveView(sinks.context, time_origin_s=TIME_ORIGIN_S)
        with connect(
            f"ws://127.0.0.1:{sinks.port}",
            subprotocols=[Subprotocol(SUBPROTOCOL)],
            open_timeout=scaled(10.0),
            close_timeout=scaled(5.0),
        ) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            ops: list[str] = []
            channels: dict[str, dict[str, Any]] = {}

            def scene_advertised() -> bool:
                text = receive(ws, 0.05)
                if isinstance(text, str):
                    message = json.loads(text)
                    ops.append(message["op"])
                    if message["op"] == "advertise":
                        channels.update({c["topic"]: c for c in message["channels"]})
                return SCENE_TOPIC in channels

            wait_for(scene_advertised, 10.0, "the scene channel advertised", last_seen=lambda: ops)
            assert ops[0] == "serverInfo"
            scene = channels[SCENE_TOPIC]
            assert (scene["schemaName"], scene["encoding"]) == ("foxglove.SceneUpdate", "protobuf")
            ws.send(
                json.dumps(
                    {"op": "subscribe", "subscriptions": [{"id": 7, "channelId": scene["id"]}]}
                )
            )
            tick = iter(range(1_000_000))

            def scene_message() -> bytes | None:
                # The subscription takes effect when the server has read it: until then a
                # frame goes nowhere, so keep logging until one arrives.
                view.log_frame(frame(float(next(tick))))
                data = receive(ws, 0.05)
                if isinstance(data, bytes) and data[0] == 0x01:
                    return data
                return None

            data = wait_for(scene_message, 10.0, "a scene message on the subscription")
    subscription_id, log_time_ns = struct.unpack_from("<IQ", data, 1)
    assert subscription_id == 7
    assert log_time_ns >= round(TIME_ORIGIN_S * 1e9)
    update = message_class(scene["schemaName"], base64.b64decode(scene["schema"])).FromString(
        data[13:]
    )
    drawn = entities(update)
    position = drawn["robot/b2"].spheres[0].pose.position
    assert (position.x, position.y) == (-4.0, 3.0)
    assert [text.text for text in drawn["robot/b1"].texts] == ["b1"]
