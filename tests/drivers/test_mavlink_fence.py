"""The autopilot's own fence: the driver uploads the polygon, reads it back, enables it.

Each test starts its own SITL vehicle on 127.0.0.1 (free port, stopped by the fixture) and
its own driver. The vehicle keeps what it was sent (sim_hil/sitl_vehicle/fence.py), so the
test compares the driver's verified fence with the vehicle's store and parameters.
"""

from __future__ import annotations

import logging
import time
from types import SimpleNamespace
from typing import Any

import pytest
from pydantic import ValidationError
from waiting import scaled

from drivers.mavlink.errors import FenceUploadError
from drivers.mavlink.fence import (
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    FenceVertex,
    fence_parameters,
    mismatch,
    polygon_to_vertices,
)
from drivers.mavlink.geodesy import GeodeticOrigin, geodetic_to_local_ne
from drivers.mavlink.profiles import PROFILES
from onboard.config import ArenaConfig
from onboard.wiring import upload_autopilot_fence

ROOM_NE_M = ((-4.0, -3.0), (4.0, -3.0), (4.0, 3.0), (-4.0, 3.0))
MAV_SYS_STATUS_GEOFENCE = 1 << 20


def _vehicle_vertices(vehicle: Any) -> list[tuple[float, float]]:
    return [(item.x / 1e7, item.y / 1e7) for item in vehicle.fence.items]


# (altitude_max_m, FENCE_TYPE, FENCE_ACTION): Rover polygon only, action 2 Hold; Copter
# polygon + max altitude, action 4 Brake.
EXPECTED = {"ardupilot_rover": (None, 4, 2), "ardupilot_copter": (30.0, 5, 4)}


@pytest.mark.slow
@pytest.mark.parametrize("profile", sorted(EXPECTED))
def test_polygon_is_uploaded_read_back_and_enabled(
    profile, sitl, open_driver, make_config, wait_for
):
    altitude_max_m, fence_type, action = EXPECTED[profile]
    vehicle = sitl(profile)
    driver = open_driver(make_config(vehicle))
    verified = driver.upload_fence(ROOM_NE_M, altitude_max_m=altitude_max_m)

    # What the vehicle stores is what was sent, one inclusion vertex per item.
    sent = [c for v in verified.vertices for c in (v.latitude_deg, v.longitude_deg)]
    stored = [c for vertex in _vehicle_vertices(vehicle) for c in vertex]
    assert sent == pytest.approx(stored, abs=1e-9)
    assert {item.command for item in vehicle.fence.items} == {
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    }
    assert {item.param1 for item in vehicle.fence.items} == {4.0}
    # The vertices are the room about the vehicle's EKF origin (its GPS_GLOBAL_ORIGIN).
    home = vehicle.frame.home
    origin = GeodeticOrigin(home.latitude_deg, home.longitude_deg)
    assert verified.origin == origin
    for (north_m, east_m), vertex in zip(ROOM_NE_M, verified.vertices, strict=True):
        assert geodetic_to_local_ne(vertex.latitude_deg, vertex.longitude_deg, origin) == (
            pytest.approx((north_m, east_m), abs=0.02)
        )
    assert vehicle.params["FENCE_TYPE"] == fence_type
    assert vehicle.params["FENCE_ACTION"] == action
    assert vehicle.params["FENCE_ENABLE"] == 1
    if altitude_max_m is not None:
        assert vehicle.params["FENCE_ALT_MAX"] == altitude_max_m
    # The vehicle now reports the fence present, enabled and not breached.
    bits = MAV_SYS_STATUS_GEOFENCE

    def fence_reported() -> bool:
        status = driver.telemetry.system_status
        return status is not None and status.sensors_present & status.sensors_enabled & bits > 0

    wait_for(fence_reported, 5.0, "SYS_STATUS with the geofence present and enabled")
    assert driver.telemetry.system_status.sensors_health & bits


def test_fence_about_the_shared_gps_origin(sitl, open_driver, make_config):
    vehicle = sitl("ardupilot_rover")
    shared = {"latitude_deg": -35.3630, "longitude_deg": 149.1650}
    driver = open_driver(
        make_config(vehicle, pose={"source": "global_position_int", "origin": shared})
    )
    verified = driver.upload_fence(ROOM_NE_M)
    assert verified.origin == GeodeticOrigin(-35.3630, 149.1650)
    assert _vehicle_vertices(vehicle)[0] == pytest.approx(
        (verified.vertices[0].latitude_deg, verified.vertices[0].longitude_deg), abs=1e-9
    )


def test_vehicle_without_an_ekf_origin_gets_no_fence(sitl, open_driver, make_config, monkeypatch):
    vehicle = sitl("ardupilot_copter")
    # An EKF that has no origin yet: ArduPilot refuses to send GPS_GLOBAL_ORIGIN.
    monkeypatch.setattr(vehicle.factory, "can_build", lambda name: name != "GPS_GLOBAL_ORIGIN")
    driver = open_driver(make_config(vehicle))
    with pytest.raises(FenceUploadError, match="origin failed: vehicle has no EKF origin"):
        driver.upload_fence(ROOM_NE_M)
    assert vehicle.fence.items == ()


@pytest.mark.slow
def test_lost_item_request_is_requested_again(sitl, open_driver, make_config):
    vehicle = sitl("ardupilot_rover")
    driver = open_driver(make_config(vehicle))
    vehicle.drop_fence_requests(2)  # the first request and one re-request never arrive
    verified = driver.upload_fence(ROOM_NE_M)
    assert vehicle.fence.requests_dropped == 2
    assert len(vehicle.fence.items) == len(verified.vertices) == 4


