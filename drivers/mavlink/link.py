"""Link health: is the flight controller still there, and how well is it heard?

The agent must act when its flight controller goes silent (stop streaming, hold, report),
so the driver keeps an explicit state instead of leaving callers to guess from timestamps:

    CONNECTING --vehicle heartbeat--> CONNECTED --no heartbeat for N intervals--> LOST
    LOST --(stream transports reopened every reconnect interval)--> heartbeat --> CONNECTED
    any --close()--> CLOSED

Loss is declared once ``loss_heartbeats`` (default 3) heartbeat intervals pass without a
vehicle HEARTBEAT, i.e. within three missed heartbeats at ArduPilot's and PX4's 1 Hz. The
monitor is pure: it is told the time and the messages, so it is tested without sockets.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass


class LinkState(enum.Enum):
    """What the agent may expect of the link right now."""

    CONNECTING = "connecting"
    """Transport open, no vehicle heartbeat yet: do not command."""
    CONNECTED = "connected"
    """Vehicle heartbeats are fresh: setpoints are being delivered."""
    LOST = "lost"
    """Heartbeats stopped: streaming is paused, the vehicle's own timeout stops it; the
    driver is reconnecting. Hold, and re-take control once CONNECTED again if needed."""
    CLOSED = "closed"
    """The driver was closed."""


@dataclass(frozen=True)
class LinkHealth:
    """A snapshot of the link for logs, the ground station and the agent's decisions."""

    connection: str
    state: LinkState
    heartbeat_age_s: float | None
    """Seconds since the last vehicle HEARTBEAT, None if none was ever heard."""
    message_rates_hz: Mapping[str, float]
    """Received messages per second over the last rate window, by message type."""
    losses: int
    reconnections: int
    transport_reopens: int
    unsigned_rejected: int
    bad_signature_rejected: int
    telemetry_rejected: int
    malformed_frames: int
    sent_setpoints: int
    in_control: bool = False
    """The vehicle's HEARTBEAT shows the profile's velocity mode (and armed, if arming)."""
    foreign_address_rejected: int = 0
    """UDP datagrams dropped unparsed for coming from another address than the vehicle's."""
    foreign_system_rejected: int = 0
    """Frames from other system ids than the vehicle's, once it is known."""
    vehicle_signs: bool = False
    """The vehicle's frames carry MAVLink 2 signatures (checked only with our key set)."""
    message_interval_failures: tuple[str, ...] = ()
    """SET_MESSAGE_INTERVAL requests at open() that the vehicle did not accept, with why."""


class RateMeter:
    """Messages per second by type, counted over a sliding window."""

    def __init__(self, window_s: float = 2.0) -> None:
        if window_s <= 0:
            raise ValueError(f"rate window must be positive, got {window_s}")
        self.window_s = window_s
        self._arrivals: dict[str, deque[float]] = {}

    def record(self, message_type: str, now_s: float) -> None:
        arrivals = self._arrivals.setdefault(message_type, deque())
        arrivals.append(now_s)
        self._prune(arrivals, now_s)

    def _prune(self, arrivals: deque[float], now_s: float) -> None:
        while arrivals and arrivals[0] <= now_s - self.window_s:
            arrivals.popleft()

    def rates_hz(self, now_s: float) -> dict[str, float]:
        rates = {}
        for message_type, arrivals in self._arrivals.items():
            self._prune(arrivals, now_s)
            if arrivals:
                rates[message_type] = len(arrivals) / self.window_s
        return rates


class LinkMonitor:
    """The link state machine, driven by vehicle heartbeats and the clock."""

    def __init__(self, heartbeat_interval_s: float = 1.0, loss_heartbeats: int = 3) -> None:
        if heartbeat_interval_s <= 0 or loss_heartbeats < 1:
            raise ValueError("heartbeat interval must be positive and loss_heartbeats >= 1")
        self.loss_after_s = heartbeat_interval_s * loss_heartbeats
        self.state = LinkState.CONNECTING
        self.last_heartbeat_s: float | None = None
        self.losses = 0
        self.reconnections = 0
        """LOST -> CONNECTED transitions: the vehicle was heard again after a loss."""
        self.transport_reopens = 0
        self.lost_since_s: float | None = None

    def heartbeat_age_s(self, now_s: float) -> float | None:
        return None if self.last_heartbeat_s is None else now_s - self.last_heartbeat_s

    def on_vehicle_heartbeat(self, now_s: float) -> LinkState:
        """A vehicle heartbeat arrived; returns the new state."""
        if self.state is LinkState.CLOSED:
            return self.state
        self.last_heartbeat_s = now_s
        if self.state is LinkState.LOST:
            self.reconnections += 1
        self.state = LinkState.CONNECTED
        self.lost_since_s = None
        return self.state

    def update(self, now_s: float) -> LinkState:
        """Declare loss once the heartbeat is older than loss_heartbeats intervals."""
        if self.state is LinkState.CONNECTED:
            age = self.heartbeat_age_s(now_s)
            if age is not None and age > self.loss_after_s:
                self.state = LinkState.LOST
                self.losses += 1
                self.lost_since_s = now_s
        return self.state

    def on_transport_failed(self, now_s: float) -> LinkState:
        """The transport itself failed (TCP reset, serial unplugged): lost at once."""
        if self.state is LinkState.CONNECTED:
            self.losses += 1
        if self.state is not LinkState.CLOSED:
            self.state = LinkState.LOST
            self.lost_since_s = self.lost_since_s if self.lost_since_s is not None else now_s
        return self.state

    def on_transport_reopened(self) -> None:
        """The transport was reopened after a failure; CONNECTED again at the next heartbeat."""
        self.transport_reopens += 1

    def close(self) -> None:
        self.state = LinkState.CLOSED
