"""MavlinkConfig: everything the MAVLink driver needs, validated when it is loaded.

One schema, defaults defined here once, errors naming the dotted key (onboard.config's
StrictModel: unknown keys are errors). A robot's YAML carries it as::

    flight_controller:
      kind: mavlink
      connection: udpin:0.0.0.0:14550   # or tcp:host:port, udpout:host:port, /dev/ttyACM0,921600
      profile: ardupilot_blimp          # ardupilot_rover | ardupilot_copter | ardupilot_blimp | px4
      system_id: 255                    # Blimp: must be the vehicle's MAV_GCS_SYSID / SYSID_MYGCS
      component_id: 191                 # MAV_COMP_ID_ONBOARD_COMPUTER
      setpoint_rate_hz: 10
      max_speed_mps: 0.3
      arm: false                        # arming is opt-in
      signing: {key_file: /etc/swarm/mavlink.key}
      pose: {source: local_position_ned}  # or {source: global_position_int, origin: {...}}
      fence: {upload: true, action: null, altitude_max_m: null}  # the autopilot's own fence

Checks that need the profile happen here too: PX4 needs a setpoint stream above 2 Hz and a
pre-stream longer than 1 s; the Blimp bridge only works from the vehicle's GCS system id.
Files are not read here (a key file is read when the driver starts), so loading a config
never touches the machine it describes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, ValidationError, field_validator, model_validator

from drivers.mavlink.errors import ConnectionSpecError, SigningKeyError
from drivers.mavlink.profiles import (
    MAV_COMP_ID_ONBOARD_COMPUTER,
    PROFILES,
    AutopilotProfile,
    VelocityCommand,
)
from drivers.mavlink.rc_bridge import BlimpRcBridge, RcChannelCalibration
from drivers.mavlink.transport import ConnectionSpec, parse_connection
from onboard.config import (
    ConfigError,
    StrictModel,
    apply_overrides,
    format_validation_error,
    load_yaml_mapping,
)

ProfileName = Literal["ardupilot_rover", "ardupilot_copter", "ardupilot_blimp", "px4"]


class SigningConfig(StrictModel):
    """MAVLink 2 signing: exactly one of key_hex, key_file, passphrase.

    passphrase gives SHA-256(passphrase), the key MAVProxy's 'signing setup' derives.
    allow_unsigned: message names accepted without a signature (a SiK radio's RADIO_STATUS
    cannot be signed); everything else unsigned or wrongly signed is rejected and counted.
    """

    key_hex: SecretStr | None = None
    key_file: Path | None = None
    passphrase: SecretStr | None = None
    link_id: int = Field(0, ge=0, le=255)
    allow_unsigned: tuple[str, ...] = ("RADIO_STATUS",)

    @model_validator(mode="after")
    def _one_key_source(self) -> SigningConfig:
        given = [n for n in ("key_hex", "key_file", "passphrase") if getattr(self, n) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of key_hex, key_file, passphrase")
        if self.key_hex is not None:
            from drivers.mavlink.wire import signing_key_from_hex

            try:
                signing_key_from_hex(self.key_hex.get_secret_value())
            except SigningKeyError as exc:
                raise ValueError(f"key_hex: {exc.reason}") from None
        return self

    @field_validator("allow_unsigned")
    @classmethod
    def _known_messages(cls, names: tuple[str, ...]) -> tuple[str, ...]:
        from drivers.mavlink.wire import message_id

        for name in names:
            try:
                message_id(name)
            except KeyError:
                raise ValueError(f"unknown MAVLink message {name!r}") from None
        return tuple(n.upper() for n in names)

    def load_key(self) -> bytes:
        """The 32-byte key (reads key_file now); SigningKeyError says what is wrong."""
        from drivers.mavlink import wire

        if self.key_hex is not None:
            return wire.signing_key_from_hex(self.key_hex.get_secret_value())
        if self.key_file is not None:
            return wire.signing_key_from_file(str(self.key_file))
        assert self.passphrase is not None
        return wire.signing_key_from_passphrase(self.passphrase.get_secret_value())


class OriginConfig(StrictModel):
    """The shared frame's origin for GPS conversion (WGS84 degrees)."""

    latitude_deg: float = Field(gt=-90, lt=90)
    longitude_deg: float = Field(ge=-180, le=180)


