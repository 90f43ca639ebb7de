"""The web view's one port serves rerun's viewer and its stream, and nothing that writes.

Real servers on 127.0.0.1: the rerun Relay and web viewer (rerun-sdk), and the read-only
gateway in front of them (groundstation.web_view). The browser itself is in
test_web_view_browser.py.
"""

from __future__ import annotations

import http.client
import socket
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from waiting import scaled

from groundstation.cli import gcs_command, parse_point
from groundstation.rerun_view import (
    RerunOutput,
    SwarmRerunView,
    frame_from_statuses,
    rerun_recording,
)
from groundstation.robot_status import RobotStatus
from groundstation.web_view import (
    READ_CALLS,
    RELAY_SERVICE,
    WebViewError,
    WebViewOptions,
    page_host,
    serve_gateway,
    web_url,
)

pytestmark = pytest.mark.timeout(120)
GRPC_WEB = {"Content-Type": "application/grpc-web+proto", "X-Grpc-Web": "1"}
EMPTY_REQUEST = struct.pack(">BI", 0, 0)  # a gRPC-web frame: flags, length, no message


@pytest.fixture
def served(tmp_path: Path) -> Iterator[RerunOutput]:
    with rerun_recording("web-test", tmp_path / "v.rrd", False, WebViewOptions(port=0)) as output:
        view = SwarmRerunView(output.recording)
        view.log_frame(
            frame_from_statuses(0.0, [RobotStatus("r1", 0.0, 1.0, position_m=(1.0, 2.0), z=0.5)])
        )
        output.recording.flush()
        yield output


def port_of(output: RerunOutput) -> int:
    assert output.gateway is not None
    return output.gateway.port


def request(
    port: int,
    method: str,
    path: str,
    body: bytes | None = None,
    headers: dict[str, str] | None = None,
) -> tuple[int, bytes, Any]:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=scaled(20.0))
    try:
        connection.request(method, path, body=body, headers=headers or {})
        response = connection.getresponse()
        # A stream never ends by itself: the first bytes of it are enough.
        data = (
            response.read1(65536)
            if method == "POST" and response.status == 200
            else (response.read())
        )
        return response.status, data, response
    finally:
        connection.close()


def test_the_page_is_the_viewer_told_to_read_from_the_same_origin(served: RerunOutput) -> None:
    port = port_of(served)
    assert served.web_url == web_url("127.0.0.1", port)
    assert served.web_url.endswith(f"?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{port}%2Frelay")
    status, page, _ = request(port, "GET", "/")
    assert status == 200
    assert b"re_viewer.js" in page
    status, wasm, _ = request(port, "GET", "/re_viewer_bg.wasm")
    assert status == 200
    assert wasm.startswith(b"\0asm")  # the viewer itself, passed through whole
    assert len(wasm) > 1_000_000
    status, _, _ = request(port, "HEAD", "/")
    assert status == 200


def test_the_stream_is_read_through_the_gateway(served: RerunOutput) -> None:
    path = RELAY_SERVICE + "ReadMessages"
    assert path in READ_CALLS
    status, data, response = request(port_of(served), "POST", path, EMPTY_REQUEST, GRPC_WEB)
    assert status == 200
    assert response.getheader("Content-Type", "").startswith("application/grpc-web")
    assert data[:1] == b"\x00"  # a gRPC-web data frame: the recording's first messages
    assert len(data) > 5


@pytest.mark.parametrize("call", ["WriteMessages", "WriteTable", "NoSuchCall"])
def test_every_write_is_refused(served: RerunOutput, call: str) -> None:
    status, body, _ = request(
        port_of(served), "POST", RELAY_SERVICE + call, EMPTY_REQUEST, GRPC_WEB
    )
    assert status == 403
    assert b"read-only" in body
    assert served.gateway is not None
    assert served.gateway.refused >= 1


@pytest.mark.parametrize("method", ["PUT", "DELETE", "OPTIONS"])
def test_other_methods_are_unsupported(served: RerunOutput, method: str) -> None:
    status, _, _ = request(port_of(served), method, "/")
    assert status == 501


def test_an_sdk_speaking_grpc_gets_no_stream_in(served: RerunOutput) -> None:
    """The rerun SDK writes over HTTP/2 (gRPC): the HTTP/1.1 gateway answers its preface
    with 505 (HTTP version not supported) and closes, so nothing reaches the Relay."""
    with socket.create_connection(("127.0.0.1", port_of(served)), timeout=scaled(20.0)) as sock:
        sock.sendall(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n")
        answer = sock.recv(200)
    assert answer.startswith(b"505 ")


def test_a_taken_port_is_a_clear_error() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with (
            pytest.raises(WebViewError, match=f"127.0.0.1:{port}"),
            serve_gateway(WebViewOptions(port=port), viewer_port=1, relay_port=1),
        ):
            pass


def test_a_wildcard_bind_is_shown_with_this_machine_s_name() -> None:
    assert page_host("0.0.0.0") == socket.gethostname()
    assert page_host("192.168.1.10") == "192.168.1.10"
    with pytest.raises(ValueError, match="TCP port"):
        WebViewOptions(port=70000)


@pytest.mark.parametrize(("text", "point"), [("1,2", (1.0, 2.0)), ("-0.5, 3", (-0.5, 3.0))])
def test_source_is_read_as_north_east(text: str, point: tuple[float, float]) -> None:
    assert parse_point(text) == point


@pytest.mark.parametrize("source", ["1", "north,east", "1,2,3", "nan,1"])
def test_a_bad_source_is_refused_before_anything_opens(tmp_path: Path, source: str) -> None:
    result = CliRunner().invoke(
        gcs_command, ["--source", source, "--web", "--out", str(tmp_path / "o")]
    )
    assert result.exit_code == 2
    assert "--source" in result.output
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("header", "status"),
    [
        ("Content-Length: -5", b"400"),  # a negative length would read to the end
        ("Content-Length: twelve", b"400"),
        ("Content-Length: 1000000000", b"413"),  # a client must not fill the memory
        ("Transfer-Encoding: chunked", b"411"),
    ],
)
def test_a_read_call_with_a_body_it_cannot_bound_is_refused(
    served: RerunOutput, header: str, status: bytes
) -> None:
    request_text = (
        f"POST {RELAY_SERVICE}ReadMessages HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        f"Content-Type: application/grpc-web+proto\r\n{header}\r\n\r\n"
    )
    with socket.create_connection(("127.0.0.1", port_of(served)), timeout=scaled(20.0)) as sock:
        sock.sendall(request_text.encode())
        answer = sock.recv(200)
    assert answer.split()[1] == status, answer
