"""metrics.json as written: MissionMetrics.to_json, with values worked out by hand."""

from __future__ import annotations

import json

from sim_hil.metrics import MissionMetrics


def metrics(**values: object) -> MissionMetrics:
    document: dict[str, object] = {
        "success": True,
        "time_to_goal_s": 3.0,
        "final_center_distance": 0.1,
        "min_center_distance": 0.1,
        "level_curve_mae": None,
        "max_speed": 0.2,
        "steps": 30,
        "duration_s": 3.0,
    }
    document.update(values)
    return MissionMetrics(**document)  # type: ignore[arg-type]


def test_metrics_json_holds_no_float_rounding_noise() -> None:
    # 506 steps of 0.01 s is 5.0600000000000005 in binary: the file says 5.06.
    text = json.dumps(
        metrics(time_to_goal_s=506 * 0.01, duration_s=0.1 + 0.2, max_speed=0.7 * 3).to_json()
    )
    document = json.loads(text)
    assert "5.0600000000000005" not in text
    assert (document["time_to_goal_s"], document["duration_s"], document["max_speed"]) == (
        5.06,
        0.3,
        2.1,
    )


def test_metrics_json_keeps_twelve_significant_digits_at_any_scale() -> None:
    document = metrics(
        level_curve_mae=1.234567890123456e-9,
        final_center_distance=12345.678901234567,
        min_separation_m=0.12345678901234568,
    ).to_json()
    assert document["level_curve_mae"] == 1.23456789012e-9  # not rounded away to 0
    assert document["final_center_distance"] == 12345.6789012
    assert document["min_separation_m"] == 0.123456789012
    assert document["steps"] == 30
    assert document["success"] is True


def test_an_interrupted_run_is_no_success_and_says_why() -> None:
    judged = metrics().with_recording([]).interrupted_run()
    document = judged.to_json()
    assert (judged.success, judged.verdict) == (False, "interrupted")
    assert (document["verdict"], document["interrupted"], document["success"]) == (
        "interrupted",
        True,
        False,
    )
    assert metrics().to_json()["interrupted"] is False
