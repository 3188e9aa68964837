"""What both consoles share: the address and the token, the server in a thread, the page's
files, and the checks every request passes.

Security model (``docs/console.md``):

- The server binds to ``127.0.0.1`` unless told otherwise; a non-local address needs a token
  (:func:`check_bind`), since anyone on the network could then reach it.
- On a local address, every request's ``Host`` header must name the address the server was
  started on or ``localhost`` (a DNS-rebinding page cannot talk to it); every WebSocket's
  ``Origin`` must be the page's own, the host it asked for (another site's page cannot read the
  feed).
- GET requests never change anything.  Controls are POSTs that carry the token in the
  :data:`TOKEN_HEADER` header, compared in constant time; a custom header also makes a
  cross-site form or fetch impossible without a CORS preflight, which the server never grants.
- Pages are served with a Content-Security-Policy that allows only the server's own scripts,
  styles and connections; the pages put every text from a manifest, a protocol or a note into
  the document with ``textContent``, never as markup.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import socket
import threading
import time
from importlib import resources
from pathlib import Path

from motorlab.errors import UsageError

#: The environment variable the console's token is read from (or ``--monitor-token-file``).
TOKEN_ENV = "MOTORLAB_CONSOLE_TOKEN"
#: The request header that carries the token of a control.
TOKEN_HEADER = "x-motorlab-token"
#: How long the server may take to start listening, s.
START_TIMEOUT_S = 10.0
#: The page's files (``motorlab/console/static``), by name -> content type.
STATIC_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".css": "text/css; charset=utf-8"}  # fmt: skip


def parse_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host is ``127.0.0.1`` when not given.

    Raises
    ------
    UsageError
        No port, a port outside 0-65535 (0: any free port), or an empty host.
    """
    host, _, port = str(text).rpartition(":")
    host = host.strip("[]") if host else "127.0.0.1"
    try:
        value = int(port)
    except ValueError:
        raise UsageError(
            f"address {text!r}: expected [HOST:]PORT, e.g. 8765 or 0.0.0.0:8765"
        ) from None
    if not 0 <= value < 65536 or not host:
        raise UsageError(f"address {text!r}: expected a port from 0 to 65535 and a host")
    return host, value


def is_local(host: str) -> bool:
    """Whether ``host`` is a loopback address (or ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(host: str, token: str | None, *, flag: str) -> None:
    """Refuse a non-local address without a token (one line, naming ``flag``)."""
    if not is_local(host) and token is None:
        raise UsageError(
            f"{flag} {host}: a console reachable from other machines needs a token; set "
            f"${TOKEN_ENV} or pass --monitor-token-file PATH (mode 600), or bind 127.0.0.1"
        )


def resolve_console_token(token_file: Path | None, environ=None) -> str | None:
    """The console token as canonical text (``0x`` and 16 hex digits), or None for none.

    From ``token_file`` (mode 600, created with a fresh token if missing) or
    :data:`TOKEN_ENV`; the same rules as the udp bridge's token, never a command line.
    """
    from motorlab.devices.udp_token import create_token_file, parse_token, read_token_file

    if token_file is not None:
        exists = os.path.lexists(token_file)
        value = read_token_file(token_file) if exists else create_token_file(token_file)
        return canonical(value)
    text = (os.environ if environ is None else environ).get(TOKEN_ENV)
    if text is None:
        return None
    return canonical(parse_token(text, where=f"${TOKEN_ENV}"))


def canonical(value: int) -> str:
    return f"0x{value:016x}"


def token_matches(given: str | None, token: str | None) -> bool:
    """Whether a request's header ``given`` is the session's token (constant-time compare).

    Without a token set, nothing matches: the console is read-only.
    """
    if token is None or not given or len(given) > 64:
        return False
    try:
        value = int(given.strip(), 0)
    except ValueError:
        value = -1
    text = canonical(value) if 0 < value < 2**64 else "-" * len(token)
    return hmac.compare_digest(text.encode("ascii"), token.encode("ascii"))


def static_text(name: str) -> str:
    """One of the page's files (``motorlab/console/static/NAME``)."""
    return resources.files("motorlab.console").joinpath("static", name).read_text("utf-8")


def allowed_hosts(host: str, port: int) -> set[str] | None:
    """The ``Host`` header values a request may carry; None: any (a non-local address, which
    the network reaches by names and addresses of its own, and which needs the token)."""
    if not is_local(host):
        return None
    names = {host, "localhost", "127.0.0.1", "[::1]"}
    if ":" in host and not host.startswith("["):
        names.add(f"[{host}]")
    return {f"{name}:{port}" for name in names}


def security_middleware(app, hosts: set[str] | None):
    """An ASGI wrapper: the Host check on every request (``hosts``; None: any), the Origin
    check on every WebSocket (the page's own origin: the request's host), and the page's
    security headers on every response."""

    async def guarded(scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        ok = bool(host) and (hosts is None or host in hosts) and '"' not in host
        if scope["type"] == "websocket":
            origin = headers.get("origin")
            ok = ok and (origin is None or origin == f"http://{host}")
            if not ok:
                await receive()  # the connect message
                return await send({"type": "websocket.close", "code": 1008})
            return await app(scope, receive, send)
        if not ok:
            body = b"refused: unknown Host\n"
            await send({"type": "http.response.start", "status": 403,
                        "headers": [(b"content-type", b"text/plain"),
                                    (b"content-length", str(len(body)).encode())]})  # fmt: skip
            return await send({"type": "http.response.body", "body": body})
        csp = (f"default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self'; "
               f"connect-src 'self' ws://{host}; base-uri 'none'; form-action 'none'; "
               "frame-ancestors 'none'")  # fmt: skip

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                extra = [(b"content-security-policy", csp.encode("latin-1")),
                         (b"x-content-type-options", b"nosniff"),
                         (b"referrer-policy", b"no-referrer"),
                         (b"cache-control", b"no-store")]  # fmt: skip
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        return await app(scope, receive, send_with_headers)

    return guarded


class ServerThread:
    """A uvicorn server for ``app`` on ``host:port``, in a daemon thread of this process.

    The socket is bound here, so that a busy port or a bad address is one line before the
    session starts; port 0 takes any free port (:attr:`port` says which).
    """

    def __init__(self, app, host: str, port: int, *, flag: str = "--monitor") -> None:
        import uvicorn

        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except (OSError, OverflowError) as exc:
            sock.close()
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise UsageError(f"{flag} {host}:{port}: cannot listen ({why})") from None
        sock.listen(128)
        self.host = host
        self.port = sock.getsockname()[1]
        self._sock = sock
        self.app = security_middleware(app, allowed_hosts(host, self.port))
        # A client that never reads must not hold the session's end: connections get 1 s.
        config = uvicorn.Config(self.app, log_level="warning", access_log=False, lifespan="off",
                                ws_max_size=65536, ws_ping_interval=None,
                                timeout_graceful_shutdown=1)  # fmt: skip
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]},
                                       name="motorlab-console", daemon=True)  # fmt: skip

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> ServerThread:
        self.thread.start()
        deadline = time.monotonic() + START_TIMEOUT_S
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise UsageError(f"console {self.url}: the server did not start")
            time.sleep(0.01)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        if self.thread.is_alive():
            self.thread.join(timeout=5.0)
        self._sock.close()

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
