"""The SITL vehicle's configuration: one typed schema, validated when it is loaded.

A fleet file names the shared home and lists the vehicles; each vehicle picks the autopilot
profile it impersonates, its MAVLink ids, its port and its start pose in the shared frame::

    home: {latitude_deg: -35.363262, longitude_deg: 149.165237, altitude_amsl_m: 584.0}
    vehicles:
      - profile: ardupilot_blimp        # ardupilot_rover | ardupilot_copter | px4
        system_id: 1
        port: 0                         # UDP; 0: pick a free port
        tcp_port: null                  # also a TCP server (0: a free port); null: none
        start_position_m: [0.0, 0.0]    # north, east in the shared frame
        model: {kind: blimp, max_speed_mps: 0.3}
        telemetry: {local_position_ned_hz: 10, attitude_hz: 10, global_position_int_hz: 5}
        signing_key_hex: null           # 64 hex digits: require MAVLink 2 signing
        parameters: {MAX_VEL_XY: 0.4}   # override the profile's defaults

The home defaults to ArduPilot SITL's default location (CMAC, Canberra) so tools that show a
map have somewhere sensible to draw.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from onboard.config import (
    ConfigError,
    StrictModel,
    apply_overrides,
    format_validation_error,
    load_yaml_mapping,
)
from sim_hil.scenario import IntegratorVehicle, VehicleConfig

ProfileName = Literal["ardupilot_rover", "ardupilot_copter", "ardupilot_blimp", "px4"]
Vector2 = tuple[float, float]

SIGNING_KEY_BYTES = 32


class HomeConfig(StrictModel):
    """The shared frame's origin: LOCAL_POSITION_NED (0, 0, 0) of every vehicle is here."""

    latitude_deg: float = Field(-35.363262, ge=-90.0, le=90.0)
    longitude_deg: float = Field(149.165237, ge=-180.0, le=180.0)
    altitude_amsl_m: float = Field(584.0, ge=-500.0, le=10000.0)


class TelemetryRatesConfig(StrictModel):
    """Default stream rates; ground software may change them (REQUEST_DATA_STREAM,
    SET_MESSAGE_INTERVAL). HEARTBEAT is always 1 Hz, as on the autopilots."""

    local_position_ned_hz: float = Field(10.0, ge=0.0, le=200.0)
    attitude_hz: float = Field(10.0, ge=0.0, le=200.0)
    global_position_int_hz: float = Field(5.0, ge=0.0, le=200.0)
    sys_status_hz: float = Field(1.0, ge=0.0, le=50.0)


