"""Login throttling per (username, client address) and per client address.

In memory, per process (one clinic machine runs one dashboard process). Two keys are
counted for every login attempt: the (username, address) pair and the address alone.

- **Atomic:** begin() checks the limits and reserves the attempt in one critical section,
  so N concurrent wrong passwords are N reserved attempts: once failures plus attempts in
  flight reach the limit, further attempts are refused (429) before any password hash is
  computed.
- **Slow down, never lock out:** after `max_failures` failures within `window_s` for a
  key, that key may try again once per delay, and the delay doubles per further failure
  (base_delay_s, 2x, 4x ... up to max_delay_s). Nothing is locked for a fixed time, and an
  attacker guessing the admin's password from another address only slows down *their own*
  (username, address) pair and address: the admin logging in from their own machine is not
  delayed at all.
- **Spraying** many usernames from one address is limited by the per-address key, with a
  larger budget (`max_failures_per_address`).

A success clears the (username, address) key. Refusals are 429 problems with Retry-After.
Concurrent password-hash work is bounded elsewhere (the accounts service).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

from server.problems import ApiError


@dataclass
class _Key:
    failures: deque[float] = field(default_factory=deque)  # monotonic s of recent failures
    in_flight: int = 0
    next_allowed_s: float = 0.0  # monotonic s: the next attempt once over the limit


class Attempt:
    """One reserved login attempt; call failed() or succeeded() exactly once."""

    def __init__(self, throttle: LoginThrottle, keys: tuple[tuple[str, ...], ...]) -> None:
        self._throttle, self._keys, self._done = throttle, keys, False

    def failed(self) -> None:
        if not self._done:
            self._done = True
            self._throttle._finish(self._keys, failed=True)

    def succeeded(self) -> None:
        if not self._done:
            self._done = True
            self._throttle._finish(self._keys, failed=False)

    def cancel(self) -> None:
        """Neither outcome (the check itself failed): release the reservation only."""
        if not self._done:
            self._done = True
            self._throttle._finish(self._keys, failed=None)


class LoginThrottle:
    """Failure counts and delays per (username, address) and per address."""

    def __init__(
        self,
        max_failures: int = 5,
        window_s: float = 300.0,
        base_delay_s: float = 2.0,
        max_delay_s: float = 60.0,
        max_failures_per_address: int = 20,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_failures, self.window_s = max_failures, window_s
        self.base_delay_s, self.max_delay_s = base_delay_s, max_delay_s
        self.max_failures_per_address = max_failures_per_address
        self._clock = clock
        self._lock = threading.Lock()
        self._keys: dict[tuple[str, ...], _Key] = {}

    def _limit(self, key: tuple[str, ...]) -> int:
        return self.max_failures if len(key) == 2 else self.max_failures_per_address

    def _prune(self, k: _Key, now: float) -> None:
        while k.failures and k.failures[0] < now - self.window_s:
            k.failures.popleft()

    def _wait_s(self, key: tuple[str, ...], k: _Key, now: float) -> float:
        """0 when key may try now; else the seconds until it may."""
        limit = self._limit(key)
        if len(k.failures) + k.in_flight < limit:
            return 0.0
        if len(k.failures) < limit:  # under the limit once the attempts in flight end
            return self.base_delay_s
        if k.in_flight == 0 and now >= k.next_allowed_s:
            return 0.0  # one slowed-down attempt
        return max(k.next_allowed_s - now, self.base_delay_s if k.in_flight else 0.0)

    def begin(self, username: str, address: str) -> Attempt:
        """Reserve an attempt for username from address; a 429 problem when over a limit."""
        keys = ((username.lower(), address), (address,))
        now = self._clock()
        with self._lock:
            waits = []
            for key in keys:
                k = self._keys.setdefault(key, _Key())
                self._prune(k, now)
                waits.append(self._wait_s(key, k, now))
            wait = max(waits)
            if wait <= 0:
                for key in keys:
                    self._keys[key].in_flight += 1
                return Attempt(self, keys)
        who = f"{username!r}" if waits[0] >= waits[1] else "this address"
        raise ApiError(
            429,
            "too_many_attempts",
            f"too many failed logins for {who}: slowed down",
            field="username",
            fix=f"wait {math.ceil(wait)} s and try again",
            headers={"Retry-After": str(math.ceil(wait))},
        )

    def _finish(self, keys: tuple[tuple[str, ...], ...], failed: bool | None) -> None:
        now = self._clock()
        with self._lock:
            for key in keys:
                k = self._keys.setdefault(key, _Key())
                k.in_flight = max(0, k.in_flight - 1)
                if failed:
                    k.failures.append(now)
                    self._prune(k, now)
                    over = len(k.failures) - self._limit(key)
                    if over >= 0:
                        delay = min(self.max_delay_s, self.base_delay_s * 2.0**over)
                        k.next_allowed_s = now + delay
                elif failed is False and len(key) == 2:
                    k.failures.clear()
                    k.next_allowed_s = 0.0
                if not k.failures and k.in_flight == 0:
                    del self._keys[key]  # memory stays bounded by recent activity
