"""Request/response over MAVLink: commands and their COMMAND_ACK, parameters and PARAM_VALUE.

MAVLink commands are acknowledged asynchronously: the caller sends COMMAND_LONG and waits
for a COMMAND_ACK with the same command id, re-sending (with the confirmation field
incremented) when none comes, as MAVSDK and MAVProxy do over lossy radios. A refusal carries
a MAV_RESULT, and ArduPilot explains it in STATUSTEXT lines sent around the ACK ('PreArm:
Hardware safety switch', 'Mode change failed: ...'); the tracker keeps the recent lines so
CommandRefusedError can say why in the vehicle's words.

The driver's I/O thread feeds the tracker; callers on other threads wait on it. Both sides
meet under one condition variable.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from drivers.mavlink.errors import CommandRefusedError, CommandTimeoutError, ParameterTimeoutError
from drivers.mavlink.telemetry import StatusText
from drivers.mavlink.wire import enum_name

MAV_RESULT_ACCEPTED = 0
MAV_RESULT_IN_PROGRESS = 5
IN_PROGRESS_TIMEOUT_S = 3.0
"""After an IN_PROGRESS ack, wait this long (or the ack timeout, if longer) for the next."""
STATUSTEXT_REASON_WINDOW_S = 1.0
"""STATUSTEXT lines this long before the command, or after it, explain a refusal."""
STATUSTEXT_AFTER_ACK_S = 0.2
"""After a refusal, wait this long for an explanation that follows the ACK."""


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int
    received_s: float


class CommandTracker:
    """COMMAND_ACKs, PARAM_VALUEs and STATUSTEXTs from the vehicle, waited on by callers."""

    def __init__(self, monotonic: Callable[[], float], statustext_history: int = 64) -> None:
        self.monotonic = monotonic
        self._monotonic = monotonic
        self._condition = threading.Condition()
        self._acks: dict[int, CommandAck] = {}
        self._parameters: dict[str, tuple[float, float]] = {}
        self._statustexts: deque[StatusText] = deque(maxlen=statustext_history)
        self._closed = False

    # --- fed by the I/O thread ---------------------------------------------------------------

    def on_command_ack(self, command: int, result: int, received_s: float) -> None:
        with self._condition:
            self._acks[command] = CommandAck(command, result, received_s)
            self._condition.notify_all()

    def on_param_value(self, name: str, value: float, received_s: float) -> None:
        with self._condition:
            self._parameters[name] = (value, received_s)
            self._condition.notify_all()

    def on_statustext(self, text: StatusText) -> None:
        with self._condition:
            self._statustexts.append(text)
            self._condition.notify_all()

    def close(self) -> None:
        """Wake every waiter; their waits then time out at once."""
        with self._condition:
            self._closed = True
            self._condition.notify_all()

    def recent_statustexts(self) -> list[StatusText]:
        with self._condition:
            return list(self._statustexts)

    # --- used by callers ---------------------------------------------------------------------

    def run_command(
        self,
        name: str,
        command: int,
        send: Callable[[int], None],
        ack_timeout_s: float,
        attempts: int,
    ) -> None:
        """Send a command until acknowledged; raise CommandRefusedError or CommandTimeoutError.

        send(confirmation) transmits one COMMAND_LONG. IN_PROGRESS extends the wait without
        re-sending (the vehicle is working on it).
        """
        started_s = self._monotonic()
        for attempt in range(attempts):
            with self._condition:
                self._acks.pop(command, None)
            sent_s = self._monotonic()
            send(attempt)
            ack = self._wait_ack(command, sent_s, ack_timeout_s)
            if ack is None:
                continue
            if ack.result == MAV_RESULT_ACCEPTED:
                return
            reason = self._reason_for(started_s)
            raise CommandRefusedError(name, ack.result, enum_name("MAV_RESULT", ack.result), reason)
        raise CommandTimeoutError(name, ack_timeout_s * attempts, attempts)

    def _wait_ack(self, command: int, sent_s: float, timeout_s: float) -> CommandAck | None:
        deadline_s = sent_s + timeout_s
        with self._condition:
            while not self._closed:
                ack = self._acks.get(command)
                if ack is not None and ack.result == MAV_RESULT_IN_PROGRESS:
                    # Keep waiting for the final answer, from now on.
                    self._acks.pop(command)
                    deadline_s = self._monotonic() + max(timeout_s, IN_PROGRESS_TIMEOUT_S)
                    continue
                if ack is not None:
                    return ack
                remaining_s = deadline_s - self._monotonic()
                if remaining_s <= 0:
                    return None
                self._condition.wait(remaining_s)
        return None

    def _reason_for(self, started_s: float) -> tuple[str, ...]:
        """STATUSTEXT lines around a refused command (waiting briefly for late ones)."""
        deadline_s = self._monotonic() + STATUSTEXT_AFTER_ACK_S
        since_s = started_s - STATUSTEXT_REASON_WINDOW_S
        with self._condition:
            while not self._closed:
                lines = tuple(t.text for t in self._statustexts if t.received_s >= since_s)
                remaining_s = deadline_s - self._monotonic()
                if lines or remaining_s <= 0:
                    return lines
                self._condition.wait(remaining_s)
        return ()

    def read_parameter(
        self,
        name: str,
        request: Callable[[], None],
        timeout_s: float,
        attempts: int,
    ) -> float:
        """Request a parameter until a PARAM_VALUE for it arrives; ParameterTimeoutError if not."""
        for _attempt in range(attempts):
            requested_s = self._monotonic()
            request()
            deadline_s = requested_s + timeout_s
            with self._condition:
                while not self._closed:
                    entry = self._parameters.get(name)
                    if entry is not None and entry[1] >= requested_s:
                        return entry[0]
                    remaining_s = deadline_s - self._monotonic()
                    if remaining_s <= 0:
                        break
                    self._condition.wait(remaining_s)
        raise ParameterTimeoutError(name, timeout_s * attempts)
