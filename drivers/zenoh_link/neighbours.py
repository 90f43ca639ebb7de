"""The neighbour tracker: other robots' poses from Zenoh, as the relative positions r_j − r_i.

This is the agent's only input from other agents (docs/algorithm.md: geometry only). It
subscribes to ``swarm/<swarm_id>/*/pose`` and to the swarm's liveliness tokens, and nothing
else: telemetry and events cannot reach it, by construction of the key space.

For each other robot it keeps the latest valid pose, stamped with its receive time on the
local monotonic clock (the sender's monotonic clock is another machine's and cannot be
compared; only its wall clock, synchronised, is, for the pose's latency below).
A pose is refused when it does not decode (WireError), comes from an id outside the swarm's
roster (when the network is secured and the roster known), is in another frame, or is
implausible (docs/security.md, "Plausibility"):

- outside the arena by more than its margin (``outside_arena``);
- a move from the held pose no robot could make: |Δr| > v_max (Δt + allowance) + jitter,
  Δt between the two arrivals (``implausible_speed``);
- not newer than the held one from the same sender: sequence number not greater, i.e.
  reordered, duplicated or poisoned (``out_of_order``);
- from another sender (``session_id``) while the held one is live (``other_source``): a
  restarted robot's new session takes over once the old one's pose is stale
  (``max_pose_age_s``), or at once when its liveliness token went, and starts its sequence
  afresh; two senders for longer than twice that are two processes claiming one id
  (``duplicate_source``, an alarm: ``duplicate_ids``).

A robot is visible while its pose is younger than ``max_pose_age_s`` and its liveliness token
is present (``require_liveliness``); when the token disappears, the robot leaves at once.

    offset_j = r_j + v_j τ_j − r_i  (north, east) in the shared frame, from the own pose r_i,

τ_j the age of the neighbour's pose (docs/netlab.md, "Latency"): carried forward along its
own velocity to now, since on a real network a pose is tens of milliseconds old when it
arrives and the safety filter's barriers act on it at several hertz (uncompensated, 100 ms
of latency set the default mission circling for good). The age is the local time since it
arrived plus its network latency, measured at arrival on the wall clocks the swarm keeps
synchronised (chrony); where a sender's clock reads ahead of ours by more than the tolerance
its latency is unknown and only the local age is carried forward (logged once per robot). A
pose older than ``max_pose_age_s`` when it arrives (the backlog of a stalled link) is refused
(``stale_on_arrival``): no agent acts on where a robot was that long ago.
Bounded against a liar: the carried age by ``Extrapolation.max_s``, the velocity by the
plausible speed. Off (``Extrapolation`` None): offset_j = r_j − r_i as received.

Refusals are counted per reason, with the last one kept, so the agent can report them in its
telemetry; the log says each reason once and then sums it at most every 10 s.
Zenoh calls the callbacks on its own threads, hence the lock.
"""

from __future__ import annotations

import logging
import math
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
from drivers.zenoh_link.messages import PoseMessage, WireDecoder
from drivers.zenoh_link.policy import AllVisible, NeighbourPolicy, select_neighbours
from onboard.arena import Arena
from onboard.interfaces import NeighbourOffset, OwnPoseSource, Pose2D

if TYPE_CHECKING:
    import zenoh

_LOG = logging.getLogger(__name__)
MonotonicClock = Callable[[], float]
PoseObserver = Callable[[PoseMessage, float, bool], None]
"""Called with every decoded pose, its receive time and whether it was kept (black box)."""


@dataclass(frozen=True)
class ReceivedPose:
    """A neighbour's pose as received, with the local monotonic receive time and its network
    latency as measured then (None: unknown, the sender's clock disagrees with ours)."""

    message: PoseMessage
    received_s: float
    network_latency_s: float | None = None


@dataclass(frozen=True)
class Extrapolation:
    """How a neighbour's pose is carried forward to now along its velocity (module doc).

    max_s: the longest it is carried; clock_tolerance_s: how far ahead of ours a sender's wall
    clock may read (a latency below zero by at most this is taken as zero, beyond it as
    unknown)."""

    max_s: float = 0.5
    clock_tolerance_s: float = 0.05

    def __post_init__(self) -> None:
        if not (self.max_s >= 0 and self.clock_tolerance_s >= 0):
            raise ValueError(f"extrapolation bounds must be >= 0, got {self}")

    def network_latency_s(self, sent_wall_s: float, received_wall_s: float) -> float | None:
        """How long the pose was on its way; None when the sender's clock reads ahead of
        ours by more than the tolerance (its latency cannot be told)."""
        latency = received_wall_s - sent_wall_s
        return None if latency < -self.clock_tolerance_s else max(0.0, latency)


