"""GPS positions to the swarm's shared local frame about a configured origin.

Outdoors the robots have no common EKF origin: each autopilot's LOCAL_POSITION_NED is about
wherever its own EKF started. For relative positions to agree across robots, every robot
converts GLOBAL_POSITION_INT to north/east metres about one origin given in config.

Local tangent plane, first order about the origin latitude φ0 on the WGS84 ellipsoid:

    north = (φ - φ0) · M(φ0),   M = a (1 - e²) / (1 - e² sin²φ0)^(3/2)   (meridian radius)
    east  = (λ - λ0) · N(φ0) · cos φ0,   N = a / sqrt(1 - e² sin²φ0)      (prime vertical)

The error grows with the square of the distance: below 1 cm within 1 km of the origin at
mid latitudes, well under GPS noise for a swarm that stays within a field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_SEMI_MAJOR_AXIS_M = 6378137.0
WGS84_ECCENTRICITY_SQUARED = 6.69437999014e-3


@dataclass(frozen=True)
class GeodeticOrigin:
    """The shared frame's origin: latitude and longitude in degrees (WGS84)."""

    latitude_deg: float
    longitude_deg: float

    def __post_init__(self) -> None:
        if not (-90.0 < self.latitude_deg < 90.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(f"origin ({self.latitude_deg}, {self.longitude_deg}) is not on Earth")

    def radii_m(self) -> tuple[float, float]:
        """(M, N cos φ0): metres per radian of latitude and of longitude at the origin."""
        phi = math.radians(self.latitude_deg)
        w = 1.0 - WGS84_ECCENTRICITY_SQUARED * math.sin(phi) ** 2
        meridian_m = WGS84_SEMI_MAJOR_AXIS_M * (1.0 - WGS84_ECCENTRICITY_SQUARED) / w**1.5
        prime_vertical_m = WGS84_SEMI_MAJOR_AXIS_M / math.sqrt(w)
        return meridian_m, prime_vertical_m * math.cos(phi)


def geodetic_to_local_ne(
    latitude_deg: float, longitude_deg: float, origin: GeodeticOrigin
) -> tuple[float, float]:
    """(north_m, east_m) of a WGS84 position about the origin."""
    meridian_m, parallel_m = origin.radii_m()
    d_lon_deg = (longitude_deg - origin.longitude_deg + 180.0) % 360.0 - 180.0
    north_m = math.radians(latitude_deg - origin.latitude_deg) * meridian_m
    east_m = math.radians(d_lon_deg) * parallel_m
    return north_m, east_m


def local_ne_to_geodetic(
    north_m: float, east_m: float, origin: GeodeticOrigin
) -> tuple[float, float]:
    """(latitude_deg, longitude_deg) of a local position: the inverse of geodetic_to_local_ne."""
    meridian_m, parallel_m = origin.radii_m()
    latitude_deg = origin.latitude_deg + math.degrees(north_m / meridian_m)
    longitude_deg = origin.longitude_deg + math.degrees(east_m / parallel_m)
    return latitude_deg, (longitude_deg + 180.0) % 360.0 - 180.0
