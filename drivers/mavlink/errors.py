"""Errors at the MAVLink boundary, each carrying the data a caller or a log line needs.

Everything the driver raises derives from MavlinkError, so the agent can catch one type for
"the flight controller did not do what we asked" and still tell a refused mode change (with
the vehicle's own reason) from a link that never came up.
"""

from __future__ import annotations


class MavlinkError(Exception):
    """Base of every error the MAVLink driver raises."""


class ConnectionSpecError(MavlinkError, ValueError):
    """A connection string pymavlink's syntax does not allow."""

    def __init__(self, connection: str, reason: str) -> None:
        self.connection = connection
        self.reason = reason
        super().__init__(f"connection {connection!r}: {reason}")


class ConnectionOpenError(MavlinkError):
    """The port or socket could not be opened (device missing, port in use, refused)."""

    def __init__(self, connection: str, reason: str) -> None:
        self.connection = connection
        self.reason = reason
        super().__init__(f"cannot open MAVLink connection {connection!r}: {reason}")


class HeartbeatTimeoutError(MavlinkError):
    """No vehicle HEARTBEAT arrived on a connection within the timeout."""

    def __init__(self, connection: str, timeout_s: float, detail: str = "") -> None:
        self.connection = connection
        self.timeout_s = timeout_s
        self.detail = detail
        message = f"no vehicle heartbeat on {connection!r} within {timeout_s:.1f} s"
        super().__init__(message + (f" ({detail})" if detail else ""))


class ProfileMismatchError(MavlinkError):
    """The vehicle's HEARTBEAT does not look like the configured autopilot profile."""

    def __init__(self, profile: str, expected: str, heard: str) -> None:
        self.profile = profile
        self.expected = expected
        self.heard = heard
        super().__init__(f"profile {profile}: expected {expected}, vehicle reports {heard}")


class CommandRefusedError(MavlinkError):
    """The vehicle answered a command with a COMMAND_ACK other than ACCEPTED.

    result is the MAV_RESULT value and result_name its name; reason holds the STATUSTEXT
    lines the vehicle sent around the refusal (ArduPilot explains pre-arm failures and
    refused mode changes that way), empty when it said nothing.
    """

    def __init__(
        self, command: str, result: int, result_name: str, reason: tuple[str, ...]
    ) -> None:
        self.command = command
        self.result = result
        self.result_name = result_name
        self.reason = reason
        why = "; ".join(reason) if reason else "no reason given"
        super().__init__(f"{command} refused: {result_name} ({result}): {why}")


class CommandTimeoutError(MavlinkError):
    """No COMMAND_ACK for a command within the timeout (after its retransmissions)."""

    def __init__(self, command: str, timeout_s: float, attempts: int) -> None:
        self.command = command
        self.timeout_s = timeout_s
        self.attempts = attempts
        super().__init__(f"{command}: no COMMAND_ACK within {timeout_s:.1f} s ({attempts} sent)")


class ModeNotReachedError(MavlinkError):
    """The vehicle acknowledged a mode change but its HEARTBEAT never showed the mode."""

    def __init__(self, mode: str, heard_mode: str | None, timeout_s: float) -> None:
        self.mode = mode
        self.heard_mode = heard_mode
        self.timeout_s = timeout_s
        super().__init__(
            f"mode {mode} acknowledged but heartbeat shows {heard_mode} after {timeout_s:.1f} s"
        )


class ParameterTimeoutError(MavlinkError):
    """A PARAM_REQUEST_READ got no PARAM_VALUE within the timeout."""

    def __init__(self, name: str, timeout_s: float) -> None:
        self.name = name
        self.timeout_s = timeout_s
        super().__init__(f"parameter {name}: no PARAM_VALUE within {timeout_s:.1f} s")


class LinkNotUpError(MavlinkError):
    """An operation that needs the vehicle was asked for while the link is not connected."""

    def __init__(self, connection: str, state: str) -> None:
        self.connection = connection
        self.state = state
        super().__init__(f"MAVLink link {connection!r} is {state}")


class BridgeMismatchError(MavlinkError):
    """The Blimp RC-override bridge's assumptions disagree with the vehicle's parameters."""

    def __init__(self, parameter: str, expected: float, vehicle: float, consequence: str) -> None:
        self.parameter = parameter
        self.expected = expected
        self.vehicle = vehicle
        self.consequence = consequence
        super().__init__(
            f"{parameter} is {vehicle:g} on the vehicle, bridge needs {expected:g}: {consequence}"
        )


class SigningKeyError(MavlinkError, ValueError):
    """A MAVLink 2 signing key that cannot be used (wrong length, unreadable file)."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(f"signing key from {source}: {reason}")


class TelemetryRejectedError(MavlinkError, ValueError):
    """A decoded telemetry message whose values cannot be true (NaN, out of range)."""

    def __init__(self, message_type: str, reason: str) -> None:
        self.message_type = message_type
        self.reason = reason
        super().__init__(f"{message_type} rejected: {reason}")


class FenceUploadError(MavlinkError):
    """The autopilot's fence could not be uploaded, read back or enabled.

    stage names the step that failed (origin, upload, download, verify, parameter,
    unsupported) and reason says how, in words a log line can carry.
    """

    def __init__(self, stage: str, reason: str) -> None:
        self.stage = stage
        self.reason = reason
        super().__init__(f"autopilot fence {stage} failed: {reason}")
