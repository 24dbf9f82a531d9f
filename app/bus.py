"""Per-session publish/subscribe for live messages (WebSocket, rerun, tests).

publish() is thread-safe and is called from session worker threads. Each message is
serialised once (orjson) and the same bytes are handed to every subscriber; subscribers must
not block (the server's callback only schedules the bytes onto its event loop). A bounded
history per session lets a late viewer catch up. Message shapes: docs/stream-messages.md.
"""

from __future__ import annotations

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


class Subscription:
    """Handle returned by Bus.subscribe; call close() to stop receiving."""

    def __init__(self, bus: Bus, session_id: str, token: int) -> None:
        self._bus, self.session_id, self._token = bus, session_id, token

    def close(self) -> None:
        self._bus._unsubscribe(self.session_id, self._token)


class Bus:
    """Fan-out of serialised messages per session id, with replayable recent history."""

    def __init__(self, history: int = 600) -> None:
        self._history = history
        self._lock = threading.Lock()
        self._channels: dict[str, _Channel] = {}
        self._next = 0

    def _channel(self, session_id: str) -> _Channel:
        ch = self._channels.get(session_id)
        if ch is None:
            ch = self._channels[session_id] = _Channel(deque(maxlen=self._history))
        return ch

    def publish(self, session_id: str, message: dict[str, Any]) -> bytes:
        """Stamp seq and wall time (t_wall_s, Unix s), serialise once, deliver to all."""
        with self._lock:
            ch = self._channel(session_id)
            ch.seq += 1
            msg = {**message, "session_id": session_id, "seq": ch.seq, "t_wall_s": time.time()}
            data = encode(msg)
            ch.history.append(data)
            subs = list(ch.subscribers.values())
        for deliver in subs:
            deliver(data)
        return data

    def subscribe(self, session_id: str, deliver: Deliver, replay: bool = True) -> Subscription:
        """Register deliver(bytes); with replay, the recent history is delivered first."""
        with self._lock:
            ch = self._channel(session_id)
            self._next += 1
            token = self._next
            backlog = list(ch.history) if replay else []
            ch.subscribers[token] = deliver
        for data in backlog:
            deliver(data)
        return Subscription(self, session_id, token)

    def _unsubscribe(self, session_id: str, token: int) -> None:
        with self._lock:
            ch = self._channels.get(session_id)
            if ch is not None:
                ch.subscribers.pop(token, None)

    def history(self, session_id: str) -> list[bytes]:
        with self._lock:
            return list(self._channel(session_id).history)
