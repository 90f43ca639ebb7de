"""Vehicle telemetry as typed values, validated where it enters.

Each dataclass is one MAVLink message the driver uses, in SI units with the frame in the
name, stamped with the driver's monotonic clock at receipt (``received_s``; the autopilot's
boot time is kept as ``time_boot_s`` for logs, but the agent compares ages on its own
clock). A message whose numbers cannot be true (NaN position, latitude beyond ±90°) raises
TelemetryRejectedError and is dropped and counted; it never reaches the agent.

    LOCAL_POSITION_NED  -> LocalPositionNed   (position_ned_m, velocity_ned_mps)
    ATTITUDE            -> Attitude           (roll/pitch/yaw rad, rates rad/s)
    GLOBAL_POSITION_INT -> GlobalPosition     (degE7 -> deg, mm -> m, cm/s -> m/s)
    HEARTBEAT           -> VehicleHeartbeat   (mode name from the profile, armed flag)
    SYS_STATUS          -> SystemStatus       (sensor bitmasks, battery, comms drop rate)
    STATUSTEXT          -> StatusText         (severity and text; also logged by the driver)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.mavlink.errors import TelemetryRejectedError
from drivers.mavlink.profiles import MAV_MODE_FLAG_SAFETY_ARMED, AutopilotProfile
from drivers.mavlink.wire import Message

UINT16_UNKNOWN = 0xFFFF
INT16_UNKNOWN = -1
MAV_SEVERITY_NAMES = (
    "EMERGENCY",
    "ALERT",
    "CRITICAL",
    "ERROR",
    "WARNING",
    "NOTICE",
    "INFO",
    "DEBUG",
)


def _finite(message_type: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise TelemetryRejectedError(message_type, f"{name} is {value}")


@dataclass(frozen=True)
class LocalPositionNed:
    """LOCAL_POSITION_NED: position and velocity about the autopilot's local origin (EKF)."""

    north_m: float
    east_m: float
    down_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    time_boot_s: float
    received_s: float

    @classmethod
    def from_message(cls, message: Message, received_s: float) -> LocalPositionNed:
        _finite(
            "LOCAL_POSITION_NED",
            x=message.x,
            y=message.y,
            z=message.z,
            vx=message.vx,
            vy=message.vy,
            vz=message.vz,
        )
        return cls(
            north_m=float(message.x),
            east_m=float(message.y),
            down_m=float(message.z),
            vn_mps=float(message.vx),
            ve_mps=float(message.vy),
            vd_mps=float(message.vz),
            time_boot_s=message.time_boot_ms / 1000.0,
            received_s=received_s,
        )


@dataclass(frozen=True)
class Attitude:
    """ATTITUDE: Euler angles of the body frame (FRD) relative to local NED."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_radps: float
    pitch_rate_radps: float
    yaw_rate_radps: float
    time_boot_s: float
    received_s: float

    @classmethod
    def from_message(cls, message: Message, received_s: float) -> Attitude:
        _finite(
            "ATTITUDE",
            roll=message.roll,
            pitch=message.pitch,
            yaw=message.yaw,
            rollspeed=message.rollspeed,
            pitchspeed=message.pitchspeed,
            yawspeed=message.yawspeed,
        )
        return cls(
            roll_rad=float(message.roll),
            pitch_rad=float(message.pitch),
            yaw_rad=float(message.yaw),
            roll_rate_radps=float(message.rollspeed),
            pitch_rate_radps=float(message.pitchspeed),
            yaw_rate_radps=float(message.yawspeed),
            time_boot_s=message.time_boot_ms / 1000.0,
            received_s=received_s,
        )


@dataclass(frozen=True)
class GlobalPosition:
    """GLOBAL_POSITION_INT: the fused global position (WGS84) and NED ground velocity."""

    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float
    relative_altitude_m: float
    vn_mps: float
    ve_mps: float
    vd_mps: float
    heading_deg: float | None
    time_boot_s: float
    received_s: float

    @classmethod
    def from_message(cls, message: Message, received_s: float) -> GlobalPosition:
        latitude_deg = message.lat / 1e7
        longitude_deg = message.lon / 1e7
        if not -90.0 <= latitude_deg <= 90.0:
            raise TelemetryRejectedError("GLOBAL_POSITION_INT", f"latitude {latitude_deg}°")
        if not -180.0 <= longitude_deg <= 180.0:
            raise TelemetryRejectedError("GLOBAL_POSITION_INT", f"longitude {longitude_deg}°")
        heading = None if message.hdg == UINT16_UNKNOWN else message.hdg / 100.0
        return cls(
            latitude_deg=latitude_deg,
            longitude_deg=longitude_deg,
            altitude_amsl_m=message.alt / 1000.0,
            relative_altitude_m=message.relative_alt / 1000.0,
            vn_mps=message.vx / 100.0,
            ve_mps=message.vy / 100.0,
            vd_mps=message.vz / 100.0,
            heading_deg=heading,
            time_boot_s=message.time_boot_ms / 1000.0,
            received_s=received_s,
        )


@dataclass(frozen=True)
class VehicleHeartbeat:
    """HEARTBEAT of the vehicle: what it is, which mode it is in, whether it is armed."""

    system_id: int
    component_id: int
    mav_type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mode_name: str | None
    """The profile's name for custom_mode; None for a mode the profile does not know."""
    received_s: float

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    @classmethod
    def from_message(
        cls, message: Message, profile: AutopilotProfile, received_s: float
    ) -> VehicleHeartbeat:
        return cls(
            system_id=message.get_srcSystem(),
            component_id=message.get_srcComponent(),
            mav_type=message.type,
            autopilot=message.autopilot,
            base_mode=message.base_mode,
            custom_mode=message.custom_mode,
            system_status=message.system_status,
            mode_name=profile.mode_name(message.custom_mode),
            received_s=received_s,
        )


