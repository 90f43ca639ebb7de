"""One source of defaults: the core's CoreParams; configs and black boxes follow it."""

from __future__ import annotations

from dataclasses import asdict

import pytest

from onboard.blackbox import core_params_from_json, core_params_to_json
from onboard.config import ControllerConfig
from onboard.core import CoreParams, FilterParams
from onboard.reexecute import ReexecutionError, reexecute


def test_an_empty_controller_section_is_the_core_s_defaults() -> None:
    """Before: CoreParams() had a Kalman filter while ControllerConfig() had none."""
    assert ControllerConfig().core_params() == CoreParams()
    assert CoreParams().filter is None


def test_a_black_box_record_round_trips() -> None:
    params = CoreParams(
        k1=2.0, epsilon=0.05, filter=FilterParams(relative_noise=0.1), formation_axes=("q", "n")
    )
    assert core_params_from_json(core_params_to_json(params)) == params


@pytest.mark.parametrize("lost", ["filter", "epsilon", "formation_axes"])
def test_an_older_black_box_lacking_a_key_is_refused_not_filled(lost: str) -> None:
    """Before: a missing key took today's default, and a black box recorded without a
    filter key replayed with a Kalman filter the robot never had."""
    document = asdict(CoreParams(k1=2.0))
    del document[lost]
    with pytest.raises(ValueError, match=f"lacks {lost}"):
        core_params_from_json(document)
    with pytest.raises(ReexecutionError, match=f"config record unusable: core_params lacks {lost}"):
        reexecute("r1", {"core_params": document, "initial_heading": [1.0, 0.0]}, [])
