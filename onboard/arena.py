"""The room or field the swarm flies in: a polygon in the shared frame (north, east, metres).

Pure geometry, no I/O. The neighbour tracker refuses a pose outside the arena by more than
a margin (docs/security.md, plausibility): a robot can be a little outside the walls by
position noise, never 100 km away. The same polygon is what a geofence is drawn from.

    inside(p) ⇔ p is in the polygon (even-odd rule) or within ``margin_m`` of an edge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Point = tuple[float, float]


@dataclass(frozen=True)
class Arena:
    """A simple polygon (vertices in order, not closed) and the margin that still counts."""

    vertices: tuple[Point, ...]
    margin_m: float = 0.0

    def __post_init__(self) -> None:
        if len(self.vertices) < 3:
            raise ValueError(f"an arena needs at least 3 vertices, got {len(self.vertices)}")
        if not all(math.isfinite(c) for v in self.vertices for c in v):
            raise ValueError("arena vertices must be finite")
        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            raise ValueError(f"margin_m must be finite and >= 0, got {self.margin_m}")
        if abs(signed_area(self.vertices)) <= 1e-9:
            raise ValueError("arena vertices enclose no area")

    @classmethod
    def box(
        cls, north_m: tuple[float, float], east_m: tuple[float, float], margin_m: float = 0.0
    ) -> Arena:
        """The axis-aligned rectangle [north_min, north_max] x [east_min, east_max]."""
        (n0, n1), (e0, e1) = sorted(north_m), sorted(east_m)
        return cls(((n0, e0), (n1, e0), (n1, e1), (n0, e1)), margin_m)

    def contains(self, north_m: float, east_m: float) -> bool:
        """Inside the polygon or within margin_m of its boundary; False for a non-finite point."""
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            return False
        if point_in_polygon((north_m, east_m), self.vertices):
            return True
        return self.margin_m > 0 and boundary_distance((north_m, east_m), self.vertices) <= (
            self.margin_m
        )

    def inside_polygon(self, points_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(N,) whether each of the (N, 2) points is inside the polygon itself (no margin):
        the even-odd rule of point_in_polygon, for many points at once; NaN is outside."""
        points = np.asarray(points_m, dtype=np.float64).reshape(-1, 2)
        x, y = points[:, 0], points[:, 1]
        inside = np.zeros(len(points), dtype=bool)
        for (x0, y0), (x1, y1) in zip(
            self.vertices, self.vertices[1:] + self.vertices[:1], strict=True
        ):
            straddles = (x0 > x) != (x1 > x)
            with np.errstate(divide="ignore", invalid="ignore"):
                y_cross = y0 + (x - x0) * (y1 - y0) / (x1 - x0)
            inside ^= straddles & (y < y_cross)
        return inside & np.isfinite(points).all(axis=1)

    def bounds(self) -> tuple[float, float, float, float]:
        """(north_min, north_max, east_min, east_max) of the vertices."""
        norths = [v[0] for v in self.vertices]
        easts = [v[1] for v in self.vertices]
        return min(norths), max(norths), min(easts), max(easts)


def signed_area(vertices: tuple[Point, ...]) -> float:
    """The shoelace formula: positive for counter-clockwise vertices (north as x)."""
    total = 0.0
    for (x0, y0), (x1, y1) in zip(vertices, vertices[1:] + vertices[:1], strict=True):
        total += x0 * y1 - x1 * y0
    return total / 2.0


def point_in_polygon(point: Point, vertices: tuple[Point, ...]) -> bool:
    """Even-odd ray casting along +east; a point exactly on an edge may fall either way."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in zip(vertices, vertices[1:] + vertices[:1], strict=True):
        if (x0 > x) != (x1 > x):
            y_cross = y0 + (x - x0) * (y1 - y0) / (x1 - x0)
            if y < y_cross:
                inside = not inside
    return inside


def boundary_distance(point: Point, vertices: tuple[Point, ...]) -> float:
    """Distance from ``point`` to the nearest edge of the polygon."""
    return min(
        _segment_distance(point, a, b)
        for a, b in zip(vertices, vertices[1:] + vertices[:1], strict=True)
    )


def _segment_distance(p: Point, a: Point, b: Point) -> float:
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = (
        0.0
        if length2 == 0
        else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2))
    )
    return math.hypot(p[0] - (a[0] + t * dx), p[1] - (a[1] + t * dy))
