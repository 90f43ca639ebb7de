"""The swarm in Foxglove: a 3-D scene, the robots' events, their fixes on a map, z in a plot.

The Foxglove SDK logs each message to every sink of its context, an MCAP file and a live
WebSocket server alike, so one ``log_frame`` both records and shows the swarm. The view is
fed exactly as the rerun view is: one ``SwarmFrame`` per view tick (``frame_from_statuses``
live, a recording in replay), so the two views agree on what they show.

World frame: ``world`` is east-north-up (ENU), x = east, y = north, z = up, so a robot at
(north, east) is drawn at (east, north, 0). ENU is what Foxglove aligns maps and location
fixes to (the 3-D panel's ``enuFrameId``), and it is right-handed with z up, as the 3-D panel
draws its grid and orbits its camera.

Why a SceneUpdate: the swarm is drawn shapes, not only poses. PosesInFrame would give the
positions as arrows but no label, colour by z, trail or graph; a SceneUpdate carries all of
them, one entity each, and replaces an entity by id, so a frame updates what changed. The
FrameTransforms place each robot's frame (its id) in ``world``, x along q̂, so a 3-D panel can
follow one robot and the LocationFix of a robot names its frame.

Topics (Foxglove well-known schemas, protobuf):
    /swarm/scene              SceneUpdate: per robot ``robot/<id>`` a sphere coloured by its
                              measured z (the rerun view's log scale), its id as a label, the
                              n̂ (red) and q̂ (blue) arrows; ``trail/<id>`` its recent path as a
                              line strip (every ``trail_every_frames`` frames, at most
                              ``max_trail_points``, as rerun); ``graph`` the neighbour pairs
                              as line segments; ``fence`` the polygon as a line loop and
                              ``source`` a black cube, when they are known
    /tf                       FrameTransforms: world -> <robot id>
    /swarm/log                Log: one per event, name = robot id
    /robots/<id>/location     LocationFix, only when a geodetic origin is given
    /swarm/z                  JSON (swarm_seek.SwarmZ): the count of placed robots and the
                              min, median and max of their measured z, for a Plot panel

Colours follow sim_hil.colours, as every view of the swarm does. groundstation/
foxglove_layout.json arranges these topics in the Foxglove app (3-D, Map, Plot, Log).

Time: a frame's ``time_s`` (seconds since the session or recording began) is logged at
``time_origin_s + time_s`` on the epoch clock, so the Log panel shows wall-clock times.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from drivers.mavlink.geodesy import GeodeticOrigin, local_ne_to_geodetic
from drivers.zenoh_link.messages import EventMessage, Severity
from groundstation.alarms import Alarm
from groundstation.rerun_view import FloatArray, SwarmFrame, ZColourScale, decimate
from onboard.arena import Arena
from sim_hil.colours import FENCE_RGB, GRAPH_RGB, N_HAT_RGB, Q_HAT_RGB, SOURCE_RGB

if TYPE_CHECKING:
    import foxglove
    from foxglove import messages as fm
    from foxglove.websocket import WebSocketServer

LAYOUT_PATH = Path(__file__).with_name("foxglove_layout.json")
WORLD_FRAME = "world"
SCENE_TOPIC = "/swarm/scene"
TRANSFORMS_TOPIC = "/tf"
LOG_TOPIC = "/swarm/log"
Z_TOPIC = "/swarm/z"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765

ROBOT_DIAMETER_M = 0.12  # rerun draws robots with a 0.06 m radius

# The swarm's event severities (drivers/zenoh_link/messages.py) on Foxglove's log levels.
LOG_LEVELS: dict[Severity, str] = {
    "debug": "Debug",
    "info": "Info",
    "warning": "Warning",
    "error": "Error",
    "critical": "Fatal",
}

Z_SCHEMA: dict[str, Any] = {
    "title": "swarm_seek.SwarmZ",
    "type": "object",
    "properties": {
        "robots": {"type": "integer", "description": "robots with a known position"},
        "z_min": {"type": "number", "description": "the smallest measured z"},
        "z_median": {"type": "number", "description": "the median measured z"},
        "z_max": {"type": "number", "description": "the largest measured z"},
    },
    "required": ["robots"],
}


def to_enu(north_east_m: FloatArray) -> FloatArray:
    """(north, east) -> the world frame's (x, y) = (east, north)."""
    return np.column_stack((north_east_m[:, 1], north_east_m[:, 0]))


def yaw_enu_rad(vector_ne: FloatArray) -> float:
    """The heading of a (north, east) vector in the world frame, from +x (east) toward +y."""
    return math.atan2(float(vector_ne[0]), float(vector_ne[1]))


