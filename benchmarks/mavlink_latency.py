"""Setpoint latency into the SITL vehicle, and the achieved setpoint stream (issue 3 point 11).

    python benchmarks/mavlink_latency.py [--seconds S] [--rate-hz 50] [--physics-rate-hz 100]

Prints, from one run on 127.0.0.1 (all clocks are this process's time.monotonic):

1. raw pymavlink loopback: SET_POSITION_TARGET_LOCAL_NED packed by pymavlink, sent over UDP,
   received and parsed by pymavlink on another thread: the floor any MAVLink link pays;
2. pymavlink sender -> SITL vehicle: a hand-paced stream at --rate-hz, each setpoint with a
   unique vx, measured to the vehicle decoding it ("decoded") and to the first physics step
   that flies it ("acted on"). The vehicle steps at 100 Hz, so acting waits 0-10 ms for the
   next step; a 50 Hz sender is phase-locked to that clock and waits the same amount every
   time, so the stream is run again with each send dithered over one step to sample every
   phase (median about 5 ms expected);
3. drivers.mavlink.MavlinkDriver -> SITL vehicle (ArduPilot Copter, GUIDED): the driver's own
   50 Hz stream, measured from the frame leaving the driver (its transport's write) to the
   vehicle acting on it, and from the agent's send_velocity() call to the vehicle acting on
   the new value (which includes waiting for the driver's next stream tick).

4. the cost of a fleet: CPU time (all threads) per wall second for 1 and 10 vehicles in one
   process, each stepping at the physics rate and streaming default telemetry to one ground
   station.

For each stream the rate and jitter (standard deviation and p99 of |interval − period|) are
measured where the setpoints arrive, on the vehicle. Figures are wall-clock on a shared
2-core machine: compare within one run.
"""

from __future__ import annotations

import argparse
import queue
import socket
import statistics
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim_hil.sitl_vehicle import SitlFleet, SitlFleetConfig, SitlVehicleConfig

VELOCITY_MASK = 0x0DC7


def percentiles_ms(samples_s: list[float]) -> str:
    if not samples_s:
        return "no samples"
    values = np.array(samples_s) * 1e3
    return (
        f"p50 {np.percentile(values, 50):6.3f} ms   p99 {np.percentile(values, 99):6.3f} ms   "
        f"max {values.max():6.3f} ms   (n = {len(values)})"
    )


def stream_figures(arrivals_s: list[float], rate_hz: float) -> str:
    if len(arrivals_s) < 3:
        return "too few setpoints"
    intervals = np.diff(np.array(arrivals_s))
    period = 1.0 / rate_hz
    achieved = (len(arrivals_s) - 1) / (arrivals_s[-1] - arrivals_s[0])
    deviation_ms = np.abs(intervals - period) * 1e3
    return (
        f"rate {achieved:6.2f} Hz   jitter sd {np.std(intervals) * 1e3:5.3f} ms   "
        f"p99 |dt - {period * 1e3:.0f} ms| {np.percentile(deviation_ms, 99):5.3f} ms"
    )


def target(vx: float, sequence_ms: int = 0) -> Any:
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        sequence_ms, 1, 1, 1, VELOCITY_MASK, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0
    )


def as_float32(value: float) -> float:
    return float(np.float32(value))


