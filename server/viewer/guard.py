"""Auth and Origin check for the viser 3D view, which serves on its own 127.0.0.1 port.

viser has no access control: any process on the machine, and any web page the clinician
opens (a cross-origin WebSocket), could watch the walker. ViewerGuard answers every HTTP
request and WebSocket upgrade on that port before viser does:

- the page is served only under ``/t/<token>/``, where the token is a random per-session
  secret the dashboard hands (to a logged-in user, GET /api/sessions/{id}/viewer) to the
  iframe; viser's client then opens its WebSocket at ``/t/<token>`` (it derives the URL from
  the page's path);
- an upgrade needs a live token *and* an Origin equal to the view's own origin (the iframe's
  page), so a foreign page is refused (403) even with a stolen token;
- anything else is 404 (the bare ``/`` too), with the security headers of the dashboard.

Tokens expire after ttl_s and all end with the viewer. The guard is installed by wrapping
the process_request hook that viser passes to websockets' ``serve`` while the ViserServer is
being built (install_guard), since viser offers no hook of its own.
"""

from __future__ import annotations

import contextlib
import dataclasses
import http
import secrets
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import websockets.asyncio.server as ws_server
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

TOKEN_TTL_S = 12 * 3600.0
"""Lifetime of a viewer token in s (the dashboard's login lifetime)."""
_HEADERS = {
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Content-Security-Policy": "frame-ancestors http://127.0.0.1:* http://localhost:*",
}
ProcessRequest = Callable[[Any, Request], Response | None]


class ViewerGuard:
    """Per-session tokens and the request check of the 3D view's port."""

    def __init__(self, ttl_s: float = TOKEN_TTL_S) -> None:
        self.ttl_s = ttl_s
        self.origin = ""  # set once the port is known
        self._lock = threading.Lock()
        self._tokens: dict[str, tuple[str, float]] = {}  # token -> (session id, expiry s)
        self.refused = 0  # requests refused so far (tests, logs)

    def issue(self, session_id: str) -> str:
        """A fresh token for session_id (monotonic expiry after ttl_s)."""
        token = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            self._tokens = {t: v for t, v in self._tokens.items() if v[1] > now}
            self._tokens[token] = (session_id, now + self.ttl_s)
        return token

    def revoke_all(self) -> None:
        with self._lock:
            self._tokens.clear()

    def valid(self, token: str) -> bool:
        with self._lock:
            got = self._tokens.get(token)
        return got is not None and got[1] > time.monotonic()

    def _refuse(self, status: http.HTTPStatus, why: str) -> Response:
        self.refused += 1
        headers = Headers({**_HEADERS, "Content-Type": "text/plain; charset=utf-8"})
        return Response(status, status.phrase, headers, why.encode())

    def check(self, inner: ProcessRequest) -> ProcessRequest:
        """Wrap viser's process_request (static page server) with the token and Origin check."""

        def guarded(connection: Any, request: Request) -> Response | None:
            path = request.path.partition("?")[0]
            parts = [p for p in path.split("/") if p]
            if len(parts) < 2 or parts[0] != "t" or not self.valid(parts[1]):
                return self._refuse(http.HTTPStatus.NOT_FOUND, "open the view from the dashboard")
            if request.headers.get("Upgrade", "").lower() == "websocket":
                if request.headers.get("Origin") != self.origin:
                    return self._refuse(http.HTTPStatus.FORBIDDEN, "foreign origin")
                return None  # viser's WebSocket handler takes it from here
            rest = "/" + "/".join(parts[2:])
            resp = inner(connection, dataclasses.replace(request, path=rest))
            if resp is not None:
                for k, v in _HEADERS.items():
                    resp.headers[k] = v
            return resp

        return guarded


_install_lock = threading.Lock()


@contextlib.contextmanager
def install_guard(guard: ViewerGuard) -> Iterator[None]:
    """While the block runs, a websockets ``serve`` called by viser gets guard.check around
    its process_request; every other caller of ``serve`` is passed through unchanged."""
    original = ws_server.serve

    def serve(*args: Any, **kwargs: Any) -> Any:
        inner = kwargs.get("process_request")
        if inner is not None and getattr(inner, "__module__", "").startswith("viser."):
            kwargs["process_request"] = guard.check(inner)
        return original(*args, **kwargs)

    with _install_lock:
        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield
        finally:
            ws_server.serve = original  # type: ignore[misc]
