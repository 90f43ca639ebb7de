"""The suite's one waiting helper: deadlines scale by one factor, failures say what was seen."""

from __future__ import annotations

import importlib

import pytest
import waiting


def test_a_timed_out_wait_names_what_it_waited_for_and_the_last_value_seen() -> None:
    seen = [3]
    with pytest.raises(AssertionError, match=r"waiting for a count of 5; last seen: \[3\]"):
        waiting.wait_for(lambda: len(seen) == 5, 0.05, "a count of 5", last_seen=lambda: seen)
    with pytest.raises(AssertionError, match=r"waiting for a name; last seen: ''"):
        waiting.wait_for(lambda: "", 0.05, "a name")


def test_a_wait_returns_the_conditions_value_as_soon_as_it_holds() -> None:
    values = iter([0, None, "", 7])
    assert waiting.wait_for(lambda: next(values), 5.0, "a truthy value") == 7


@pytest.mark.parametrize("text", ["0.5", "fast", "inf", "nan"])
def test_a_time_scale_that_would_shorten_deadlines_or_is_not_a_number_is_refused(
    monkeypatch: pytest.MonkeyPatch, text: str
) -> None:
    monkeypatch.setenv(waiting.TIME_SCALE_ENV, text)
    with pytest.raises(ValueError, match=waiting.TIME_SCALE_ENV):
        importlib.reload(waiting)
    monkeypatch.delenv(waiting.TIME_SCALE_ENV)
    importlib.reload(waiting)


def test_the_time_scale_stretches_deadlines(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(waiting.TIME_SCALE_ENV, "3")
    try:
        assert importlib.reload(waiting).scaled(10.0) == 30.0
    finally:
        monkeypatch.delenv(waiting.TIME_SCALE_ENV)
        importlib.reload(waiting)
