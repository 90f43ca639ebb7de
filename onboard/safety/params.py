"""What the safety filter keeps, as plain values (no numba: configs build it, see filter.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Point = tuple[float, float]
BreachAction = Literal["hold", "return"]
BREACH_ACTIONS: tuple[BreachAction, ...] = ("hold", "return")


@dataclass(frozen=True)
class SafetyParams:
    """What the filter keeps: separation, fence, how hard it brakes, what a breach does."""

    min_separation_m: float | None = None  # centre to centre; None: no separation constraint
    fence: tuple[Point, ...] | None = None  # polygon (north, east) in order; None: no fence
    fence_margin_m: float = 0.0  # keep this far inside the polygon
    barrier_rate_hz: float = 1.0  # γ: the approach speed allowed per metre of gap
    max_speed_mps: float | None = None  # the filter's output never exceeds it
    breach_action: BreachAction = "hold"
    return_speed_mps: float = 0.1
    response_time_s: float = 0.0  # the vehicle's velocity time constant (0: it follows at once)
    too_close_m: float | None = None  # flagged too_close below it (default: min_separation_m)
    # [low, high] heights [m] the robot occupies: others whose bands do not overlap it pass
    # over or under and keep no separation from it; None: unknown, in every robot's way.
    altitude_band_m: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        problems = []
        if self.min_separation_m is not None and not (
            math.isfinite(self.min_separation_m) and self.min_separation_m > 0
        ):
            problems.append(f"min_separation_m must be > 0, got {self.min_separation_m}")
        if self.fence is not None and (
            len(self.fence) < 3 or not all(math.isfinite(c) for p in self.fence for c in p)
        ):
            problems.append("fence needs at least 3 finite vertices")
        if not (math.isfinite(self.fence_margin_m) and self.fence_margin_m >= 0):
            problems.append(f"fence_margin_m must be >= 0, got {self.fence_margin_m}")
        if not (math.isfinite(self.barrier_rate_hz) and self.barrier_rate_hz > 0):
            problems.append(f"barrier_rate_hz must be > 0, got {self.barrier_rate_hz}")
        if self.max_speed_mps is not None and not (
            math.isfinite(self.max_speed_mps) and self.max_speed_mps > 0
        ):
            problems.append(f"max_speed_mps must be > 0, got {self.max_speed_mps}")
        if self.breach_action not in BREACH_ACTIONS:
            problems.append(f"breach_action must be hold or return, got {self.breach_action!r}")
        if not (math.isfinite(self.return_speed_mps) and self.return_speed_mps >= 0):
            problems.append(f"return_speed_mps must be >= 0, got {self.return_speed_mps}")
        if not (math.isfinite(self.response_time_s) and self.response_time_s >= 0):
            problems.append(f"response_time_s must be >= 0, got {self.response_time_s}")
        if self.too_close_m is not None and not (
            math.isfinite(self.too_close_m) and self.too_close_m > 0
        ):
            problems.append(f"too_close_m must be > 0, got {self.too_close_m}")
        if self.altitude_band_m is not None and not (
            len(self.altitude_band_m) == 2
            and all(math.isfinite(h) for h in self.altitude_band_m)
            and self.altitude_band_m[0] <= self.altitude_band_m[1]
        ):
            problems.append(
                f"altitude_band_m must be finite [low, high] with low <= high, got "
                f"{self.altitude_band_m}"
            )
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def active(self) -> bool:
        """Whether there is anything to keep (a separation or a fence)."""
        return self.min_separation_m is not None or self.fence is not None

    def search_range_m(self, fastest_mps: float) -> float:
        """How far a neighbour can be and still bind at speed ``fastest_mps``."""
        if self.min_separation_m is None:
            return 0.0
        return self.min_separation_m + 2.0 * fastest_mps / self.barrier_rate_hz