class FoxgloveView:
    """Logs SwarmFrames and events to the channels of a Foxglove context it is given.

    The context's sinks (``foxglove_sinks``) decide where the messages go; creating the view
    opens nothing. ``origin`` enables the LocationFix topics, ``fence`` and ``source_m``
    (north, east) add them to the scene.
    """

    def __init__(
        self,
        context: foxglove.Context,
        *,
        origin: GeodeticOrigin | None = None,
        fence: Arena | None = None,
        source_m: tuple[float, float] | None = None,
        time_origin_s: float = 0.0,
        arrow_length_m: float = 0.3,
        trail_every_frames: int = 10,
        max_trail_points: int = 60,
    ) -> None:
        from foxglove import Channel
        from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel

        if trail_every_frames < 1 or max_trail_points < 2:
            raise ValueError("trail_every_frames must be >= 1 and max_trail_points >= 2")
        if arrow_length_m <= 0:
            raise ValueError("arrow_length_m must be positive")
        self._context = context
        self._origin = origin
        self._fence = fence
        self._source_m = source_m
        self._time_origin_s = time_origin_s
        self._arrow_length_m = arrow_length_m
        self._trail_every_frames = trail_every_frames
        self._max_trail_points = max_trail_points
        self._colours = ZColourScale()
        self._scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self._transforms = FrameTransformsChannel(TRANSFORMS_TOPIC, context=context)
        self._log = LogChannel(LOG_TOPIC, context=context)
        self._z = Channel(Z_TOPIC, schema=Z_SCHEMA, context=context)
        self._locations: dict[str, Any] = {}
        self._drawn_ids: set[str] = set()
        self.frames_logged = 0

    def log_frame(self, frame: SwarmFrame) -> None:
        """The swarm at one instant: scene, transforms, z summary and, with an origin, fixes."""
        from foxglove import messages as fm

        log_time_ns = self._log_time_ns(frame.time_s)
        stamp = self._timestamp(frame.time_s)
        enu = to_enu(frame.positions_m)
        placed: npt.NDArray[np.bool_] = np.asarray(np.isfinite(enu).all(axis=1), dtype=bool)
        rgba = self._colours.colours(frame.z)
        colours = [_colour(tuple(int(c) for c in row)) for row in rgba]
        with_trails = self.frames_logged % self._trail_every_frames == 0

        entities: list[fm.SceneEntity] = []
        transforms: list[fm.FrameTransform] = []
        ids_now: set[str] = set()
        for i, robot_id in enumerate(frame.robot_ids):
            if not placed[i]:
                continue
            ids_now.add(robot_id)
            entities.append(self._robot_entity(frame, i, enu[i], colours[i], stamp))
            if with_trails and i < len(frame.trails_m):
                entities.append(self._trail_entity(robot_id, frame.trails_m[i], colours[i], stamp))
            transforms.append(self._robot_transform(robot_id, enu[i], frame.q_hat[i], stamp))
            if self._origin is not None:
                self._log_location(robot_id, frame.positions_m[i], colours[i], stamp, log_time_ns)
        entities.append(self._graph_entity(frame.edges, enu, placed, stamp))
        entities.extend(self._fixed_entities(stamp))
        # A robot no longer in the frame (its position forgotten, or gone from the roster)
        # must not stay drawn where it last was.
        gone = sorted(self._drawn_ids - ids_now)
        deletions = [
            fm.SceneEntityDeletion(
                timestamp=stamp, type=fm.SceneEntityDeletionType.MatchingId, id=f"{kind}/{robot_id}"
            )
            for robot_id in gone
            for kind in ("robot", "trail")
        ]
        self._drawn_ids = ids_now
        self._scene.log(
            fm.SceneUpdate(deletions=deletions, entities=entities), log_time=log_time_ns
        )
        self._transforms.log(fm.FrameTransforms(transforms=transforms), log_time=log_time_ns)
        self._z.log(_z_summary(frame.z[placed]), log_time=log_time_ns)
        self.frames_logged += 1

    def log_event(
        self, time_s: float, robot_id: str, severity: Severity, text: str, code: str | None = None
    ) -> None:
        """One robot's event (an EventMessage's severity, code and text) on /swarm/log."""
        from foxglove import messages as fm

        message = f"{code}: {text}" if code else text
        self._log.log(
            fm.Log(
                timestamp=self._timestamp(time_s),
                level=getattr(fm.LogLevel, LOG_LEVELS[severity]),
                message=message,
                name=robot_id,
            ),
            log_time=self._log_time_ns(time_s),
        )

    def log_event_message(self, time_s: float, event: EventMessage) -> None:
        """An event as the robot published it; ``time_s`` is when the station heard it, on the
        frames' clock (the robot's own clock is not comparable with ours)."""
        self.log_event(time_s, event.robot_id, event.severity, event.text, code=event.code)

    def log_alarm(self, time_s: float, alarm: Alarm) -> None:
        """An alarm the ground station raised on a robot, as a warning on /swarm/log."""
        self.log_event(time_s, alarm.robot_id, "warning", alarm.detail, code=str(alarm.kind))

    def _robot_entity(
        self, frame: SwarmFrame, i: int, xy: FloatArray, colour: fm.Color, stamp: fm.Timestamp
    ) -> fm.SceneEntity:
        from foxglove import messages as fm

        robot_id = frame.robot_ids[i]
        centre = _pose(xy)
        arrows = []
        for vector, rgb in ((frame.n_hat[i], N_HAT_RGB), (frame.q_hat[i], Q_HAT_RGB)):
            if np.isfinite(vector).all():
                arrows.append(
                    fm.ArrowPrimitive(
                        pose=_pose(xy, yaw_enu_rad(vector)),
                        shaft_length=0.7 * self._arrow_length_m,
                        shaft_diameter=0.02,
                        head_length=0.3 * self._arrow_length_m,
                        head_diameter=0.06,
                        color=_colour(rgb),
                    )
                )
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=WORLD_FRAME,
            id=f"robot/{robot_id}",
            spheres=[fm.SpherePrimitive(pose=centre, size=_size(ROBOT_DIAMETER_M), color=colour)],
            arrows=arrows,
            texts=[
                fm.TextPrimitive(
                    pose=_pose(xy, z_m=ROBOT_DIAMETER_M),
                    billboard=True,
                    font_size=14.0,
                    scale_invariant=True,
                    color=_colour((255, 255, 255)),
                    text=robot_id,
                )
            ],
            metadata=[fm.KeyValuePair(key="z", value=f"{frame.z[i]:.6g}")],
        )

    def _trail_entity(
        self, robot_id: str, trail_m: FloatArray, colour: fm.Color, stamp: fm.Timestamp
    ) -> fm.SceneEntity:
        from foxglove import messages as fm

        path = to_enu(decimate(trail_m, self._max_trail_points))
        path = path[np.isfinite(path).all(axis=1)]
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=WORLD_FRAME,
            id=f"trail/{robot_id}",
            lines=[
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip,
                    thickness=0.02,
                    points=[_point(p) for p in path],
                    color=colour,
                )
            ],
        )

    def _graph_entity(
        self,
        edges: tuple[tuple[int, int], ...],
        enu: FloatArray,
        placed: npt.NDArray[np.bool_],
        stamp: fm.Timestamp,
    ) -> fm.SceneEntity:
        from foxglove import messages as fm

        points = [_point(enu[k]) for i, j in edges if placed[i] and placed[j] for k in (i, j)]
        return fm.SceneEntity(
            timestamp=stamp,
            frame_id=WORLD_FRAME,
            id="graph",
            lines=[
                fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineList,
                    thickness=0.01,
                    points=points,
                    color=_colour(GRAPH_RGB),
                )
            ],
        )

    def _fixed_entities(self, stamp: fm.Timestamp) -> list[fm.SceneEntity]:
        """The fence and the source, sent with every update: a live client that connects
        late has nothing else to draw them from (the server keeps no history)."""
        from foxglove import messages as fm

        fixed = []
        if self._fence is not None:
            corners = to_enu(np.array(self._fence.vertices, dtype=np.float64))
            fixed.append(
                fm.SceneEntity(
                    timestamp=stamp,
                    frame_id=WORLD_FRAME,
                    id="fence",
                    lines=[
                        fm.LinePrimitive(
                            type=fm.LinePrimitiveLineType.LineLoop,
                            thickness=0.03,
                            points=[_point(c) for c in corners],
                            color=_colour(FENCE_RGB),
                        )
                    ],
                )
            )
        if self._source_m is not None:
            xy = to_enu(np.array([self._source_m], dtype=np.float64))[0]
            fixed.append(
                fm.SceneEntity(
                    timestamp=stamp,
                    frame_id=WORLD_FRAME,
                    id="source",
                    cubes=[
                        fm.CubePrimitive(pose=_pose(xy), size=_size(0.2), color=_colour(SOURCE_RGB))
                    ],
                    texts=[
                        fm.TextPrimitive(
                            pose=_pose(xy, z_m=0.2),
                            billboard=True,
                            font_size=14.0,
                            scale_invariant=True,
                            color=_colour((255, 255, 255)),
                            text="source",
                        )
                    ],
                )
            )
        return fixed

    def _robot_transform(
        self, robot_id: str, xy: FloatArray, q_hat: FloatArray, stamp: fm.Timestamp
    ) -> fm.FrameTransform:
        from foxglove import messages as fm

        # The robot's frame has x along q̂ when it is known; before its first telemetry, the
        # world's axes (the transform still places it).
        yaw = yaw_enu_rad(q_hat) if np.isfinite(q_hat).all() else 0.0
        return fm.FrameTransform(
            timestamp=stamp,
            parent_frame_id=WORLD_FRAME,
            child_frame_id=robot_id,
            translation=_vector3(xy),
            rotation=_yaw_quaternion(yaw),
        )

    def _log_location(
        self,
        robot_id: str,
        north_east_m: FloatArray,
        colour: fm.Color,
        stamp: fm.Timestamp,
        log_time_ns: int,
    ) -> None:
        from foxglove import messages as fm
        from foxglove.channels import LocationFixChannel

        assert self._origin is not None
        channel = self._locations.get(robot_id)
        if channel is None:
            channel = LocationFixChannel(f"/robots/{robot_id}/location", context=self._context)
            self._locations[robot_id] = channel
        latitude_deg, longitude_deg = local_ne_to_geodetic(
            float(north_east_m[0]), float(north_east_m[1]), self._origin
        )
        channel.log(
            fm.LocationFix(
                timestamp=stamp,
                frame_id=robot_id,
                latitude=latitude_deg,
                longitude=longitude_deg,
                color=colour,
            ),
            log_time=log_time_ns,
        )

    def _log_time_ns(self, time_s: float) -> int:
        return round((self._time_origin_s + time_s) * 1e9)

    def _timestamp(self, time_s: float) -> fm.Timestamp:
        from foxglove.messages import Timestamp

        total_ns = self._log_time_ns(time_s)
        return Timestamp(sec=total_ns // 1_000_000_000, nsec=total_ns % 1_000_000_000)


def _z_summary(z: FloatArray) -> dict[str, Any]:
    known = z[np.isfinite(z)]
    summary: dict[str, Any] = {"robots": len(z)}
    if known.size:  # JSON has no NaN: an unknown statistic is left out
        summary |= {
            "z_min": float(known.min()),
            "z_median": float(np.median(known)),
            "z_max": float(known.max()),
        }
    return summary


def _colour(rgb: tuple[int, ...]) -> fm.Color:
    from foxglove.messages import Color

    alpha = rgb[3] / 255 if len(rgb) > 3 else 1.0
    return Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def _point(xy: FloatArray) -> fm.Point3:
    from foxglove.messages import Point3

    return Point3(x=float(xy[0]), y=float(xy[1]), z=0.0)


def _vector3(xy: FloatArray, z_m: float = 0.0) -> fm.Vector3:
    from foxglove.messages import Vector3

    return Vector3(x=float(xy[0]), y=float(xy[1]), z=z_m)


def _size(edge_m: float) -> fm.Vector3:
    from foxglove.messages import Vector3

    return Vector3(x=edge_m, y=edge_m, z=edge_m)


def _yaw_quaternion(yaw_rad: float) -> fm.Quaternion:
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2), w=math.cos(yaw_rad / 2))


