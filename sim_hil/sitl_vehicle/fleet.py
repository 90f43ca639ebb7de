"""A fleet: SITL vehicles that share one process, one real-time thread and one frame.

The fleet owns the loop: it waits on every vehicle's socket with ``select`` until the next
physics step is due, hands arriving datagrams to their vehicle at once (so a command is
decoded and ACKed without waiting for a tick), steps each vehicle's model at its fixed
physics rate on the monotonic clock, and sends the telemetry that has come due. One thread
for all vehicles keeps a ten-robot swarm cheap on a 2-core machine, and one SharedFrame
makes their positions agree (issue 3 point 8).

A vehicle whose handler raises is logged and counted (``SitlVehicle.handler_errors``); the
loop and the other vehicles carry on. ``start()`` binds every port before it returns, so the
ports are ready to read from ``fleet.vehicles[i].port``; ``stop()`` (or leaving the ``with``
block) ends the thread within one physics period and closes the sockets.
"""

from __future__ import annotations

import logging
import selectors
import threading
import time
from collections.abc import Callable

from sim_hil.sitl_vehicle.config import SitlFleetConfig
from sim_hil.sitl_vehicle.frame import SharedFrame
from sim_hil.sitl_vehicle.vehicle import SitlVehicle

_LOG = logging.getLogger(__name__)
# Longest the loop sleeps, so stop() and link-fault ends are noticed promptly.
_MAX_WAIT_S = 0.02


class SitlFleet:
    """Run configured SITL vehicles in real time; a context manager (``with SitlFleet(c):``)."""

    def __init__(
        self, config: SitlFleetConfig, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.config = config
        self.frame = SharedFrame(config.home)
        self._clock = clock
        self.vehicles = [SitlVehicle(v, self.frame, clock) for v in config.vehicles]
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.loop_errors = 0

    def vehicle(self, system_id: int) -> SitlVehicle:
        """The vehicle with this system id; KeyError names the ids there are."""
        for vehicle in self.vehicles:
            if vehicle.system_id == system_id:
                return vehicle
        ids = ", ".join(str(v.system_id) for v in self.vehicles)
        raise KeyError(f"no SITL vehicle with system id {system_id} (have {ids})")

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> SitlFleet:
        """Bind every vehicle's port and start the real-time thread."""
        if self._thread is not None:
            return self
        opened: list[SitlVehicle] = []
        try:
            for vehicle in self.vehicles:
                vehicle.open()
                opened.append(vehicle)
        except Exception:
            for vehicle in opened:
                vehicle.close()
            raise
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sitl-fleet", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for vehicle in self.vehicles:
            vehicle.close()

    def __enter__(self) -> SitlFleet:
        return self.start()

    def __exit__(self, *_: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # ---------------------------------------------------------------- the loop
    def _run(self) -> None:
        with selectors.DefaultSelector() as selector:
            for vehicle in self.vehicles:
                for descriptor in vehicle.filenos():  # its UDP socket, its TCP server's
                    selector.register(descriptor, selectors.EVENT_READ, vehicle)
            while not self._stop.is_set():
                now_s = self._clock()
                next_step_s = min(v.next_step_s for v in self.vehicles)
                wait_s = min(max(0.0, next_step_s - now_s), _MAX_WAIT_S)
                for key, _ in selector.select(wait_s):
                    vehicle = key.data
                    self._guarded(vehicle, vehicle.receive)
                for vehicle in self.vehicles:
                    self._guarded(vehicle, vehicle.step_due)
                    self._guarded(vehicle, vehicle.send_due)

    def _guarded(self, vehicle: SitlVehicle, action: Callable[[float], None]) -> None:
        """Run one vehicle's part of the loop; its failure is logged, not propagated."""
        try:
            action(self._clock())
        except Exception:
            self.loop_errors += 1
            _LOG.exception("SITL vehicle %d: %s failed", vehicle.system_id, action.__name__)
