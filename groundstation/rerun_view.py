"""The swarm in rerun: positions, trails, the n and q arrows, the graph and z as colour.

One ``SwarmFrame`` of plain arrays is logged per view tick, all robots in one batched call
per entity (rerun manages about 22k log calls/s, so one call per robot per message would
not keep up with 100 robots at 50 Hz; sampling the swarm at the station's
``rerun_rate_hz`` does). The live ground station builds frames from its robot statuses;
replay builds them from a recording, so both views look the same.

Screen frame: rerun's 2-D views put +y down, so a robot at (north, east) is drawn at
(east, -north): east to the right, north up, as on a map of the room.

Entities:
    swarm/robots      Points2D, labelled by robot id, coloured by the robot's measured z
    swarm/trails      LineStrips2D, each robot's recent path, every ``trail_every_frames``
                      frames and at most ``max_trail_points`` points: full trails at every
                      frame would make a 100-robot .rrd grow by about 2 GB an hour
    swarm/n, swarm/q  Arrows2D of the body frame (n̂ = R q̂), ``arrow_length_m`` long
    swarm/graph       LineStrips2D, one segment per neighbour pair
    swarm/fence       LineStrips2D, static: the room's fence, where the station knows it
    swarm/source      Points2D, static: the source, where the operator knows it
    robots/<id>/z     Scalars, the measured z against time
    alarms            TextLog: alarms raised and cleared, warnings the robots reported

The z shown is what the robot measured, after its own filter when it runs one (the value
its control law used, as telemetry reports it): never a true field value, which a robot
cannot know.

The recording stream is passed in (``rr.RecordingStream``) and the caller chooses its sink:
a viewer (``spawn``) or an .rrd file (``save``), see ``rerun_recording``.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from groundstation.robot_status import RobotStatus, natural_sort_key
from groundstation.web_view import (
    LOOPBACK,
    ReadOnlyGateway,
    WebViewOptions,
    free_port,
    page_host,
    serve_gateway,
    web_url,
)
from sim_hil.colours import FENCE_RGB, FIELD_COLORMAP, GRAPH_RGB, N_HAT_RGB, Q_HAT_RGB

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

    from drivers.zenoh_link.messages import Severity
    from groundstation.alarms import Alarm
    from onboard.arena import Arena

FloatArray = npt.NDArray[np.float64]
NAN2 = (math.nan, math.nan)
SOURCE_MARK_RGB = (255, 255, 255)  # the figures' black source, on rerun's dark background
TEXT_LOG_LEVELS: dict[Severity, str] = {
    "debug": "DEBUG",
    "info": "INFO",
    "warning": "WARN",
    "error": "ERROR",
    "critical": "CRITICAL",
}
WEB_RELAY_MEMORY = "512MiB"
"""What the web view's Relay keeps for late browsers; beyond it the oldest data goes first."""


@dataclass(frozen=True)
class SwarmFrame:
    """The swarm at one instant as plain arrays, N robots; NaN marks an unknown value.

    positions_m, n_hat, q_hat: (N, 2) in the shared frame (north, east).
    z: (N,) the robots' measured (filtered) z. edges: pairs of indices into robot_ids.
    trails_m: one (K, 2) array per robot.
    """

    time_s: float
    robot_ids: tuple[str, ...]
    positions_m: FloatArray
    n_hat: FloatArray
    q_hat: FloatArray
    z: FloatArray
    edges: tuple[tuple[int, int], ...] = ()
    trails_m: tuple[FloatArray, ...] = field(default=())

    def __post_init__(self) -> None:
        count = len(self.robot_ids)
        for name in ("positions_m", "n_hat", "q_hat"):
            if getattr(self, name).shape != (count, 2):
                raise ValueError(f"{name} must have shape ({count}, 2)")
        if self.z.shape != (count,):
            raise ValueError(f"z must have shape ({count},)")