@dataclass(frozen=True)
class Plausibility:
    """What a neighbour's pose must satisfy beyond decoding (agent_config.PosePlausibility).

    arena: poses outside it by more than its margin are refused; None: no bounds check.
    A move from the held pose longer than max_speed_mps x (dt + latency_allowance_s) +
    position_jitter_m is refused; dt is the time between the two arrivals on our clock.
    """

    arena: Arena | None = None
    max_speed_mps: float = 3.0
    position_jitter_m: float = 0.5
    latency_allowance_s: float = 0.25

    def reachable_m(self, dt_s: float) -> float:
        return self.max_speed_mps * (max(0.0, dt_s) + self.latency_allowance_s) + (
            self.position_jitter_m
        )


@dataclass
class _Contender:
    """Poses for a robot id from another sender than the one held, while that one is live."""

    session_id: str | None
    first_s: float
    last_s: float


REFUSAL_LOG_PERIOD_S = 10.0
"""A reason's refusals are logged once when first seen, then summed at most this often."""


class PoseBook:
    """The latest pose per robot and who is alive: the tracker's state, without Zenoh.

    Kept apart from the subscriptions so that its rules are testable with exact times.
    """

    def __init__(
        self,
        *,
        own_robot_id: str,
        frame_id: str,
        max_pose_age_s: float,
        require_liveliness: bool,
        roster: tuple[str, ...] | None = None,
        plausibility: Plausibility | None = None,
        extrapolation: Extrapolation | None = None,
    ) -> None:
        if not max_pose_age_s > 0:
            raise ValueError(f"max_pose_age_s must be > 0, got {max_pose_age_s}")
        self.own_robot_id = validate_id(own_robot_id)
        self.frame_id = validate_id(frame_id, "frame_id")
        self.max_pose_age_s = max_pose_age_s
        self.require_liveliness = require_liveliness
        self.roster = frozenset(roster) if roster is not None else None
        """The swarm's robot ids (security roster); None: any id may be a neighbour."""
        self.plausibility = plausibility if plausibility is not None else Plausibility()
        self.extrapolation = extrapolation
        """None: offsets as received, not carried forward."""
        self._unsynchronised: set[str] = set()  # robots whose clock disagreement was logged
        self.duplicate_after_s = 2.0 * max_pose_age_s
        """Two senders for one id for this long is not a restart (that takes max_pose_age_s)."""
        self.refusals: Counter[str] = Counter()
        self.last_refusal: str | None = None
        self._poses: dict[str, ReceivedPose] = {}
        self._alive: set[str] = set()
        self._contenders: dict[str, _Contender] = {}
        self._duplicates: dict[str, float] = {}  # robot id -> when the second sender was last seen
        self._logged: dict[str, tuple[float, int]] = {}  # reason -> (last log time, count then)
        self._lock = threading.Lock()

    def offer(
        self, message: PoseMessage, received_s: float, received_wall_s: float | None = None
    ) -> bool:
        """Keep ``message`` if it is usable and newer; False (and counted) if refused.
        ``received_wall_s``: our wall clock at arrival, for its network latency (None:
        unknown)."""
        robot_id = message.robot_id
        if robot_id == self.own_robot_id:
            return False  # our own pose echoes back through the wildcard: not a neighbour
        refusal = self._refusal_on_its_own(message)
        # Measured only for a pose from the swarm, so an invented id never reaches the log.
        latency_s = None if refusal else self._network_latency_s(message, received_wall_s)
        if refusal is None and latency_s is not None and latency_s > self.max_pose_age_s:
            # A link that stalled delivers its backlog at once: each pose is "new" to the
            # arrival clock but older than any this agent may act on (or the sender's clock
            # is behind ours by that much). Used, it steered the swarm by where robots were.
            refusal = (
                "stale_on_arrival",
                f"{robot_id}: {latency_s:.2f} s old on arrival, beyond max_pose_age_s "
                f"{self.max_pose_age_s:g} s (a stalled link; or its clock is behind ours: "
                "synchronise the swarm's clocks)",
            )
        if refusal is not None:
            self._refuse(*refusal, received_s)
            return False
        with self._lock:
            held = self._poses.get(robot_id)
            if held is not None and received_s - held.received_s <= self.max_pose_age_s:
                refusal = self._judge_against_held(message, held, received_s)
                if refusal is not None:
                    self._refuse_locked(*refusal, received_s)
                    return False
            elif held is not None and held.message.session_id != message.session_id:
                # The held sender went quiet and another took over: a restart, a new seq.
                self._contenders.pop(robot_id, None)
            self._poses[robot_id] = ReceivedPose(message, received_s, latency_s)
        return True

    def _refusal_on_its_own(self, message: PoseMessage) -> tuple[str, str] | None:
        """Why ``message`` is refused whatever pose is held (reason, detail), or None."""
        robot_id = message.robot_id
        if self.roster is not None and robot_id not in self.roster:
            return "unknown_robot", f"{robot_id}: not in the swarm's roster"
        if message.frame_id != self.frame_id:
            return "frame", f"{robot_id}: frame {message.frame_id!r}"
        arena = self.plausibility.arena
        if arena is not None and not arena.contains(message.north_m, message.east_m):
            return (
                "outside_arena",
                f"{robot_id}: at ({message.north_m:.1f}, {message.east_m:.1f}) m, outside the "
                "arena",
            )
        return None

    def _judge_against_held(
        self, message: PoseMessage, held: ReceivedPose, received_s: float
    ) -> tuple[str, str] | None:
        """Why ``message`` cannot follow the live ``held`` pose, or None if it can."""
        robot_id = message.robot_id
        if message.session_id != held.message.session_id:
            contender = self._contenders.get(robot_id)
            if (
                contender is None
                or contender.session_id != message.session_id
                or received_s - contender.last_s > self.max_pose_age_s
            ):
                contender = _Contender(message.session_id, received_s, received_s)
                self._contenders[robot_id] = contender
            contender.last_s = received_s
            if contender.last_s - contender.first_s >= self.duplicate_after_s:
                self._duplicates[robot_id] = received_s
                return (
                    "duplicate_source",
                    f"{robot_id}: two senders at once (sessions "
                    f"{held.message.session_id} and {message.session_id})",
                )
            return (
                "other_source",
                f"{robot_id}: session {message.session_id} while {held.message.session_id} is live",
            )
        if message.seq <= held.message.seq:
            return ("out_of_order", f"{robot_id}: seq {message.seq} after {held.message.seq}")
        moved_m = math.hypot(
            message.north_m - held.message.north_m, message.east_m - held.message.east_m
        )
        dt_s = received_s - held.received_s
        if moved_m > self.plausibility.reachable_m(dt_s):
            return ("implausible_speed", f"{robot_id}: moved {moved_m:.2f} m in {dt_s:.2f} s")
        return None

    def refuse_undecodable(self, error: WireError, received_s: float | None = None) -> None:
        self._refuse(type(error).__name__, str(error), received_s)

    def appeared(self, robot_id: str, now_s: float | None = None) -> None:
        if self.roster is not None and robot_id not in self.roster:
            self._refuse("unknown_robot", f"{robot_id}: liveliness token, not in the roster", now_s)
            return
        with self._lock:
            self._alive.add(robot_id)

    def disappeared(self, robot_id: str) -> None:
        with self._lock:
            self._alive.discard(robot_id)
            self._poses.pop(robot_id, None)  # its next session starts its seq afresh
            self._contenders.pop(robot_id, None)

    def alive_ids(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._alive)

    def duplicate_ids(self, now_s: float) -> frozenset[str]:
        """Robot ids that two senders claimed within the last ``duplicate_after_s``."""
        with self._lock:
            for robot_id, seen_s in list(self._duplicates.items()):
                if now_s - seen_s > self.duplicate_after_s:
                    del self._duplicates[robot_id]
            return frozenset(self._duplicates)

    def refusal_counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self.refusals)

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
        """r_j (+ v_j τ_j) − r_i for every visible robot, with the age τ_j of its pose
        (since it was sent, where the clocks agree; else since it arrived)."""
        offsets = []
        for held in self.visible(now_s):
            message = held.message
            age_s = max(0.0, now_s - held.received_s) + (held.network_latency_s or 0.0)
            ahead_n, ahead_e = self._carried_m(message, age_s)
            offsets.append(
                NeighbourOffset(
                    robot_id=message.robot_id,
                    north_m=message.north_m + ahead_n - own.north_m,
                    east_m=message.east_m + ahead_e - own.east_m,
                    age_s=age_s,
                    vn_mps=message.vn_mps,
                    ve_mps=message.ve_mps,
                    altitude_band_m=message.altitude_band_m,
                )
            )
        return offsets

    def _carried_m(self, message: PoseMessage, age_s: float) -> tuple[float, float]:
        """How far the pose is carried forward (north, east): its velocity, at most the
        plausible speed, for its age, at most Extrapolation.max_s."""
        if self.extrapolation is None:
            return 0.0, 0.0
        speed = math.hypot(message.vn_mps, message.ve_mps)
        if not speed > 0.0:
            return 0.0, 0.0
        scale = min(age_s, self.extrapolation.max_s) * min(
            1.0, self.plausibility.max_speed_mps / speed
        )
        return message.vn_mps * scale, message.ve_mps * scale

    def _network_latency_s(
        self, message: PoseMessage, received_wall_s: float | None
    ) -> float | None:
        if self.extrapolation is None or received_wall_s is None:
            return None
        latency = self.extrapolation.network_latency_s(message.wall_time_s, received_wall_s)
        if latency is None and message.robot_id not in self._unsynchronised:
            self._unsynchronised.add(message.robot_id)
            _LOG.warning(
                "%s: its clock reads %+.3f s ahead of ours: its poses are carried forward by "
                "their local age only; synchronise the swarm's clocks (chrony)",
                message.robot_id,
                message.wall_time_s - received_wall_s,
            )
        return latency

    def _refuse(self, reason: str, detail: str, now_s: float | None) -> None:
        with self._lock:
            self._refuse_locked(reason, detail, now_s)

    def _refuse_locked(self, reason: str, detail: str, now_s: float | None) -> None:
        self.refusals[reason] += 1
        self.last_refusal = detail
        count = self.refusals[reason]
        logged = self._logged.get(reason)
        if logged is None:
            self._logged[reason] = (now_s if now_s is not None else 0.0, count)
            _LOG.warning("neighbour pose refused (%s): %s", reason, detail)
        elif now_s is not None and now_s - logged[0] >= REFUSAL_LOG_PERIOD_S:
            # Bounded: a flood of bad poses is one line per reason per period, not one each.
            self._logged[reason] = (now_s, count)
            _LOG.warning(
                "%d neighbour poses refused (%s) in the last %.0f s, %d in all; last: %s",
                count - logged[1],
                reason,
                now_s - logged[0],
                count,
                detail,
            )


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
        plausibility: Plausibility | None = None,
        extrapolation: Extrapolation | None = None,
        monotonic: MonotonicClock = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        on_pose: PoseObserver | None = None,
    ) -> None:
        self._session = session
        self._poses_key = all_poses_key(swarm_id)
        self._liveliness_key = all_liveliness_key(swarm_id)
        self._own_pose = own_pose
        self._policy: NeighbourPolicy = policy if policy is not None else AllVisible()
        self._monotonic = monotonic
        self._wall_clock = wall_clock
        self._pose_observer = on_pose
        # Every other robot's pose arrives here at the pose rate: N - 1 decodes per tick,
        # the agent's largest cost in a large swarm, so the fast decoder (the same verdict
        # as PoseMessage.decode for every payload: messages.WireDecoder).
        self._decoder = WireDecoder()
        self.book = PoseBook(
            own_robot_id=own_robot_id,
            frame_id=frame_id,
            max_pose_age_s=max_pose_age_s,
            require_liveliness=require_liveliness,
            roster=roster,
            plausibility=plausibility,
            extrapolation=extrapolation,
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

    def all_offsets(self, now_s: float) -> list[NeighbourOffset]:
        """Every robot tracked and fresh, as offsets r_j − r_i (the safety filter's view)."""
        own = self._own_pose.latest_pose()
        return [] if own is None else self.book.offsets_from(own, now_s)

    def refusal_counts(self) -> dict[str, int]:
        """Poses refused so far, by reason (for the agent's telemetry)."""
        return self.book.refusal_counts()

    def duplicate_ids(self, now_s: float) -> frozenset[str]:
        """Robot ids two senders claim right now (an alarm; see PoseBook)."""
        return self.book.duplicate_ids(now_s)

    def _on_pose(self, sample: zenoh.Sample) -> None:
        import zenoh

        received_s, received_wall_s = self._monotonic(), self._wall_clock()
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            message = self._decoder.decode(str(sample.key_expr), sample.payload.to_bytes())
        except WireError as error:
            self.book.refuse_undecodable(error, received_s)
            return
        if not isinstance(message, PoseMessage):  # a pose key carries a pose: never here
            return
        kept = self.book.offer(message, received_s, received_wall_s)
        if self._pose_observer is not None:
            try:
                self._pose_observer(message, received_s, kept)
            except Exception:  # the observer's failure must not stop pose tracking
                _LOG.exception("pose observer failed on %s", sample.key_expr)

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        import zenoh

        now_s = self._monotonic()
        try:
            robot_id = parse_liveliness_key(str(sample.key_expr)).robot_id
        except WireError as error:
            self.book.refuse_undecodable(error, now_s)
            return
        if sample.kind == zenoh.SampleKind.PUT:
            self.book.appeared(robot_id, now_s)
        else:
            _LOG.info("neighbour %s left (liveliness token gone)", robot_id)
            self.book.disappeared(robot_id)
