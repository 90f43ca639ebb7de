"""Byte transports for a MAVLink link, named by pymavlink's connection strings.

The driver speaks MAVLink through pymavlink's MAVLink 2 codec but owns its sockets: a link
that must survive cable pulls and radio drop-outs needs to notice a closed TCP stream,
reconnect without blocking retries, and never print to stdout, which mavutil's connection
classes do. The strings are the ones pymavlink and MAVProxy users already write:

    udpin:0.0.0.0:14550     listen; replies go to whoever sent last (ArduPilot SITL's --out)
    udp:0.0.0.0:14550       the same (pymavlink's legacy spelling)
    udpout:10.0.0.2:14550   send to that address; replies come back to our ephemeral port
    tcp:127.0.0.1:5760      connect (ArduPilot SITL serial0)
    /dev/ttyACM0  or  /dev/ttyACM0,921600  or  COM3   serial, baud from the string or config

Nothing here opens anything until ``open_transport`` is called; pyserial is imported there,
so a machine without it can still use UDP and TCP.

A UDP socket takes datagrams from anyone who can reach its port, so both UDP transports
answer to one vehicle address only once it is known (``PeerPinning``): udpout from the start
(the address it sends to), udpin from the first vehicle heartbeat (the link pins it). A
datagram from any other address is dropped before it is parsed and counted
(``foreign_datagrams``); replies then go to the vehicle only, never to the latest sender.
Serial and TCP need nothing of the kind: the cable or the connection is the peer.
"""

from __future__ import annotations

import contextlib
import errno
import socket
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

from drivers.mavlink.errors import ConnectionOpenError, ConnectionSpecError

ConnectionKind = Literal["serial", "udpin", "udpout", "tcp"]

UDP_MAX_DATAGRAM_BYTES = 65535
MAX_FOREIGN_DROPS_PER_READ = 256
"""A flood from a foreign address cannot keep one read() busy for ever."""
Address = tuple[str, int]
TCP_READ_BYTES = 4096
SERIAL_READ_BYTES = 4096


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection string. host/port for sockets, device/baud_rate for serial."""

    text: str
    kind: ConnectionKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud_rate: int = 0


def _host_port(text: str, rest: str) -> tuple[str, int]:
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ConnectionSpecError(text, "expected host:port after the scheme")
    try:
        port = int(port_text)
    except ValueError:
        raise ConnectionSpecError(text, f"port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535:
        raise ConnectionSpecError(text, f"port {port} is outside 0..65535")
    return host, port


def parse_connection(text: str, baud_rate: int = 57600) -> ConnectionSpec:
    """Parse a pymavlink connection string; ConnectionSpecError says what is wrong with it."""
    text = text.strip()
    if not text:
        raise ConnectionSpecError(text, "empty connection string")
    scheme, sep, rest = text.partition(":")
    if sep and scheme in ("udpin", "udp", "udpout", "tcp"):
        host, port = _host_port(text, rest)
        if scheme in ("udpout", "tcp") and port == 0:
            raise ConnectionSpecError(text, f"{scheme} needs the remote port")
        kind: ConnectionKind = "udpin"
        if scheme in ("udpout", "tcp"):
            kind = "udpout" if scheme == "udpout" else "tcp"
        return ConnectionSpec(text=text, kind=kind, host=host, port=port)
    if sep and scheme in ("tcpin", "udpbcast", "mcast", "ws", "wss", "wsserver", "uds", "unix"):
        raise ConnectionSpecError(text, f"{scheme}: not supported; use udpin, udpout, tcp, serial")
    device, comma, baud_text = text.partition(",")
    if comma:
        try:
            baud_rate = int(baud_text)
        except ValueError:
            raise ConnectionSpecError(text, f"baud rate {baud_text!r} is not a number") from None
    if baud_rate <= 0:
        raise ConnectionSpecError(text, f"baud rate must be positive, got {baud_rate}")
    if not (device.startswith("/") or device.upper().startswith("COM")):
        raise ConnectionSpecError(
            text, "not a serial device (/dev/... or COMn) nor udpin:, udpout:, tcp:"
        )
    return ConnectionSpec(text=text, kind="serial", device=device, baud_rate=baud_rate)


class TransportClosedError(Exception):
    """The other end closed the stream or the device went away; reopen to continue."""


class Transport(Protocol):
    """A byte pipe the driver's I/O thread polls; every method is non-blocking."""

    def fileno(self) -> int: ...

    def read(self) -> bytes:
        """Bytes available now (b'' if none); TransportClosedError when the link is gone."""
        ...

    def write(self, frame: bytes) -> None:
        """Send one frame; dropped silently when there is nowhere to send it yet."""
        ...

    def close(self) -> None: ...


@runtime_checkable
class PeerPinning(Protocol):
    """A datagram transport that can be pinned to the vehicle's address."""

    pinned_peer: Address | None
    """Datagrams from any other address are dropped; None: not pinned yet."""
    last_source: Address | None
    """Where the datagram the last read() returned came from."""
    foreign_datagrams: int
    last_foreign_source: Address | None

    def pin_peer(self, address: Address) -> None: ...