def frame_from_statuses(time_s: float, statuses: Sequence[RobotStatus]) -> SwarmFrame:
    """The robots with a known position, in id order; edges from each one's neighbour list."""
    placed = sorted(
        (s for s in statuses if s.position_m is not None),
        key=lambda s: natural_sort_key(s.robot_id),
    )
    ids = tuple(s.robot_id for s in placed)
    index = {robot_id: i for i, robot_id in enumerate(ids)}
    edges = set()
    for status in placed:
        for neighbour in status.neighbour_ids:
            j = index.get(neighbour)
            if j is not None and j != index[status.robot_id]:
                edges.add(tuple(sorted((index[status.robot_id], j))))
    return SwarmFrame(
        time_s=time_s,
        robot_ids=ids,
        positions_m=_vectors([s.position_m for s in placed]),
        n_hat=_vectors([s.n_hat for s in placed]),
        q_hat=_vectors([s.q_hat for s in placed]),
        z=np.array([math.nan if s.z is None else s.z for s in placed], dtype=np.float64),
        edges=tuple(sorted(edges)),  # type: ignore[arg-type]
        trails_m=tuple(np.array(s.trail_m, dtype=np.float64).reshape(-1, 2) for s in placed),
    )


def _vectors(values: Sequence[tuple[float, float] | None]) -> FloatArray:
    rows = [NAN2 if v is None else v for v in values]
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def to_screen(north_east_m: FloatArray) -> FloatArray:
    """(north, east) -> rerun's 2-D (x right, y down): (east, -north)."""
    return np.column_stack((north_east_m[:, 1], -north_east_m[:, 0]))


def decimate(path_m: FloatArray, max_points: int) -> FloatArray:
    """At most ``max_points`` of a path, evenly spaced, always keeping its last point."""
    if len(path_m) <= max_points:
        return path_m
    keep = np.linspace(0, len(path_m) - 1, max_points).round().astype(int)
    return path_m[keep]


class ZColourScale:
    """Colours for z on a log scale over the range seen so far, so colours stay comparable.

    z spans decades on a light field (z = 1/I), so a linear scale would paint every robot
    but the farthest the same colour. Unknown z is drawn grey.
    """

    def __init__(self) -> None:
        self._low = math.inf
        self._high = -math.inf

    def colours(self, z: FloatArray) -> npt.NDArray[np.uint8]:
        from matplotlib import colormaps

        known = np.isfinite(z) & (z > 0)
        if known.any():
            logs = np.log10(z[known])
            self._low = min(self._low, float(logs.min()))
            self._high = max(self._high, float(logs.max()))
        span = self._high - self._low
        rgba = np.full((len(z), 4), (128, 128, 128, 255), dtype=np.uint8)
        if known.any():
            scaled = (np.log10(z[known]) - self._low) / span if span > 0 else 0.5
            mapped = colormaps[FIELD_COLORMAP](scaled)
            rgba[known] = (np.asarray(mapped) * 255).astype(np.uint8)
        return rgba


