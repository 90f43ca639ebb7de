"""COMMAND_ACK and PARAM_VALUE waiting: accepted, refused with the vehicle's words, timeouts.

The vehicle side is played by callbacks that answer the way an autopilot does (at once, late,
or never); the tracker under test is the real one, with the real clock.
"""

from __future__ import annotations

import threading
import time

import pytest

from drivers.mavlink import commands
from drivers.mavlink.commands import CommandTracker
from drivers.mavlink.errors import CommandRefusedError, CommandTimeoutError, ParameterTimeoutError
from drivers.mavlink.telemetry import StatusText

ARM = 400


@pytest.fixture
def tracker():
    tracker = CommandTracker(time.monotonic)
    yield tracker
    tracker.close()


def test_accepted_command_returns_after_one_send(tracker):
    sent: list[int] = []

    def send(confirmation: int) -> None:
        sent.append(confirmation)
        tracker.on_command_ack(ARM, 0, time.monotonic())

    tracker.run_command("ARM", ARM, send, ack_timeout_s=1.0, attempts=3)
    assert sent == [0]


def test_refusal_carries_the_result_and_the_statustext_reason(tracker):
    def send(_confirmation: int) -> None:
        now = time.monotonic()
        tracker.on_statustext(StatusText(2, "PreArm: Throttle below failsafe", 1, now))
        tracker.on_command_ack(ARM, 4, now)  # MAV_RESULT_FAILED

    with pytest.raises(CommandRefusedError) as caught:
        tracker.run_command("ARM", ARM, send, ack_timeout_s=1.0, attempts=3)
    error = caught.value
    assert (error.command, error.result, error.result_name) == ("ARM", 4, "MAV_RESULT_FAILED")
    assert error.reason == ("PreArm: Throttle below failsafe",)
    assert "PreArm: Throttle below failsafe" in str(error)


def test_reason_sent_just_after_the_ack_is_still_caught(tracker, monkeypatch):
    # The tracker returns as soon as the late line arrives, so a long window costs nothing
    # and a Timer thread starved past the usual 0.2 s on a loaded machine cannot lose it;
    # a tracker that does not wait for late lines at all still fails.
    monkeypatch.setattr(commands, "STATUSTEXT_AFTER_ACK_S", 5.0)

    def send(_confirmation: int) -> None:
        tracker.on_command_ack(ARM, 1, time.monotonic())  # TEMPORARILY_REJECTED
        late = StatusText(4, "Arm: Waiting for GPS", 1, time.monotonic())
        threading.Timer(0.05, tracker.on_statustext, [late]).start()

    with pytest.raises(CommandRefusedError) as caught:
        tracker.run_command("ARM", ARM, send, ack_timeout_s=1.0, attempts=1)
    assert caught.value.reason == ("Arm: Waiting for GPS",)


def test_unanswered_command_is_resent_with_rising_confirmation_then_times_out(tracker):
    sent: list[int] = []
    started = time.monotonic()
    with pytest.raises(CommandTimeoutError) as caught:
        tracker.run_command("ARM", ARM, sent.append, ack_timeout_s=0.1, attempts=3)
    assert sent == [0, 1, 2]
    assert caught.value.attempts == 3
    # Three full ack timeouts, and not the seconds a wrong unit or an extra wait would add.
    assert 0.3 <= time.monotonic() - started < 2.0


def test_a_lost_first_ack_is_recovered_by_the_retry(tracker):
    def send(confirmation: int) -> None:
        if confirmation == 1:
            tracker.on_command_ack(ARM, 0, time.monotonic())

    tracker.run_command("ARM", ARM, send, ack_timeout_s=0.1, attempts=3)


def test_in_progress_waits_for_the_final_answer(tracker):
    def send(_confirmation: int) -> None:
        tracker.on_command_ack(ARM, 5, time.monotonic())  # IN_PROGRESS
        threading.Timer(0.15, tracker.on_command_ack, [ARM, 0, time.monotonic()]).start()

    tracker.run_command("ARM", ARM, send, ack_timeout_s=0.1, attempts=1)


def test_parameter_read_waits_for_a_fresh_value(tracker):
    tracker.on_param_value("LOIT_MAX_VELX", 9.9, time.monotonic() - 10.0)  # stale answer

    def request() -> None:
        answer = ["LOIT_MAX_VELX", 0.4, time.monotonic() + 0.05]
        threading.Timer(0.05, tracker.on_param_value, answer).start()

    # A generous timeout: the read returns as soon as the fresh value arrives.
    assert tracker.read_parameter("LOIT_MAX_VELX", request, 5.0, 1) == pytest.approx(0.4)


def test_unanswered_parameter_times_out_naming_it(tracker):
    requests: list[None] = []
    with pytest.raises(ParameterTimeoutError, match="SIMPLE"):
        tracker.read_parameter("SIMPLE", lambda: requests.append(None), 0.05, 2)
    assert len(requests) == 2
