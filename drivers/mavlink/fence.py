"""The autopilot's own fence: an inclusion polygon uploaded, read back and enabled.

The onboard safety filter keeps the robot inside the arena; the autopilot's fence is the
second layer that still acts when the companion computer misbehaves. It travels over the
MAVLink mission protocol with mission_type MAV_MISSION_TYPE_FENCE (ArduPilot
libraries/GCS_MAVLink/MissionItemProtocol.cpp, MissionItemProtocol_Fence.cpp):

    upload:   MISSION_COUNT(n, fence) -> vehicle MISSION_REQUEST_INT(seq) / MISSION_REQUEST(seq)
              -> MISSION_ITEM_INT(seq) ... -> vehicle MISSION_ACK(ACCEPTED)
    download: MISSION_REQUEST_LIST(fence) -> MISSION_COUNT(n) -> MISSION_REQUEST_INT(seq)
              -> MISSION_ITEM_INT(seq) ... -> our MISSION_ACK(ACCEPTED)

Each vertex is one MISSION_ITEM_INT, command MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
param1 = the polygon's vertex count, x/y = latitude/longitude in 1e-7 degrees, frame
MAV_FRAME_GLOBAL. The vehicle re-requests an item it did not get after about 1 s
(MissionItemProtocol::update), so a lost request or item costs a second, not the upload; we
resend MISSION_COUNT while no request comes and re-request a download item that does not
arrive. An item whose seq the vehicle did not ask for is answered INVALID_SEQUENCE and does
not end the upload, so that answer is not a failure. Every wait has a deadline: a vehicle
that never answers gives FenceUploadError naming the step, never a hang.

The I/O thread files the vehicle's mission messages in a MissionInbox; FenceClient runs on
the caller's thread and waits on it.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from drivers.mavlink.errors import FenceUploadError, MavlinkError
from drivers.mavlink.geodesy import GeodeticOrigin, local_ne_to_geodetic
from drivers.mavlink.profiles import FenceSupport
from drivers.mavlink.wire import Codec, Message, enum_name

MAV_MISSION_TYPE_FENCE = 1
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_FRAME_GLOBAL = 0
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_INVALID_SEQUENCE = 13

MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_REAL32 = 9

FENCE_TYPE_ALT_MAX = 1
FENCE_TYPE_POLYGON = 4
"""FENCE_TYPE bits (AC_Fence.h AC_FENCE_TYPE_ALT_MAX, AC_FENCE_TYPE_POLYGON)."""

DEGREES_E7 = 1e7
VERTEX_TOLERANCE_DEG = 1e-7
"""Read-back vertices must agree within one unit of MISSION_ITEM_INT's x/y."""

MISSION_MESSAGES = frozenset(
    {"MISSION_COUNT", "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM_INT", "MISSION_ACK"}
)


@dataclass(frozen=True)
class FenceVertex:
    """One polygon vertex, WGS84 degrees."""

    latitude_deg: float
    longitude_deg: float


@dataclass(frozen=True)
class VerifiedFence:
    """What the vehicle holds after upload_fence: read back and compared, parameters echoed."""

    polygon_ne_m: tuple[tuple[float, float], ...]
    vertices: tuple[FenceVertex, ...]
    origin: GeodeticOrigin
    parameters: dict[str, float]
    action: str


def polygon_to_vertices(
    polygon_ne_m: Sequence[tuple[float, float]], origin: GeodeticOrigin
) -> tuple[FenceVertex, ...]:
    """The polygon's vertices (north, east metres about origin) as rounded 1e-7 degrees."""
    if len(polygon_ne_m) < 3:
        raise FenceUploadError("upload", f"a polygon needs 3 vertices, got {len(polygon_ne_m)}")
    vertices = []
    for north_m, east_m in polygon_ne_m:
        latitude_deg, longitude_deg = local_ne_to_geodetic(north_m, east_m, origin)
        vertices.append(
            FenceVertex(
                round(latitude_deg * DEGREES_E7) / DEGREES_E7,
                round(longitude_deg * DEGREES_E7) / DEGREES_E7,
            )
        )
    return tuple(vertices)


def mismatch(sent: Sequence[FenceVertex], read_back: Sequence[FenceVertex]) -> str | None:
    """Why the read-back polygon differs from the one sent, None if they agree."""
    if len(sent) != len(read_back):
        return f"sent {len(sent)} vertices, vehicle holds {len(read_back)}"
    for index, (a, b) in enumerate(zip(sent, read_back, strict=True)):
        # The 1e-12 absorbs the float rounding of degE7 / 1e7, not a real difference.
        limit_deg = VERTEX_TOLERANCE_DEG + 1e-12
        if (
            abs(a.latitude_deg - b.latitude_deg) > limit_deg
            or abs(a.longitude_deg - b.longitude_deg) > limit_deg
        ):
            return f"vertex {index}: sent {a}, vehicle holds {b}"
    return None


