"""Per-session publish/subscribe for live messages (WebSocket, rerun, tests).

publish() is thread-safe and is called from session worker threads and from request threads
(approve mode, notes, the emergency stop). Each message is serialised once (orjson) and the
same bytes are handed to every subscriber, in the order of their `seq`: stamping and delivery
happen under one lock, so a subscriber never gets seq n+1 before seq n (a viewer skips what it
sees out of order as a repeat, which would lose the message), and a late subscriber's replayed
history comes before anything new. Subscribers must therefore not block (the server's callback
only schedules the bytes onto its event loop); the lock is re-entrant, so a callback may
publish. A bounded
history per session lets a late viewer catch up. Memory stays bounded for the life of the
process: the session manager retires a session's channel when its worker ends (its history
is cut to the last `retired_history` messages), and at most `max_channels` channels are
kept (the least recently used one without subscribers is dropped first). Message shapes:
docs/dev/stream-messages.md.
"""

from __future__ import annotations

import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import orjson

Deliver = Callable[[bytes], None]


def _default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"cannot serialise {type(obj).__name__}")


def encode(message: dict[str, Any]) -> bytes:
    """Serialise one message (numpy arrays and scalars allowed)."""
    return orjson.dumps(message, default=_default, option=orjson.OPT_SERIALIZE_NUMPY)


@dataclass
class _Channel:
    history: deque[bytes]
    subscribers: dict[int, Deliver] = field(default_factory=dict)
    seq: int = 0
    stream_id: str = field(default_factory=lambda: secrets.token_hex(8))
    """Names this run of seq numbers: a new process (server restart) or a channel created
    again after it was retired starts seq at 1 under a new stream_id."""


class Subscription:
    """Handle returned by Bus.subscribe; call close() to stop receiving."""

    def __init__(self, bus: Bus, session_id: str, token: int) -> None:
        self._bus, self.session_id, self._token = bus, session_id, token

    def close(self) -> None:
        self._bus._unsubscribe(self.session_id, self._token)


class Bus:
    """Fan-out of serialised messages per session id, with replayable recent history."""

    def __init__(
        self, history: int = 600, max_channels: int = 64, retired_history: int = 32
    ) -> None:
        self._history = history
        self.max_channels = max_channels
        self.retired_history = retired_history
        self._lock = threading.RLock()  # held while delivering: seq order
        self._channels: dict[str, _Channel] = {}  # in order of last use (oldest first)
        self._next = 0

    def _channel(self, session_id: str) -> _Channel:
        ch = self._channels.pop(session_id, None)
        if ch is None:
            ch = _Channel(deque(maxlen=self._history))
        self._channels[session_id] = ch  # now the most recently used
        if len(self._channels) > self.max_channels:
            for sid in list(self._channels):
                if len(self._channels) <= self.max_channels:
                    break
                if sid != session_id and not self._channels[sid].subscribers:
                    del self._channels[sid]
        return ch

    def retire(self, session_id: str) -> None:
        """The session's worker ended: keep only the last retired_history messages of its
        history (its final status for a late viewer); a resumed session's new messages are
        kept in full again."""
        with self._lock:
            ch = self._channels.get(session_id)
            if ch is not None:
                ch.history = deque(
                    list(ch.history)[-self.retired_history :] if self.retired_history else [],
                    maxlen=self._history,
                )

    def channels(self) -> int:
        """Channels held now (for tests and the soak benchmark)."""
        with self._lock:
            return len(self._channels)

    def publish(self, session_id: str, message: dict[str, Any]) -> bytes:
        """Stamp seq, stream_id and wall time (t_wall_s, Unix s), serialise once, deliver to
        all in seq order (under the lock: another thread's next message waits until this one is
        handed to every subscriber)."""
        with self._lock:
            ch = self._channel(session_id)
            ch.seq += 1
            msg = {**message, "session_id": session_id, "seq": ch.seq,
                   "stream_id": ch.stream_id, "t_wall_s": time.time()}  # fmt: skip
            data = encode(msg)
            ch.history.append(data)
            for deliver in list(ch.subscribers.values()):
                deliver(data)
        return data

    def subscribe(self, session_id: str, deliver: Deliver, replay: bool = True) -> Subscription:
        """Register deliver(bytes); with replay, the recent history is delivered first,
        before any message published after it (both under the lock)."""
        with self._lock:
            ch = self._channel(session_id)
            self._next += 1
            token = self._next
            for data in list(ch.history) if replay else []:
                deliver(data)
            ch.subscribers[token] = deliver
        return Subscription(self, session_id, token)

    def _unsubscribe(self, session_id: str, token: int) -> None:
        with self._lock:
            ch = self._channels.get(session_id)
            if ch is not None:
                ch.subscribers.pop(token, None)

    def history(self, session_id: str) -> list[bytes]:
        with self._lock:
            ch = self._channels.get(session_id)
            return [] if ch is None else list(ch.history)
