"""The SITL vehicle's link: MAVLink 2 framing (with optional signing) over UDP and TCP.

An autopilot's telemetry port talks to whoever is on the other end. Here that is a UDP socket
bound to 127.0.0.1:<port> that answers *every* peer that has sent to it (pymavlink's udpin
answers only the last sender, which breaks as soon as a ground station and the agent's driver
share a vehicle), plus fixed udpout targets it streams to from the start, the way
ArduPilot SITL's ``--out`` feeds a listening MAVSDK (``udpin://``) or MAVProxy. Optionally
also a TCP server, as ArduPilot SITL's serial0 on tcp:5760 (libraries/AP_HAL_SITL
UARTDriver: one TCP listener per serial port): every connected client gets every frame
(``tcp:127.0.0.1:N`` in MAVProxy and pymavlink, ``tcpout://127.0.0.1:N`` in MAVSDK).
Both bind 127.0.0.1 unless told otherwise (``bind_host``).

Framing is MAVLink 2, always: the v20 dialect module is imported explicitly, so the
environment's MAVLINK20 variable cannot drop the vehicle back to MAVLink 1. Each peer gets its
own decoder (a datagram cut short by one peer cannot corrupt another's stream). With a
signing key, outgoing frames are signed and incoming frames that are unsigned or wrongly
signed are rejected and counted, as an autopilot with signing enabled does.
"""

from __future__ import annotations

import contextlib
import selectors
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

Address = tuple[str, int]
MavlinkMessage = Any  # pymavlink's generated message classes carry no type information

# Seconds of silence after which a peer that once sent to us is no longer streamed to: long
# enough to ride out a link fault test, short enough not to spray a dead port forever.
PEER_TIMEOUT_S = 30.0
# pymavlink's signing timestamps count 10 us ticks since 2015-01-01 (the MAVLink 2 spec).
SIGNING_EPOCH_S = 1_420_070_400
MAX_DATAGRAM_BYTES = 65_535
# A TCP client that has not read this much of what we sent is dropped rather than let the
# vehicle's memory grow (a stalled ground station must not stall the vehicle).
MAX_TCP_BACKLOG_BYTES = 1 << 20
TCP_READ_BYTES = 65_536


class SitlLinkError(Exception):
    """The vehicle's link failed; ``address`` names the endpoint, ``reason`` what happened."""

    def __init__(self, address: Address, reason: str) -> None:
        self.address = address
        self.reason = reason
        super().__init__(f"{address[0]}:{address[1]}: {reason}")


def signing_timestamp() -> int:
    """Now in MAVLink 2 signing ticks (10 us since 2015-01-01 UTC)."""
    return int((max(time.time(), SIGNING_EPOCH_S) - SIGNING_EPOCH_S) * 100_000)


@dataclass
class DecodeCounters:
    """What a link has rejected: frames with a bad signature (or none, when one is required)
    and frames that failed to decode for any other reason (CRC, length)."""

    rejected_signature: int = 0
    rejected_other: int = 0
    accepted: int = 0
    rejection_reasons: list[str] = field(default_factory=list)


