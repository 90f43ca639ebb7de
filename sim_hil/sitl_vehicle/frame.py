"""The shared frame: one home, local north-east-down offsets and their geodetic positions.

Every SITL vehicle of a fleet reports LOCAL_POSITION_NED relative to the same home and
GLOBAL_POSITION_INT as that home moved by the same offset, so the relative position of two
vehicles is the same whether read from their local or their global positions (issue 3 point 8).

Over the few hundred metres a swarm covers, the flat-earth (equirectangular) map around home
is what ArduPilot's Location::offset uses:

    lat = lat_home + north / R,     lon = lon_home + east / (R cos lat_home)     [rad]

with R = 6 378 100 m, ArduPilot's RADIUS_OF_EARTH, so a ground station that measures
distances the ArduPilot way finds the simulated offsets exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sim_hil.sitl_vehicle.config import HomeConfig

EARTH_RADIUS_M = 6_378_100.0


@dataclass(frozen=True)
class GeodeticPosition:
    """WGS-84 latitude and longitude [deg], altitude above mean sea level [m]."""

    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float


class SharedFrame:
    """The fleet's common origin and the map from local NED offsets to geodetic positions."""

    def __init__(self, home: HomeConfig) -> None:
        self.home = home
        self._metres_per_rad_lon = EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))
        if self._metres_per_rad_lon < 1.0:
            raise ValueError("home is too close to a pole for a flat local frame")

    def to_geodetic(self, north_m: float, east_m: float, down_m: float) -> GeodeticPosition:
        """The geodetic position of a point given in the shared local NED frame."""
        return GeodeticPosition(
            latitude_deg=self.home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M),
            longitude_deg=self.home.longitude_deg + math.degrees(east_m / self._metres_per_rad_lon),
            altitude_amsl_m=self.home.altitude_amsl_m - down_m,
        )

    def to_local(self, position: GeodeticPosition) -> tuple[float, float, float]:
        """Inverse of to_geodetic: (north, east, down) [m] of a geodetic position."""
        north = math.radians(position.latitude_deg - self.home.latitude_deg) * EARTH_RADIUS_M
        east = math.radians(position.longitude_deg - self.home.longitude_deg)
        return (
            north,
            east * self._metres_per_rad_lon,
            self.home.altitude_amsl_m - position.altitude_amsl_m,
        )
