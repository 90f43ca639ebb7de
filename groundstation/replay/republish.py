"""Re-publishing a recorded run on Zenoh, on its original schedule or faster.

Each record's payload goes out unchanged (the original seq, timestamps and values) on the
key of its robot and topic, at (log time − first log time) / speed after the start, so a
ground station subscribed to that swarm id watches the old run as if it were live. Each
replayed robot holds a liveliness token from its first message to the end of the replay,
as its agent did.

Safety: recorded *poses* published into a live swarm would be taken by real agents as
neighbours and move them. The replay therefore goes to its own swarm id (``replay`` unless
told otherwise), and before publishing anything the republisher looks for agents' liveliness
tokens on the target swarm id and refuses if any robot there is alive.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from drivers.zenoh_link.errors import WireError, ZenohLinkError
from drivers.zenoh_link.keys import (
    Topic,
    all_liveliness_key,
    liveliness_key,
    parse_liveliness_key,
    topic_key,
)
from drivers.zenoh_link.publish import MONITORING_DELIVERY, declare_publisher
from groundstation.replay.recording import ReplayRecord

if TYPE_CHECKING:
    import zenoh

DEFAULT_REPLAY_SWARM_ID = "replay"
NS_PER_S = 1e9


class LiveSwarmError(ZenohLinkError):
    """Agents are alive on the target swarm id: replayed poses would steer real robots."""

    def __init__(self, swarm_id: str, robot_ids: list[str]) -> None:
        self.swarm_id = swarm_id
        self.robot_ids = robot_ids
        super().__init__(
            f"robots {', '.join(robot_ids)} are alive on swarm {swarm_id!r}; refusing to "
            "re-publish recorded poses into a live swarm (choose another --swarm-id)"
        )


@dataclass(frozen=True)
class RepublishResult:
    messages: int
    duration_s: float
    max_lateness_s: float


def live_robots(session: zenoh.Session, swarm_id: str, timeout_s: float = 1.0) -> list[str]:
    """Robot ids whose liveliness token is present on ``swarm_id`` now."""
    robots = []
    for reply in session.liveliness().get(all_liveliness_key(swarm_id), timeout=timeout_s):
        if reply.ok is None:
            continue
        try:
            robots.append(parse_liveliness_key(str(reply.ok.key_expr)).robot_id)
        except WireError:
            continue  # not one of our tokens
    return sorted(set(robots))


class Republisher:
    """Publishes records on a session it is given; ``stop`` ends a replay early."""

    def __init__(
        self,
        session: zenoh.Session,
        swarm_id: str,
        speed: float = 1.0,
        monotonic: Callable[[], float] = time.monotonic,
    ) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self._session = session
        self._swarm_id = swarm_id
        self._speed = speed
        self._monotonic = monotonic
        self._stop = threading.Event()
        self._publishers: dict[tuple[str, str], Any] = {}
        self._tokens: dict[str, Any] = {}

    def stop(self) -> None:
        self._stop.set()

    def check_not_live(self) -> None:
        """Raise LiveSwarmError if any agent is alive on the target swarm id."""
        robots = live_robots(self._session, self._swarm_id)
        if robots:
            raise LiveSwarmError(self._swarm_id, robots)

    def run(self, records: Iterable[ReplayRecord]) -> RepublishResult:
        """Publish every record on schedule; returns what was sent and how late it ran."""
        self.check_not_live()
        started_s = self._monotonic()
        origin_ns: int | None = None
        sent = 0
        max_late_s = 0.0
        try:
            for record in records:
                if origin_ns is None:
                    origin_ns = record.log_time_ns
                due_s = started_s + (record.log_time_ns - origin_ns) / NS_PER_S / self._speed
                wait_s = due_s - self._monotonic()
                if wait_s > 0 and self._stop.wait(wait_s):
                    break
                if self._stop.is_set():
                    break
                max_late_s = max(max_late_s, self._monotonic() - due_s)
                self._publisher(record.robot_id, record.topic).put(record.payload)
                sent += 1
        finally:
            for publisher in self._publishers.values():
                publisher.undeclare()
            self._publishers.clear()
            for token in self._tokens.values():
                token.undeclare()
            self._tokens.clear()
        return RepublishResult(sent, self._monotonic() - started_s, max_late_s)

    def _publisher(self, robot_id: str, topic: Topic) -> Any:
        publisher = self._publishers.get((robot_id, topic))
        if publisher is None:
            if robot_id not in self._tokens:
                # As a live agent would: present from its first message to the end.
                key = liveliness_key(self._swarm_id, robot_id)
                self._tokens[robot_id] = self._session.liveliness().declare_token(key)
            key = topic_key(self._swarm_id, robot_id, topic)
            publisher = declare_publisher(self._session, key, MONITORING_DELIVERY)
            self._publishers[(robot_id, topic)] = publisher
        return publisher
