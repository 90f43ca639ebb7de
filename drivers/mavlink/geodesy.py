"""GPS positions to the swarm's shared local frame about a configured origin.

Outdoors the robots have no common EKF origin: each autopilot's LOCAL_POSITION_NED is about
wherever its own EKF started. For relative positions to agree across robots, every robot
converts GLOBAL_POSITION_INT to north/east metres about one origin given in config.

The map is ArduPilot's (libraries/AP_Common/Location.cpp offset and get_distance_NE, with
LOCATION_SCALING_FACTOR = 0.011131884502145034 m per 1e-7 degree, i.e. a sphere of radius
R = 6 378 100 m), so a robot on GPS agrees with an ArduPilot EKF whose origin is the shared
origin, and with the SITL vehicles' shared frame:

    north = (φ - φ0) · R,    east = (λ - λ0) · R · cos φ0        [angles in radians]

Against the WGS84 ellipsoid this scales north by up to 0.7% (0.34% at 35° latitude), the same
for every robot, so the swarm's geometry is scaled, not distorted. Over a field (< 1 km) the
flat map's own error is under a centimetre. PX4's local frame uses a 6 371 km sphere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ARDUPILOT_EARTH_RADIUS_M = 6378100.0
"""RADIUS_OF_EARTH in ArduPilot's AP_Math/definitions.h."""


@dataclass(frozen=True)
class GeodeticOrigin:
    """The shared frame's origin: latitude and longitude in degrees (WGS84)."""

    latitude_deg: float
    longitude_deg: float

    def __post_init__(self) -> None:
        if not (-89.0 < self.latitude_deg < 89.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(
                f"origin ({self.latitude_deg}, {self.longitude_deg}) is not usable for a flat map"
            )

    def metres_per_radian(self) -> tuple[float, float]:
        """(along a meridian, along the origin's parallel)."""
        return (
            ARDUPILOT_EARTH_RADIUS_M,
            ARDUPILOT_EARTH_RADIUS_M * math.cos(math.radians(self.latitude_deg)),
        )


def geodetic_to_local_ne(
    latitude_deg: float, longitude_deg: float, origin: GeodeticOrigin
) -> tuple[float, float]:
    """(north_m, east_m) of a WGS84 position about the origin."""
    meridian_m, parallel_m = origin.metres_per_radian()
    d_lon_deg = (longitude_deg - origin.longitude_deg + 180.0) % 360.0 - 180.0
    north_m = math.radians(latitude_deg - origin.latitude_deg) * meridian_m
    east_m = math.radians(d_lon_deg) * parallel_m
    return north_m, east_m


def local_ne_to_geodetic(
    north_m: float, east_m: float, origin: GeodeticOrigin
) -> tuple[float, float]:
    """(latitude_deg, longitude_deg) of a local position: the inverse of geodetic_to_local_ne."""
    meridian_m, parallel_m = origin.metres_per_radian()
    latitude_deg = origin.latitude_deg + math.degrees(north_m / meridian_m)
    longitude_deg = origin.longitude_deg + math.degrees(east_m / parallel_m)
    return latitude_deg, (longitude_deg + 180.0) % 360.0 - 180.0
