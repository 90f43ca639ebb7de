"""The swarm's live view in a browser: rerun's own web viewer, served read-only.

rerun-sdk ships a web viewer (HTML + Wasm, served by ``rr.serve_web_viewer``) and a Relay
(a gRPC server, ``rr.RelayServerSink``) that buffers the log stream for viewers that
connect late. The viewer runs in the browser and reads the stream from the Relay over
gRPC-web, so any machine that can open the page must reach the Relay too. The Relay,
though, accepts writes from any client (its ``WriteMessages`` call): on the ground network
an outside process could draw robots that are not there, or hide an alarm.

So both rerun servers listen on loopback only, and the one port the ground network sees is a
small read-only gateway in front of them (``ReadOnlyGateway``):
- ``GET``/``HEAD`` go to the web viewer's static files;
- ``POST`` to the Relay's read calls (``READ_CALLS``) go to the Relay;
- every other call, ``WriteMessages`` and ``WriteTable`` among them, is refused (403), and
  every other method (PUT, OPTIONS, ...) is unsupported (501).

The page and the stream share one origin (``http://HOST:PORT``), so a browser needs one port
and no CORS. Nothing here, or anywhere in the ground station, sends a command to a robot:
the view is a picture of the swarm, never a remote control.
"""

from __future__ import annotations

import contextlib
import http.client
import socket
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, ClassVar, TypeVar
from urllib.parse import quote

_Command = TypeVar("_Command", bound=Callable[..., Any])

DEFAULT_WEB_PORT = 9090
LOOPBACK = "127.0.0.1"
RELAY_SERVICE = "/rerun.sdk_comms.v1alpha1.MessageProxyService/"
READ_CALLS = frozenset({RELAY_SERVICE + "ReadMessages", RELAY_SERVICE + "ReadTables"})
"""The Relay's calls a viewer makes to read the stream; its write calls are never forwarded."""
MAX_BROWSERS = 16
"""Connections served at once: each open page holds one stream; more are refused (503)."""
CHUNK_BYTES = 64 * 1024
MAX_REQUEST_BYTES = 64 * 1024
"""The largest request body forwarded: the viewer's read requests are a few bytes."""
WILDCARD_BINDS = frozenset({"0.0.0.0", "::", ""})  # noqa: S104 (names them, binds nothing)
# Hop-by-hop headers (RFC 9110 section 7.6.1) and the ones the gateway sets itself.
_NOT_FORWARDED = frozenset(
    {
        "connection",
        "keep-alive",
        "proxy-connection",
        "te",
        "trailer",
        "transfer-encoding",
        "upgrade",
        "host",
        "content-length",
        "origin",
        "referer",
    }
)


def web_view_options(web_help: str) -> Callable[[_Command], _Command]:
    """``--web``, ``--web-port`` and ``--web-bind``, as ``swarm gcs`` and ``swarm replay`` take
    them (``serve_web``, ``web_port``, ``web_bind``); ``web_help`` says what ``--web`` serves."""
    import click

    options = (
        click.option("--web", "serve_web", is_flag=True, help=web_help),
        click.option(
            "--web-port",
            type=click.IntRange(min=0, max=65535),
            default=DEFAULT_WEB_PORT,
            show_default=True,
            help="The web view's one port: page and stream (0: any free one, printed).",
        ),
        click.option(
            "--web-bind",
            default=LOOPBACK,
            show_default=True,
            metavar="ADDRESS",
            help="Address the web view listens on; this machine's address on the "
            "ground network (or 0.0.0.0) lets other machines open it.",
        ),
    )

    def decorate(command: _Command) -> _Command:
        for option in reversed(options):
            command = option(command)
        return command

    return decorate


class WebViewError(RuntimeError):
    """The web view cannot be served (its port is taken, its address is not this machine's)."""


@dataclass(frozen=True)
class WebViewOptions:
    """Where the web view listens: loopback unless the operator opens it to the network."""

    bind: str = LOOPBACK
    port: int = DEFAULT_WEB_PORT  # 0: a free port

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"web port {self.port} is not a TCP port (0-65535)")


def free_port(host: str = LOOPBACK) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def page_host(bind: str) -> str:
    """The host a browser should use: the bound address, or this machine's name for a
    wildcard bind (the operator may need its address on the ground network instead)."""
    if bind in WILDCARD_BINDS:
        return socket.gethostname()
    return bind


def web_url(host: str, port: int) -> str:
    """The viewer page, told to read the stream from the same origin's Relay calls."""
    origin = f"http://{host}:{port}"
    return f"{origin}/?url={quote(f'rerun+{origin}/relay', safe='')}"


