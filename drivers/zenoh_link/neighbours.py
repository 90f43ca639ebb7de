"""The neighbour tracker: other robots' poses from Zenoh, as the relative positions r_j − r_i.

This is the agent's only input from other agents (ALGORITHM.md: geometry only). It
subscribes to ``swarm/<swarm_id>/*/pose`` and to the swarm's liveliness tokens, and nothing
else: telemetry and events cannot reach it, by construction of the key space.

For each other robot it keeps the latest valid pose, stamped with its receive time on the
local monotonic clock (the sender's clock is another machine's and cannot be compared).
A pose is refused when it does not decode (WireError), comes from an id outside the swarm's
roster (when the network is secured and the roster known), is in another frame, or is not newer
than the one held (sequence number not greater: reordered or duplicated); a lower sequence
number is accepted once the held pose is stale, since that is a restarted sender. A robot is
visible while its pose is younger than ``max_pose_age_s`` and its liveliness token is
present (``require_liveliness``); when the token disappears, the robot leaves at once.

    offset_j = r_j − r_i  (north, east) in the shared frame, from the own pose r_i.

Refusals are counted per reason, with the last one kept, so the agent can report them.
Zenoh calls the callbacks on its own threads, hence the lock.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.keys import (
    all_liveliness_key,
    all_poses_key,
    parse_liveliness_key,
    validate_id,
)
from drivers.zenoh_link.messages import PoseMessage
from drivers.zenoh_link.policy import AllVisible, NeighbourPolicy, select_neighbours
from onboard.interfaces import NeighbourOffset, OwnPoseSource, Pose2D

if TYPE_CHECKING:
    import zenoh

_LOG = logging.getLogger(__name__)
MonotonicClock = Callable[[], float]
PoseObserver = Callable[[PoseMessage, float, bool], None]
"""Called with every decoded pose, its receive time and whether it was kept (black box)."""


@dataclass(frozen=True)
class ReceivedPose:
    """A neighbour's pose as received, with the local monotonic receive time."""

    message: PoseMessage
    received_s: float