class PoseConfig(StrictModel):
    """Where latest_pose comes from.

    local_position_ned: the autopilot's LOCAL_POSITION_NED (indoors with motion capture
    feeding the EKF, or all robots sharing one EKF origin). global_position_int: GPS converted
    about ``origin``, the same origin on every robot. A pose older than max_age_s is None.
    """

    source: Literal["local_position_ned", "global_position_int"] = "local_position_ned"
    origin: OriginConfig | None = None
    max_age_s: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _origin_for_gps(self) -> PoseConfig:
        if self.source == "global_position_int" and self.origin is None:
            raise ValueError("global_position_int needs origin: {latitude_deg, longitude_deg}")
        return self


class TimeoutsConfig(StrictModel):
    """How long to wait for the vehicle, and when silence means loss."""

    heartbeat_wait_s: float = Field(10.0, gt=0)
    """First vehicle HEARTBEAT after opening the link."""
    command_ack_s: float = Field(1.0, gt=0)
    """COMMAND_ACK per attempt; a command is sent command_attempts times."""
    command_attempts: int = Field(3, ge=1, le=10)
    mode_confirm_s: float = Field(3.0, gt=0)
    """After an accepted mode change, until the HEARTBEAT shows the mode."""
    parameter_s: float = Field(1.0, gt=0)
    setpoint_stale_s: float = Field(0.5, gt=0)
    """No send_velocity within this: the driver streams zero velocity (and logs it)."""
    loss_heartbeats: int = Field(3, ge=1)
    reconnect_interval_s: float = Field(1.0, gt=0)
    connect_s: float = Field(2.0, gt=0)
    """TCP connect timeout."""


class BlimpBridgeConfig(StrictModel):
    """ArduPilot Blimp VELOCITY mode through RC_CHANNELS_OVERRIDE (see rc_bridge.BlimpRcBridge).

    With read_vehicle_parameters the driver reads LOIT_MAX_VELX/Y, SIMPLE, RCMAP_* and the
    GCS system id from the vehicle when taking control and uses the vehicle's values; a GCS
    system id other than ours is refused (the blimp would ignore every override).
    """

    gcs_system_id: int = Field(255, ge=1, le=255)
    override_rate_hz: float = Field(10.0, gt=0, le=50)
    read_vehicle_parameters: bool = True
    right_channel: int = Field(1, ge=1, le=8)
    front_channel: int = Field(2, ge=1, le=8)
    up_channel: int = Field(3, ge=1, le=8)
    yaw_channel: int = Field(4, ge=1, le=8)
    trim_pwm: int = Field(1500, ge=800, le=2200)
    min_pwm: int = Field(1100, ge=800, le=2200)
    max_pwm: int = Field(1900, ge=800, le=2200)
    dead_zone_pwm: int = Field(20, ge=0, le=200)
    max_vel_x_mps: float = Field(0.5, gt=0)
    max_vel_y_mps: float = Field(0.5, gt=0)
    simple_mode: bool = False

    @model_validator(mode="after")
    def _bridge_is_consistent(self) -> BlimpBridgeConfig:
        try:
            self.rc_bridge()
        except ValueError as exc:
            raise ValueError(str(exc)) from None
        return self

    def rc_bridge(self) -> BlimpRcBridge:
        stick = RcChannelCalibration(
            trim_pwm=self.trim_pwm,
            min_pwm=self.min_pwm,
            max_pwm=self.max_pwm,
            dead_zone_pwm=self.dead_zone_pwm,
        )
        return BlimpRcBridge(
            right_channel=self.right_channel,
            front_channel=self.front_channel,
            up_channel=self.up_channel,
            yaw_channel=self.yaw_channel,
            right=stick,
            front=stick,
            up=RcChannelCalibration(
                trim_pwm=self.trim_pwm,
                min_pwm=self.min_pwm,
                max_pwm=self.max_pwm,
                dead_zone_pwm=30,
            ),
            yaw=stick,
            max_vel_x_mps=self.max_vel_x_mps,
            max_vel_y_mps=self.max_vel_y_mps,
            simple_mode=self.simple_mode,
        )


