"""Security headers on every HTTP response of the dashboard (pages, API, static files).

Content-Security-Policy: scripts, styles, images and connections from this origin only
(WebSockets to the same host included), no plugins, no <base> rewriting, and the page may
not be framed by anyone (frame-ancestors 'none', with X-Frame-Options: DENY for older
browsers). The only frame the page itself may show is the 3D walker view (viser, on its own
127.0.0.1 port): its origin is added to frame-src while the view runs. Inline style
attributes are allowed (style-src-attr), inline scripts never, except the Swagger UI's one
bootstrap script on /docs, which is allowed by its SHA-256 hash. Referrer-Policy no-referrer
keeps URLs (the viewer's carries a token) out of Referer headers; X-Content-Type-Options
nosniff stops MIME sniffing.
"""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

FIXED = {
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cross-Origin-Opener-Policy": "same-origin",
}


def csp(frame_origin: str | None = None, script_hashes: tuple[str, ...] = ()) -> str:
    """The Content-Security-Policy value; frame_origin (scheme://host:port) may be framed."""
    scripts = " ".join(["'self'", *(f"'sha256-{h}'" for h in script_hashes)])
    frames = frame_origin or "'none'"
    return "; ".join(
        [
            "default-src 'self'",
            f"script-src {scripts}",
            "style-src 'self'",
            "style-src-attr 'unsafe-inline'",
            "img-src 'self' data: blob:",
            "font-src 'self' data:",
            "connect-src 'self'",
            f"frame-src {frames}",
            "frame-ancestors 'none'",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'self'",
        ]
    )


def inline_script_hashes(html: str) -> tuple[str, ...]:
    """Base64 SHA-256 of every inline <script> body of a page (for script-src)."""
    bodies = re.findall(r"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", html, flags=re.S)
    return tuple(
        base64.b64encode(hashlib.sha256(b.encode()).digest()).decode() for b in bodies if b
    )


class SecurityHeaders:
    """Add the headers above to every http response (a handler's own CSP is kept)."""

    def __init__(
        self,
        app: ASGIApp,
        frame_origin: Callable[[], str | None],
        page_hashes: Callable[[str], tuple[str, ...]] = lambda _: (),
    ) -> None:
        self.app, self.frame_origin, self.page_hashes = app, frame_origin, page_hashes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        policy = csp(self.frame_origin(), self.page_hashes(scope.get("path", "")))

        async def with_headers(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                headers = list(msg.get("headers", []))
                have = {k.lower() for k, _ in headers}
                extra = {**FIXED, "Content-Security-Policy": policy}
                for name, value in extra.items():
                    if name.lower().encode() not in have:
                        headers.append((name.lower().encode(), value.encode()))
                msg = {**msg, "headers": headers}
            await send(msg)

        await self.app(scope, receive, with_headers)
