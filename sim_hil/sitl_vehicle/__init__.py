"""SITL MAVLink vehicles: simulated robots that speak MAVLink 2 as ArduPilot or PX4 would.

A SITL vehicle is the stand-in for a flight controller on the bench: it answers the driver in
drivers/mavlink/ and common ground software (MAVProxy, MAVSDK, QGroundControl) the way the
autopilot it impersonates does (HEARTBEAT, SYS_STATUS, parameters, commands and their ACKs,
mode and arming rules, the guided/offboard timeout, yaw and yaw-rate targets, the landed
state and height, the Blimp's RC override, the Copter and Rover geofence with its breach
action), while a vehicle model from sim_hil.vehicles
(integrator, blimp, unicycle) moves it in real time. Code proven
against it should need no change to fly on the real autopilot.

Every vehicle of a fleet reports its position in one shared frame (x = north, y = east,
metres) around one home (lat, lon, alt): LOCAL_POSITION_NED of every vehicle is relative to
the same origin and GLOBAL_POSITION_INT is that offset from the same home, so relative
positions agree across vehicles as they do under motion capture or a common EKF origin.

In-process (tests): a fleet opens its UDP ports and starts its real-time thread on entry, and
closes both on exit. Port 0 picks a free port; read the chosen one back::

    from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

    config = SitlFleetConfig(vehicles=(SitlVehicleConfig(profile="ardupilot_rover"),))
    with SitlFleet(config) as fleet:
        vehicle = fleet.vehicles[0]
        port = vehicle.port          # the driver connects with f"udpout:127.0.0.1:{port}"
        vehicle.cut_link(2.0)        # link fault: silent both ways for 2 s
        vehicle.position_ned_m       # (north, east, down) in the shared frame

Several vehicles share one process, one thread and one frame; give each a start position::

    SitlFleetConfig(
        home=HomeConfig(latitude_deg=52.0, longitude_deg=4.37, altitude_amsl_m=0.0),
        vehicles=(
            SitlVehicleConfig(profile="ardupilot_blimp", system_id=1, start_position_m=(0, 0)),
            SitlVehicleConfig(profile="ardupilot_blimp", system_id=2, start_position_m=(2, 0)),
        ),
    )

As a process: ``swarm sitl-vehicle --profile px4 --port 0`` (or ``--config fleet.yaml`` with
the SitlFleetConfig schema; ``--count 3`` for three vehicles with consecutive system ids).
Once every socket is open it prints one line per vehicle to stdout and flushes it::

    SITL-READY system_id=1 port=41235 profile=px4 url=udpout:127.0.0.1:41235

Wait for that line (it is the readiness signal), then connect to the URL it gives (MAVProxy
``--master=udpout:127.0.0.1:41235``, MAVSDK ``udpout://127.0.0.1:41235``). ``--tcp-port N``
(0: free) adds a TCP server and ``tcp_port=N tcp_url=tcp:127.0.0.1:N`` to the line (MAVSDK
``tcpout://``); ``--bind ADDRESS`` binds elsewhere than 127.0.0.1. SIGTERM or
SIGINT stops it cleanly (exit status 0). ``--udpout HOST:PORT`` also streams to a listening
client (MAVSDK's ``udpin://``); ``--signing-key HEX`` requires MAVLink 2 signing (and
SETUP_SIGNING sets or clears the key at run time, refused while armed, as on ArduPilot);
``--silent-after S --silent-for D`` cuts the link once, for link-loss tests;
``--fail-prearm REASON`` refuses arming with that reason (the refusal path).

Vehicle hooks for in-process tests: ``vehicle.cut_link(seconds)``,
``vehicle.fail_prearm(reason)``, ``vehicle.mode_name``, ``vehicle.armed``,
``vehicle.params``, ``vehicle.statustexts_sent``, ``vehicle.rejected_signature_count``,
``vehicle.applied_setpoints`` (when each command reached the physics), ``vehicle.yaw_rad``,
``vehicle.landed_state``, ``vehicle.urls`` (what the SITL-READY line prints).

The transport is a UDP endpoint bound to 127.0.0.1:<port> that answers every peer that has
sent to it (pymavlink's udpin would answer only the last one), plus optional udpout targets it
streams to from the start, and optionally a TCP server that streams to every client.
Outgoing frames are always MAVLink 2: the v20 dialect is imported explicitly, never chosen
by the MAVLINK20 environment variable.
"""

from typing import TYPE_CHECKING, Any

from sim_hil.sitl_vehicle.config import (
    HomeConfig,
    SitlFleetConfig,
    SitlVehicleConfig,
    TelemetryRatesConfig,
    load_fleet_config,
)

if TYPE_CHECKING:
    from sim_hil.sitl_vehicle.fleet import SitlFleet
    from sim_hil.sitl_vehicle.vehicle import SitlVehicle


def __getattr__(name: str) -> Any:
    """SitlFleet and SitlVehicle load the vehicle models (numba) on first use only, so that
    ``swarm sitl-vehicle --help`` and a fleet file's validation stay fast (PEP 562)."""
    if name == "SitlFleet":
        from sim_hil.sitl_vehicle.fleet import SitlFleet

        return SitlFleet
    if name == "SitlVehicle":
        from sim_hil.sitl_vehicle.vehicle import SitlVehicle

        return SitlVehicle
    raise AttributeError(f"module 'sim_hil.sitl_vehicle' has no attribute {name!r}")


__all__ = [
    "HomeConfig",
    "SitlFleet",
    "SitlFleetConfig",
    "SitlVehicle",
    "SitlVehicleConfig",
    "TelemetryRatesConfig",
    "load_fleet_config",
]
