"""The dashboard's guard: optuna-dashboard has write endpoints (delete a study, edit notes) and no
authentication, and a page on any web site can reach 127.0.0.1 through DNS rebinding. So only
GET and HEAD pass, and only with a Host header naming this machine's loopback address."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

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


def _refuse(start_response: Callable[..., Any], status: str, reason: str) -> list[bytes]:
    body = f"{reason}\n".encode()
    start_response(status, [("Content-Type", "text/plain; charset=utf-8"),
                            ("Content-Length", str(len(body))), ("Allow", ", ".join(READ_METHODS))])
    return [body]
