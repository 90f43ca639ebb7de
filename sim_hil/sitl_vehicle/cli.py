"""``swarm sitl-vehicle``: run one or several SITL MAVLink vehicles as a process.

The vehicles come from a fleet file (``--config``, the SitlFleetConfig schema, with
``--set key.path=value`` overrides) or from flags for the common cases (``--profile``,
``--count``, ``--port``, ``--tcp-port``, ``--bind``...). Once every port is bound the command
prints one readiness line per vehicle and flushes stdout, so a test or a launcher can wait
for it::

    SITL-READY system_id=1 port=41235 profile=px4 url=udpout:127.0.0.1:41235

and, with ``--tcp-port``, `` tcp_port=41240 tcp_url=tcp:127.0.0.1:41240`` at its end. The
fields keep their order (parsers match the ``system_id= port= profile=`` prefix); each URL
pastes into MAVProxy's ``--master`` or pymavlink's ``mavlink_connection`` (MAVSDK spells
them ``udpout://`` and ``tcpout://``). Everything binds 127.0.0.1 unless ``--bind`` says
otherwise (``--bind 0.0.0.0`` serves the network: the vehicle has no authentication beyond
MAVLink signing).

SIGTERM and SIGINT stop the vehicles cleanly (exit status 0). ``--silent-after S
--silent-for D`` cuts every vehicle's link once, D seconds long, S seconds after start,
for link-loss tests run against a separate process; ``--fail-prearm REASON`` makes arming
fail with that reason (COMMAND_ACK FAILED and STATUSTEXT "PreArm: REASON") unless forced.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import click

from onboard.config import ConfigError
from sim_hil.sitl_vehicle.config import (
    SitlFleetConfig,
    load_fleet_config,
    parse_fleet_config,
)

if TYPE_CHECKING:
    from sim_hil.sitl_vehicle.vehicle import SitlVehicle

PROFILES = ("ardupilot_rover", "ardupilot_copter", "ardupilot_blimp", "px4")
MODEL_KINDS = ("integrator", "blimp", "unicycle")


def ready_line(vehicle: SitlVehicle) -> str:
    """The readiness line of one vehicle (see the module docstring); fields only appended."""
    urls = vehicle.urls
    line = (
        f"SITL-READY system_id={vehicle.system_id} port={vehicle.port} "
        f"profile={vehicle.profile.name} url={urls['url']}"
    )
    if vehicle.tcp_port is not None:
        line += f" tcp_port={vehicle.tcp_port} tcp_url={urls['tcp_url']}"
    return line


def fleet_from_flags(
    *,
    profile: str,
    count: int,
    first_system_id: int,
    port: int,
    spacing_m: float,
    model: str,
    udpout: tuple[str, ...],
    signing_key: str | None,
    gcs_system_id: int,
    home: tuple[float, float, float] | None,
    physics_rate_hz: float = 100.0,
    tcp_port: int | None = None,
    bind_host: str = "127.0.0.1",
) -> SitlFleetConfig:
    """A fleet of ``count`` like vehicles in a row along east, consecutive ids and ports."""
    vehicles: list[dict[str, Any]] = []
    for i in range(count):
        vehicles.append(
            {
                "profile": profile,
                "system_id": first_system_id + i,
                "bind_host": bind_host,
                "port": 0 if port == 0 else port + i,
                "tcp_port": None if tcp_port is None else (0 if tcp_port == 0 else tcp_port + i),
                "start_position_m": (0.0, i * spacing_m),
                "model": {"kind": model},
                "udpout": udpout,
                "signing_key_hex": signing_key,
                "gcs_system_id": gcs_system_id,
                "physics_rate_hz": physics_rate_hz,
            }
        )
    document: dict[str, Any] = {"vehicles": vehicles}
    if home is not None:
        lat, lon, alt = home
        document["home"] = {"latitude_deg": lat, "longitude_deg": lon, "altitude_amsl_m": alt}
    return parse_fleet_config(document, "command line")


@click.command("sitl-vehicle")
@click.option("--config", "config_path", type=click.Path(exists=True, path_type=Path))
@click.option("--set", "overrides", multiple=True, help="key.path=value for --config")
@click.option("--profile", type=click.Choice(PROFILES), default="ardupilot_rover")
@click.option("--count", type=click.IntRange(1, 250), default=1)
@click.option("--system-id", "first_system_id", type=click.IntRange(1, 250), default=1)
@click.option("--port", type=click.IntRange(0, 65535), default=0, help="UDP; 0: free ports")
@click.option(
    "--tcp-port",
    type=click.IntRange(0, 65535),
    default=None,
    help="also a TCP server (consecutive ports with --count); 0: free ports",
)
@click.option(
    "--bind",
    "bind_host",
    default="127.0.0.1",
    show_default=True,
    help="address the UDP and TCP endpoints bind (0.0.0.0: every interface)",
)
@click.option("--spacing-m", type=float, default=2.0, help="east spacing between vehicles")
@click.option("--model", type=click.Choice(MODEL_KINDS), default="integrator")
@click.option("--udpout", multiple=True, help="HOST:PORT of a listening client")
@click.option("--signing-key", default=None, help="64 hex digits: require MAVLink 2 signing")
@click.option("--gcs-system-id", type=click.IntRange(1, 255), default=255)
@click.option("--home", type=(float, float, float), default=None, help="LAT LON ALT_AMSL")
@click.option("--silent-after", type=click.FloatRange(0), default=None)
@click.option("--silent-for", type=click.FloatRange(0), default=0.0)
@click.option("--physics-rate-hz", type=click.FloatRange(10, 1000), default=100.0)
@click.option("--fail-prearm", default=None, help="a pre-arm failure reason: arming refused")
@click.option("--log-level", type=click.Choice(["DEBUG", "INFO", "WARNING"]), default="WARNING")
def sitl_vehicle_command(
    *,
    config_path: Path | None,
    overrides: tuple[str, ...],
    profile: str,
    count: int,
    first_system_id: int,
    port: int,
    tcp_port: int | None,
    bind_host: str,
    spacing_m: float,
    model: str,
    udpout: tuple[str, ...],
    signing_key: str | None,
    gcs_system_id: int,
    home: tuple[float, float, float] | None,
    silent_after: float | None,
    silent_for: float,
    physics_rate_hz: float,
    fail_prearm: str | None,
    log_level: str,
) -> None:
    """Run SITL MAVLink vehicles (ArduPilot Rover/Copter/Blimp or PX4) until stopped."""
    logging.basicConfig(level=log_level, stream=sys.stderr)
    try:
        if config_path is not None:
            config = load_fleet_config(config_path, list(overrides))
        else:
            config = fleet_from_flags(
                profile=profile,
                count=count,
                first_system_id=first_system_id,
                port=port,
                spacing_m=spacing_m,
                model=model,
                udpout=udpout,
                signing_key=signing_key,
                gcs_system_id=gcs_system_id,
                home=home,
                physics_rate_hz=physics_rate_hz,
                tcp_port=tcp_port,
                bind_host=bind_host,
            )
    except ConfigError as exc:
        raise click.ClickException(str(exc)) from exc

    stop = threading.Event()

    def on_signal(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    # The vehicles' models (numba) only to run them, not for --help.
    from sim_hil.sitl_vehicle.fleet import SitlFleet
    from sim_hil.sitl_vehicle.transport import SitlLinkError

    fleet = SitlFleet(config)
    try:
        fleet.start()
    except SitlLinkError as exc:
        raise click.ClickException(str(exc)) from exc
    try:
        for vehicle in fleet.vehicles:
            vehicle.fail_prearm(fail_prearm)
            click.echo(ready_line(vehicle))
        sys.stdout.flush()
        started_s = time.monotonic()
        silence_pending = silent_after is not None
        while not stop.wait(0.05):
            if silence_pending and time.monotonic() - started_s >= (silent_after or 0.0):
                silence_pending = False
                for vehicle in fleet.vehicles:
                    vehicle.cut_link(silent_for)
            if not fleet.running:
                raise click.ClickException("the SITL loop stopped unexpectedly")
    finally:
        fleet.stop()