class _GatewayHandler(BaseHTTPRequestHandler):
    server: ReadOnlyGateway
    protocol_version = "HTTP/1.1"
    # The web viewer's files and the Relay's responses pass through unchanged.
    error_content_type = "text/plain; charset=utf-8"
    error_message_format = "%(code)d %(message)s: %(explain)s\n"
    refusals: ClassVar[str] = "the swarm's web view is read-only"
    # A client that opens a connection and says nothing is dropped, not given a thread for
    # ever; an open page reads its stream continuously, well within this.
    timeout = 60.0

    def do_GET(self) -> None:
        self._forward(self.server.viewer_port)

    def do_HEAD(self) -> None:
        self._forward(self.server.viewer_port)

    def do_POST(self) -> None:
        path = self.path.split("?", 1)[0]
        if path not in READ_CALLS:
            self.server.refused += 1
            self._refuse(403, f"{self.refusals}: {path} is not forwarded")
            return
        self._forward(self.server.relay_port)

    def _refuse(self, code: int, why: str) -> None:
        self.close_connection = True
        self.send_error(code, explain=why)

    def _forward(self, port: int) -> None:
        if not self.server.slots.acquire(blocking=False):
            self._refuse(503, f"more than {MAX_BROWSERS} connections at once")
            return
        try:
            self._relay_exchange(port)
        except (OSError, http.client.HTTPException) as exc:
            with contextlib.suppress(OSError):
                self._refuse(502, f"the view's server did not answer ({exc})")
        finally:
            self.server.slots.release()

    def _request_body(self) -> bytes | None:
        """The request's body, or None after refusing a length that is not one this gateway
        forwards (a read call's request is a few bytes; reading more would let any client
        fill the station's memory)."""
        if self.headers.get("Transfer-Encoding"):
            self._refuse(411, "send the body with a Content-Length")
            return None
        text = self.headers.get("Content-Length") or "0"
        length = int(text) if text.isdigit() else -1
        if length < 0:
            self._refuse(400, f"Content-Length {text[:20]!r} is not a length")
            return None
        if length > MAX_REQUEST_BYTES:
            self._refuse(413, f"a request body of at most {MAX_REQUEST_BYTES} bytes")
            return None
        return self.rfile.read(length)

    def _relay_exchange(self, port: int) -> None:
        body = self._request_body()
        if body is None:
            return
        upstream = http.client.HTTPConnection(LOOPBACK, port, timeout=None)
        try:
            headers = {k: v for k, v in self.headers.items() if k.lower() not in _NOT_FORWARDED}
            upstream.request(self.command, self.path, body=body or None, headers=headers)
            response = upstream.getresponse()
            self.send_response(response.status, response.reason)
            for key, value in response.getheaders():
                if key.lower() not in _NOT_FORWARDED and not key.lower().startswith(
                    "access-control-"
                ):
                    self.send_header(key, value)
            if self.command == "HEAD":  # no body follows, whatever the length says
                length_said = response.getheader("Content-Length")
                if length_said is not None:
                    self.send_header("Content-Length", length_said)
                self.end_headers()
                return
            # The stream is open-ended (a live swarm): re-chunk whatever arrives, at once.
            self.send_header("Transfer-Encoding", "chunked")
            self.end_headers()
            while chunk := response.read1(CHUNK_BYTES):
                self.wfile.write(b"%x\r\n%s\r\n" % (len(chunk), chunk))
                self.wfile.flush()
            self.wfile.write(b"0\r\n\r\n")
            self.wfile.flush()
        finally:
            upstream.close()

    def log_message(self, format: str, *args: object) -> None:
        pass  # a browser's every file request is not the operator's business


class ReadOnlyGateway(ThreadingHTTPServer):
    """The web view's one network-facing port (see the module docstring)."""

    daemon_threads = True

    def __init__(self, options: WebViewOptions, *, viewer_port: int, relay_port: int) -> None:
        super().__init__((options.bind, options.port), _GatewayHandler)
        self.viewer_port = viewer_port
        self.relay_port = relay_port
        self.slots = threading.BoundedSemaphore(MAX_BROWSERS)
        self.refused = 0

    @property
    def port(self) -> int:
        return int(self.server_address[1])


@contextlib.contextmanager
def serve_gateway(
    options: WebViewOptions, *, viewer_port: int, relay_port: int
) -> Iterator[ReadOnlyGateway]:
    """The gateway serving on a thread of its own until the block ends."""
    try:
        gateway = ReadOnlyGateway(options, viewer_port=viewer_port, relay_port=relay_port)
    except OSError as exc:
        raise WebViewError(
            f"cannot serve the web view on {options.bind}:{options.port}: {exc.strerror or exc}"
        ) from exc
    thread = threading.Thread(target=gateway.serve_forever, name="web-view", daemon=True)
    thread.start()
    try:
        yield gateway
    finally:
        gateway.shutdown()
        gateway.server_close()
        thread.join(timeout=5.0)
