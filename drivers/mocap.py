"""Motion capture as the agent's relative-position source: r_j − r_i straight from the system.

Indoors the swarm's shared frame is the motion-capture system's world frame, and the system
already sees every robot. So instead of each robot publishing its pose over Zenoh, an agent
can read all rigid bodies from the system itself (Vicon, OptiTrack, Qualisys or VRPN through
the ``motioncapture`` package, libmotioncapture's Python binding, which also has a ``mock``
type for tests). Each robot is a rigid body named by its robot id; this robot's own body
gives r_i, every other body a candidate neighbour, and the configured neighbour policy
(drivers.zenoh_link.policy.select_neighbours) picks N_i exactly as for Zenoh poses:

    offset_j = r_j − r_i  (north, east) in the shared frame [m]

Frames. Positions arrive in the system's world frame, as its calibration set it up.
``frame: enu`` (x east, y north, z up, the usual z-up mocap world) gives north = y, east = x;
``frame: ned`` (x north, y east, z down) gives north = x, east = y. The vertical axis is
dropped (the strategy is 2-D) and orientation is not used. A z-up world with x to the north
has y to the west, which is neither: set the world's axes to one of the two when calibrating.

Timing. A reader thread waits for each frame (``waitForNextFrame`` releases the GIL) and
stamps every body in it with the receive time on the local monotonic clock, the one the agent
passes as ``now_s``. A body missing from the frames (occluded, switched off) keeps its last
fix until that is older than ``max_pose_age_s``, then it is dropped; when this robot's own
body is stale there are no offsets at all (the agent holds). A body whose name is not a
valid robot id (a lamp, a wand) or whose position is not finite is refused and counted.

The own body doubles as an OwnPoseSource (``latest_pose``): position from the last fix,
velocity as a finite difference over at least VELOCITY_BASELINE_S, since differencing
successive frames at 100 Hz or more would turn millimetre noise into cm/s of velocity noise.

A caution measured with motioncapture 1.1: ``motioncapture.connect`` holds the GIL while it
connects, and for Vicon, OptiTrack and VRPN it blocks until a server answers, freezing the
whole process (Qualisys raises at once). So before connecting to Vicon or VRPN, whose
servers speak TCP, this driver checks that the port answers and raises MotionCaptureError if
not; OptiTrack's NatNet is UDP and cannot be probed this way. Likewise a system that stops
streaming leaves the reader thread inside ``waitForNextFrame``: it is a daemon thread,
and the bodies go stale, which the agent sees as no neighbours.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any, Final, Self

from drivers.zenoh_link.errors import KeyExprError
from drivers.zenoh_link.keys import validate_id
from drivers.zenoh_link.policy import select_neighbours
from onboard.interfaces import NeighbourOffset, Pose2D

if TYPE_CHECKING:
    from drivers.mocap_config import MotionCapture

_LOG = logging.getLogger(__name__)

VELOCITY_BASELINE_S: Final = 0.1
"""Shortest interval a velocity is differenced over [s]."""
TCP_PORTS: Final[Mapping[str, int]] = {"vicon": 801, "vrpn": 3883}
"""Default TCP ports of the systems whose server can be probed before connecting."""
_ERROR_BACKOFF_S: Final = 0.1
_JOIN_TIMEOUT_S: Final = 1.0

MonotonicClock = Callable[[], float]
Connector = Callable[[str, dict[str, str]], Any]
"""``motioncapture.connect``'s signature: (system type, options) -> a MotionCapture."""


class MotionCaptureError(Exception):
    """The motion-capture system cannot be used: names the system, the host and why."""

    def __init__(self, system: str, hostname: str | None, reason: str) -> None:
        self.system = system
        self.hostname = hostname
        self.reason = reason
        where = "" if hostname is None else f" at {hostname}"
        super().__init__(f"motion capture {system}{where}: {reason}")


