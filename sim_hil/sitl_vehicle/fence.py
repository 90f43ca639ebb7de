"""The vehicle's own geofence: the fence items it stores and the breach it acts on.

ArduPilot Copter and Rover keep a fence uploaded over the mission protocol with
mission_type MAV_MISSION_TYPE_FENCE and check it against the vehicle's position
(libraries/AC_Fence). The SITL vehicle models what the swarm's driver and ground software
see of that:

- FenceStore, the vehicle's side of the protocol (GCS_MAVLink/MissionItemProtocol.cpp):
  MISSION_COUNT starts an upload and the vehicle requests each item with
  MISSION_REQUEST_INT, re-requesting after ``REREQUEST_S`` of silence and cancelling the
  upload (MISSION_ACK OPERATION_CANCELLED) after ``UPLOAD_TIMEOUT_S``; an item with another
  seq than the one asked for gets MISSION_ACK INVALID_SEQUENCE and the upload goes on; an
  item in a frame or with a command a fence cannot hold (MissionItemProtocol_Fence.cpp)
  ends the upload with UNSUPPORTED_FRAME or UNSUPPORTED; the last item is answered
  MISSION_ACK ACCEPTED and replaces the stored fence. Downloads (MISSION_REQUEST_LIST,
  then MISSION_REQUEST_INT or MISSION_REQUEST per item) serve what was stored; during an
  upload they are DENIED. MISSION_CLEAR_ALL empties the fence.
- FenceMonitor, AC_Fence's polygon check: with FENCE_ENABLE = 1, the polygon bit of
  FENCE_TYPE and an inclusion polygon stored, a position outside the polygon is a breach
  (counted once per entry, breach time kept); back inside clears it. What the vehicle then
  does (switch to the mode FENCE_ACTION names, only while armed: ArduCopter/fence.cpp,
  Rover/fence.cpp) is the vehicle's, using profiles.FenceSupport.action_modes.
- The report: SYS_STATUS MAV_SYS_STATUS_GEOFENCE present / enabled / healthy as
  AC_Fence::sys_status_present/enabled/failed (enabled needs an action other than report
  only), FENCE_STATUS (breach_status, breach_count, breach_type BOUNDARY, breach_time) while
  enabled, and the STATUSTEXT "Polygon fence breached" (print_fence_message).

Simplifications: only inclusion polygons are checked (exclusion polygons and circles are
stored and served but not enforced), the max-altitude fence is a parameter only (the
vehicle flies at a fixed altitude), and the 100 m give-up distance is not modelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.mavlink.profiles import AutopilotProfile
from sim_hil.sitl_vehicle.params import ParameterTable
from sim_hil.sitl_vehicle.transport import MavlinkMessage

MAV_MISSION_TYPE_FENCE = 1
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15
FENCE_TYPE_POLYGON = 4
# MissionItemProtocol_Fence.cpp convert_MISSION_ITEM_INT_to_AC_PolyFenceItem: the frames and
# commands a fence item may have (GLOBAL, GLOBAL_INT, their RELATIVE_ALT and TERRAIN_ALT forms;
# polygon vertices, return point, circles).
FENCE_FRAMES = frozenset({0, 5, 3, 6, 10, 11})
FENCE_COMMANDS = frozenset({5000, 5001, 5002, 5003, 5004, 5005})
FENCE_BREACH_NONE = 0
FENCE_BREACH_BOUNDARY = 3
FENCE_ACTION_REPORT_ONLY = 0

REREQUEST_S = 1.0
"""MissionItemProtocol::update: wp_recv_timeout_ms = 1000 (plus the link's slowdown)."""
UPLOAD_TIMEOUT_S = 8.0
"""Silence after which an unfinished upload is cancelled (MissionItemProtocol.h
upload_timeout_ms = 8000)."""
BREACH_TEXT = "Polygon fence breached"


@dataclass(frozen=True)
class FenceItem:
    """One stored fence item, as MISSION_ITEM_INT carries it."""

    command: int
    frame: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, message: MavlinkMessage) -> FenceItem:
        return cls(
            int(message.command),
            int(message.frame),
            float(message.param1),
            float(message.param2),
            float(message.param3),
            float(message.param4),
            int(message.x),
            int(message.y),
            float(message.z),
        )


@dataclass
class _Upload:
    """An upload in progress: who sends it, how many items, which comes next."""

    peer: tuple[int, int]
    items: list[FenceItem]
    count: int
    last_heard_s: float
    last_request_s: float