class _DatagramFilter:
    """Receiving side of both UDP transports: one datagram per read, foreign ones dropped."""

    def __init__(self, sock: socket.socket, pinned_peer: Address | None) -> None:
        self._sock = sock
        self.pinned_peer = pinned_peer
        self.last_source: Address | None = None
        self.foreign_datagrams = 0
        self.last_foreign_source: Address | None = None

    def pin_peer(self, address: Address) -> None:
        self.pinned_peer = (str(address[0]), int(address[1]))

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self) -> bytes:
        for _ in range(MAX_FOREIGN_DROPS_PER_READ):
            try:
                data, sender = self._sock.recvfrom(UDP_MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError, ConnectionRefusedError):
                # ConnectionRefused: the ICMP answer to an earlier datagram nobody took.
                return b""
            source = (str(sender[0]), int(sender[1]))
            if self.pinned_peer is not None and source != self.pinned_peer:
                self.foreign_datagrams += 1
                self.last_foreign_source = source
                continue
            self.last_source = source
            return bytes(data)
        return b""


class UdpInTransport(_DatagramFilter):
    """Listen on host:port; answer the vehicle once pinned, before that the latest sender."""

    def __init__(self, sock: socket.socket) -> None:
        super().__init__(sock, None)

    @property
    def local_port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def _peer(self) -> Address | None:
        return self.pinned_peer if self.pinned_peer is not None else self.last_source

    def write(self, frame: bytes) -> None:
        if self._peer is None:
            return
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self._sock.sendto(frame, self._peer)

    def close(self) -> None:
        self._sock.close()


class UdpOutTransport(_DatagramFilter):
    """Send to host:port from an ephemeral port; read only what that address sends back."""

    def __init__(self, sock: socket.socket, remote: Address) -> None:
        super().__init__(sock, remote)
        self._remote = remote

    def write(self, frame: bytes) -> None:
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self._sock.sendto(frame, self._remote)

    def close(self) -> None:
        self._sock.close()


class TcpTransport:
    """A connected TCP stream; EOF or reset raises TransportClosedError."""

    def __init__(self, sock: socket.socket) -> None:
        self._sock = sock

    def fileno(self) -> int:
        return self._sock.fileno()

    def read(self) -> bytes:
        try:
            data = self._sock.recv(TCP_READ_BYTES)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            raise TransportClosedError(str(exc)) from exc
        if not data:
            raise TransportClosedError("closed by the peer")
        return data

    def write(self, frame: bytes) -> None:
        try:
            self._sock.sendall(frame)
        except (BlockingIOError, InterruptedError):
            # A full send buffer on a link that cannot keep up: drop the frame rather than
            # stall the I/O thread; setpoints are re-sent at the stream rate anyway.
            pass
        except OSError as exc:
            raise TransportClosedError(str(exc)) from exc

    def close(self) -> None:
        self._sock.close()


class SerialTransport:
    """A serial port through pyserial (imported by open_transport, only when needed)."""

    def __init__(self, port: object, device: str, write_timeout: type[Exception]) -> None:
        self._port = port
        self._device = device
        self._write_timeout = write_timeout

    def fileno(self) -> int:
        return int(self._port.fileno())  # type: ignore[attr-defined]

    def read(self) -> bytes:
        try:
            data = self._port.read(SERIAL_READ_BYTES)  # type: ignore[attr-defined]
        except OSError as exc:
            raise TransportClosedError(f"{self._device}: {exc}") from exc
        return bytes(data)

    def write(self, frame: bytes) -> None:
        try:
            self._port.write(frame)  # type: ignore[attr-defined]
        except self._write_timeout:
            # The UART (or its flow control) cannot keep up: drop, as for a full TCP buffer.
            pass
        except OSError as exc:
            raise TransportClosedError(f"{self._device}: {exc}") from exc

    def close(self) -> None:
        self._port.close()  # type: ignore[attr-defined]


def open_transport(spec: ConnectionSpec, connect_timeout_s: float = 2.0) -> Transport:
    """Open the port or socket a spec names; ConnectionOpenError names it and says why."""
    try:
        if spec.kind == "udpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((spec.host, spec.port))
            sock.setblocking(False)
            return UdpInTransport(sock)
        if spec.kind == "udpout":
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            return UdpOutTransport(sock, (socket.gethostbyname(spec.host), spec.port))
        if spec.kind == "tcp":
            sock = socket.create_connection((spec.host, spec.port), timeout=connect_timeout_s)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.setblocking(False)
            return TcpTransport(sock)
    except OSError as exc:
        reason = exc.strerror or errno.errorcode.get(exc.errno or 0, "") or str(exc)
        raise ConnectionOpenError(spec.text, reason) from exc
    try:
        import serial  # pyserial; only a serial link needs it
    except ImportError as exc:
        raise ConnectionOpenError(spec.text, "pyserial is not installed") from exc
    try:
        port = serial.Serial(spec.device, spec.baud_rate, timeout=0, write_timeout=0.1)
    except (OSError, serial.SerialException) as exc:
        raise ConnectionOpenError(spec.text, str(exc)) from exc
    return SerialTransport(port, spec.device, serial.SerialTimeoutException)
