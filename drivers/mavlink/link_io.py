"""The link's I/O thread: one thread owns the transport and the codec's receive side.

It waits in poll() on the transport and on a wake-up socket, parses every frame it reads
into VehicleState, sends our HEARTBEAT at its rate, calls the stream tick at the stream rate
(or at once, rate-capped, when the agent sends a new command), advances the link state
machine, and reopens the transport after a failure (TCP closed, serial unplugged) or, for a
stream transport, while the link is lost. Other threads send through ``send`` under the codec
lock; a transport failure they hit is handed to this thread, which alone replaces the
transport.

On UDP the first vehicle HEARTBEAT pins the vehicle's address (udpout: the address sent to,
from the start): datagrams from any other address are dropped unparsed and counted in the
vehicle state (transport.PeerPinning). The pin holds for the life of the transport, so a
vehicle that comes back from another port needs the driver reopened; letting a LOST link
re-pin would hand the link to whoever speaks first while the vehicle is silent.

An unexpected exception in one iteration is logged with its traceback and counted
(``io_errors``); the loop carries on, so one malformed frame cannot silence the heartbeat.

With a ``traffic`` log (the agent's .tlog, drivers.mavlink.tlog), every frame decoded from
the vehicle and every frame handed to the transport is recorded as it passes, on the thread
that moves it; the log only appends to memory and never raises, so it cannot stall the link.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
from collections.abc import Callable
from typing import Protocol

from drivers.mavlink import profiles as pf
from drivers.mavlink.errors import MavlinkError
from drivers.mavlink.link import LinkState
from drivers.mavlink.transport import (
    ConnectionSpec,
    PeerPinning,
    Transport,
    TransportClosedError,
)
from drivers.mavlink.vehicle_state import VehicleState
from drivers.mavlink.wire import Codec, FrameSink, Message

MAV_STATE_ACTIVE = 4
MAX_READS_PER_WAKE = 64
MAX_WAIT_S = 0.05
"""Longest poll() wait, so stop() and loss detection are prompt."""
STREAM_TRANSPORTS = ("tcp", "serial")
"""Transports reopened while the link is lost (a UDP socket needs no reopening)."""

TransportFactory = Callable[[ConnectionSpec, float], Transport]


class TrafficLog(Protocol):
    """Where the link records its traffic (drivers.mavlink.tlog.TlogWriter); never raises."""

    def received(self, frame: bytes) -> None: ...

    def sent(self, frame: bytes) -> None: ...


def fold_datagram(
    parse: Callable[[bytes], list[Message] | None],
    vehicle: VehicleState,
    data: bytes,
    now_s: float,
    log: logging.Logger,
) -> bool:
    """Parse one read's bytes and fold every message into the vehicle state.

    The one path from the wire to what the agent reads (the fuzz tests drive it directly).
    Returns True if the vehicle's HEARTBEAT was among the messages. The parser is pymavlink's,
    in robust mode; should it raise all the same, the bytes count as malformed and are dropped,
    so no input can stop the I/O loop.
    """
    try:
        messages = parse(data) or []
    except Exception as exc:  # pymavlink's decoders are not ours to trust with arbitrary bytes
        with vehicle.lock:
            vehicle.counts["malformed"] += 1
        log.debug("MAVLink parser raised on %d bytes: %r", len(data), exc)
        return False
    heard_vehicle = False
    for message in messages:
        heard_vehicle = vehicle.handle(message, now_s) or heard_vehicle
    return heard_vehicle


class LinkIO:
    """The I/O thread of one MAVLink link; start() opens, stop() closes everything."""

    def __init__(
        self,
        spec: ConnectionSpec,
        codec: Codec,
        sink: FrameSink,
        vehicle: VehicleState,
        *,
        monotonic: Callable[[], float],
        log: logging.Logger,
        transport_factory: TransportFactory,
        connect_timeout_s: float,
        reconnect_interval_s: float,
        heartbeat_rate_hz: float,
        stream_rate_hz: float,
        immediate_max_rate_hz: float,
        on_stream_tick: Callable[[float], None],
        on_link_change: Callable[[], None],
        traffic: TrafficLog | None = None,
    ) -> None:
        self.spec = spec
        self.codec = codec
        self._sink = sink
        self._vehicle = vehicle
        self._monotonic = monotonic
        self._log = log
        self._transport_factory = transport_factory
        self._connect_timeout_s = connect_timeout_s
        self._reconnect_interval_s = reconnect_interval_s
        self._intervals_s = {
            "heartbeat": 1.0 / heartbeat_rate_hz,
            "stream": 1.0 / stream_rate_hz,
            "immediate": 1.0 / immediate_max_rate_hz,
        }
        self._on_stream_tick = on_stream_tick
        self._on_link_change = on_link_change
        self._traffic = traffic
        self._codec_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._transport: Transport | None = None
        self._pinning: PeerPinning | None = None  # the transport, when it pins (see _attach)
        self._foreign_seen = 0
        self._pending_failure: BaseException | None = None
        self._wake_reader: socket.socket | None = None
        # The poll set of (transport, wake-up) descriptors, built again when either changes.
        self._poller: select.poll | None = None
        self._polled: tuple[int, int] = (-1, -1)
        self._wake_writer: socket.socket | None = None
        self._new_command = False
        self._last_stream_s = -1e9
        self.streaming = False
        """Set by the driver: whether stream ticks happen at all."""
        self.io_errors = 0

    # --- lifecycle (the driver's thread) ---------------------------------------------------

    def start(self) -> None:
        """Open the transport (ConnectionOpenError if it cannot) and start the thread."""
        self._attach(self._transport_factory(self.spec, self._connect_timeout_s))
        self._wake_reader, self._wake_writer = socket.socketpair()
        self._wake_reader.setblocking(False)
        self._wake_writer.setblocking(False)
        self._stop.clear()
        # Agents hosted in one process (SITL) each run on a thread named after their robot: an
        # I/O thread started from one says whose it is in the shared log.
        owner = threading.current_thread()
        name = "mavlink-io" if owner is threading.main_thread() else f"{owner.name}-mavlink-io"
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._detach()
        for wake in (self._wake_reader, self._wake_writer):
            if wake is not None:
                wake.close()
        self._wake_reader = self._wake_writer = None

    # --- used from any thread --------------------------------------------------------------

    def send(self, build: Callable[[Codec], None]) -> None:
        """Pack and write one message under the codec lock (the codec is not thread-safe)."""
        try:
            with self._codec_lock:
                build(self.codec)
        except TransportClosedError as exc:
            self._pending_failure = exc  # the I/O thread replaces the transport

    def wake(self) -> None:
        """A new command is waiting: stream it now rather than at the next tick."""
        writer = self._wake_writer
        if writer is not None:
            # A full socket buffer already means "wake up"; a closed one means closing.
            with contextlib.suppress(OSError):
                writer.send(b"\0")

    # --- the thread ------------------------------------------------------------------------

    def _run(self) -> None:
        now_s = self._monotonic()
        due_s = {"heartbeat": now_s, "stream": now_s, "reopen": now_s}
        while not self._stop.is_set():
            try:
                self._tick(due_s)
            except Exception:
                self.io_errors += 1
                self._log.exception("MAVLink I/O loop error on %s", self.spec.text)
                self._stop.wait(0.01)

    def _tick(self, due_s: dict[str, float]) -> None:
        intervals_s = self._intervals_s
        now_s = self._monotonic()
        wake_s = min(due_s["heartbeat"], due_s["stream"], now_s + MAX_WAIT_S)
        if self._new_command and self.streaming:
            # A command held back by the rate cap goes out as soon as the cap allows.
            wake_s = min(wake_s, self._last_stream_s + intervals_s["immediate"])
        self._poll(max(0.0, wake_s - now_s))
        if self._pending_failure is not None:
            failure, self._pending_failure = self._pending_failure, None
            self._on_transport_failed(failure)
        now_s = self._monotonic()
        before, after = self._vehicle.update(now_s)
        if after is not before:
            self._on_link_change()
            if after is LinkState.LOST:
                self._log.warning(
                    "link %s lost: no heartbeat for %.1f s; streaming zero velocity, reconnecting",
                    self.spec.text,
                    self._vehicle.monitor.loss_after_s,
                )
        if now_s >= due_s["heartbeat"]:
            self.send(
                lambda c: c.heartbeat_send(
                    pf.MAV_TYPE_ONBOARD_CONTROLLER, pf.MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                )
            )
            due_s["heartbeat"] = max(due_s["heartbeat"] + intervals_s["heartbeat"], now_s)
        if (
            self._new_command
            and self.streaming
            and now_s - self._last_stream_s >= intervals_s["immediate"]
        ):
            # A new command goes out now; the stream's phase restarts from it.
            self._stream(now_s)
            due_s["stream"] = now_s + intervals_s["stream"]
        elif now_s >= due_s["stream"]:
            if self.streaming and now_s - self._last_stream_s < intervals_s["immediate"]:
                # A late tick soon after a send: keeping the phase would send twice within the
                # cap (the Blimp's override rate is a cap, not only an average). Wait for it.
                due_s["stream"] = self._last_stream_s + intervals_s["immediate"]
            else:
                if self.streaming:
                    self._stream(now_s)
                # Keep the phase (a steady rate), but never try to catch up a backlog.
                due_s["stream"] = max(due_s["stream"] + intervals_s["stream"], now_s)
        if now_s >= due_s["reopen"] and self._needs_reopen():
            self._reopen()
            due_s["reopen"] = now_s + self._reconnect_interval_s

    def _stream(self, now_s: float) -> None:
        self._new_command = False
        self._last_stream_s = now_s
        self._on_stream_tick(now_s)

    def _poll(self, wait_s: float) -> None:
        transport, wake = self._transport, self._wake_reader
        if transport is None or wake is None:
            self._stop.wait(wait_s)
            return
        try:
            fileno = transport.fileno()
            # poll(), not select(): select() refuses descriptors numbered 1024 or more, which
            # a process holding many sockets (agents hosted together, each with its Zenoh
            # links) reaches, and the link then fails for good.
            watched = (fileno, wake.fileno())
            if self._poller is None or self._polled != watched:  # new transport or wake-up
                self._poller, self._polled = select.poll(), watched
                for descriptor in watched:
                    self._poller.register(descriptor, select.POLLIN)
            readable = [fd for fd, _ in self._poller.poll(max(0.0, wait_s) * 1000.0)]
            if wake.fileno() in readable:
                with contextlib.suppress(BlockingIOError):
                    while wake.recv(4096):
                        pass
                self._new_command = True
            if fileno not in readable:
                return
            for _ in range(MAX_READS_PER_WAKE):
                data = transport.read()
                self._note_foreign(transport)
                if not data:
                    break
                now_s = self._monotonic()
                if fold_datagram(self._parse, self._vehicle, data, now_s, self._log):
                    self._pin_vehicle(transport)
        except (TransportClosedError, OSError, ValueError) as exc:
            self._on_transport_failed(exc)

    def _parse(self, data: bytes) -> list[Message] | None:
        with self._codec_lock:
            messages = self.codec.parse_buffer(data)
        if self._traffic is not None and messages:
            for message in messages:
                # MAVProxy's rule: undecodable bytes (and refused signatures) are not logged.
                if message.get_type() != "BAD_DATA":
                    self._traffic.received(bytes(message.get_msgbuf()))
        return messages

    def _note_foreign(self, transport: Transport) -> None:
        pinning = self._pinning
        if pinning is None or transport is not pinning:
            return
        dropped = pinning.foreign_datagrams - self._foreign_seen
        if dropped > 0:
            self._foreign_seen = pinning.foreign_datagrams
            self._vehicle.on_foreign_datagrams(
                dropped, pinning.last_foreign_source, self._monotonic()
            )

    def _pin_vehicle(self, transport: Transport) -> None:
        """The vehicle's heartbeat came in this datagram: from now on, only its address."""
        pinning = self._pinning
        if pinning is None or transport is not pinning or pinning.pinned_peer is not None:
            return
        source = pinning.last_source
        if source is None:
            return
        pinning.pin_peer(source)
        self._log.info(
            "MAVLink %s: vehicle at %s:%d; datagrams from any other address are dropped",
            self.spec.text,
            source[0],
            source[1],
        )

    def _attach(self, transport: Transport) -> None:
        self._foreign_seen = 0
        self._transport = transport
        # Asked once: isinstance against a runtime-checkable Protocol costs tens of
        # microseconds, and the reads that need the answer come in every datagram.
        self._pinning = transport if isinstance(transport, PeerPinning) else None
        traffic = self._traffic
        if traffic is None:
            self._sink.write_frame = transport.write
            return

        def write_and_record(frame: bytes) -> None:
            transport.write(frame)  # a frame the transport refused (raised) was not sent
            traffic.sent(frame)

        self._sink.write_frame = write_and_record

    def _detach(self) -> None:
        self._sink.write_frame = None
        transport, self._transport = self._transport, None
        if transport is not None:
            transport.close()

    def _on_transport_failed(self, exc: BaseException) -> None:
        self._vehicle.transport_failed(self._monotonic())
        self._on_link_change()
        self._log.warning("MAVLink transport %s failed: %s", self.spec.text, exc)
        self._detach()

    def _needs_reopen(self) -> bool:
        if self._transport is None:
            return True
        return self.spec.kind in STREAM_TRANSPORTS and self._vehicle.state is LinkState.LOST

    def _reopen(self) -> None:
        self._detach()
        try:
            self._attach(self._transport_factory(self.spec, self._connect_timeout_s))
        except MavlinkError as exc:
            self._log.info("reconnect to %s failed: %s", self.spec.text, exc)
            return
        with self._vehicle.lock:
            self._vehicle.monitor.on_transport_reopened()
        self._log.info("reopened %s; waiting for the vehicle's heartbeat", self.spec.text)
