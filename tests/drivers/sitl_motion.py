"""Helpers shared by the driver-against-SITL tests: the vehicle's speed, and making it move."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from drivers.mavlink.driver import MavlinkDriver
    from sim_hil.sitl_vehicle.vehicle import SitlVehicle


def speed(vehicle: SitlVehicle) -> float:
    vn, ve, _vd = vehicle.velocity_ned_mps
    return math.hypot(vn, ve)


def moving(
    driver: MavlinkDriver,
    vehicle: SitlVehicle,
    vn_mps: float = 0.2,
    ve_mps: float = 0.0,
    sent_s: list[float] | None = None,
) -> Callable[[], bool]:
    """A wait_for condition that re-sends the command on every poll until the vehicle moves.

    One send_velocity moves the vehicle only until the driver's stale watchdog zeroes it
    (setpoint_stale_s, 0.5 s by default), which a loaded machine can outlast before the
    vehicle's speed is first looked at. sent_s, if given, collects each send's time.
    """

    def condition() -> bool:
        if sent_s is not None:
            sent_s.append(time.monotonic())
        driver.send_velocity(vn_mps, ve_mps)
        return speed(vehicle) > 0.15

    return condition


def model_options(profile: str) -> dict[str, Any]:
    # The Blimp's sticks are body-frame unless SIMPLE is set; the integrator model turns its
    # heading to the velocity at once, which a body-frame bridge would chase. SIMPLE = 1 keeps
    # the integrator's perfect tracking meaningful; the blimp model is tested body-frame in
    # test_mavlink_sitl_control.
    return {"parameters": {"SIMPLE": 1}} if profile == "ardupilot_blimp" else {}