def raw_loopback(count: int, rate_hz: float) -> list[float]:
    """pymavlink -> UDP -> pymavlink on a receiver thread, one setpoint per period."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(1.0)
    arrivals: queue.Queue[tuple[float, float]] = queue.Queue()

    def receive() -> None:
        mav = mavlink2.MAVLink(None)
        while True:
            try:
                datagram = receiver.recv(65535)
            except (TimeoutError, OSError):
                return
            for message in mav.parse_buffer(datagram) or ():
                arrivals.put((time.monotonic(), as_float32(message.vx)))

    thread = threading.Thread(target=receive, daemon=True)
    thread.start()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    sent: dict[float, float] = {}
    paced(count, rate_hz, lambda k: _send(sender, mav, receiver.getsockname(), k, sent))
    time.sleep(0.1)
    receiver.close()
    thread.join()
    sender.close()
    latencies = []
    while not arrivals.empty():
        arrived_s, vx = arrivals.get()
        latencies.append(arrived_s - sent[vx])
    return latencies


def _send(sock: socket.socket, mav: Any, address: Any, k: int, sent: dict[float, float]) -> None:
    vx = 0.01 + 1e-4 * k
    frame = target(vx).pack(mav)
    sent[as_float32(vx)] = time.monotonic()
    sock.sendto(frame, address)


def paced(count: int, rate_hz: float, send: Callable[[int], None], dither_s: float = 0.0) -> None:
    """Call send(k) for k < count on absolute deadlines rate_hz apart, each optionally
    shifted by a random fraction of dither_s (to sample every phase of the vehicle's step)."""
    period = 1.0 / rate_hz
    start = time.monotonic()
    rng = np.random.default_rng(0)
    for k in range(count):
        deadline = start + k * period + rng.uniform(0.0, dither_s)
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        send(k)


def copter_fleet(physics_rate_hz: float) -> SitlFleet:
    vehicle = SitlVehicleConfig(
        profile="ardupilot_copter", initial_mode="GUIDED", physics_rate_hz=physics_rate_hz
    )
    return SitlFleet(SitlFleetConfig(vehicles=(vehicle,)))


def pymavlink_into_vehicle(
    count: int, rate_hz: float, physics_rate_hz: float, dither_s: float = 0.0
) -> tuple[list[float], list[float], list[float]]:
    """A hand-paced pymavlink stream into an armed Copter in GUIDED."""
    with copter_fleet(physics_rate_hz) as fleet:
        vehicle = fleet.vehicles[0]
        vehicle.rules.request_arm(arm=True, force=True, now_s=time.monotonic())
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        sent: dict[float, float] = {}
        address = ("127.0.0.1", vehicle.port)
        paced(count, rate_hz, lambda k: _send(sock, mav, address, k, sent), dither_s)
        time.sleep(0.1)
        sock.close()
    # Read once the fleet's thread has stopped appending.
    applied = [a for a in vehicle.applied_setpoints if as_float32(a.north_mps) in sent]
    received = [a.received_s - sent[as_float32(a.north_mps)] for a in applied]
    acted = [a.applied_s - sent[as_float32(a.north_mps)] for a in applied]
    return received, acted, [a.received_s for a in applied]


class StampingTransport:
    """The driver's transport, recording when each velocity target leaves it."""

    def __init__(self, inner: Any, departures: list[tuple[float, float]]) -> None:
        self._inner = inner
        self._departures = departures
        self._parser = mavlink2.MAVLink(None)

    def fileno(self) -> int:
        return int(self._inner.fileno())

    def read(self) -> bytes:
        return bytes(self._inner.read())

    def write(self, frame: bytes) -> None:
        left_s = time.monotonic()
        self._inner.write(frame)
        for message in self._parser.parse_buffer(frame) or ():
            if message.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                self._departures.append((left_s, as_float32(message.vx)))

    def close(self) -> None:
        self._inner.close()


def driver_into_vehicle(
    seconds: float, rate_hz: float, physics_rate_hz: float
) -> tuple[list[float], list[float], list[float]] | str:
    """The MAVLink driver's stream into the vehicle; a string says why it could not run."""
    try:
        from drivers.mavlink.config import MavlinkConfig
        from drivers.mavlink.driver import MavlinkDriver
        from drivers.mavlink.transport import open_transport
    except ImportError as exc:
        return f"driver not importable: {exc}"
    departures: list[tuple[float, float]] = []
    calls: dict[float, float] = {}
    with copter_fleet(physics_rate_hz) as fleet:
        vehicle = fleet.vehicles[0]
        config = MavlinkConfig(
            connection=f"udpout:127.0.0.1:{vehicle.port}",
            profile="ardupilot_copter",
            setpoint_rate_hz=rate_hz,
            arm=True,
        )

        def factory(spec: Any, timeout_s: float) -> StampingTransport:
            return StampingTransport(open_transport(spec, timeout_s), departures)

        with MavlinkDriver(config, transport_factory=factory) as driver:
            driver.take_control()
            # A new value every 100 ms: five driver frames each, at 50 Hz.
            steps = int(seconds / 0.1)
            for k in range(steps):
                vx = 0.01 + 1e-3 * k
                calls[as_float32(vx)] = time.monotonic()
                driver.send_velocity(vx, 0.0)
                time.sleep(0.1)
    applied = [a for a in vehicle.applied_setpoints if as_float32(a.north_mps) in calls]
    # Pair the i-th frame of each value leaving the driver with the i-th one flown.
    by_value: dict[float, list[float]] = {}
    for left_s, vx in departures:
        if vx in calls:
            by_value.setdefault(vx, []).append(left_s)
    seen: dict[float, int] = {}
    from_driver, from_call = [], []
    first_of_value: dict[float, float] = {}
    for a in applied:
        vx = as_float32(a.north_mps)
        index = seen.get(vx, 0)
        seen[vx] = index + 1
        if index < len(by_value.get(vx, ())):
            from_driver.append(a.applied_s - by_value[vx][index])
        first_of_value.setdefault(vx, a.applied_s)
    from_call = [first_of_value[v] - calls[v] for v in first_of_value]
    return from_driver, from_call, [a.received_s for a in applied]


def fleet_cpu_share(count: int, seconds: float, physics_rate_hz: float) -> float:
    """CPU seconds per wall second of a fleet of ``count`` vehicles with one peer each."""
    vehicles = tuple(
        SitlVehicleConfig(
            profile="ardupilot_rover",
            system_id=i + 1,
            start_position_m=(0, i),
            physics_rate_hz=physics_rate_hz,
        )
        for i in range(count)
    )
    with SitlFleet(SitlFleetConfig(vehicles=vehicles)) as fleet:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        peers = []
        for vehicle in fleet.vehicles:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            heartbeat = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
            sock.sendto(heartbeat.pack(mav), ("127.0.0.1", vehicle.port))
            peers.append(sock)
        cpu_start, wall_start = time.process_time(), time.monotonic()
        time.sleep(seconds)
        share = (time.process_time() - cpu_start) / (time.monotonic() - wall_start)
        for sock in peers:
            sock.close()
    return share


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate-hz", type=float, default=50.0)
    parser.add_argument("--physics-rate-hz", type=float, default=100.0)
    args = parser.parse_args()
    step_s = 1.0 / args.physics_rate_hz
    count = int(args.seconds * args.rate_hz)

    print(
        f"setpoint latency on 127.0.0.1, {args.seconds:.0f} s per stream at {args.rate_hz:.0f} Hz"
    )
    raw = raw_loopback(count, args.rate_hz)
    print(f"  raw pymavlink loopback (send -> parsed):     {percentiles_ms(raw)}")
    received, acted, arrivals = pymavlink_into_vehicle(count, args.rate_hz, args.physics_rate_hz)
    print(f"  pymavlink -> vehicle decoded:                {percentiles_ms(received)}")
    print(f"  pymavlink -> vehicle acted on (next step):   {percentiles_ms(acted)}")
    print(
        f"  pymavlink stream at the vehicle:             {stream_figures(arrivals, args.rate_hz)}"
    )
    # A sender locked to a multiple of the physics period waits the same part of a step
    # every time; dithering each send over one physics period samples every phase.
    _, dithered, _ = pymavlink_into_vehicle(
        count, args.rate_hz, args.physics_rate_hz, dither_s=step_s
    )
    print(f"  same, send phase dithered over one step:     {percentiles_ms(dithered)}")
    result = driver_into_vehicle(args.seconds, args.rate_hz, args.physics_rate_hz)
    if isinstance(result, str):
        print(f"  driver: {result}")
        return
    from_driver, from_call, driver_arrivals = result
    print(f"  driver frame -> vehicle acted on:            {percentiles_ms(from_driver)}")
    print(f"  send_velocity() -> vehicle acted on:         {percentiles_ms(from_call)}")
    driver_stream = stream_figures(driver_arrivals, args.rate_hz)
    print(f"  driver stream at the vehicle:                {driver_stream}")
    for count in (1, 10):
        share = fleet_cpu_share(count, min(args.seconds, 5.0), args.physics_rate_hz)
        print(
            f"  fleet of {count:2d} vehicles in one process:     {share * 100:5.1f} % of one core"
        )
    wait_ms = statistics.median(acted) * 1e3 - statistics.median(received) * 1e3
    print(
        f"  ('acted on' includes waiting for the next {args.physics_rate_hz:.0f} Hz physics step,"
        f" 0-{step_s * 1e3:.1f} ms by the sender's phase; undithered median wait"
        f" {wait_ms:.2f} ms here)"
    )


if __name__ == "__main__":
    main()