@pytest.mark.slow
def test_silent_vehicle_fails_within_the_timeout(sitl, open_driver, make_config):
    vehicle = sitl("ardupilot_copter")
    driver = open_driver(
        make_config(vehicle, fence={"item_timeout_s": 0.3, "transfer_timeout_s": 1.0})
    )
    vehicle.ignore_fence_protocol()
    started_s = time.monotonic()
    with pytest.raises(FenceUploadError, match=r"upload failed: no MISSION_ACK within 1\.0 s"):
        driver.upload_fence(ROOM_NE_M)
    assert time.monotonic() - started_s < scaled(3.0)
    assert vehicle.params["FENCE_ENABLE"] == 0  # nothing enabled on a fence never stored


@pytest.mark.parametrize("profile", ["ardupilot_blimp", "px4"])
def test_profiles_without_an_autopilot_fence_refuse(profile, sitl, open_driver, make_config):
    vehicle = sitl(profile)
    config = make_config(vehicle, **({"system_id": 255} if profile == "ardupilot_blimp" else {}))
    driver = open_driver(config)
    with pytest.raises(FenceUploadError, match="unsupported"):
        driver.upload_fence(ROOM_NE_M)
    assert PROFILES[profile].no_fence_reason


def test_read_back_mismatch_is_named() -> None:
    sent = (FenceVertex(1.0, 2.0), FenceVertex(1.0, 3.0), FenceVertex(2.0, 3.0))
    assert mismatch(sent, sent) is None
    moved = (*sent[:2], FenceVertex(2.0, 3.000001))
    assert "vertex 2" in (mismatch(sent, moved) or "")
    assert "3 vertices, vehicle holds 2" in (mismatch(sent, sent[:2]) or "")


def test_polygon_needs_three_vertices() -> None:
    with pytest.raises(FenceUploadError, match="3 vertices"):
        polygon_to_vertices([(0.0, 0.0), (1.0, 1.0)], GeodeticOrigin(0.0, 0.0))


def test_fence_parameters_per_profile() -> None:
    copter = PROFILES["ardupilot_copter"].fence
    rover = PROFILES["ardupilot_rover"].fence
    assert copter is not None
    assert rover is not None
    assert fence_parameters(copter, None, None) == (
        "brake_or_land",
        {"FENCE_TYPE": 4.0, "FENCE_ACTION": 4.0, "FENCE_ENABLE": 1.0},
    )
    assert fence_parameters(rover, "rtl_or_hold", None)[1]["FENCE_ACTION"] == 1.0
    with pytest.raises(FenceUploadError, match="FENCE_ALT_MAX"):
        fence_parameters(rover, None, 20.0)
    # FENCE_ENABLE goes last: never an enabled fence with the old type or action.
    assert list(fence_parameters(copter, None, 20.0)[1])[-1] == "FENCE_ENABLE"


def test_config_refuses_an_action_the_profile_lacks(make_config) -> None:
    vehicle = SimpleNamespace(port=14550, config=SimpleNamespace(profile="ardupilot_rover"))
    with pytest.raises(ValidationError, match=r"fence\.action 'brake_or_land'"):
        make_config(vehicle, fence={"action": "brake_or_land"})
    with pytest.raises(ValidationError, match="no FENCE_ALT_MAX"):
        make_config(vehicle, fence={"altitude_max_m": 20.0})


class _FakeDriver:
    def __init__(self, error: Exception | None = None) -> None:
        self.error = error
        self.uploads: list[tuple[Any, ...]] = []

    def upload_fence(self, polygon: Any, altitude_max_m: Any, action: Any) -> Any:
        self.uploads.append((polygon, altitude_max_m, action))
        if self.error is not None:
            raise self.error
        return SimpleNamespace(
            vertices=polygon,
            origin=GeodeticOrigin(0.0, 0.0),
            action="hold",
            parameters={"FENCE_ENABLE": 1.0},
        )


def _agent(make_config: Any, profile: str, arena: bool = True, **fence: Any) -> Any:
    vehicle = SimpleNamespace(port=14550, config=SimpleNamespace(profile=profile))
    extra = {"system_id": 255} if profile == "ardupilot_blimp" else {}
    return SimpleNamespace(
        robot_id="r1",
        autopilot=make_config(vehicle, fence=fence, **extra),
        arena=ArenaConfig(polygon=ROOM_NE_M) if arena else None,
    )


def test_agent_uploads_the_arena_and_refuses_to_start_when_it_fails(make_config, caplog):
    driver = _FakeDriver()
    upload_autopilot_fence(_agent(make_config, "ardupilot_rover"), driver)
    assert driver.uploads == [(ROOM_NE_M, None, None)]
    failing = _FakeDriver(FenceUploadError("upload", "no MISSION_ACK within 10.0 s"))
    with caplog.at_level(logging.ERROR), pytest.raises(FenceUploadError):
        upload_autopilot_fence(_agent(make_config, "ardupilot_copter"), failing)
    assert "refusing to start" in caplog.text


def test_agent_skips_the_fence_when_told_or_unsupported(make_config, caplog):
    driver = _FakeDriver()
    with caplog.at_level(logging.INFO):
        upload_autopilot_fence(_agent(make_config, "ardupilot_rover", upload=False), driver)
        upload_autopilot_fence(_agent(make_config, "ardupilot_blimp"), driver)
        upload_autopilot_fence(_agent(make_config, "ardupilot_copter", arena=False), driver)
    assert driver.uploads == []
    assert "autopilot.fence.upload is false" in caplog.text
    assert "Blimp has no fence" in caplog.text
    assert "no arena" in caplog.text