class MissionInbox:
    """The vehicle's mission-protocol messages of one type, waited on by FenceClient."""

    def __init__(self, monotonic: Callable[[], float], capacity: int = 256) -> None:
        self._monotonic = monotonic
        self._condition = threading.Condition()
        self._messages: deque[Message] = deque(maxlen=capacity)
        self._closed = False

    def put(self, message: Message) -> None:
        """Called by the I/O thread for every MISSION_* message from the vehicle."""
        if int(getattr(message, "mission_type", 0)) != MAV_MISSION_TYPE_FENCE:
            return
        with self._condition:
            self._messages.append(message)
            self._condition.notify_all()

    def clear(self) -> None:
        with self._condition:
            self._messages.clear()

    def close(self) -> None:
        with self._condition:
            self._closed = True
            self._condition.notify_all()

    def take(self, wanted: Callable[[Message], bool], deadline_s: float) -> Message | None:
        """The oldest message ``wanted`` accepts (others before it are dropped), or None at
        the deadline."""
        with self._condition:
            while not self._closed:
                while self._messages:
                    message = self._messages.popleft()
                    if wanted(message):
                        return message
                remaining_s = deadline_s - self._monotonic()
                if remaining_s <= 0:
                    return None
                self._condition.wait(remaining_s)
        return None


class FenceClient:
    """Upload and download of the fence polygon over one link (the caller's thread)."""

    def __init__(
        self,
        send: Callable[[Callable[[Codec], None]], None],
        inbox: MissionInbox,
        monotonic: Callable[[], float],
        *,
        target_system: int,
        target_component: int,
        own_system: int,
        own_component: int,
        item_timeout_s: float,
        transfer_timeout_s: float,
    ) -> None:
        self._send = send
        self._inbox = inbox
        self._monotonic = monotonic
        self._target = (target_system, target_component)
        self._own = (own_system, own_component)
        self._item_timeout_s = item_timeout_s
        self._transfer_timeout_s = transfer_timeout_s

    def _for_us(self, message: Message) -> bool:
        system = int(getattr(message, "target_system", 0))
        component = int(getattr(message, "target_component", 0))
        return system in (0, self._own[0]) and component in (0, self._own[1])

    def upload_and_enable(
        self,
        vertices: Sequence[FenceVertex],
        parameters: dict[str, float],
        set_parameter: Callable[[str, float, int], float],
    ) -> None:
        """Upload, read back and compare, then set the parameters in order; each step's
        failure is a FenceUploadError naming it. set_parameter returns the echoed value."""
        self.upload(vertices)
        why = mismatch(vertices, self.download())
        if why is not None:
            raise FenceUploadError("verify", why)
        for name, value in parameters.items():
            param_type = MAV_PARAM_TYPE_REAL32 if name == "FENCE_ALT_MAX" else MAV_PARAM_TYPE_INT8
            try:
                held = set_parameter(name, value, param_type)
            except MavlinkError as exc:
                raise FenceUploadError("parameter", f"{name}: {exc}") from None
            if abs(held - value) > 1e-3:
                raise FenceUploadError(
                    "parameter", f"{name} set to {value:g}, vehicle holds {held:g}"
                )

    def upload(self, vertices: Sequence[FenceVertex]) -> None:
        """Send the polygon; returns once the vehicle ACKs it ACCEPTED."""
        count = len(vertices)
        self._inbox.clear()
        deadline_s = self._monotonic() + self._transfer_timeout_s
        send_count = self._send_count(count)
        send_count()
        requested: set[int] = set()
        while True:
            now_s = self._monotonic()
            if now_s >= deadline_s:
                raise FenceUploadError(
                    "upload",
                    f"no MISSION_ACK within {self._transfer_timeout_s:.1f} s "
                    f"({len(requested)} of {count} items requested)",
                )
            message = self._inbox.take(
                lambda m: (
                    self._for_us(m)
                    and m.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")
                ),
                min(deadline_s, now_s + self._item_timeout_s),
            )
            if message is None:
                if not requested:
                    send_count()  # the count or the first request was lost
                continue
            if message.get_type() == "MISSION_ACK":
                result = int(message.type)
                if result == MAV_MISSION_ACCEPTED and len(requested) == count:
                    return
                if result == MAV_MISSION_INVALID_SEQUENCE:
                    continue  # an item the vehicle did not ask for; it asks again
                raise FenceUploadError(
                    "upload",
                    f"vehicle answered MISSION_ACK {enum_name('MAV_MISSION_RESULT', result)} "
                    f"({result}) after {len(requested)} of {count} items",
                )
            seq = int(message.seq)
            if not 0 <= seq < count:
                raise FenceUploadError("upload", f"vehicle asked for item {seq} of {count}")
            requested.add(seq)
            self._send(self._item_sender(seq, count, vertices[seq]))

    def _item_sender(self, seq: int, count: int, vertex: FenceVertex) -> Callable[[Codec], None]:
        system, component = self._target

        def send(codec: Codec) -> None:
            codec.mission_item_int_send(
                system,
                component,
                seq,
                MAV_FRAME_GLOBAL,
                MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                0,
                1,
                float(count),
                0.0,
                0.0,
                0.0,
                round(vertex.latitude_deg * DEGREES_E7),
                round(vertex.longitude_deg * DEGREES_E7),
                0.0,
                MAV_MISSION_TYPE_FENCE,
            )

        return send

    def _send_count(self, count: int) -> Callable[[], None]:
        system, component = self._target
        return lambda: self._send(
            lambda c: c.mission_count_send(system, component, count, MAV_MISSION_TYPE_FENCE)
        )

    def download(self) -> tuple[FenceVertex, ...]:
        """The fence items the vehicle holds, as polygon inclusion vertices."""
        system, component = self._target
        self._inbox.clear()
        deadline_s = self._monotonic() + self._transfer_timeout_s
        count_message = self._exchange(
            lambda c: c.mission_request_list_send(system, component, MAV_MISSION_TYPE_FENCE),
            lambda m: m.get_type() == "MISSION_COUNT",
            deadline_s,
            "MISSION_COUNT",
        )
        count = int(count_message.count)
        vertices: list[FenceVertex] = []
        for seq in range(count):
            item = self._exchange(
                _request_item(system, component, seq),
                _is_item(seq),
                deadline_s,
                f"MISSION_ITEM_INT {seq} of {count}",
            )
            if int(item.command) != MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION:
                raise FenceUploadError(
                    "download",
                    f"item {seq} is command {int(item.command)}, not an inclusion vertex",
                )
            vertices.append(FenceVertex(int(item.x) / DEGREES_E7, int(item.y) / DEGREES_E7))
        self._send(
            lambda c: c.mission_ack_send(
                system, component, MAV_MISSION_ACCEPTED, MAV_MISSION_TYPE_FENCE
            )
        )
        return tuple(vertices)

    def _exchange(
        self,
        request: Callable[[Codec], None],
        wanted: Callable[[Message], bool],
        deadline_s: float,
        what: str,
    ) -> Message:
        """Send request until a wanted answer comes (one resend per item timeout)."""
        while True:
            now_s = self._monotonic()
            if now_s >= deadline_s:
                raise FenceUploadError(
                    "download", f"no {what} within {self._transfer_timeout_s:.1f} s"
                )
            self._send(request)
            answer = self._inbox.take(
                lambda m: self._for_us(m) and (wanted(m) or m.get_type() == "MISSION_ACK"),
                min(deadline_s, now_s + self._item_timeout_s),
            )
            if answer is None:
                continue
            if answer.get_type() == "MISSION_ACK" and not wanted(answer):
                result = int(answer.type)
                raise FenceUploadError(
                    "download",
                    f"vehicle answered MISSION_ACK {enum_name('MAV_MISSION_RESULT', result)} "
                    f"({result}) instead of {what}",
                )
            return answer