class MavlinkCodec:
    """MAVLink 2 encoder for one vehicle, and a factory of per-peer decoders."""

    def __init__(self, system_id: int, component_id: int, signing_key: bytes | None) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.signing_key = signing_key
        self.counters = DecodeCounters()
        self._encoder = self._new_mavlink()
        if signing_key is not None:
            self._encoder.signing.sign_outgoing = True

    def _new_mavlink(self) -> mavlink2.MAVLink:
        mav = mavlink2.MAVLink(None, srcSystem=self.system_id, srcComponent=self.component_id)
        mav.robust_parsing = True
        if self.signing_key is not None:
            mav.signing.secret_key = self.signing_key
            mav.signing.timestamp = signing_timestamp()
            mav.signing.link_id = 0
            # No allow_unsigned_callback: an unsigned frame decodes as BAD_DATA.
        return mav

    def set_signing_key(self, key: bytes | None, initial_timestamp: int) -> None:
        """Sign with ``key`` from now on (None: stop signing and accept unsigned frames).

        Decoders made before keep the old key: the vehicle makes new ones (new_decoder).
        The encoder keeps its sequence numbers; its timestamp starts at the one given,
        caught up with the clock by encode() as before.
        """
        self.signing_key = key
        signing = self._encoder.signing
        signing.secret_key = key
        signing.sign_outgoing = key is not None
        signing.timestamp = max(0, int(initial_timestamp))

    def encode(self, message: MavlinkMessage) -> bytes:
        """Frame one message as this vehicle (next sequence number, signed if keyed)."""
        if self.signing_key is not None:
            # pymavlink only adds one tick per signed frame; without catching up with the
            # clock, a vehicle that has run for minutes signs with a timestamp a receiver
            # starting a new stream rejects as over a minute old (MAVLink 2 signing spec).
            signing = self._encoder.signing
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        return bytes(message.pack(self._encoder))

    def new_decoder(self) -> Callable[[bytes], list[MavlinkMessage]]:
        """A decoder for one peer's datagrams; rejected frames are counted, not returned."""
        mav = self._new_mavlink()
        counters = self.counters

        def decode(datagram: bytes) -> list[MavlinkMessage]:
            if mav.signing.secret_key is not None:
                # The 'too old' test for a new stream compares with our clock: keep it now.
                mav.signing.timestamp = max(mav.signing.timestamp, signing_timestamp())
            accepted = []
            for message in mav.parse_buffer(datagram) or ():
                if message.get_type() == "BAD_DATA":
                    reason = str(getattr(message, "reason", ""))
                    if "signature" in reason.lower():
                        counters.rejected_signature += 1
                    else:
                        counters.rejected_other += 1
                    if len(counters.rejection_reasons) < 32:
                        counters.rejection_reasons.append(reason)
                    continue
                counters.accepted += 1
                accepted.append(message)
            return accepted

        return decode


