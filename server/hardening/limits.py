"""ASGI middleware refusing request bodies above a size limit with a 413 problem.

The Content-Length header is checked first; a body sent without one (chunked) is counted while
it is read, and the request is refused as soon as it passes the limit, before a handler sees it.
"""

from __future__ import annotations

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.problems import problem


class _TooLarge(HTTPException):
    """Raised while reading a body past the limit; an HTTPException so that FastAPI's body
    parsing re-raises it and the problem handler answers 413."""

    def __init__(self, max_bytes: int) -> None:
        super().__init__(413, f"request body larger than {max_bytes} bytes")


class BodyLimit:
    """Refuse HTTP request bodies larger than max_bytes (413, problem shape)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app, self.max_bytes = app, max_bytes

    def _refuse(self) -> ASGIApp:
        return problem(
            413,
            "too_large",
            f"request body larger than {self.max_bytes} bytes",
            field="body",
            fix=f"send at most {self.max_bytes} bytes (import large files in parts)",
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    too_big = int(value) > self.max_bytes
                except ValueError:
                    too_big = False
                if too_big:
                    await self._refuse()(scope, receive, send)
                    return
        seen = 0
        started = False

        async def counting_receive() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    raise _TooLarge(self.max_bytes)
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            if msg["type"] == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except _TooLarge:
            if not started:
                await self._refuse()(scope, receive, send)