@dataclass(frozen=True)
class BodyFix:
    """The latest position of one rigid body in the shared frame, with its receive time."""

    robot_id: str
    north_m: float
    east_m: float
    received_s: float
    vn_mps: float = 0.0
    ve_mps: float = 0.0


def to_north_east(position: Any, frame: str) -> tuple[float, float]:
    """(north, east) [m] of a mocap position (x, y, z) in the ``enu`` or ``ned`` world frame."""
    x, y = float(position[0]), float(position[1])
    return (y, x) if frame == "enu" else (x, y)


def split_host_port(hostname: str, default_port: int) -> tuple[str, int]:
    """``host`` or ``host:port`` (as libmotioncapture takes them) into host and port."""
    host, sep, port = hostname.rpartition(":")
    if sep and port.isdigit():
        return host, int(port)
    return hostname, default_port


class MotionCaptureNeighbours:
    """RelativePositionSource (and OwnPoseSource) from a motion-capture system's rigid bodies.

    Nothing is opened until ``with``: then the system is connected (``connect`` defaults to
    ``motioncapture.connect``, imported only then) and the reader thread starts. ``monotonic``
    must be the clock the agent passes as ``now_s``.
    """

    def __init__(
        self,
        config: MotionCapture,
        *,
        own_robot_id: str,
        monotonic: MonotonicClock = time.monotonic,
        connect: Connector | None = None,
        probe_timeout_s: float = 2.0,
    ) -> None:
        self.config = config
        self.own_robot_id = validate_id(own_robot_id)
        self._monotonic = monotonic
        self._connect = connect
        self._probe_timeout_s = probe_timeout_s
        self._fixes: dict[str, BodyFix] = {}
        self._velocity_reference: dict[str, BodyFix] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None
        self.frames = 0
        """Frames received so far."""
        self.refusals: Counter[str] = Counter()
        """Bodies refused per reason (``name``, ``not_finite``) and frame errors (``frame``)."""
        self.last_refusal: str | None = None

    def __enter__(self) -> Self:
        connection = self._open()
        self._stop.clear()
        self._reader = threading.Thread(
            target=self._read_until_stopped,
            args=(connection,),
            name=f"mocap-{self.config.system}",
            daemon=True,
        )
        self._reader.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop.set()
        if self._reader is not None:
            # It leaves at its next frame; a silent system keeps it in waitForNextFrame.
            self._reader.join(timeout=_JOIN_TIMEOUT_S)
            if self._reader.is_alive():
                _LOG.warning("mocap reader still waiting for a frame; left as a daemon thread")
            self._reader = None

    def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """N_i under the policy as offsets r_j − r_i; empty while the own body is not fresh."""
        return select_neighbours(self.all_offsets(now_s), self.config.neighbours)

    def all_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """Every other fresh body as offsets r_j − r_i (the safety filter's view)."""
        fresh = self._fresh(now_s)
        own = fresh.pop(self.own_robot_id, None)
        if own is None:
            return []
        return [
            NeighbourOffset(
                robot_id=fix.robot_id,
                north_m=fix.north_m - own.north_m,
                east_m=fix.east_m - own.east_m,
                age_s=max(0.0, now_s - fix.received_s),
            )
            for fix in fresh.values()
        ]

    def latest_pose(self) -> Pose2D | None:
        """This robot's own pose from its rigid body; None until seen or once stale."""
        own = self._fresh(self._monotonic()).get(self.own_robot_id)
        if own is None:
            return None
        return Pose2D(own.north_m, own.east_m, own.vn_mps, own.ve_mps, own.received_s)

    def refusal_counts(self) -> dict[str, int]:
        """Bodies refused so far, by reason (for the agent's telemetry)."""
        with self._lock:
            return dict(self.refusals)

    def duplicate_ids(self, now_s: float) -> frozenset[str]:
        """Always empty: the motion-capture system names each body once."""
        return frozenset()

    def visible_ids(self, now_s: float) -> list[str]:
        """Every body with a fresh fix, this robot's own included, by id."""
        return sorted(self._fresh(now_s))

    def _fresh(self, now_s: float) -> dict[str, BodyFix]:
        with self._lock:
            stale = [
                rid
                for rid, fix in self._fixes.items()
                if now_s - fix.received_s > self.config.max_pose_age_s
            ]
            for robot_id in stale:
                del self._fixes[robot_id]
                self._velocity_reference.pop(robot_id, None)
            return dict(self._fixes)

    def _open(self) -> Any:
        config = self.config
        options = dict(config.options)
        if config.system != "mock":
            if config.hostname is None:
                raise MotionCaptureError(config.system, None, "hostname is required")
            options["hostname"] = config.hostname
            self._probe(config.hostname)
        connect = self._connect
        if connect is None:
            try:
                import motioncapture
            except ImportError as exc:
                raise MotionCaptureError(
                    config.system,
                    config.hostname,
                    "the motioncapture package is not installed (pip install "
                    "'.[robot]' in the checkout, or the release's wheelhouse)",
                ) from exc
            connect = motioncapture.connect
        try:
            return connect(config.system, options)
        except RuntimeError as exc:
            raise MotionCaptureError(config.system, config.hostname, str(exc)) from exc

    def _probe(self, hostname: str) -> None:
        """Refuse at once when a TCP system's port does not answer (connect would freeze)."""
        default_port = TCP_PORTS.get(self.config.system)
        if default_port is None:
            return
        host, port = split_host_port(hostname, default_port)
        try:
            with socket.create_connection((host, port), timeout=self._probe_timeout_s):
                pass
        except OSError as exc:
            raise MotionCaptureError(
                self.config.system,
                hostname,
                f"nothing answers on TCP port {port} ({exc}); is the server running and reachable?",
            ) from exc

    def _read_until_stopped(self, connection: Any) -> None:
        while not self._stop.is_set():
            try:
                connection.waitForNextFrame()
                bodies = connection.rigidBodies
            except Exception as exc:  # a bad frame or a dropped link: counted, retried
                self._refuse("frame", f"{type(exc).__name__}: {exc}")
                self._stop.wait(_ERROR_BACKOFF_S)
                continue
            self._take_frame(bodies, self._monotonic())

    def _take_frame(self, bodies: Mapping[str, Any], received_s: float) -> None:
        for name, body in bodies.items():
            try:
                robot_id = validate_id(name)
            except KeyExprError:
                self._refuse("name", f"rigid body {name!r} is not a robot id")
                continue
            north_m, east_m = to_north_east(body.position, self.config.frame)
            if not (math.isfinite(north_m) and math.isfinite(east_m)):
                self._refuse("not_finite", f"{robot_id}: position {list(body.position)}")
                continue
            self._store(robot_id, north_m, east_m, received_s)
        with self._lock:
            self.frames += 1

    def _store(self, robot_id: str, north_m: float, east_m: float, received_s: float) -> None:
        with self._lock:
            held = self._fixes.get(robot_id)
            vn, ve = (0.0, 0.0) if held is None else (held.vn_mps, held.ve_mps)
            fix = BodyFix(robot_id, north_m, east_m, received_s, vn, ve)
            reference = self._velocity_reference.get(robot_id)
            if reference is None:
                self._velocity_reference[robot_id] = fix
            elif received_s - reference.received_s >= VELOCITY_BASELINE_S:
                dt = received_s - reference.received_s
                fix = BodyFix(
                    robot_id,
                    north_m,
                    east_m,
                    received_s,
                    (north_m - reference.north_m) / dt,
                    (east_m - reference.east_m) / dt,
                )
                self._velocity_reference[robot_id] = fix
            self._fixes[robot_id] = fix

    def _refuse(self, reason: str, detail: str) -> None:
        with self._lock:
            first = self.refusals[reason] == 0
            self.refusals[reason] += 1
            self.last_refusal = detail
        if first:
            _LOG.warning("mocap: %s", detail)
