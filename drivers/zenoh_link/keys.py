"""The swarm's Zenoh key expressions, defined once for the agents and the ground station.

    swarm/<swarm_id>/<robot_id>/pose       geometry: the ONLY topic an agent subscribes to
    swarm/<swarm_id>/<robot_id>/telemetry  monitoring: field values, filter, body frame, loop
    swarm/<swarm_id>/<robot_id>/event      monitoring: health events and warnings
    swarm/<swarm_id>/alive/<robot_id>      liveliness token: present while the agent runs

The communication-free strategy (docs/algorithm.md) lets agents share geometry only, so the
split is in the key space itself: an agent's subscription is ``swarm/<swarm_id>/*/pose``,
which cannot match a monitoring key. Liveliness tokens live under their own ``alive``
segment, which is therefore reserved and cannot be a robot id.

Ids are short ASCII tokens (letters, digits, ``_`` and ``-``, starting with a letter or
digit): they must not contain the key-expression metacharacters ``/ * $ ? #``, which would
let one robot's id match another's keys.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final, Literal, get_args

from drivers.zenoh_link.errors import KeyExprError

ROOT: Final = "swarm"
LIVELINESS_SEGMENT: Final = "alive"

Topic = Literal["pose", "telemetry", "event"]
TOPICS: Final[tuple[Topic, ...]] = get_args(Topic)
MONITORING_TOPICS: Final[tuple[Topic, ...]] = ("telemetry", "event")

ID_PATTERN: Final = r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$"
_ID_RE: Final = re.compile(ID_PATTERN)
_RESERVED_IDS: Final = frozenset({LIVELINESS_SEGMENT, *TOPICS})


def validate_id(value: object, what: str = "robot_id") -> str:
    """Return ``value`` if it is a usable swarm or robot id, else raise KeyExprError."""
    if not isinstance(value, str) or not _ID_RE.fullmatch(value):
        raise KeyExprError(
            f"{what} {value!r} must be 1-64 characters of letters, digits, '_' or '-', "
            "starting with a letter or digit"
        )
    if value in _RESERVED_IDS:
        raise KeyExprError(f"{what} {value!r} is reserved in the key space")
    return value


def topic_key(swarm_id: str, robot_id: str, topic: Topic) -> str:
    """The key one robot publishes ``topic`` on."""
    if topic not in TOPICS:
        raise KeyExprError(f"unknown topic {topic!r}; expected one of {', '.join(TOPICS)}")
    return f"{ROOT}/{validate_id(swarm_id, 'swarm_id')}/{validate_id(robot_id)}/{topic}"


def pose_key(swarm_id: str, robot_id: str) -> str:
    return topic_key(swarm_id, robot_id, "pose")


def telemetry_key(swarm_id: str, robot_id: str) -> str:
    return topic_key(swarm_id, robot_id, "telemetry")


def event_key(swarm_id: str, robot_id: str) -> str:
    return topic_key(swarm_id, robot_id, "event")


def liveliness_key(swarm_id: str, robot_id: str) -> str:
    """The liveliness token an agent declares for as long as it runs."""
    return (
        f"{ROOT}/{validate_id(swarm_id, 'swarm_id')}/{LIVELINESS_SEGMENT}/{validate_id(robot_id)}"
    )


def all_poses_key(swarm_id: str) -> str:
    """What an agent subscribes to: every robot's pose, and nothing else."""
    return f"{ROOT}/{validate_id(swarm_id, 'swarm_id')}/*/pose"


def all_topics_key(swarm_id: str, topic: Topic | None = None) -> str:
    """What the ground station subscribes to: one topic of every robot, or all of them."""
    if topic is not None and topic not in TOPICS:
        raise KeyExprError(f"unknown topic {topic!r}; expected one of {', '.join(TOPICS)}")
    return f"{ROOT}/{validate_id(swarm_id, 'swarm_id')}/*/{topic or '*'}"


def all_liveliness_key(swarm_id: str) -> str:
    """Every agent's liveliness token in the swarm."""
    return f"{ROOT}/{validate_id(swarm_id, 'swarm_id')}/{LIVELINESS_SEGMENT}/*"


@dataclass(frozen=True)
class TopicKey:
    """A parsed ``swarm/<swarm_id>/<robot_id>/<topic>`` key."""

    swarm_id: str
    robot_id: str
    topic: Topic

    def __str__(self) -> str:
        return topic_key(self.swarm_id, self.robot_id, self.topic)


@dataclass(frozen=True)
class LivelinessKey:
    """A parsed ``swarm/<swarm_id>/alive/<robot_id>`` key."""

    swarm_id: str
    robot_id: str

    def __str__(self) -> str:
        return liveliness_key(self.swarm_id, self.robot_id)


def _segments(key_expr: object) -> list[str]:
    if not isinstance(key_expr, str):
        raise KeyExprError(f"key expression {key_expr!r} is not a string")
    parts = key_expr.split("/")
    if len(parts) != 4 or parts[0] != ROOT:
        raise KeyExprError(f"expected {ROOT}/<swarm_id>/.../..., got {key_expr!r}")
    return parts


def parse_topic_key(key_expr: str) -> TopicKey:
    """Split a concrete topic key into its ids and topic; KeyExprError if it is not one."""
    _, swarm_id, robot_id, topic = _segments(key_expr)
    try:
        validate_id(swarm_id, "swarm_id")
        validate_id(robot_id)
    except KeyExprError as exc:
        raise exc.at_key(key_expr) from None
    if topic not in TOPICS:
        raise KeyExprError(f"unknown topic {topic!r}", key_expr=key_expr)
    return TopicKey(swarm_id, robot_id, topic)


def parse_liveliness_key(key_expr: str) -> LivelinessKey:
    """Split a liveliness token's key into swarm and robot id; KeyExprError if it is not one."""
    _, swarm_id, segment, robot_id = _segments(key_expr)
    if segment != LIVELINESS_SEGMENT:
        raise KeyExprError("not a liveliness key", key_expr=key_expr)
    try:
        validate_id(swarm_id, "swarm_id")
        validate_id(robot_id)
    except KeyExprError as exc:
        raise exc.at_key(key_expr) from None
    return LivelinessKey(swarm_id, robot_id)