def _pose(xy: FloatArray, yaw_rad: float = 0.0, z_m: float = 0.0) -> fm.Pose:
    from foxglove.messages import Pose

    return Pose(position=_vector3(xy, z_m), orientation=_yaw_quaternion(yaw_rad))


@dataclass(frozen=True)
class FoxgloveSinks:
    """An open Foxglove context and its sinks; ``opened_at_s`` is the epoch time they opened."""

    context: foxglove.Context
    opened_at_s: float
    mcap_path: Path | None
    server: WebSocketServer | None

    @property
    def port(self) -> int | None:
        """The live server's port (the one the system chose when asked for port 0)."""
        return None if self.server is None else self.server.port


@contextmanager
def foxglove_sinks(
    mcap_path: Path | None,
    serve: bool,
    *,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    name: str = "swarm-seek ground station",
    allow_overwrite: bool = False,
) -> Iterator[FoxgloveSinks]:
    """A fresh Foxglove context writing to ``mcap_path`` and/or serving on ``host:port``.

    Each call has its own context, so two views (a test's, a replay's) never share channels,
    and nothing is logged to the SDK's global context. The server binds to loopback unless
    told otherwise: the swarm's telemetry is not for the whole network. On exit the server
    stops and the MCAP file is closed, which writes its summary and index.
    """
    import foxglove

    if mcap_path is None and not serve:
        raise ValueError("foxglove_sinks needs an MCAP path, a live server, or both")
    context = foxglove.Context()
    with ExitStack() as stack:
        if mcap_path is not None:
            mcap_path.parent.mkdir(parents=True, exist_ok=True)
            writer = foxglove.open_mcap(mcap_path, allow_overwrite=allow_overwrite, context=context)
            stack.callback(writer.close)
        server = None
        if serve:
            server = foxglove.start_server(name=name, host=host, port=port, context=context)
            stack.callback(server.stop)
        yield FoxgloveSinks(
            context=context, opened_at_s=time.time(), mcap_path=mcap_path, server=server
        )
