"""The safety path's writes (the e-stop's event, state and audit row, the release's), kept in
memory and written in order by one thread when storage allows: never lost, never waited for.

An emergency stop answers from the plant's acknowledgment; storage trouble (a full disk, a
database locked by another process, a read-only file) only delays these rows. The journal
retries each write until it succeeds (a write that fails for any other reason is a bug: it is
logged and kept, like the others), and reports what waits (status(): pending writes, the age
in s of the oldest, the last error) for /api/health and the session's `safety.storage`.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

RETRY_S = 0.5
"""Pause (s) before a failed write is tried again."""
STALLED_S = 1.0
"""A write waiting longer than this (s) is storage trouble (health and session say so)."""


@dataclass
class _Write:
    what: str
    session_id: str
    fn: Callable[[], None]
    queued_at: float  # monotonic s


class Journal:
    """One writer thread over a FIFO of writes; submit() never blocks on storage."""

    def __init__(self, on_thread_end: Callable[[], None] | None = None) -> None:
        self._cond = threading.Condition()
        self._queue: deque[_Write] = deque()
        self._busy = False
        self._closing = False
        self.last_error: str | None = None
        self._on_thread_end = on_thread_end
        self._thread = threading.Thread(target=self._run, name="safety-journal", daemon=True)
        self._thread.start()

    def submit(self, what: str, session_id: str, fn: Callable[[], None]) -> None:
        """Queue a write (`fn` runs in the journal's thread, retried until it succeeds)."""
        with self._cond:
            self._queue.append(_Write(what, session_id, fn, time.monotonic()))
            self._cond.notify_all()

    def wait_written(self, timeout_s: float) -> bool:
        """Wait up to timeout_s for every queued write; True when all are written."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._queue and not self._busy, timeout_s)

    def status(self, session_id: str | None = None) -> dict[str, Any]:
        """pending writes (of one session, or all), oldest_s (age of the oldest, s),
        stalled (waiting longer than STALLED_S) and the last storage error."""
        now = time.monotonic()
        with self._cond:
            mine = [w for w in self._queue if session_id is None or w.session_id == session_id]
            oldest = max((now - w.queued_at for w in mine), default=0.0)
            return {
                "pending": len(mine),
                "oldest_s": round(oldest, 3),
                "stalled": oldest > STALLED_S,
                "last_error": self.last_error if mine else None,
            }

    def close(self, timeout_s: float) -> None:
        """Try to write what waits (up to timeout_s), then end the thread."""
        self.wait_written(timeout_s)
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._thread.join(timeout_s)
        left = self.status()["pending"]
        if left:
            log.error("%d safety-path writes could not be stored before shutdown", left)

    def _run(self) -> None:
        try:
            while True:
                with self._cond:
                    self._cond.wait_for(lambda: self._queue or self._closing)
                    if not self._queue:
                        return
                    head = self._queue[0]
                    self._busy = True
                try:
                    head.fn()
                except Exception as e:  # kept and retried: storage trouble passes
                    with self._cond:
                        self.last_error = f"{head.what}: {e}"
                        self._busy = False
                        closing = self._closing
                        self._cond.notify_all()
                    log.warning("session %s: %s not stored yet: %s", head.session_id,
                                head.what, e)  # fmt: skip
                    if closing:
                        return
                    with self._cond:
                        self._cond.wait(RETRY_S)
                    continue
                with self._cond:
                    self._queue.popleft()
                    self._busy = False
                    if not self._queue:
                        self.last_error = None
                    self._cond.notify_all()
        finally:
            if self._on_thread_end is not None:
                self._on_thread_end()