class SwarmRerunView:
    """Logs SwarmFrames to a rerun recording stream it is given."""

    def __init__(
        self,
        recording: rr.RecordingStream,
        arrow_length_m: float = 0.3,
        trail_every_frames: int = 10,
        max_trail_points: int = 60,
    ) -> None:
        if trail_every_frames < 1 or max_trail_points < 2:
            raise ValueError("trail_every_frames must be >= 1 and max_trail_points >= 2")
        self._recording = recording
        self._arrow_length_m = arrow_length_m
        self._trail_every_frames = trail_every_frames
        self._max_trail_points = max_trail_points
        self._colours = ZColourScale()
        self.frames_logged = 0

    def log_frame(self, frame: SwarmFrame) -> None:
        import rerun as rr

        rec = self._recording
        rec.set_time("time", duration=frame.time_s)
        screen = to_screen(frame.positions_m)
        colours = self._colours.colours(frame.z)
        rec.log(
            "swarm/robots",
            rr.Points2D(screen, colors=colours, radii=0.06, labels=list(frame.robot_ids)),
        )
        if self.frames_logged % self._trail_every_frames == 0:
            trails = [to_screen(decimate(t, self._max_trail_points)) for t in frame.trails_m]
            rec.log("swarm/trails", rr.LineStrips2D(trails, colors=colours, radii=0.01))
        for name, vectors, colour in (
            ("n", frame.n_hat, N_HAT_RGB),  # the convention of every view (sim_hil.colours)
            ("q", frame.q_hat, Q_HAT_RGB),
        ):
            known = np.isfinite(vectors).all(axis=1) & np.isfinite(frame.positions_m).all(axis=1)
            rec.log(
                f"swarm/{name}",
                rr.Arrows2D(
                    vectors=to_screen(vectors[known]) * self._arrow_length_m,
                    origins=screen[known],
                    colors=colour,
                ),
            )
        segments = [screen[[i, j]] for i, j in frame.edges]
        rec.log("swarm/graph", rr.LineStrips2D(segments, colors=GRAPH_RGB, radii=0.005))
        for robot_id, z in zip(frame.robot_ids, frame.z, strict=True):
            if math.isfinite(z):
                rec.log(f"robots/{robot_id}/z", rr.Scalars(float(z)))
        self.frames_logged += 1

    def log_room(self, fence: Arena | None, source_m: tuple[float, float] | None) -> None:
        """The fence and the source, static: on every timeline, for viewers that join late."""
        import rerun as rr

        rec = self._recording
        if fence is not None:
            corners = np.array(fence.vertices + fence.vertices[:1], dtype=np.float64)
            rec.log(
                "swarm/fence",
                rr.LineStrips2D([to_screen(corners)], colors=FENCE_RGB, radii=0.02),
                static=True,
            )
        if source_m is not None:
            rec.log(
                "swarm/source",
                rr.Points2D(
                    to_screen(np.array([source_m], dtype=float)),
                    colors=SOURCE_MARK_RGB,
                    radii=0.1,
                    labels=["source"],
                ),
                static=True,
            )

    def log_alarm(self, time_s: float, alarm: Alarm) -> None:
        """An alarm the ground station raised on a robot, as an error on the alarms log."""
        self.log_event(time_s, alarm.robot_id, "error", f"{alarm.kind}: {alarm.detail}")

    def log_event(self, time_s: float, robot_id: str, severity: Severity, text: str) -> None:
        """One line on the alarms log."""
        import rerun as rr

        self._recording.set_time("time", duration=time_s)
        self._recording.log(
            "alarms", rr.TextLog(f"{robot_id}: {text}", level=TEXT_LOG_LEVELS[severity])
        )


def swarm_blueprint() -> rrb.Blueprint:
    """The view's layout: the room large, z of every robot on one plot, the alarms log."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/swarm", name="swarm"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/robots", name="z (measured, per robot)"),
                rrb.TextLogView(origin="/alarms", name="alarms and warnings"),
                row_shares=[3, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


@dataclass
class RerunOutput:
    """A recording stream and where it goes; ``web_url`` is the web view's page, if served."""

    recording: rr.RecordingStream
    web_url: str | None = None
    gateway: ReadOnlyGateway | None = None


@contextmanager
def rerun_recording(
    application_id: str,
    rrd_path: Path | None,
    spawn_viewer: bool,
    web: WebViewOptions | None = None,
) -> Iterator[RerunOutput]:
    """A recording stream saving to ``rrd_path``, streaming to a spawned viewer and/or
    served to browsers as a read-only web view (groundstation.web_view), in any mix.

    Without a display there is no viewer to spawn: pass ``spawn_viewer=False``. On exit the
    stream is flushed and disconnected, which writes the .rrd footer and stops the servers.
    """
    import rerun as rr

    recording = rr.RecordingStream(application_id)
    if rrd_path is not None:
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
    sinks: list[Any] = []
    if spawn_viewer:
        recording.spawn(connect=False)  # start the viewer; the sink below streams to it
        sinks.append(rr.GrpcSink())
    if rrd_path is not None:
        sinks.append(rr.FileSink(str(rrd_path)))
    relay_port = None
    if web is not None:
        # Loopback only: browsers reach it through the read-only gateway.
        relay_port = free_port()
        sinks.append(rr.RelayServerSink(LOOPBACK, relay_port, server_memory_limit=WEB_RELAY_MEMORY))
    if sinks:
        recording.set_sinks(*sinks, default_blueprint=swarm_blueprint())
    try:
        with contextlib.ExitStack() as stack:
            output = RerunOutput(recording)
            if web is not None and relay_port is not None:
                viewer_port = free_port()
                rr.serve_web_viewer(bind_ip=LOOPBACK, web_port=viewer_port, open_browser=False)
                output.gateway = stack.enter_context(
                    serve_gateway(web, viewer_port=viewer_port, relay_port=relay_port)
                )
                output.web_url = web_url(page_host(web.bind), output.gateway.port)
            yield output
    finally:  # also when the web view could not start: the sinks close, the .rrd is whole
        recording.flush()
        recording.disconnect()
