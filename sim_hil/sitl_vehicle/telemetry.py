"""What the vehicle tells the world: its telemetry messages and the schedule they stream on.

An autopilot streams status and state at rates the ground software chooses. The SITL vehicle
streams HEARTBEAT at 1 Hz (fixed, as both autopilots do), and SYS_STATUS, LOCAL_POSITION_NED,
ATTITUDE, GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD and EXTENDED_SYS_STATE at configured
default rates that REQUEST_DATA_STREAM (ArduPilot's stream groups) and
MAV_CMD_SET_MESSAGE_INTERVAL change, one message or one group at a time. On request it also
builds AUTOPILOT_VERSION, HOME_POSITION, GPS_GLOBAL_ORIGIN and PROTOCOL_VERSION.

The fields follow what ground software reads:
- HEARTBEAT: the profile's MAV_TYPE and MAV_AUTOPILOT, base_mode with CUSTOM_MODE_ENABLED
  (and SAFETY_ARMED, GUIDED_ENABLED in the velocity mode), custom_mode, system_status
  STANDBY when disarmed and ACTIVE when armed.
- SYS_STATUS: sensors present, enabled and healthy (gyro, accel, mag, baro, GPS, the control
  loops, motor outputs, AHRS, battery, the pre-arm check) and the fence healthy though absent,
  as ArduPilot reports it, so MAVProxy sees a healthy vehicle rather than a fence breach; the
  pre-arm health bit clears while a pre-arm check fails.
- AUTOPILOT_VERSION: MAVLINK2, COMMAND_INT, MISSION_INT, PARAM_FLOAT, the SET_POSITION_TARGET
  bits (advertised even by Blimp, as the firmware does) and the parameter encoding (C cast on
  ArduPilot, bytewise on PX4).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from drivers.mavlink.profiles import AutopilotProfile
from sim_hil.sitl_vehicle.config import TelemetryRatesConfig
from sim_hil.sitl_vehicle.firmware import behaviour_for
from sim_hil.sitl_vehicle.frame import SharedFrame
from sim_hil.sitl_vehicle.transport import MavlinkMessage

HEARTBEAT_RATE_HZ = 1.0

_M = mavlink2
SENSOR_BITS = (
    _M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | _M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | _M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | _M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | _M.MAV_SYS_STATUS_SENSOR_GPS
    | _M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | _M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | _M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | _M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | _M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | _M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | _M.MAV_SYS_STATUS_AHRS
    | _M.MAV_SYS_STATUS_SENSOR_BATTERY
    | _M.MAV_SYS_STATUS_PREARM_CHECK
)
CAPABILITIES_COMMON = (
    _M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | _M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | _M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | _M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | _M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | _M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
# Version numbers the vehicle claims (firmware.py): official releases.
_FIRMWARE_VERSION_TYPE_OFFICIAL = 255

# ArduPilot's REQUEST_DATA_STREAM groups (GCS_MAVLink/GCS_Common.cpp STREAM_*) for the
# messages this vehicle sends; MAV_DATA_STREAM_ALL (0) is all of them.
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    2: ("SYS_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE"),  # EXTENDED_STATUS
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),  # POSITION
    10: ("ATTITUDE",),  # EXTRA1
    11: ("VFR_HUD",),  # EXTRA2
}
STREAMED_MESSAGES = ("HEARTBEAT", *sorted({m for g in DATA_STREAM_GROUPS.values() for m in g}))


@dataclass(frozen=True)
class VehicleSnapshot:
    """The vehicle's state at one instant, in the shared frame (north, east, down)."""

    time_boot_s: float
    position_ned_m: tuple[float, float, float]
    velocity_ned_mps: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rps: float
    armed: bool
    custom_mode: int
    in_velocity_mode: bool
    prearm_ok: bool
    fence_present: bool = False
    fence_enabled: bool = False
    fence_breached: bool = False
    landed_state: int = _M.MAV_LANDED_STATE_ON_GROUND


