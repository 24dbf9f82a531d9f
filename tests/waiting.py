"""wait_for: how a test waits for what another thread or process does (never a bare sleep).

A test that synchronises by sleeping passes or fails with the machine's load; one that polls
without a deadline hangs. wait_for polls a condition until it holds or a deadline passes, and
then fails with a message naming what was awaited and the condition's last value.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(
    condition: Callable[[], T | None],
    timeout_s: float,
    *,
    interval_s: float = 0.01,
    what: str = "the condition",
) -> T:
    """Poll condition() every interval_s (s) until it returns a truthy value, and return it.

    Raises AssertionError naming `what` when it is still falsy after timeout_s (s); the
    condition is evaluated once more at the deadline, so a slow machine gets the full time.
    Exceptions raised by the condition propagate at once.

    >>> wait_for(lambda: 42, 1.0, what="the answer")
    42
    """
    if timeout_s <= 0 or interval_s <= 0:
        raise ValueError(f"timeout_s={timeout_s} and interval_s={interval_s} must be > 0")
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            shown = repr(value)
            shown = shown if len(shown) <= 200 else shown[:200] + "..."
            raise AssertionError(
                f"timed out after {timeout_s} s waiting for {what} (last: {shown})"
            )
        time.sleep(min(interval_s, max(0.0, deadline - time.monotonic())))