class PoseBook:
    """The latest pose per robot and who is alive: the tracker's state, without Zenoh.

    Kept apart from the subscriptions so that its rules are testable with exact times.
    """

    def __init__(
        self, *, own_robot_id: str, frame_id: str, max_pose_age_s: float,
        require_liveliness: bool, roster: tuple[str, ...] | None = None,
    ) -> None:
        if not max_pose_age_s > 0:
            raise ValueError(f"max_pose_age_s must be > 0, got {max_pose_age_s}")
        self.own_robot_id = validate_id(own_robot_id)
        self.frame_id = validate_id(frame_id, "frame_id")
        self.max_pose_age_s = max_pose_age_s
        self.require_liveliness = require_liveliness
        self.roster = frozenset(roster) if roster is not None else None
        """The swarm's robot ids (security roster); None: any id may be a neighbour."""
        self.refusals: Counter[str] = Counter()
        self.last_refusal: str | None = None
        self._poses: dict[str, ReceivedPose] = {}
        self._alive: set[str] = set()
        self._lock = threading.Lock()

    def offer(self, message: PoseMessage, received_s: float) -> bool:
        """Keep ``message`` if it is usable and newer; False (and counted) if refused."""
        if message.robot_id == self.own_robot_id:
            return False  # our own pose echoes back through the wildcard: not a neighbour
        if self.roster is not None and message.robot_id not in self.roster:
            self._refuse("unknown_robot", f"{message.robot_id}: not in the swarm's roster")
            return False
        if message.frame_id != self.frame_id:
            self._refuse("frame", f"{message.robot_id}: frame {message.frame_id!r}")
            return False
        with self._lock:
            held = self._poses.get(message.robot_id)
            if held is not None and message.seq <= held.message.seq:
                held_stale = received_s - held.received_s > self.max_pose_age_s
                if not held_stale:
                    self._refuse_locked(
                        "out_of_order",
                        f"{message.robot_id}: seq {message.seq} after {held.message.seq}",
                    )
                    return False
            self._poses[message.robot_id] = ReceivedPose(message, received_s)
        return True

    def refuse_undecodable(self, error: WireError) -> None:
        self._refuse(type(error).__name__, str(error))

    def appeared(self, robot_id: str) -> None:
        if self.roster is not None and robot_id not in self.roster:
            self._refuse("unknown_robot", f"{robot_id}: liveliness token, not in the roster")
            return
        with self._lock:
            self._alive.add(robot_id)

    def disappeared(self, robot_id: str) -> None:
        with self._lock:
            self._alive.discard(robot_id)
            self._poses.pop(robot_id, None)

    def alive_ids(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def visible(self, now_s: float) -> list[ReceivedPose]:
        """Poses younger than max_pose_age_s of robots that are alive; stale ones are dropped."""
        with self._lock:
            stale = [
                robot_id
                for robot_id, held in self._poses.items()
                if now_s - held.received_s > self.max_pose_age_s
            ]
            for robot_id in stale:
                del self._poses[robot_id]
            return [
                held
                for robot_id, held in sorted(self._poses.items())
                if not self.require_liveliness or robot_id in self._alive
            ]

    def offsets_from(self, own: Pose2D, now_s: float) -> list[NeighbourOffset]:
        """r_j − r_i for every visible robot, with the age of its pose."""
        return [
            NeighbourOffset(
                robot_id=held.message.robot_id,
                north_m=held.message.north_m - own.north_m,
                east_m=held.message.east_m - own.east_m,
                age_s=max(0.0, now_s - held.received_s),
            )
            for held in self.visible(now_s)
        ]

    def _refuse(self, reason: str, detail: str) -> None:
        with self._lock:
            self._refuse_locked(reason, detail)

    def _refuse_locked(self, reason: str, detail: str) -> None:
        self.refusals[reason] += 1
        self.last_refusal = detail


class NeighbourTracker:
    """RelativePositionSource over Zenoh: neighbours' offsets from their published poses.

    ``own_pose`` gives r_i; ``monotonic`` must be the clock the agent passes as ``now_s``.
    ``on_pose`` sees every decoded pose as received (for the black-box log); it runs on a
    Zenoh thread, and an exception in it is logged, never allowed to stop the tracking.
    """

    def __init__(
        self,
        session: zenoh.Session,
        *,
        swarm_id: str,
        own_robot_id: str,
        own_pose: OwnPoseSource,
        frame_id: str,
        max_pose_age_s: float,
        policy: NeighbourPolicy | None = None,
        require_liveliness: bool = True,
        roster: tuple[str, ...] | None = None,
        monotonic: MonotonicClock = time.monotonic,
        on_pose: PoseObserver | None = None,
    ) -> None:
        self._session = session
        self._poses_key = all_poses_key(swarm_id)
        self._liveliness_key = all_liveliness_key(swarm_id)
        self._own_pose = own_pose
        self._policy: NeighbourPolicy = policy if policy is not None else AllVisible()
        self._monotonic = monotonic
        self._pose_observer = on_pose
        self.book = PoseBook(
            own_robot_id=own_robot_id,
            frame_id=frame_id,
            max_pose_age_s=max_pose_age_s,
            require_liveliness=require_liveliness,
            roster=roster,
        )
        self._subscribers: list[Any] = []

    @property
    def subscribed_key_exprs(self) -> tuple[str, str]:
        """What this tracker listens to: poses, and liveliness tokens."""
        return (self._poses_key, self._liveliness_key)

    def __enter__(self) -> Self:
        import zenoh

        try:
            self._subscribers.append(
                self._session.liveliness().declare_subscriber(
                    self._liveliness_key, self._on_liveliness, history=True
                )
            )
            self._subscribers.append(
                self._session.declare_subscriber(self._poses_key, self._on_pose)
            )
        except zenoh.ZError as exc:
            self.__exit__(None, None, None)
            raise ZenohLinkError(f"cannot subscribe to {self._poses_key}: {exc}") from exc
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers.clear()

    def neighbour_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """N_i under the policy, as offsets r_j − r_i; empty until the own pose is known."""
        own = self._own_pose.latest_pose()
        if own is None:
            return []
        return select_neighbours(self.book.offsets_from(own, now_s), self._policy)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        import zenoh

        received_s = self._monotonic()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            message = PoseMessage.decode(sample.payload.to_bytes(), str(sample.key_expr))
        except WireError as error:
            self.book.refuse_undecodable(error)
            return
        kept = self.book.offer(message, received_s)
        if self._pose_observer is not None:
            try:
                self._pose_observer(message, received_s, kept)
            except Exception:  # the observer's failure must not stop pose tracking
                _LOG.exception("pose observer failed on %s", sample.key_expr)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        import zenoh

        try:
            robot_id = parse_liveliness_key(str(sample.key_expr)).robot_id
        except WireError as error:
            self.book.refuse_undecodable(error)
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self.book.appeared(robot_id)
        else:
            _LOG.info("neighbour %s left (liveliness token gone)", robot_id)
            self.book.disappeared(robot_id)