class FenceConfig(StrictModel):
    """The autopilot's own fence (drivers.mavlink.fence), uploaded before the agent takes control.

    upload: on by default; profiles without an autopilot fence (ArduPilot Blimp, PX4 for now)
    skip it whatever this says. action: a name of the profile's FENCE_ACTION values
    (profiles.FenceSupport.actions), None for the profile's default (Copter brake_or_land,
    Rover hold). altitude_max_m: sets FENCE_ALT_MAX and the max-altitude fence (Copter only).
    """

    upload: bool = True
    action: str | None = None
    altitude_max_m: float | None = Field(None, ge=10.0, le=1000.0)
    item_timeout_s: float = Field(1.5, gt=0)
    """One mission-protocol answer; MISSION_COUNT or a download request is resent after it."""
    transfer_timeout_s: float = Field(10.0, gt=0)
    """A whole upload or download."""


class MavlinkConfig(StrictModel):
    """The MAVLink flight-controller driver's configuration."""

    kind: Literal["mavlink"] = "mavlink"
    connection: str
    baud_rate: int = Field(57600, gt=0)
    profile: ProfileName
    system_id: int = Field(255, ge=1, le=255)
    """Ours. 255 is ArduPilot's default GCS id, the only one whose RC override it accepts."""
    component_id: int = Field(MAV_COMP_ID_ONBOARD_COMPUTER, ge=1, le=255)
    target_system: int | None = Field(None, ge=1, le=255)
    """The vehicle's system id; None locks onto the first autopilot heard."""
    target_component: int = Field(1, ge=1, le=255)
    heartbeat_rate_hz: float = Field(1.0, gt=0, le=10)
    setpoint_rate_hz: float = Field(10.0, gt=0, le=100)
    max_speed_mps: float = Field(0.3, gt=0)
    attitude_max_age_s: float = Field(0.5, gt=0)
    """Yaw older than this is not steered by: Blimp body-frame sticks go to trim, and a
    Rover stop is sent without a heading."""
    arm: bool = False
    hold_mode: str | None = None
    """Mode for release_control(); None uses the profile's hold mode."""
    hold_on_close: bool = True
    """On close, switch the vehicle to the hold mode (Blimp: release the override)."""
    pre_stream_s: float = Field(1.5, ge=0)
    """PX4: setpoints streamed for this long before asking for OFFBOARD (must exceed 1 s)."""
    message_rates_hz: dict[str, float] = Field(
        default_factory=lambda: {
            "LOCAL_POSITION_NED": 10.0,
            "ATTITUDE": 10.0,
            "GLOBAL_POSITION_INT": 5.0,
            "SYS_STATUS": 1.0,
        }
    )
    """Requested with MAV_CMD_SET_MESSAGE_INTERVAL after connecting ({} requests nothing)."""
    check_vehicle_type: bool = True
    """Refuse a vehicle whose HEARTBEAT autopilot/type differ from the profile's."""
    timeouts: TimeoutsConfig = Field(default_factory=TimeoutsConfig)
    signing: SigningConfig | None = None
    pose: PoseConfig = Field(default_factory=PoseConfig)
    blimp: BlimpBridgeConfig = Field(default_factory=BlimpBridgeConfig)
    fence: FenceConfig = Field(default_factory=FenceConfig)

    @field_validator("connection")
    @classmethod
    def _parseable(cls, text: str) -> str:
        try:
            parse_connection(text)
        except ConnectionSpecError as exc:
            raise ValueError(exc.reason) from None
        return text.strip()

    @field_validator("message_rates_hz")
    @classmethod
    def _known_rates(cls, rates: dict[str, float]) -> dict[str, float]:
        from drivers.mavlink.wire import message_id

        for name, rate_hz in rates.items():
            try:
                message_id(name)
            except KeyError:
                raise ValueError(f"unknown MAVLink message {name!r}") from None
            if not rate_hz > 0:
                raise ValueError(f"{name}: rate must be positive, got {rate_hz}")
        return {name.upper(): rate for name, rate in rates.items()}

    @model_validator(mode="after")
    def _fits_profile(self) -> MavlinkConfig:
        profile = self.autopilot_profile
        if self.hold_mode is not None and self.hold_mode not in profile.modes:
            raise ValueError(
                f"hold_mode {self.hold_mode!r} is not a {profile.name} mode "
                f"({', '.join(profile.modes)})"
            )
        if profile.pre_stream is not None:
            if self.setpoint_rate_hz <= profile.pre_stream.min_rate_hz:
                raise ValueError(
                    f"setpoint_rate_hz must exceed {profile.pre_stream.min_rate_hz:g} "
                    f"Hz for {profile.name} (OFFBOARD drops out below it)"
                )
            if self.pre_stream_s <= profile.pre_stream.min_duration_s:
                raise ValueError(
                    f"pre_stream_s must exceed {profile.pre_stream.min_duration_s:g} "
                    f"s for {profile.name}"
                )
        support = profile.fence
        action = self.fence.action
        if support is not None and action is not None and action not in support.actions:
            raise ValueError(
                f"fence.action {action!r} is not a {profile.name} FENCE_ACTION "
                f"({', '.join(support.actions)})"
            )
        altitude_max_m = self.fence.altitude_max_m
        if support is not None and altitude_max_m is not None and not support.has_altitude_max:
            raise ValueError(f"fence.altitude_max_m: {profile.name} has no FENCE_ALT_MAX")
        if (
            profile.velocity_command is VelocityCommand.RC_CHANNELS_OVERRIDE
            and self.system_id != self.blimp.gcs_system_id
        ):
            raise ValueError(
                f"system_id {self.system_id} != blimp.gcs_system_id {self.blimp.gcs_system_id}: "
                "ArduPilot accepts RC_CHANNELS_OVERRIDE only from its GCS system id "
                "(MAV_GCS_SYSID, SYSID_MYGCS before 4.7)"
            )
        return self

    @property
    def autopilot_profile(self) -> AutopilotProfile:
        return PROFILES[self.profile]

    @property
    def connection_spec(self) -> ConnectionSpec:
        return parse_connection(self.connection, self.baud_rate)

    @property
    def effective_hold_mode(self) -> str:
        return self.hold_mode or self.autopilot_profile.hold_mode


def load_mavlink_config(path: Path | str, overrides: list[str] | None = None) -> MavlinkConfig:
    """Read a MavlinkConfig from YAML: the whole file, its flight_controller section, or the
    autopilot section of a robot's agent config (what `swarm deploy` writes to the robot).

    With a section, overrides may name the file's own key paths (``autopilot.arm=true``, as
    ``swarm start --set`` takes them) or the section's (``arm=true``), and problems name the
    file's key path (``autopilot.system_id``), so both read as the file the user gave."""
    document = load_yaml_mapping(path)
    sections = [s for s in ("flight_controller", "autopilot") if isinstance(document.get(s), dict)]
    section = sections[0] if sections else ""
    overrides = list(overrides or [])
    if section:
        document = document[section]
        overrides = [override.removeprefix(f"{section}.") for override in overrides]
    document = apply_overrides(document, overrides)
    try:
        return MavlinkConfig.model_validate(document)
    except ValidationError as exc:
        problems = format_validation_error(exc, document, root=section)
        raise ConfigError(str(path), problems) from None
