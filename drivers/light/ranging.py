"""Sensitivity ranges of a light sensor and auto-ranging between them, with hysteresis.

A light chip trades range for resolution: a long integration or a high gain resolves dim
light but saturates in bright light. Flying towards a lamp, a blimp can see its intensity
grow by orders of magnitude, so the drivers step between ranges on their own.

A range is described by its ``lux_per_count`` (resolution) and ``full_scale_counts``
(saturation). Ranges are ordered from the most sensitive (index 0) to the least. From a
reading of ``c`` counts in range i, the same light would read c · lux_per_count_i /
lux_per_count_j counts in range j. The rule, one decision per sample:

    step to less sensitive (i + 1)   if saturated or c ≥ HIGH · full_scale_i
    step to more sensitive (i − 1)   while the predicted counts there ≤ LOW · full_scale_{i−1}

Hysteresis: after a step up the signal sits at ≤ LOW of the new full scale, below HIGH, so
the next sample does not step back; after a step down from ≥ HIGH of full scale, the test
for stepping back up asks for ≤ LOW < HIGH of that same full scale, which fails. The light
must change by HIGH/LOW = 2× before the range changes again, so noise does not make it hunt.
HIGH leaves 25 % headroom for light that grows during one integration.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

HIGH_FRACTION = 0.8
LOW_FRACTION = 0.4


@dataclass(frozen=True)
class SensorRange:
    """One sensitivity setting of a chip.

    label: human-readable setting (logged and shown by ``swarm calibrate``).
    lux_per_count: lux of one count of the value used for ranging (the resolution).
    full_scale_counts: the count at which the chip saturates.
    integration_s: length of the light-collecting window (the timestamp is its middle).
    ready_s: time after the start at which the result may be read (datasheet maximum).
    """

    label: str
    lux_per_count: float
    full_scale_counts: int
    integration_s: float
    ready_s: float


def next_range_index(
    ranges: Sequence[SensorRange], index: int, counts: int, saturated: bool
) -> int:
    """The range for the next sample after reading ``counts`` in ``ranges[index]``."""
    current = ranges[index]
    if saturated or counts >= HIGH_FRACTION * current.full_scale_counts:
        return min(index + 1, len(ranges) - 1)
    signal_lux = counts * current.lux_per_count
    while index > 0:
        more = ranges[index - 1]
        if signal_lux / more.lux_per_count > LOW_FRACTION * more.full_scale_counts:
            break
        index -= 1
    return index
