"""Fixtures for the MAVLink driver tests: SITL vehicles on 127.0.0.1, drivers, a TCP relay.

Every vehicle binds 127.0.0.1 on a free port (port 0) and runs in this process
(sim_hil.sitl_vehicle.SitlFleet, started and stopped here); drivers are closed before their
vehicles stop. Waiting is on conditions with deadlines, never fixed sleeps.
"""

from __future__ import annotations

import contextlib
import select
import socket
import threading
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

import pytest
import waiting

if TYPE_CHECKING:
    # Imported inside the fixtures at run time: the light and Zenoh tests in this directory
    # share this conftest and must collect even where the simulator or pymavlink cannot load.
    from drivers.mavlink.config import MavlinkConfig
    from drivers.mavlink.driver import MavlinkDriver
    from sim_hil.sitl_vehicle import SitlFleet, SitlVehicle


def _mavlink_config(vehicle: SitlVehicle, **overrides: Any) -> MavlinkConfig:
    """A driver config for a SITL vehicle, with test-friendly timeouts."""
    from drivers.mavlink.config import MavlinkConfig

    document: dict[str, Any] = {
        "connection": f"udpout:127.0.0.1:{vehicle.port}",
        "profile": vehicle.config.profile,
        "setpoint_rate_hz": 20.0,
        "max_speed_mps": 0.5,
        "timeouts": {"heartbeat_wait_s": waiting.scaled(5.0), "command_ack_s": waiting.scaled(0.5)},
    }
    timeouts = overrides.pop("timeouts", {})
    document.update(overrides)
    document["timeouts"] = {**document["timeouts"], **timeouts}
    return MavlinkConfig.model_validate(document)


@pytest.fixture
def wait_for() -> Callable[..., Any]:
    """wait_for(condition, timeout_s, what): poll until truthy, else fail naming what (the
    deadline scaled for a slow machine: tests/waiting.py)."""
    return waiting.wait_for


@pytest.fixture
def make_config() -> Callable[..., MavlinkConfig]:
    """make_config(vehicle, **overrides): a driver config for that SITL vehicle."""
    return _mavlink_config


@pytest.fixture
def sitl() -> Iterator[Callable[..., SitlVehicle]]:
    """Start one SITL vehicle: sitl("px4", model={"kind": "blimp"}, ...); stopped after."""
    from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

    fleets: list[SitlFleet] = []

    def start(profile: str, **vehicle_options: Any) -> SitlVehicle:
        vehicle_config = SitlVehicleConfig.model_validate({"profile": profile, **vehicle_options})
        fleet = SitlFleet(SitlFleetConfig(vehicles=(vehicle_config,)))
        fleet.start()
        fleets.append(fleet)
        return fleet.vehicles[0]

    yield start
    for fleet in fleets:
        fleet.stop()


@pytest.fixture
def open_driver() -> Iterator[Callable[[MavlinkConfig], MavlinkDriver]]:
    """Open a MavlinkDriver; every driver opened is closed at teardown (before vehicles)."""
    from drivers.mavlink.driver import MavlinkDriver

    drivers: list[MavlinkDriver] = []

    def open_(config: MavlinkConfig) -> MavlinkDriver:
        driver = MavlinkDriver(config)
        drivers.append(driver)
        driver.open()
        return driver

    yield open_
    for driver in drivers:
        driver.close()


class TcpToUdpRelay:
    """A TCP server on 127.0.0.1 that relays each connection to a SITL vehicle's UDP port.

    ArduPilot SITL serves TCP; the SITL vehicle serves UDP. The relay lets the driver's TCP
    transport, and its reconnection after the stream breaks, be tested against the vehicle.
    """

    def __init__(self, udp_port: int) -> None:
        self._udp_address = ("127.0.0.1", udp_port)
        self._server = socket.socket()
        self._server.bind(("127.0.0.1", 0))
        self._server.listen(4)
        self.port = self._server.getsockname()[1]
        self._client: socket.socket | None = None
        self._stop = threading.Event()
        self.connections = 0
        self._thread = threading.Thread(target=self._run, name="tcp-udp-relay", daemon=True)

    def __enter__(self) -> TcpToUdpRelay:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.break_connection()
        self._server.close()

    def break_connection(self) -> None:
        """Close the current TCP connection, as a cable pull or SITL restart would."""
        client, self._client = self._client, None
        if client is not None:
            with contextlib.suppress(OSError):
                client.shutdown(socket.SHUT_RDWR)
            client.close()

    def _run(self) -> None:
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        try:
            while not self._stop.is_set():
                client = self._client
                sockets = [self._server, udp] + ([client] if client is not None else [])
                try:
                    readable, _, _ = select.select(sockets, [], [], 0.05)
                except (OSError, ValueError):
                    continue  # the client was closed under us by break_connection
                for sock in readable:
                    self._relay(sock, udp, client)
        finally:
            udp.close()

    def _relay(self, sock: socket.socket, udp: socket.socket, client: socket.socket | None) -> None:
        if sock is self._server:
            accepted, _ = self._server.accept()
            self.break_connection()
            self._client = accepted
            self.connections += 1
        elif sock is udp:
            data = udp.recv(65535)
            if client is not None and client is self._client:
                with contextlib.suppress(OSError):
                    client.sendall(data)
        else:
            try:
                data = sock.recv(65535)
            except OSError:
                data = b""
            if data:
                udp.sendto(data, self._udp_address)
            elif sock is self._client:
                self.break_connection()


@pytest.fixture
def tcp_relay() -> Iterator[Callable[[SitlVehicle], TcpToUdpRelay]]:
    relays: list[TcpToUdpRelay] = []

    def start(vehicle: SitlVehicle) -> TcpToUdpRelay:
        relay = TcpToUdpRelay(vehicle.port).__enter__()
        relays.append(relay)
        return relay

    yield start
    for relay in relays:
        relay.__exit__(None, None, None)