def _request_item(system: int, component: int, seq: int) -> Callable[[Codec], None]:
    def send(codec: Codec) -> None:
        codec.mission_request_int_send(system, component, seq, MAV_MISSION_TYPE_FENCE)

    return send


def _is_item(seq: int) -> Callable[[Message], bool]:
    def wanted(message: Message) -> bool:
        return bool(message.get_type() == "MISSION_ITEM_INT" and int(message.seq) == seq)

    return wanted


def fence_parameters(
    support: FenceSupport, action: str | None, altitude_max_m: float | None
) -> tuple[str, dict[str, float]]:
    """(action name, parameters in the order to set them): FENCE_ENABLE last, so the vehicle
    never holds an enabled fence whose type or action is still the old one."""
    action_name = action if action is not None else support.default_action
    if action_name not in support.actions:
        known = ", ".join(support.actions)
        raise FenceUploadError("parameter", f"unknown FENCE_ACTION {action_name!r} ({known})")
    fence_type = FENCE_TYPE_POLYGON
    parameters: dict[str, float] = {}
    if altitude_max_m is not None:
        if not support.has_altitude_max:
            raise FenceUploadError("parameter", "this autopilot has no FENCE_ALT_MAX")
        fence_type |= FENCE_TYPE_ALT_MAX
        parameters["FENCE_ALT_MAX"] = float(altitude_max_m)
    parameters["FENCE_TYPE"] = float(fence_type)
    parameters["FENCE_ACTION"] = float(support.actions[action_name])
    parameters["FENCE_ENABLE"] = 1.0
    return action_name, parameters
