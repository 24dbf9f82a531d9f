"""Live WebSocket streams by credential, so that revoking a token or a user closes them.

Accounts calls its revoke listeners after a logout (one token), a password change or a
deactivation (every token of the user). The registry maps each live stream to the digest of
the token it authenticated with and to its user id, and on revocation sets that stream's
event from whatever thread revoked, through the stream's event loop. The stream handler then
closes with code 4401 at once. A periodic re-check (STREAM_RECHECK_S) also ends streams whose
token expired or was revoked by another process on the same database (the CLI).
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from dataclasses import dataclass

from app.accounts import Accounts

STREAM_RECHECK_S = 5.0
"""Interval (s) at which a live stream re-resolves its token (expiry, other processes)."""


@dataclass(eq=False)
class _Live:
    digest: str
    user_id: int
    loop: asyncio.AbstractEventLoop
    revoked: asyncio.Event


class StreamRegistry:
    """The live streams of one dashboard process."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._live: set[_Live] = set()
        self._attached: set[int] = set()

    def attach(self, accounts: Accounts) -> None:
        """Listen to accounts' revocations (idempotent per Accounts object)."""
        with self._lock:
            if id(accounts) in self._attached:
                return
            self._attached.add(id(accounts))
        accounts.revoke_listeners.append(self.revoked)

    def add(self, digest: str, user_id: int) -> _Live:
        live = _Live(digest, user_id, asyncio.get_running_loop(), asyncio.Event())
        with self._lock:
            self._live.add(live)
        return live

    def remove(self, live: _Live) -> None:
        with self._lock:
            self._live.discard(live)

    def revoked(self, digest: str | None, user_id: int | None) -> None:
        """Revocation listener: flag every stream of this token or user (any thread)."""
        with self._lock:
            hit = [
                s for s in self._live
                if (digest is not None and s.digest == digest)
                or (user_id is not None and s.user_id == user_id)
            ]  # fmt: skip
        for s in hit:
            with contextlib.suppress(RuntimeError):  # its loop already closed
                s.loop.call_soon_threadsafe(s.revoked.set)

    def __len__(self) -> int:
        with self._lock:
            return len(self._live)
