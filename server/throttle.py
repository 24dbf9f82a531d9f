"""Login throttling: after repeated wrong passwords for one username, refuse for a while.

In memory, per process (one clinic machine runs one dashboard process). After `max_failures`
failures within `window_s`, logins for that username get 429 for `lockout_s` seconds, which
makes guessing a password over the API impractical while a mistyping clinician waits a minute.
"""

from __future__ import annotations

import threading
import time
from collections import deque

from server.problems import ApiError


class LoginThrottle:
    """Counts recent failures per username (case-insensitive)."""

    def __init__(self, max_failures: int = 5, window_s: float = 300.0, lockout_s: float = 60.0):
        self.max_failures, self.window_s, self.lockout_s = max_failures, window_s, lockout_s
        self._lock = threading.Lock()
        self._failures: dict[str, deque[float]] = {}
        self._locked_until: dict[str, float] = {}

    def check(self, username: str) -> None:
        """Raise a 429 problem while the username is locked out."""
        key = username.lower()
        with self._lock:
            until = self._locked_until.get(key, 0.0)
        wait = until - time.monotonic()
        if wait > 0:
            raise ApiError(
                429,
                "too_many_attempts",
                f"too many failed logins for {username!r}",
                field="username",
                fix=f"wait {int(wait) + 1} s and try again",
            )

    def failed(self, username: str) -> None:
        key, now = username.lower(), time.monotonic()
        with self._lock:
            q = self._failures.setdefault(key, deque())
            q.append(now)
            while q and q[0] < now - self.window_s:
                q.popleft()
            if len(q) >= self.max_failures:
                self._locked_until[key] = now + self.lockout_s
                q.clear()

    def succeeded(self, username: str) -> None:
        with self._lock:
            self._failures.pop(username.lower(), None)
