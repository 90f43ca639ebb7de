"""The SITL vehicle's own fence: the mission protocol that stores it, and the breach action.

The store is tested as a pure state machine with the time passed in (the exchange
MissionItemProtocol.cpp defines: requests, re-requests, INVALID_SEQUENCE, DENIED during an
upload, cancellation). The breach is tested end to end: a SITL vehicle on 127.0.0.1 (free
port), our driver uploading the fence and flying the vehicle out of it with velocity
setpoints, and a second ground station on the same port reading FENCE_STATUS off the wire.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from waiting import scaled, wait_for

from drivers.mavlink.config import MavlinkConfig
from drivers.mavlink.driver import MavlinkDriver
from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig
from sim_hil.sitl_vehicle.fence import (
    BREACH_TEXT,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_DENIED,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_OPERATION_CANCELLED,
    MAV_MISSION_TYPE_FENCE,
    REREQUEST_S,
    UPLOAD_TIMEOUT_S,
    FenceMonitor,
    FenceStore,
)

GCS = (255, 191)
SQUARE_DEG = [(-35.0, 149.0), (-35.0, 149.1), (-34.9, 149.1), (-34.9, 149.0)]
MAV_SYS_STATUS_GEOFENCE = 1 << 20


def _message(message: Any) -> Any:
    """A message as the vehicle receives it: packed and parsed, from the GCS's ids."""
    mav = mavlink2.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
    return mav.decode(bytearray(message.pack(mav)))


def _item(seq: int, latitude_deg: float, longitude_deg: float, count: int = 4) -> Any:
    return _message(
        mavlink2.MAVLink_mission_item_int_message(
            1,
            1,
            seq,
            0,
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            0,
            1,
            float(count),
            0,
            0,
            0,
            round(latitude_deg * 1e7),
            round(longitude_deg * 1e7),
            0.0,
            MAV_MISSION_TYPE_FENCE,
        )
    )


def _count(count: int) -> Any:
    return _message(mavlink2.MAVLink_mission_count_message(1, 1, count, MAV_MISSION_TYPE_FENCE))


def _upload(store: FenceStore, vertices: list[tuple[float, float]], now_s: float = 0.0) -> None:
    replies = store.handle(_count(len(vertices)), now_s)
    for seq, (lat, lon) in enumerate(vertices):
        assert [(r.get_type(), r.seq) for r in replies] == [("MISSION_REQUEST_INT", seq)]
        replies = store.handle(_item(seq, lat, lon, len(vertices)), now_s)
    assert [(r.get_type(), r.type) for r in replies] == [("MISSION_ACK", MAV_MISSION_ACCEPTED)]


def test_upload_is_stored_and_served_back() -> None:
    store = FenceStore()
    _upload(store, SQUARE_DEG)
    assert store.inclusion_polygons() == [SQUARE_DEG]
    (count,) = store.handle(
        _message(mavlink2.MAVLink_mission_request_list_message(1, 1, MAV_MISSION_TYPE_FENCE)), 0.0
    )
    assert (count.get_type(), count.count, count.mission_type) == ("MISSION_COUNT", 4, 1)
    (item,) = store.handle(
        _message(mavlink2.MAVLink_mission_request_int_message(1, 1, 2, MAV_MISSION_TYPE_FENCE)), 0.0
    )
    assert (item.seq, item.command, item.param1) == (2, 5001, 4.0)
    assert (item.x, item.y) == (-349000000, 1491000000)
    assert (item.target_system, item.target_component) == GCS
    (as_float,) = store.handle(
        _message(mavlink2.MAVLink_mission_request_message(1, 1, 1, MAV_MISSION_TYPE_FENCE)), 0.0
    )
    assert as_float.get_type() == "MISSION_ITEM"
    assert (as_float.x, as_float.y) == pytest.approx((-35.0, 149.1))


def test_clear_all_empties_the_fence() -> None:
    store = FenceStore()
    _upload(store, SQUARE_DEG)
    (ack,) = store.handle(
        _message(mavlink2.MAVLink_mission_clear_all_message(1, 1, MAV_MISSION_TYPE_FENCE)), 0.0
    )
    assert ack.type == MAV_MISSION_ACCEPTED
    assert store.items == ()


def test_out_of_sequence_item_is_refused_and_the_upload_goes_on() -> None:
    store = FenceStore()
    store.handle(_count(4), 0.0)
    (ack,) = store.handle(_item(2, *SQUARE_DEG[2]), 0.1)
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", MAV_MISSION_INVALID_SEQUENCE)
    (request,) = store.handle(_item(0, *SQUARE_DEG[0]), 0.2)
    assert request.seq == 1
    # No download and no clear while receiving.
    (denied,) = store.handle(
        _message(mavlink2.MAVLink_mission_request_list_message(1, 1, MAV_MISSION_TYPE_FENCE)), 0.3
    )
    assert denied.type == MAV_MISSION_DENIED


def test_item_in_a_local_frame_ends_the_upload_and_keeps_the_old_fence() -> None:
    store = FenceStore()
    _upload(store, SQUARE_DEG)
    store.handle(_count(4), 1.0)
    local = _message(
        mavlink2.MAVLink_mission_item_int_message(
            1,
            1,
            0,
            1,
            MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            0,
            1,
            4.0,
            0,
            0,
            0,
            10,
            20,
            0.0,
            MAV_MISSION_TYPE_FENCE,
        )
    )
    (ack,) = store.handle(local, 1.1)
    assert ack.type == mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
    assert not store.receiving
    assert store.inclusion_polygons() == [SQUARE_DEG]