@dataclass(frozen=True)
class SystemStatus:
    """SYS_STATUS: onboard sensors (MAV_SYS_STATUS_SENSOR bits), battery, link quality."""

    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    load_percent: float
    battery_voltage_v: float | None
    battery_current_a: float | None
    battery_remaining_percent: int | None
    drop_rate_comm_percent: float
    received_s: float

    @property
    def unhealthy_sensors(self) -> int:
        """Bits of sensors that are enabled but not healthy."""
        return self.sensors_enabled & ~self.sensors_health

    @classmethod
    def from_message(cls, message: Message, received_s: float) -> SystemStatus:
        voltage = None if message.voltage_battery == UINT16_UNKNOWN else message.voltage_battery
        current = None if message.current_battery == INT16_UNKNOWN else message.current_battery
        remaining = None if message.battery_remaining == -1 else int(message.battery_remaining)
        return cls(
            sensors_present=message.onboard_control_sensors_present,
            sensors_enabled=message.onboard_control_sensors_enabled,
            sensors_health=message.onboard_control_sensors_health,
            load_percent=message.load / 10.0,
            battery_voltage_v=None if voltage is None else voltage / 1000.0,
            battery_current_a=None if current is None else current / 100.0,
            battery_remaining_percent=remaining,
            drop_rate_comm_percent=message.drop_rate_comm / 100.0,
            received_s=received_s,
        )


@dataclass(frozen=True)
class StatusText:
    """STATUSTEXT: a line of text from the autopilot (pre-arm failures, mode refusals)."""

    severity: int
    text: str
    system_id: int
    received_s: float

    @property
    def severity_name(self) -> str:
        if 0 <= self.severity < len(MAV_SEVERITY_NAMES):
            return MAV_SEVERITY_NAMES[self.severity]
        return f"SEVERITY{self.severity}"

    @classmethod
    def from_message(cls, message: Message, received_s: float) -> StatusText:
        text = message.text
        if isinstance(text, bytes):
            text = text.decode("utf-8", errors="replace")
        return cls(
            severity=int(message.severity),
            text=str(text).rstrip("\x00").strip(),
            system_id=message.get_srcSystem(),
            received_s=received_s,
        )

    def log_line(self) -> str:
        return f"vehicle {self.system_id} {self.severity_name}: {self.text}"


@dataclass(frozen=True)
class TelemetrySnapshot:
    """The latest value of each telemetry message, None until the first one arrives."""

    heartbeat: VehicleHeartbeat | None = None
    local_position: LocalPositionNed | None = None
    attitude: Attitude | None = None
    global_position: GlobalPosition | None = None
    system_status: SystemStatus | None = None