class FenceStore:
    """The stored fence items and the vehicle's side of their mission protocol.

    ``handle`` takes a fence mission message and returns the replies; ``update`` is called
    every loop and returns the re-request (or cancellation) of a stalled upload.
    ``drop_requests`` is a test hook: that many of the next item requests are not sent, as a
    lossy radio would lose them.
    """

    def __init__(self) -> None:
        self.items: tuple[FenceItem, ...] = ()
        self.uploads_accepted = 0
        self.requests_dropped = 0
        self.drop_requests = 0
        self.silent = False
        """Test hook: answer no fence message at all (a vehicle that ignores the protocol)."""
        self._upload: _Upload | None = None

    @property
    def receiving(self) -> bool:
        return self._upload is not None

    def inclusion_polygons(self) -> list[list[tuple[float, float]]]:
        """The stored inclusion polygons, each a list of (latitude, longitude) degrees.

        A polygon is param1 consecutive vertices (AC_PolyFence_loader); a run that stops
        short is dropped, as the loader refuses it.
        """
        polygons: list[list[tuple[float, float]]] = []
        index = 0
        items = self.items
        while index < len(items):
            item = items[index]
            count = int(item.param1)
            if item.command != MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION or count < 3:
                index += 1
                continue
            run = items[index : index + count]
            if len(run) == count and all(
                i.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION for i in run
            ):
                polygons.append([(i.x / 1e7, i.y / 1e7) for i in run])
            index += count
        return polygons

    def handle(self, message: MavlinkMessage, now_s: float) -> list[MavlinkMessage]:
        if self.silent:
            return []
        kind = message.get_type()
        peer = (message.get_srcSystem(), message.get_srcComponent())
        if kind == "MISSION_COUNT":
            return self._start_upload(peer, int(message.count), now_s)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._receive_item(peer, message, now_s)
        if kind in (
            "MISSION_REQUEST_LIST",
            "MISSION_REQUEST_INT",
            "MISSION_REQUEST",
            "MISSION_CLEAR_ALL",
        ):
            # MissionItemProtocol.cpp: no download or clear while an upload is under way.
            if self._upload is not None:
                return [_ack(peer, MAV_MISSION_DENIED)]
            return self._answer_idle(kind, peer, message)
        return []  # MISSION_ACK ending a download needs no answer

    def _answer_idle(
        self, kind: str, peer: tuple[int, int], message: MavlinkMessage
    ) -> list[MavlinkMessage]:
        if kind == "MISSION_REQUEST_LIST":
            return [
                mavlink2.MAVLink_mission_count_message(
                    *peer, len(self.items), MAV_MISSION_TYPE_FENCE
                )
            ]
        if kind == "MISSION_CLEAR_ALL":
            self.items = ()
            return [_ack(peer, MAV_MISSION_ACCEPTED)]
        return self._serve_item(peer, int(message.seq), kind == "MISSION_REQUEST")

    def update(self, now_s: float) -> list[MavlinkMessage]:
        upload = self._upload
        if upload is None or self.silent:
            return []
        if now_s - upload.last_heard_s > UPLOAD_TIMEOUT_S:
            self._upload = None
            return [_ack(upload.peer, MAV_MISSION_OPERATION_CANCELLED)]
        if now_s - upload.last_request_s > REREQUEST_S:
            return self._request(upload, now_s)
        return []

    def _start_upload(
        self, peer: tuple[int, int], count: int, now_s: float
    ) -> list[MavlinkMessage]:
        if self._upload is not None and self._upload.peer != peer:
            return [_ack(peer, MAV_MISSION_DENIED)]
        if count == 0:
            self._upload = None
            self.items = ()
            self.uploads_accepted += 1
            return [_ack(peer, MAV_MISSION_ACCEPTED)]
        self._upload = _Upload(peer, [], count, now_s, now_s)
        return self._request(self._upload, now_s)

    def _request(self, upload: _Upload, now_s: float) -> list[MavlinkMessage]:
        upload.last_request_s = now_s
        if self.drop_requests > 0:
            self.drop_requests -= 1
            self.requests_dropped += 1
            return []
        return [
            mavlink2.MAVLink_mission_request_int_message(
                *upload.peer, len(upload.items), MAV_MISSION_TYPE_FENCE
            )
        ]

    def _receive_item(
        self, peer: tuple[int, int], message: MavlinkMessage, now_s: float
    ) -> list[MavlinkMessage]:
        upload = self._upload
        if upload is None or upload.peer != peer:
            return [_ack(peer, MAV_MISSION_DENIED)]
        if int(message.seq) != len(upload.items):
            return [_ack(peer, MAV_MISSION_INVALID_SEQUENCE)]
        if message.get_type() == "MISSION_ITEM":
            # MISSION_ITEM carries degrees as floats; store them as MISSION_ITEM_INT would.
            item = FenceItem(
                int(message.command),
                int(message.frame),
                float(message.param1),
                float(message.param2),
                float(message.param3),
                float(message.param4),
                round(message.x * 1e7),
                round(message.y * 1e7),
                float(message.z),
            )
        else:
            item = FenceItem.from_message(message)
        refusal = (
            MAV_MISSION_UNSUPPORTED_FRAME
            if item.frame not in FENCE_FRAMES
            else MAV_MISSION_UNSUPPORTED
            if item.command not in FENCE_COMMANDS
            else None
        )
        if refusal is not None:
            self._upload = None  # a refused item ends the upload; the old fence stays
            return [_ack(peer, refusal)]
        upload.items.append(item)
        upload.last_heard_s = now_s
        if len(upload.items) == upload.count:
            self.items = tuple(upload.items)
            self._upload = None
            self.uploads_accepted += 1
            return [_ack(peer, MAV_MISSION_ACCEPTED)]
        return self._request(upload, now_s)

    def _serve_item(self, peer: tuple[int, int], seq: int, as_float: bool) -> list[MavlinkMessage]:
        if not 0 <= seq < len(self.items):
            return [_ack(peer, MAV_MISSION_INVALID_SEQUENCE)]
        item = self.items[seq]
        if as_float:
            return [
                mavlink2.MAVLink_mission_item_message(
                    *peer,
                    seq,
                    item.frame,
                    item.command,
                    0,
                    1,
                    item.param1,
                    item.param2,
                    item.param3,
                    item.param4,
                    item.x / 1e7,
                    item.y / 1e7,
                    item.z,
                    MAV_MISSION_TYPE_FENCE,
                )
            ]
        return [
            mavlink2.MAVLink_mission_item_int_message(
                *peer,
                seq,
                item.frame,
                item.command,
                0,
                1,
                item.param1,
                item.param2,
                item.param3,
                item.param4,
                item.x,
                item.y,
                item.z,
                MAV_MISSION_TYPE_FENCE,
            )
        ]


