"""In-order, exactly-once delivery of the gait cycles a device streams.

Cycles arrive by device index, possibly with gaps (a dropped or corrupt frame) and
duplicates (a resend overlapping what arrived). CycleInbox keeps them by index, tells the
link which range to re-request, hands them out in index order, and gives up on a gap only
when it stayed open for GAP_GIVE_UP_S (the device no longer holds it), counting it lost.
Not thread-safe by itself: the owning Link calls it under its lock.
"""

from __future__ import annotations

import logging
from collections import Counter, deque
from typing import Any, Final

log = logging.getLogger(__name__)

GAP_GIVE_UP_S: Final[float] = 3.0
"""A missing cycle not delivered (even after resend requests) within this time (s) is lost."""

MAX_BACKLOG: Final[int] = 256
"""Unconsumed cycles kept at most (about 4 min of walking); older ones are dropped, counted
in cycles_dropped_backlog, so a long clinician pause cannot grow memory without bound."""

Cycle = dict[str, Any]


class CycleInbox:
    """Received cycles keyed by device index; `frontier` is the next one to hand out."""

    def __init__(self, stats: Counter[str]) -> None:
        self._stats = stats
        self._cycles: dict[int, Cycle] = {}
        self._kept: deque[Cycle] = deque()
        self.frontier = 0  # next device cycle index to hand out
        self.next_rx = 0  # lowest device cycle index not yet received
        self._gap_since: float | None = None
        self._gap_at = -1  # next_rx when the current gap was first seen

    def reset(self, next_cycle: int) -> None:
        """A new device boot: forget old indices and start at next_cycle."""
        self._cycles.clear()
        self.frontier = self.next_rx = next_cycle
        self._gap_since = None

    def reconnected(self) -> None:
        """The device replays from next_rx first: restart the gap timer."""
        self._gap_since = None

    def add(self, msg: Cycle, now: float) -> tuple[bool, int]:
        """Store one cycle; returns (re-request needed, end of the first gap)."""
        i = msg["index"]
        if i < self.next_rx or i in self._cycles:
            self._stats["duplicate_cycles"] += 1
            return self._gap(now)
        self._cycles[i] = msg
        while self.next_rx in self._cycles:
            self.next_rx += 1
        if len(self._cycles) > MAX_BACKLOG:
            self._drop_oldest(len(self._cycles) - MAX_BACKLOG)
        return self._gap(now)

    def _drop_oldest(self, k: int) -> None:
        for old in sorted(self._cycles)[:k]:
            del self._cycles[old]
            self.frontier = max(self.frontier, old + 1)
            self._stats["cycles_dropped_backlog"] += 1
        if self.next_rx < self.frontier:  # a gap fell off the old end: nothing to wait for
            self.next_rx = self.frontier
            while self.next_rx in self._cycles:
                self.next_rx += 1

    def tail_missing(self, device_next: int) -> bool:
        """The device reports cycles up to device_next and no later one has arrived."""
        return device_next > self.next_rx and not any(k > self.next_rx for k in self._cycles)

    def ready(self) -> bool:
        self._skip_lost()
        return bool(self._kept) or self.frontier in self._cycles

    def take(self, seq: int | None, k: int) -> list[Cycle]:
        """Up to k next cycles walked under `seq` (any when None); others are discarded."""
        out: list[Cycle] = []
        while self._kept and len(out) < k:
            c = self._kept.popleft()
            if seq is None or c["param_seq"] == seq:
                out.append(c)
        while len(out) < k:
            self._skip_lost()
            if self.frontier not in self._cycles:
                break
            c = self._cycles.pop(self.frontier)
            self.frontier += 1
            if seq is None or c["param_seq"] == seq:
                out.append(c)
            else:
                self._stats["cycles_other_params"] += 1
        return out

    def put_back(self, cycles: list[Cycle]) -> None:
        """Return cycles of an interrupted walk; they are handed out first next time."""
        self._kept.extendleft(reversed(cycles))

    def _skip_lost(self) -> None:
        while self.frontier < self.next_rx and self.frontier not in self._cycles:
            self.frontier += 1  # a gap given up as lost

    def _gap(self, now: float) -> tuple[bool, int]:
        above = [k for k in self._cycles if k > self.next_rx]
        if not above:
            self._gap_since = None
            return False, 0
        end = min(above)
        if self._gap_since is None or self._gap_at != self.next_rx:
            self._gap_since, self._gap_at = now, self.next_rx
        elif now - self._gap_since > GAP_GIVE_UP_S:
            self._stats["cycles_lost"] += end - self.next_rx
            log.warning("cycles %d..%d never arrived; skipped", self.next_rx, end - 1)
            self.next_rx = end
            while self.next_rx in self._cycles:
                self.next_rx += 1
            self._gap_since = None
            return self._gap(now)
        return True, end