class TelemetrySchedule:
    """When each streamed message is next due; intervals set per message or per group."""

    def __init__(self, rates: TelemetryRatesConfig, now_s: float) -> None:
        self._defaults_hz = {
            "HEARTBEAT": HEARTBEAT_RATE_HZ,
            "SYS_STATUS": rates.sys_status_hz,
            "LOCAL_POSITION_NED": rates.local_position_ned_hz,
            "ATTITUDE": rates.attitude_hz,
            "GLOBAL_POSITION_INT": rates.global_position_int_hz,
            "GPS_RAW_INT": 2.0,
            "VFR_HUD": 2.0,
            "EXTENDED_SYS_STATE": 1.0,
        }
        self._interval_s: dict[str, float | None] = {}
        self._next_s: dict[str, float] = {}
        for name, rate_hz in self._defaults_hz.items():
            self._set(name, rate_hz, now_s)

    def _set(self, name: str, rate_hz: float, now_s: float) -> None:
        self._interval_s[name] = 1.0 / rate_hz if rate_hz > 0 else None
        self._next_s[name] = now_s

    def set_rate_hz(self, name: str, rate_hz: float, now_s: float) -> bool:
        """Stream ``name`` at rate_hz (0 stops it); False if the vehicle cannot stream it."""
        if name not in self._defaults_hz or not math.isfinite(rate_hz) or rate_hz < 0:
            return False
        self._set(name, rate_hz, now_s)
        return True

    def set_interval_us(self, name: str, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, > 0 sets it."""
        if name not in self._defaults_hz:
            return False
        if interval_us < 0:
            return self.set_rate_hz(name, 0.0, now_s)
        if interval_us == 0:
            return self.set_rate_hz(name, self._defaults_hz[name], now_s)
        return self.set_rate_hz(name, 1e6 / interval_us, now_s)

    def interval_us(self, name: str) -> int | None:
        """MESSAGE_INTERVAL's value: the interval, -1 when stopped, None when not streamable."""
        if name not in self._interval_s:
            return None
        interval_s = self._interval_s[name]
        return -1 if interval_s is None else round(interval_s * 1e6)

    def request_data_stream(
        self, stream_id: int, rate_hz: float, start: bool, now_s: float
    ) -> None:
        """REQUEST_DATA_STREAM: one ArduPilot stream group (or all) to rate_hz, or stopped."""
        names = (
            [n for g in DATA_STREAM_GROUPS.values() for n in g]
            if stream_id == 0
            else list(DATA_STREAM_GROUPS.get(stream_id, ()))
        )
        for name in names:
            self.set_rate_hz(name, rate_hz if start else 0.0, now_s)

    def due(self, now_s: float) -> list[str]:
        """Messages due now; each is rescheduled one interval on (no burst after a stall)."""
        ready = []
        for name, interval_s in self._interval_s.items():
            if interval_s is None or now_s < self._next_s[name]:
                continue
            ready.append(name)
            self._next_s[name] = max(self._next_s[name] + interval_s, now_s - interval_s)
        return ready


class MessageFactory:
    """Builds the telemetry and information messages of one vehicle from a snapshot."""

    def __init__(self, profile: AutopilotProfile, frame: SharedFrame, system_id: int) -> None:
        self.profile = profile
        self.behaviour = behaviour_for(profile)
        self.frame = frame
        self.system_id = system_id
        self._builders: dict[str, Callable[[VehicleSnapshot], MavlinkMessage]] = {
            "HEARTBEAT": self.heartbeat,
            "SYS_STATUS": self.sys_status,
            "LOCAL_POSITION_NED": self.local_position_ned,
            "ATTITUDE": self.attitude,
            "GLOBAL_POSITION_INT": self.global_position_int,
            "GPS_RAW_INT": self.gps_raw_int,
            "VFR_HUD": self.vfr_hud,
            "EXTENDED_SYS_STATE": self.extended_sys_state,
            "HOME_POSITION": self.home_position,
            "GPS_GLOBAL_ORIGIN": self.gps_global_origin,
            "AUTOPILOT_VERSION": self.autopilot_version,
            "PROTOCOL_VERSION": self.protocol_version,
        }

    def can_build(self, name: str) -> bool:
        if name == "PROTOCOL_VERSION":
            # ArduPilot answers MAV_CMD_REQUEST_MESSAGE(PROTOCOL_VERSION) as unsupported.
            return self.behaviour.answers_protocol_version
        return name in self._builders

    def build(self, name: str, snapshot: VehicleSnapshot) -> MavlinkMessage:
        return self._builders[name](snapshot)

    @staticmethod
    def _time_boot_ms(snapshot: VehicleSnapshot) -> int:
        return int(snapshot.time_boot_s * 1000) & 0xFFFFFFFF

    def heartbeat(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        base_mode = _M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | _M.MAV_MODE_FLAG_STABILIZE_ENABLED
        base_mode |= _M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        if snapshot.in_velocity_mode:
            base_mode |= _M.MAV_MODE_FLAG_GUIDED_ENABLED
        if snapshot.armed:
            base_mode |= _M.MAV_MODE_FLAG_SAFETY_ARMED
        status = _M.MAV_STATE_ACTIVE if snapshot.armed else _M.MAV_STATE_STANDBY
        return _M.MAVLink_heartbeat_message(
            self.profile.mav_type,
            self.profile.mav_autopilot,
            base_mode,
            snapshot.custom_mode,
            status,
            3,
        )

    def sys_status(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        health = (
            SENSOR_BITS if snapshot.prearm_ok else SENSOR_BITS & ~_M.MAV_SYS_STATUS_PREARM_CHECK
        )
        # ArduPilot reports the fence healthy (not breached) even with no fence present or
        # enabled (GCS_Common.cpp update_sensor_status_flags); MAVProxy reads a missing
        # health bit as a breach. Present and enabled follow AC_Fence::sys_status_present and
        # sys_status_enabled; a breach clears the health bit (sys_status_failed).
        fence = _M.MAV_SYS_STATUS_GEOFENCE
        if not snapshot.fence_breached:
            health |= fence
        present = SENSOR_BITS | (fence if snapshot.fence_present else 0)
        enabled = SENSOR_BITS | (fence if snapshot.fence_enabled else 0)
        return _M.MAVLink_sys_status_message(
            present, enabled, health, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def local_position_ned(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        (n, e, d), (vn, ve, vd) = snapshot.position_ned_m, snapshot.velocity_ned_mps
        return _M.MAVLink_local_position_ned_message(
            self._time_boot_ms(snapshot), n, e, d, vn, ve, vd
        )

    def attitude(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        yaw = math.atan2(math.sin(snapshot.yaw_rad), math.cos(snapshot.yaw_rad))
        return _M.MAVLink_attitude_message(
            self._time_boot_ms(snapshot), 0.0, 0.0, yaw, 0.0, 0.0, snapshot.yaw_rate_rps
        )

    def _heading_cdeg(self, snapshot: VehicleSnapshot) -> int:
        return round(math.degrees(snapshot.yaw_rad) * 100.0) % 36000

    def global_position_int(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        n, e, d = snapshot.position_ned_m
        vn, ve, vd = snapshot.velocity_ned_mps
        position = self.frame.to_geodetic(n, e, d)
        return _M.MAVLink_global_position_int_message(
            self._time_boot_ms(snapshot),
            round(position.latitude_deg * 1e7),
            round(position.longitude_deg * 1e7),
            round(position.altitude_amsl_m * 1000.0),
            round(-d * 1000.0),
            round(vn * 100.0),
            round(ve * 100.0),
            round(vd * 100.0),
            self._heading_cdeg(snapshot),
        )

    def gps_raw_int(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        n, e, d = snapshot.position_ned_m
        vn, ve, _ = snapshot.velocity_ned_mps
        position = self.frame.to_geodetic(n, e, d)
        course = math.degrees(math.atan2(ve, vn)) % 360.0
        return _M.MAVLink_gps_raw_int_message(
            int(snapshot.time_boot_s * 1e6),
            _M.GPS_FIX_TYPE_3D_FIX,
            round(position.latitude_deg * 1e7),
            round(position.longitude_deg * 1e7),
            round(position.altitude_amsl_m * 1000.0),
            80,
            120,
            round(math.hypot(vn, ve) * 100.0),
            round(course * 100.0) % 36000,
            14,
        )

    def vfr_hud(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        vn, ve, vd = snapshot.velocity_ned_mps
        speed = math.hypot(vn, ve)
        heading = self._heading_cdeg(snapshot) // 100
        altitude = self.frame.home.altitude_amsl_m - snapshot.position_ned_m[2]
        return _M.MAVLink_vfr_hud_message(speed, speed, heading, 0, altitude, -vd)

    def extended_sys_state(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        # The landed state of the vertical model (altitude.py), as the land detectors
        # report it: ON_GROUND, TAKEOFF, IN_AIR, LANDING.
        return _M.MAVLink_extended_sys_state_message(
            _M.MAV_VTOL_STATE_UNDEFINED, snapshot.landed_state
        )

    def home_position(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        home = self.frame.home
        return _M.MAVLink_home_position_message(
            round(home.latitude_deg * 1e7),
            round(home.longitude_deg * 1e7),
            round(home.altitude_amsl_m * 1000.0),
            0.0,
            0.0,
            0.0,
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(snapshot.time_boot_s * 1e6),
        )

    def gps_global_origin(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        home = self.frame.home
        return _M.MAVLink_gps_global_origin_message(
            round(home.latitude_deg * 1e7),
            round(home.longitude_deg * 1e7),
            round(home.altitude_amsl_m * 1000.0),
            int(snapshot.time_boot_s * 1e6),
        )

    def autopilot_version(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        encoding = (
            _M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            if self.behaviour.bytewise_parameters
            else _M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        )
        major, minor, patch = self.behaviour.firmware_version
        version = (major << 24) | (minor << 16) | (patch << 8) | _FIRMWARE_VERSION_TYPE_OFFICIAL
        return _M.MAVLink_autopilot_version_message(
            CAPABILITIES_COMMON | encoding,
            version,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x5157_0000 + self.system_id,
        )

    def protocol_version(self, snapshot: VehicleSnapshot) -> MavlinkMessage:
        return _M.MAVLink_protocol_version_message(200, 100, 200, [0] * 8, [0] * 8)