def test_stalled_upload_is_rerequested_then_cancelled() -> None:
    store = FenceStore()
    store.drop_requests = 1
    assert store.handle(_count(4), 0.0) == []  # the request was lost
    assert store.update(REREQUEST_S * 0.5) == []
    (again,) = store.update(REREQUEST_S + 0.01)
    assert (again.get_type(), again.seq) == ("MISSION_REQUEST_INT", 0)
    (cancelled,) = store.update(UPLOAD_TIMEOUT_S + 0.01)
    assert cancelled.type == MAV_MISSION_OPERATION_CANCELLED
    assert not store.receiving
    assert store.items == ()


def test_a_polygon_that_stops_short_is_not_enforced() -> None:
    store = FenceStore()
    _upload(store, SQUARE_DEG)
    store.items = store.items[:3]  # param1 says 4: the loader refuses the run
    assert store.inclusion_polygons() == []


def test_monitor_counts_each_breach_once() -> None:
    monitor = FenceMonitor()
    inside, outside = (-34.95, 149.05), (-34.8, 149.05)
    assert not monitor.check(inside, [SQUARE_DEG], True, 100)
    assert monitor.check(outside, [SQUARE_DEG], True, 200)
    assert not monitor.check(outside, [SQUARE_DEG], True, 300)  # the same breach
    assert not monitor.check(inside, [SQUARE_DEG], True, 400)
    assert monitor.check(outside, [SQUARE_DEG], True, 500)
    status = monitor.fence_status()
    assert (status.breach_status, status.breach_count, status.breach_type) == (1, 2, 3)
    assert status.breach_time == 500
    assert not monitor.check(outside, [SQUARE_DEG], False, 600)  # disabled: no breach
    assert not monitor.breached


class GroundStation:
    """A second peer on the vehicle's port that collects what the vehicle streams."""

    def __init__(self, port: int) -> None:
        self._address = ("127.0.0.1", port)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.setblocking(False)
        self._mav = mavlink2.MAVLink(None, srcSystem=254, srcComponent=190)
        self.messages: list[Any] = []
        self._sock.sendto(
            mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(self._mav), self._address
        )

    def received(self, kind: str) -> list[Any]:
        while True:
            try:
                data = self._sock.recv(65535)
            except BlockingIOError:
                break
            self.messages += self._mav.parse_buffer(data) or []
        return [m for m in self.messages if m.get_type() == kind]

    def close(self) -> None:
        self._sock.close()


@pytest.fixture
def fleet() -> Iterator[list[SitlFleet]]:
    fleets: list[SitlFleet] = []
    yield fleets
    for started in fleets:
        started.stop()


@pytest.mark.slow
@pytest.mark.parametrize(
    ("profile", "fence_mode"), [("ardupilot_copter", "BRAKE"), ("ardupilot_rover", "HOLD")]
)
def test_breach_switches_mode_reports_and_stops_the_setpoints(
    profile: str, fence_mode: str, fleet: list[SitlFleet]
) -> None:
    started = SitlFleet(SitlFleetConfig(vehicles=(SitlVehicleConfig(profile=profile),)))
    started.start()
    fleet.append(started)
    vehicle = started.vehicles[0]
    config = MavlinkConfig.model_validate(
        {
            "connection": f"udpout:127.0.0.1:{vehicle.port}",
            "profile": profile,
            "arm": True,
            "max_speed_mps": 0.5,
            "setpoint_rate_hz": 20.0,
            "timeouts": {"heartbeat_wait_s": scaled(5.0), "command_ack_s": scaled(0.5)},
        }
    )
    ground = GroundStation(vehicle.port)
    try:
        with MavlinkDriver(config) as driver:
            driver.upload_fence([(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)])
            driver.take_control()

            def fence_took_over() -> bool:
                driver.send_velocity(0.5, 0.0)  # north, out through the north edge
                heartbeat = driver.telemetry.heartbeat
                return heartbeat is not None and heartbeat.mode_name == fence_mode

            wait_for(
                fence_took_over,
                15.0,
                f"the fence to switch to {fence_mode}",
                last_seen=lambda: vehicle.position_ned_m,
            )
            north_m = vehicle.position_ned_m[0]
            assert 1.0 <= north_m < 1.2  # at the edge, not somewhere beyond it

            def breach_status() -> Any:
                reports = [m for m in ground.received("FENCE_STATUS") if m.breach_status == 1]
                return reports[-1] if reports else None

            status = wait_for(breach_status, 5.0, "FENCE_STATUS with a breach")
            assert (status.breach_count, status.breach_type) == (1, mavlink2.FENCE_BREACH_BOUNDARY)
            wait_for(
                lambda: any(t.text == BREACH_TEXT for t in driver.status_texts()),
                5.0,
                "the breach STATUSTEXT",
            )

            def unhealthy_fence() -> bool:
                sys_status = driver.telemetry.system_status
                return (
                    sys_status is not None
                    and (
                        sys_status.sensors_present
                        & sys_status.sensors_enabled
                        & ~sys_status.sensors_health
                        & MAV_SYS_STATUS_GEOFENCE
                    )
                    > 0
                )

            wait_for(unhealthy_fence, 5.0, "SYS_STATUS geofence present, enabled, unhealthy")

            # The setpoints keep coming, and the vehicle in the fence's mode ignores them.
            dropped_before = vehicle.rules.targets_dropped
            held_at = vehicle.position_ned_m
            window_end_s = time.monotonic() + 1.0
            while time.monotonic() < window_end_s:
                driver.send_velocity(0.5, 0.0)
                moved_m = math.dist(held_at[:2], vehicle.position_ned_m[:2])
                assert moved_m < 0.05, f"moved {moved_m:.3f} m in {fence_mode}"
                time.sleep(0.02)
            assert vehicle.rules.targets_dropped > dropped_before
            assert vehicle.mode_name == fence_mode
    finally:
        ground.close()
