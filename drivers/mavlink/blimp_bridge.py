"""Setting up the ArduPilot Blimp velocity bridge from the vehicle's own parameters.

The bridge flies the blimp by pretending to be its pilot (RC_CHANNELS_OVERRIDE in VELOCITY
mode), so it is only right if it agrees with the blimp about the sticks: which channel is
which (RCMAP_*), their calibration (RCn_MIN/TRIM/MAX/DZ/REVERSED), the speed a full stick
means (LOIT_MAX_VELX/Y) and whether sticks are body or earth frame (SIMPLE). Guessing any of
them wrong makes the blimp fly a different velocity than the agent asked for, silently.
So before taking control the driver reads them from the vehicle and builds the bridge from
what it read; the configured values are only used when read_vehicle_parameters is off.

One check refuses outright: ArduPilot accepts RC override only from its GCS system id
(GCS_Common.cpp handle_rc_channels_override ignores any other sender). If MAV_GCS_SYSID
(SYSID_MYGCS before 4.7) is not our system id, every override would be dropped without a
word, so BridgeMismatchError says which id to configure instead.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from drivers.mavlink.config import BlimpBridgeConfig
from drivers.mavlink.errors import BridgeMismatchError, ParameterTimeoutError
from drivers.mavlink.rc_bridge import BlimpRcBridge, RcChannelCalibration

GCS_SYSID_PARAMETERS = ("MAV_GCS_SYSID", "SYSID_MYGCS")
"""New name (ArduPilot 4.7+) first, then the old one."""


def read_gcs_system_id(read_parameter: Callable[[str], float]) -> float:
    """The vehicle's GCS system id, under whichever name its firmware uses."""
    last_error: ParameterTimeoutError | None = None
    for name in GCS_SYSID_PARAMETERS:
        try:
            return read_parameter(name)
        except ParameterTimeoutError as exc:
            last_error = exc
    assert last_error is not None
    raise last_error


def _calibration(read_parameter: Callable[[str], float], channel: int) -> RcChannelCalibration:
    def read_int(name: str) -> int:
        return round(read_parameter(f"RC{channel}_{name}"))

    return RcChannelCalibration(
        trim_pwm=read_int("TRIM"),
        min_pwm=read_int("MIN"),
        max_pwm=read_int("MAX"),
        dead_zone_pwm=read_int("DZ"),
        reversed=bool(read_int("REVERSED")),
    )


def bridge_from_vehicle(
    read_parameter: Callable[[str], float],
    system_id: int,
    config: BlimpBridgeConfig,
    log: logging.Logger,
) -> BlimpRcBridge:
    """Read the blimp's stick mapping and limits; BridgeMismatchError if it would ignore us."""
    gcs_system_id = read_gcs_system_id(read_parameter)
    if round(gcs_system_id) != system_id:
        raise BridgeMismatchError(
            "MAV_GCS_SYSID",
            system_id,
            gcs_system_id,
            f"the blimp ignores RC override from system {system_id}; set system_id and "
            f"blimp.gcs_system_id to {round(gcs_system_id)}, or the parameter to {system_id}",
        )
    if not config.read_vehicle_parameters:
        return config.rc_bridge()
    channels = {
        axis: round(read_parameter(f"RCMAP_{axis}"))
        for axis in ("ROLL", "PITCH", "THROTTLE", "YAW")
    }
    bridge = BlimpRcBridge(
        right_channel=channels["ROLL"],
        front_channel=channels["PITCH"],
        up_channel=channels["THROTTLE"],
        yaw_channel=channels["YAW"],
        right=_calibration(read_parameter, channels["ROLL"]),
        front=_calibration(read_parameter, channels["PITCH"]),
        up=_calibration(read_parameter, channels["THROTTLE"]),
        yaw=_calibration(read_parameter, channels["YAW"]),
        max_vel_x_mps=read_parameter("LOIT_MAX_VELX"),
        max_vel_y_mps=read_parameter("LOIT_MAX_VELY"),
        simple_mode=read_parameter("SIMPLE") != 0.0,
    )
    log.info(
        "blimp bridge from vehicle: right=ch%d front=ch%d up=ch%d yaw=ch%d, "
        "LOIT_MAX_VELX=%.2f LOIT_MAX_VELY=%.2f m/s, %s sticks",
        bridge.right_channel,
        bridge.front_channel,
        bridge.up_channel,
        bridge.yaw_channel,
        bridge.max_vel_x_mps,
        bridge.max_vel_y_mps,
        "earth-frame (SIMPLE)" if bridge.simple_mode else "body-frame",
    )
    return bridge