def _ack(peer: tuple[int, int], result: int) -> MavlinkMessage:
    return mavlink2.MAVLink_mission_ack_message(*peer, result, MAV_MISSION_TYPE_FENCE)


def inside_polygon(point: tuple[float, float], polygon: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule on (latitude, longitude); a fence spans metres, so the flat map holds."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in zip(polygon, [*polygon[1:], polygon[0]], strict=True):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


class FenceMonitor:
    """AC_Fence's polygon breach state: breached, how often, since when."""

    def __init__(self) -> None:
        self.breached = False
        self.breach_count = 0
        self.breach_time_ms = 0

    def check(
        self,
        position_deg: tuple[float, float],
        polygons: Sequence[Sequence[tuple[float, float]]],
        active: bool,
        time_boot_ms: int,
    ) -> bool:
        """Update the breach state; True on a new breach (outside every inclusion polygon's
        intersection: AC_PolyFence_loader::breached is outside any inclusion polygon)."""
        if not active or not polygons:
            self.breached = False
            return False
        outside = any(not inside_polygon(position_deg, polygon) for polygon in polygons)
        if not outside:
            self.breached = False
            return False
        if self.breached:
            return False
        self.breached = True
        self.breach_count = min(self.breach_count + 1, 65500)
        self.breach_time_ms = time_boot_ms
        return True

    def fence_status(self) -> MavlinkMessage:
        return mavlink2.MAVLink_fence_status_message(
            int(self.breached),
            self.breach_count,
            FENCE_BREACH_BOUNDARY if self.breached else FENCE_BREACH_NONE,
            self.breach_time_ms,
        )


def fence_flags(
    profile: AutopilotProfile, params: ParameterTable, store: FenceStore
) -> tuple[bool, bool, bool]:
    """(present, checked, enabled) as AC_Fence: present = polygon type configured and a
    polygon stored; checked = present and FENCE_ENABLE; enabled (the SYS_STATUS bit) also
    needs an action other than report only."""
    if profile.fence is None:
        return False, False, False
    present = bool(int(params.get("FENCE_TYPE", 0)) & FENCE_TYPE_POLYGON) and bool(
        store.inclusion_polygons()
    )
    checked = present and params.get("FENCE_ENABLE", 0.0) == 1.0
    report_only = int(params.get("FENCE_ACTION", 0)) == FENCE_ACTION_REPORT_ONLY
    return present, checked, checked and not report_only
