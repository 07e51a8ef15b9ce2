"""The dashboard's guard and server: optuna-dashboard has write endpoints (delete a study, edit
notes) and no authentication, and a page on any web site can reach 127.0.0.1 through DNS
rebinding. So only GET and HEAD pass, and only with a Host header naming this machine's loopback
address. Each connection has a thread of its own, so one slow or half-sent request holds up no
other client."""

from __future__ import annotations

import socketserver
from collections.abc import Callable, Iterable
from typing import Any
from wsgiref.simple_server import WSGIRequestHandler, WSGIServer, make_server

WSGIApp = Callable[[dict[str, Any], Callable[..., Any]], Iterable[bytes]]
READ_METHODS = ("GET", "HEAD")


def allowed_hosts(port: int) -> set[str]:
    return {f"{host}:{port}" for host in ("127.0.0.1", "localhost", "[::1]")}


def read_only(app: WSGIApp, port: int) -> WSGIApp:
    """`app` behind the method and Host checks (405 and 403 otherwise)."""
    hosts = allowed_hosts(port)

    def guarded(environ: dict[str, Any], start_response: Callable[..., Any]) -> Iterable[bytes]:
        host = environ.get("HTTP_HOST", "").lower()
        if host not in hosts:
            return _refuse(start_response, "403 Forbidden", f"Host {host!r} is not served here")
        if environ.get("REQUEST_METHOD") not in READ_METHODS:
            return _refuse(start_response, "405 Method Not Allowed",
                           "gw-tune serves the dashboard read-only")
        return app(environ, start_response)

    return guarded


def with_accept_encoding(app: WSGIApp) -> WSGIApp:
    """`app` given an `Accept-Encoding` when the client sent none: optuna-dashboard 0.21 reads
    `request.headers["Accept-Encoding"]` for /static/* and /favicon.ico, a KeyError (500)
    without one; none means any encoding, identity included."""

    def defaulted(environ: dict[str, Any], start_response: Callable[..., Any]) -> Iterable[bytes]:
        environ.setdefault("HTTP_ACCEPT_ENCODING", "identity")
        return app(environ, start_response)

    return defaulted


def _refuse(start_response: Callable[..., Any], status: str, reason: str) -> list[bytes]:
    body = f"{reason}\n".encode()
    start_response(status, [("Content-Type", "text/plain; charset=utf-8"),
                            ("Content-Length", str(len(body))), ("Allow", ", ".join(READ_METHODS))])
    return [body]


class _ThreadingServer(socketserver.ThreadingMixIn, WSGIServer):
    daemon_threads = True  # a client that never finishes its request does not hold up the exit
    request_queue_size = 128  # connections waiting to be accepted (socketserver's 5 dropped some)


class _Quiet(WSGIRequestHandler):
    timeout = 60  # seconds a connection may stay silent before it is closed (its thread ends)

    def log_message(self, *_args: Any) -> None:  # no access log on stderr
        pass


def serve(app: WSGIApp, port: int) -> WSGIServer:
    """A threaded WSGI server for `app` behind `read_only`, on 127.0.0.1:`port` (OSError: the
    port is taken, say)."""
    return make_server("127.0.0.1", port, read_only(with_accept_encoding(app), port),
                       server_class=_ThreadingServer, handler_class=_Quiet)
