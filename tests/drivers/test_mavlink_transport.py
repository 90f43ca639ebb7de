"""Connection strings in pymavlink's syntax, and the loopback transports behind them."""

from __future__ import annotations

import select
import socket
import time

import pytest
from waiting import scaled

from drivers.mavlink.errors import ConnectionOpenError, ConnectionSpecError
from drivers.mavlink.transport import (
    TransportClosedError,
    UdpInTransport,
    open_transport,
    parse_connection,
)


@pytest.mark.parametrize(
    ("text", "kind", "host", "port"),
    [
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udp:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
        ("udpout:10.0.0.2:14551", "udpout", "10.0.0.2", 14551),
        ("tcp:127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
    ],
)
def test_network_connection_strings(text, kind, host, port):
    spec = parse_connection(text)
    assert (spec.kind, spec.host, spec.port) == (kind, host, port)


def test_serial_device_with_baud_in_the_string_or_from_config():
    assert parse_connection("/dev/ttyACM0,921600").baud_rate == 921600
    device = "/dev/serial/by-id/usb-ArduPilot"
    spec = parse_connection(device, baud_rate=115200)
    assert (spec.kind, spec.device, spec.baud_rate) == ("serial", device, 115200)
    assert parse_connection("COM3").device == "COM3"


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("", "empty"),
        ("udpin:14550", "host:port"),
        ("tcp:127.0.0.1:port", "not a number"),
        ("udpout:127.0.0.1:70000", "outside"),
        ("tcp:127.0.0.1:0", "remote port"),
        ("tcpin:0.0.0.0:5760", "not supported"),
        ("/dev/ttyUSB0,fast", "baud rate"),
        ("ttyUSB0", "not a serial device"),
    ],
)
def test_bad_connection_strings_say_why(text, reason):
    with pytest.raises(ConnectionSpecError, match=reason):
        parse_connection(text)


def _read_within(transport, timeout_s=2.0) -> bytes:
    deadline = time.monotonic() + scaled(timeout_s)
    while time.monotonic() < deadline:
        select.select([transport.fileno()], [], [], 0.05)
        data = transport.read()
        if data:
            return data
    raise AssertionError("nothing arrived")


def test_udpin_answers_whoever_sent_last():
    listener = open_transport(parse_connection("udpin:127.0.0.1:0"))
    assert isinstance(listener, UdpInTransport)
    talker = open_transport(parse_connection(f"udpout:127.0.0.1:{listener.local_port}"))
    try:
        listener.write(b"dropped: nobody has spoken yet")
        talker.write(b"ping")
        assert _read_within(listener) == b"ping"
        listener.write(b"pong")
        assert _read_within(talker) == b"pong"
    finally:
        talker.close()
        listener.close()


def test_tcp_end_of_stream_raises_transport_closed():
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    client = open_transport(parse_connection(f"tcp:127.0.0.1:{port}"))
    accepted, _ = server.accept()
    try:
        accepted.sendall(b"frame")
        assert _read_within(client) == b"frame"
        accepted.close()
        with pytest.raises(TransportClosedError):
            _read_within(client)
    finally:
        client.close()
        server.close()


def test_refused_tcp_names_the_connection():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now
    with pytest.raises(ConnectionOpenError, match=f"tcp:127.0.0.1:{port}"):
        open_transport(parse_connection(f"tcp:127.0.0.1:{port}"), connect_timeout_s=1.0)


def test_missing_serial_device_names_it():
    with pytest.raises(ConnectionOpenError, match="/dev/ttyNOPE"):
        open_transport(parse_connection("/dev/ttyNOPE,57600"))


def test_pinned_udpin_drops_other_senders_and_answers_only_the_vehicle():
    listener = open_transport(parse_connection("udpin:127.0.0.1:0"))
    assert isinstance(listener, UdpInTransport)
    target = f"udpout:127.0.0.1:{listener.local_port}"
    vehicle = open_transport(parse_connection(target))
    stranger = open_transport(parse_connection(target))
    try:
        vehicle.write(b"heartbeat")
        assert _read_within(listener) == b"heartbeat"
        listener.pin_peer(listener.last_source)
        stranger.write(b"forged")
        vehicle.write(b"position")
        assert _read_within(listener) == b"position"  # the forged datagram never surfaces
        assert listener.foreign_datagrams == 1
        listener.write(b"reply")  # to the vehicle, although the stranger spoke later
        assert _read_within(vehicle) == b"reply"
    finally:
        for transport in (stranger, vehicle, listener):
            transport.close()


def test_udpout_reads_only_what_its_remote_sends():
    remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    remote.bind(("127.0.0.1", 0))
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    link = open_transport(parse_connection(f"udpout:127.0.0.1:{remote.getsockname()[1]}"))
    try:
        link.write(b"hello")
        _data, our_address = remote.recvfrom(100)
        stranger.sendto(b"forged", our_address)
        remote.sendto(b"answer", our_address)
        assert _read_within(link) == b"answer"
        assert link.foreign_datagrams == 1
    finally:
        link.close()
        stranger.close()
        remote.close()
