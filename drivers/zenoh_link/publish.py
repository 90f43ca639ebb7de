"""What an agent puts on the network: its pose, its presence, and its monitoring topics.

- PosePublisher: the agent's own pose in the shared frame, at most at ``rate_hz``, with a
  sequence number per message. Delivered RELIABLE with congestion control DROP and
  *express* (no batching): a pose is a latest value, so under congestion a newer one
  replaces it, and the control loop must never wait on the network.
- Presence: the agent's liveliness token, held for as long as the agent runs; neighbours
  drop it from their graph the moment it disappears.
- MonitoringPublisher: telemetry and events for the ground station and the logs. Loss is
  not acceptable there (the recording must be complete), so RELIABLE + BLOCK; and since a
  BLOCK put can wait on a stuck peer, the puts happen on a sender thread behind a bounded
  queue. The control loop only enqueues; if the queue is full (the network has been stuck
  for ``queue_size`` messages), the message is counted in ``dropped_count`` and reported,
  never silently absorbed.

All three are context managers that declare on enter and undeclare on exit; the session is
opened by the caller (session.py).
"""

from __future__ import annotations

import logging
import queue
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any, Final, Self

from drivers.zenoh_link.errors import ZenohLinkError
from drivers.zenoh_link.keys import event_key, liveliness_key, pose_key, telemetry_key, validate_id
from drivers.zenoh_link.messages import EventMessage, PoseMessage, Severity, TelemetryMessage
from onboard.interfaces import Pose2D

if TYPE_CHECKING:
    import zenoh

_LOG = logging.getLogger(__name__)
WallClock = Callable[[], float]


@dataclass(frozen=True)
class Delivery:
    """How Zenoh delivers one topic: reliability, what to do under congestion, batching."""

    reliable: bool
    block_when_congested: bool
    express: bool


POSE_DELIVERY: Final = Delivery(reliable=True, block_when_congested=False, express=True)
MONITORING_DELIVERY: Final = Delivery(reliable=True, block_when_congested=True, express=False)


def declare_publisher(session: zenoh.Session, key_expr: str, delivery: Delivery) -> zenoh.Publisher:
    """A Zenoh publisher on ``key_expr`` with the given delivery, JSON-encoded."""
    import zenoh

    try:
        return session.declare_publisher(
            key_expr,
            encoding=zenoh.Encoding.APPLICATION_JSON,
            reliability=zenoh.Reliability.RELIABLE
            if delivery.reliable
            else zenoh.Reliability.BEST_EFFORT,
            congestion_control=zenoh.CongestionControl.BLOCK
            if delivery.block_when_congested
            else zenoh.CongestionControl.DROP,
            express=delivery.express,
        )
    except zenoh.ZError as exc:
        raise ZenohLinkError(f"cannot declare a publisher on {key_expr}: {exc}") from exc


class PosePublisher:
    """Publishes this agent's pose on ``swarm/<swarm_id>/<robot_id>/pose``."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        swarm_id: str,
        robot_id: str,
        frame_id: str,
        rate_hz: float,
        wall_clock: WallClock = time.time,
    ) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self._session = session
        self._key_expr = pose_key(swarm_id, robot_id)
        self._robot_id = robot_id
        self._frame_id = validate_id(frame_id, "frame_id")
        self._period_s = 1.0 / rate_hz
        self._wall_clock = wall_clock
        self._publisher: zenoh.Publisher | None = None
        self._next_seq = 0
        self._next_due_s: float | None = None
        # New at every start: receivers reset this robot's sequence numbers on a new one and
        # see a second process that claims the same robot id (neighbours.py).
        self.session_id = secrets.token_hex(8)

    @property
    def key_expr(self) -> str:
        return self._key_expr

    def __enter__(self) -> Self:
        self._publisher = declare_publisher(self._session, self._key_expr, POSE_DELIVERY)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._publisher is not None:
            self._publisher.undeclare()
            self._publisher = None

    def publish(self, pose: Pose2D) -> PoseMessage:
        """Send ``pose`` now and return the message sent (for the black-box log).

        A pose that is not finite or out of range raises FieldError and nothing is sent:
        a neighbour must never receive a NaN position.
        """
        if self._publisher is None:
            raise ZenohLinkError(f"PosePublisher for {self._key_expr} used outside its `with`")
        message = PoseMessage.from_pose2d(
            pose,
            robot_id=self._robot_id,
            seq=self._next_seq,
            wall_time_s=self._wall_clock(),
            frame_id=self._frame_id,
            session_id=self.session_id,
        )
        self._publisher.put(message.encode())
        self._next_seq += 1
        return message

    def publish_if_due(self, pose: Pose2D, now_s: float) -> PoseMessage | None:
        """Send at most at ``rate_hz`` on the caller's monotonic clock; None when not due.

        The schedule advances by whole periods, so a control loop running at a multiple of
        the pose rate publishes evenly and a late tick does not shift every later one.
        """
        if self._next_due_s is not None and now_s < self._next_due_s:
            return None
        if self._next_due_s is None or now_s - self._next_due_s > self._period_s:
            self._next_due_s = now_s + self._period_s
        else:
            self._next_due_s += self._period_s
        return self.publish(pose)


class Presence:
    """This agent's liveliness token ``swarm/<swarm_id>/alive/<robot_id>``, held while inside."""

    def __init__(self, session: zenoh.Session, *, swarm_id: str, robot_id: str) -> None:
        self._session = session
        self._key_expr = liveliness_key(swarm_id, robot_id)
        self._token: zenoh.LivelinessToken | None = None

    @property
    def key_expr(self) -> str:
        return self._key_expr

    def __enter__(self) -> Self:
        import zenoh

        try:
            self._token = self._session.liveliness().declare_token(self._key_expr)
        except zenoh.ZError as exc:
            raise ZenohLinkError(f"cannot declare liveliness {self._key_expr}: {exc}") from exc
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._token is not None:
            self._token.undeclare()
            self._token = None