class UdpEndpoint:
    """A UDP socket that answers every peer that has sent to it and streams to fixed targets.

    The constructor only records the addresses; ``open()`` (or ``with``) binds the socket.
    ``receive()`` drains what is waiting without blocking; ``send()`` writes one datagram to
    every live peer and every target. Delivery failures to one peer (ICMP port unreachable
    surfaces as ConnectionRefusedError on Linux) are counted, not raised: a ground station
    that went away must not take the vehicle down.
    """

    def __init__(
        self,
        bind_host: str,
        port: int,
        targets: tuple[Address, ...] = (),
        peer_timeout_s: float = PEER_TIMEOUT_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bind_address: Address = (bind_host, port)
        self.targets = targets
        self.peer_timeout_s = peer_timeout_s
        self._clock = clock
        self._socket: socket.socket | None = None
        self._peer_last_heard_s: dict[Address, float] = {}
        self.send_failures = 0

    def open(self) -> int:
        """Bind the socket; returns the port (the chosen one when asked for port 0)."""
        if self._socket is not None:
            return self.port
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(self.bind_address)
        except OSError as exc:
            sock.close()
            raise SitlLinkError(self.bind_address, f"cannot bind: {exc.strerror or exc}") from exc
        sock.setblocking(False)
        self._socket = sock
        return self.port

    def close(self) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> UdpEndpoint:
        self.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        if self._socket is None:
            raise SitlLinkError(self.bind_address, "endpoint is not open")
        return int(self._socket.getsockname()[1])

    def fileno(self) -> int:
        if self._socket is None:
            raise SitlLinkError(self.bind_address, "endpoint is not open")
        return self._socket.fileno()

    @property
    def peers(self) -> tuple[Address, ...]:
        """Everyone we answer: live peers first, then targets not already among them."""
        now = self._clock()
        live = [a for a, t in self._peer_last_heard_s.items() if now - t <= self.peer_timeout_s]
        return tuple(live) + tuple(t for t in self.targets if t not in live)

    def receive(self) -> list[tuple[bytes, Address]]:
        """Every datagram waiting now, each with its sender (who becomes a peer)."""
        if self._socket is None:
            return []
        datagrams = []
        while True:
            try:
                datagram, sender = self._socket.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:
                # An earlier send hit a closed port; the error is reported on the next call.
                self.send_failures += 1
                continue
            address = (str(sender[0]), int(sender[1]))
            self._peer_last_heard_s[address] = self._clock()
            datagrams.append((datagram, address))
        return datagrams

    def send(self, frame: bytes) -> None:
        if self._socket is None:
            return
        for address in self.peers:
            try:
                self._socket.sendto(frame, address)
            except OSError:  # a full buffer or a closed port: count it, keep serving
                self.send_failures += 1


def client_host(bind_host: str) -> str:
    """The address a client on this machine connects to for a socket bound to bind_host."""
    return "127.0.0.1" if bind_host in ("", "0.0.0.0") else bind_host  # noqa: S104


class TcpServerEndpoint:
    """A listening TCP socket; every connected client is a peer that gets every frame.

    Same interface as UdpEndpoint: ``receive()`` returns what each client sent since (a byte
    stream, so a frame may be split across calls: each peer's decoder keeps the rest), each
    with the client's address; ``send()`` queues the frame for every client and writes what
    the socket takes. ``fileno()`` is that of an internal selector over the listener and
    the clients, so one outer ``select`` wakes for any of them. A client that disconnects,
    fails or falls MAX_TCP_BACKLOG_BYTES behind is dropped.
    """

    def __init__(self, bind_host: str, port: int) -> None:
        self.bind_address: Address = (bind_host, port)
        self._listener: socket.socket | None = None
        self._selector: selectors.BaseSelector | None = None
        self._clients: dict[Address, socket.socket] = {}
        self._backlog: dict[Address, bytearray] = {}
        self.send_failures = 0
        self.dropped_clients = 0

    def open(self) -> int:
        if self._listener is not None:
            return self.port
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind(self.bind_address)
            sock.listen(8)
        except OSError as exc:
            sock.close()
            raise SitlLinkError(self.bind_address, f"cannot listen: {exc.strerror or exc}") from exc
        sock.setblocking(False)
        selector = selectors.DefaultSelector()
        if not hasattr(selector, "fileno"):
            sock.close()
            selector.close()
            raise SitlLinkError(self.bind_address, "no pollable selector on this platform")
        selector.register(sock, selectors.EVENT_READ)
        self._listener, self._selector = sock, selector
        return self.port

    def close(self) -> None:
        for address in list(self._clients):
            self._drop(address)
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def __enter__(self) -> TcpServerEndpoint:
        self.open()
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        if self._listener is None:
            raise SitlLinkError(self.bind_address, "endpoint is not open")
        return int(self._listener.getsockname()[1])

    def fileno(self) -> int:
        if self._selector is None:
            raise SitlLinkError(self.bind_address, "endpoint is not open")
        return int(self._selector.fileno())  # type: ignore[attr-defined]

    @property
    def peers(self) -> tuple[Address, ...]:
        return tuple(self._clients)

    def _accept(self) -> None:
        assert self._listener is not None
        assert self._selector is not None
        while True:
            try:
                client, address = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            peer = (str(address[0]), int(address[1]))
            self._clients[peer] = client
            self._backlog[peer] = bytearray()
            self._selector.register(client, selectors.EVENT_READ, peer)

    def _drop(self, address: Address) -> None:
        client = self._clients.pop(address, None)
        self._backlog.pop(address, None)
        if client is None:
            return
        if self._selector is not None:
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(client)
        client.close()

    def receive(self) -> list[tuple[bytes, Address]]:
        """What every client has sent, without blocking; new connections are accepted."""
        if self._selector is None:
            return []
        chunks = []
        for key, _ in self._selector.select(0):
            if key.data is None:
                self._accept()
                continue
            address: Address = key.data
            client = self._clients.get(address)
            if client is None:
                continue
            try:
                data = client.recv(TCP_READ_BYTES)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:  # the client closed its end
                self._drop(address)
                continue
            chunks.append((data, address))
        for address in list(self._clients):
            self._flush(address)
        return chunks

    def _flush(self, address: Address) -> None:
        client, pending = self._clients.get(address), self._backlog.get(address)
        if client is None or pending is None or not pending:
            return
        try:
            sent = client.send(pending)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self.send_failures += 1
            self._drop(address)
            return
        del pending[:sent]
        if len(pending) > MAX_TCP_BACKLOG_BYTES:
            self.dropped_clients += 1
            self._drop(address)

    def send(self, frame: bytes) -> None:
        for address in list(self._clients):
            self._backlog[address] += frame
            self._flush(address)
