"""The exceptions of the Zenoh boundary: what can go wrong with a key, a payload or a session.

Everything that arrives from the network is validated where it enters (keys and payloads are
decoded here, not deep inside the agent), and a bad input raises one of these, carrying the
key expression and the field involved so the caller can log it and carry on: one robot's
malformed message must never take down a neighbour or the ground station.

    WireError
    ├── KeyExprError          a key expression or an id is not ours / not valid
    ├── MalformedMessageError the payload is not a UTF-8 JSON object of bounded size
    ├── SchemaVersionError    the payload is of a schema version this code does not read
    ├── FieldError            a field is missing, unknown, mistyped, not finite, out of range
    └── IdentityMismatchError the robot id in the payload differs from the one in the key
    ZenohLinkError            opening or using a Zenoh session failed (config, endpoints)
"""

from __future__ import annotations


class WireError(Exception):
    """A key or payload that cannot be used. ``key_expr`` is where it came from, if known."""

    def __init__(self, message: str, *, key_expr: str | None = None) -> None:
        self.key_expr = key_expr
        self.reason = message
        super().__init__(f"{key_expr}: {message}" if key_expr else message)

    def at_key(self, key_expr: str) -> WireError:
        """The same error, now saying which key expression delivered the payload."""
        self.key_expr = key_expr
        self.args = (f"{key_expr}: {self.reason}",)
        return self


class KeyExprError(WireError):
    """A key expression, swarm id or robot id that does not follow the scheme in keys.py."""


class MalformedMessageError(WireError):
    """The payload is not UTF-8, not JSON, not a JSON object, or too large."""


class SchemaVersionError(WireError):
    """The payload's ``schema_version`` is not one this code reads."""

    def __init__(self, found: object, supported: int, *, key_expr: str | None = None) -> None:
        self.found = found
        self.supported = supported
        super().__init__(
            f"schema_version {found!r} is not supported (this code reads {supported})",
            key_expr=key_expr,
        )


class FieldError(WireError):
    """One field of a message is missing, unknown, mistyped, not finite or out of range."""

    def __init__(
        self, field: str, value: object, problem: str, *, key_expr: str | None = None
    ) -> None:
        self.field = field
        self.value = value
        self.problem = problem
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        super().__init__(f"field {field!r} = {shown}: {problem}", key_expr=key_expr)


class IdentityMismatchError(WireError):
    """A payload claims to come from a robot other than the one its key names."""

    def __init__(self, key_robot_id: str, payload_robot_id: str, *, key_expr: str) -> None:
        self.key_robot_id = key_robot_id
        self.payload_robot_id = payload_robot_id
        super().__init__(
            f"payload robot_id {payload_robot_id!r} differs from the key's {key_robot_id!r}",
            key_expr=key_expr,
        )


class ZenohLinkError(Exception):
    """A Zenoh session could not be opened or used; ``endpoint`` names what failed, if known."""

    def __init__(self, message: str, *, endpoint: str | None = None) -> None:
        self.endpoint = endpoint
        super().__init__(f"{message} (endpoint {endpoint})" if endpoint else message)