class SitlVehicleConfig(StrictModel):
    """One simulated autopilot and the model that moves it."""

    profile: ProfileName
    system_id: int = Field(1, ge=1, le=255)
    component_id: int = Field(1, ge=1, le=255, description="MAV_COMP_ID_AUTOPILOT1")
    bind_host: str = Field("127.0.0.1", description="address the UDP and TCP endpoints bind")
    port: int = Field(0, ge=0, le=65535, description="UDP port; 0: pick a free port")
    tcp_port: int | None = Field(
        None, ge=0, le=65535, description="TCP server port as well; 0: a free one; None: none"
    )
    udpout: tuple[str, ...] = Field((), description="HOST:PORT listeners to stream to")
    start_position_m: Vector2 = Field((0.0, 0.0), description="north, east; shared frame")
    start_yaw_rad: float = 0.0
    altitude_m: float | None = Field(
        None,
        ge=0.0,
        description="height above home an aerial vehicle climbs to once armed; None: 1 m "
        "(a ground rover stays at 0)",
    )
    model: VehicleConfig = Field(default_factory=IntegratorVehicle)
    physics_rate_hz: float = Field(100.0, ge=10.0, le=1000.0)
    telemetry: TelemetryRatesConfig = Field(default_factory=TelemetryRatesConfig)
    gcs_system_id: int = Field(
        255, ge=1, le=255, description="the one system RC override is accepted from"
    )
    signing_key_hex: str | None = Field(None, description="64 hex digits; None: no signing")
    initial_mode: str | None = Field(None, description="mode name; None: the profile's default")
    parameters: dict[str, float] = Field(default_factory=dict)

    @field_validator("udpout")
    @classmethod
    def _host_port(cls, targets: tuple[str, ...]) -> tuple[str, ...]:
        for target in targets:
            host, sep, port = target.rpartition(":")
            if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise ValueError(f"{target!r}: expected HOST:PORT")
        return targets

    @field_validator("signing_key_hex")
    @classmethod
    def _signing_key(cls, key: str | None) -> str | None:
        if key is None:
            return None
        try:
            raw = bytes.fromhex(key)
        except ValueError as exc:
            raise ValueError("signing key must be hexadecimal") from exc
        if len(raw) != SIGNING_KEY_BYTES:
            raise ValueError(f"signing key must be {SIGNING_KEY_BYTES} bytes (64 hex digits)")
        return key

    @model_validator(mode="after")
    def _known_parameters(self) -> SitlVehicleConfig:
        # Checked against the very table the vehicle will carry, so a typo fails at load.
        from drivers.mavlink.profiles import profile_by_name
        from sim_hil.sitl_vehicle.altitude import is_ground_vehicle
        from sim_hil.sitl_vehicle.firmware import behaviour_for

        profile = profile_by_name(self.profile)
        table = behaviour_for(profile).parameter_table(self.system_id, self.gcs_system_id)
        for name, value in self.parameters.items():
            if name not in table:
                raise ValueError(f"parameters.{name}: {self.profile} has no such parameter")
            table.set(name, value)  # ParameterError (a ValueError) names the bad value
        if is_ground_vehicle(profile) and self.altitude_m:
            raise ValueError("altitude_m: a ground rover stays on the ground (0 or null)")
        if self.initial_mode is not None and self.initial_mode not in profile.modes:
            known = ", ".join(profile.modes)
            raise ValueError(
                f"initial_mode: {self.profile} has no mode {self.initial_mode!r} ({known})"
            )
        return self

    @property
    def signing_key(self) -> bytes | None:
        return None if self.signing_key_hex is None else bytes.fromhex(self.signing_key_hex)

    @property
    def udpout_addresses(self) -> tuple[tuple[str, int], ...]:
        pairs = (target.rpartition(":") for target in self.udpout)
        return tuple((host, int(port)) for host, _, port in pairs)


class SitlFleetConfig(StrictModel):
    """Vehicles that run in one process, in one thread and one shared frame."""

    home: HomeConfig = Field(default_factory=HomeConfig)
    vehicles: tuple[SitlVehicleConfig, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _distinct(self) -> SitlFleetConfig:
        ids = [v.system_id for v in self.vehicles]
        if len(set(ids)) != len(ids):
            raise ValueError("vehicles: every vehicle needs its own system_id")
        ports = [v.port for v in self.vehicles if v.port != 0]
        if len(set(ports)) != len(ports):
            raise ValueError("vehicles: two vehicles cannot bind the same port")
        tcp_ports = [v.tcp_port for v in self.vehicles if v.tcp_port]
        if len(set(tcp_ports)) != len(tcp_ports):
            raise ValueError("vehicles: two vehicles cannot bind the same tcp_port")
        return self


def parse_fleet_config(document: dict[str, object], source: str = "fleet") -> SitlFleetConfig:
    """Validate a loaded document; ConfigError lists every problem with its dotted key."""
    try:
        return SitlFleetConfig.model_validate(document)
    except ValidationError as exc:
        raise ConfigError(source, format_validation_error(exc, document)) from exc


def load_fleet_config(path: Path | str, overrides: list[str] | None = None) -> SitlFleetConfig:
    """Load a fleet YAML file, apply ``key.path=value`` overrides, validate."""
    document = load_yaml_mapping(path)
    if overrides:
        document = apply_overrides(document, overrides)
    return parse_fleet_config(document, str(path))