_STOP: Final = object()


class MonitoringPublisher:
    """Telemetry and events of one agent, sent from a sender thread so the loop never blocks."""

    def __init__(
        self,
        session: zenoh.Session,
        *,
        swarm_id: str,
        robot_id: str,
        queue_size: int = 1000,
        wall_clock: WallClock = time.time,
    ) -> None:
        self._session = session
        self._robot_id = validate_id(robot_id)
        self._keys = {
            "telemetry": telemetry_key(swarm_id, robot_id),
            "event": event_key(swarm_id, robot_id),
        }
        self._wall_clock = wall_clock
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._next_seq = {"telemetry": 0, "event": 0}
        self._dropped_count = 0
        self._dropped_lock = threading.Lock()  # counted from the loop and the sender thread
        self._sender: threading.Thread | None = None

    @property
    def dropped_count(self) -> int:
        """Messages not sent because the network was stuck and the queue full."""
        return self._dropped_count

    def __enter__(self) -> Self:
        publishers = {
            topic: declare_publisher(self._session, key, MONITORING_DELIVERY)
            for topic, key in self._keys.items()
        }
        self._sender = threading.Thread(
            target=self._send_until_stopped,
            args=(publishers,),
            name=f"monitoring-{self._robot_id}",
            daemon=True,
        )
        self._sender.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._sender is None:
            return
        # Everything already queued is sent before the sender stops: a clean exit loses nothing.
        self._queue.put(_STOP)
        self._sender.join()
        self._sender = None

    def telemetry(self, *, timestamp_s: float, **fields: Any) -> TelemetryMessage:
        """Queue one telemetry message (fields as in TelemetryMessage) and return it.

        Missing values are None (a NaN raises FieldError): e.g. z_measured=None for a dark
        or saturated light reading.
        """
        message = TelemetryMessage(
            robot_id=self._robot_id,
            seq=self._take_seq("telemetry"),
            timestamp_s=timestamp_s,
            wall_time_s=self._wall_clock(),
            **fields,
        )
        self._enqueue("telemetry", message.encode())
        return message

    def event(
        self, *, timestamp_s: float, severity: Severity, code: str, text: str
    ) -> EventMessage:
        """Queue one health event and return it."""
        message = EventMessage(
            robot_id=self._robot_id,
            seq=self._take_seq("event"),
            timestamp_s=timestamp_s,
            wall_time_s=self._wall_clock(),
            severity=severity,
            code=code,
            text=text,
        )
        self._enqueue("event", message.encode())
        return message

    def _take_seq(self, topic: str) -> int:
        seq = self._next_seq[topic]
        self._next_seq[topic] = seq + 1
        return seq

    def _enqueue(self, topic: str, payload: bytes) -> None:
        if self._sender is None:
            raise ZenohLinkError(
                f"MonitoringPublisher for {self._robot_id} used outside its `with`"
            )
        try:
            self._queue.put_nowait((topic, payload))
        except queue.Full:
            self._count_dropped()

    def _count_dropped(self) -> None:
        with self._dropped_lock:
            self._dropped_count += 1

    def _send_until_stopped(self, publishers: dict[str, zenoh.Publisher]) -> None:
        import zenoh

        try:
            while (item := self._queue.get()) is not _STOP:
                topic, payload = item
                try:
                    publishers[topic].put(payload)
                except zenoh.ZError as exc:
                    # The session is closing or a link broke: count it, keep the thread alive.
                    self._count_dropped()
                    _LOG.warning("monitoring %s not sent: %s", self._keys[topic], exc)
        finally:
            for publisher in publishers.values():
                publisher.undeclare()
