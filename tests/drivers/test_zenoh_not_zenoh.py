"""A Zenoh endpoint held by a program that is not Zenoh is reported within 5 s, by name.

The test owns a plain TCP listener on 127.0.0.1 that accepts and then either says nothing
or answers garbage; every kind of session that would connect to it must fail fast with a
message naming the endpoint and saying it does not answer as Zenoh.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator

import pytest
from waiting import scaled

from drivers.zenoh_link.config import ZenohConfig, answer_timeout_s
from drivers.zenoh_link.errors import ZenohLinkError
from drivers.zenoh_link.session import open_session, tcp_address

REPORTED_WITHIN_S = 5.0


@pytest.fixture(params=["silent", "garbage"])
def not_zenoh(request: pytest.FixtureRequest) -> Iterator[int]:
    """A listener that accepts every connection and never speaks Zenoh; yields its port."""
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    server.settimeout(0.1)
    accepted: list[socket.socket] = []
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            try:
                connection, _ = server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            accepted.append(connection)
            if request.param == "garbage":
                connection.sendall(b"HTTP/1.1 400 Bad Request\r\n\r\nnot zenoh\x00\xff" * 4)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield int(server.getsockname()[1])
    finally:
        stop.set()
        thread.join(scaled(2.0))
        for connection in accepted:
            connection.close()
        server.close()


@pytest.mark.slow
@pytest.mark.parametrize(
    "session",
    [
        lambda port: {"kind": "embedded", "rendezvous_port": port},
        lambda port: {"kind": "client", "connect": [f"tcp/127.0.0.1:{port}"]},
        lambda port: {
            "kind": "peer",
            "connect": [f"tcp/127.0.0.1:{port}"],
            "listen": ["tcp/127.0.0.1:0"],
            "gossip": False,
        },
    ],
    ids=["embedded-rendezvous", "client", "peer"],
)
def test_a_port_held_by_another_program_fails_the_open_fast_and_by_name(
    not_zenoh: int, session: object
) -> None:
    config = ZenohConfig.model_validate({"swarm_id": "test", "session": session(not_zenoh)})  # type: ignore[operator]
    started = time.monotonic()
    with pytest.raises(ZenohLinkError) as failed:
        open_session(config).close()
    elapsed_s = time.monotonic() - started
    assert f"tcp/127.0.0.1:{not_zenoh}" in str(failed.value)
    assert "does not answer as Zenoh" in str(failed.value)
    assert failed.value.endpoint == f"tcp/127.0.0.1:{not_zenoh}"
    assert elapsed_s < scaled(REPORTED_WITHIN_S), elapsed_s


def test_a_rendezvous_nobody_holds_is_left_to_zenohs_retry(unused_tcp_port: int) -> None:
    """The rendezvous holder exiting as we join is not an error: the port is free again."""
    # An embedded session takes a free rendezvous itself; this checks the probe's other half.
    from drivers.zenoh_link.session import _held_by_another_program

    assert _held_by_another_program([f"tcp/127.0.0.1:{unused_tcp_port}"]) == []


@pytest.fixture
def unused_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.mark.parametrize(
    ("endpoint", "address"),
    [
        ("tcp/127.0.0.1:7447", ("127.0.0.1", 7447)),
        ("tls/localhost:7448#iface=lo", ("localhost", 7448)),
        ("tcp/[::1]:7449", ("::1", 7449)),
        ("udp/127.0.0.1:7447", None),
        ("tcp/127.0.0.1", None),
    ],
)
def test_tcp_address_of_an_endpoint(endpoint: str, address: tuple[str, int] | None) -> None:
    assert tcp_address(endpoint) == address


@pytest.mark.parametrize(
    ("endpoints", "timeout_s"),
    [
        (["tls/127.0.0.1:7447"], 3.0),
        (["tcp/[::1]:7447", "tcp/localhost:7448"], 3.0),
        (["tls/10.77.0.1:7447"], 10.0),  # the lab's router, across 5 % loss
        (["tls/127.0.0.1:7447", "tls/ground.local:7447#iface=wlan0"], 10.0),
    ],
)
def test_a_client_over_a_network_path_outlives_tcp_retransmissions(
    endpoints: list[str], timeout_s: float
) -> None:
    """A robot's TLS handshake to the lab router took over 3 s at 5 % loss and it failed to
    start: off loopback a client's connect may take Zenoh's own 10 s."""
    from drivers.zenoh_link.config import ClientSession, zenoh_json

    assert answer_timeout_s(endpoints) == timeout_s
    document = zenoh_json(ClientSession(connect=tuple(endpoints)), block_timeout_s=0.5)
    assert document["connect"]["timeout_ms"] == int(timeout_s * 1000)
