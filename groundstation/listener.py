"""The ground station's Zenoh subscriptions: everything under the swarm id, and nothing sent.

Two subscriptions on a session the caller opened: every topic of every robot
(``swarm/<id>/*/*``) and every agent's liveliness token (``swarm/<id>/alive/*``, with
history, so robots already running when the ground station starts are seen at once). The
callbacks only hand samples to the ingest queue. The ground station never publishes and
never declares a queryable: it cannot command a robot, by construction.
"""

from __future__ import annotations

from types import TracebackType
from typing import TYPE_CHECKING, Any

from drivers.zenoh_link.keys import all_liveliness_key, all_topics_key
from groundstation.ingest import SwarmIngest

if TYPE_CHECKING:
    import zenoh


class SwarmListener:
    """Declares the subscriptions on enter and undeclares them on exit."""

    def __init__(self, session: zenoh.Session, swarm_id: str, ingest: SwarmIngest) -> None:
        self._session = session
        self._swarm_id = swarm_id
        self._ingest = ingest
        self._subscribers: list[Any] = []

    def __enter__(self) -> SwarmListener:
        import zenoh

        ingest = self._ingest

        def on_sample(sample: zenoh.Sample) -> None:
            ingest.submit_sample(str(sample.key_expr), sample.payload.to_bytes())

        def on_liveliness(sample: zenoh.Sample) -> None:
            ingest.submit_liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._subscribers.append(
            self._session.declare_subscriber(all_topics_key(self._swarm_id), on_sample)
        )
        self._subscribers.append(
            self._session.liveliness().declare_subscriber(
                all_liveliness_key(self._swarm_id), on_liveliness, history=True
            )
        )
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        for subscriber in reversed(self._subscribers):
            subscriber.undeclare()
        self._subscribers.clear()
