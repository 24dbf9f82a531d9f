"""The bus hands every subscriber its messages in `seq` order, also when two threads publish at
once (the engine's worker and a request thread: approve mode, a note, the emergency stop) and
while a late subscriber's history is replayed. A viewer drops a message whose seq is not above
the last it saw (a repeat after a reconnect), so a message delivered out of order was lost:
the second tab then kept a stale approve checkbox or proposal.

Each test lets a deliver callback start a second publisher and give it up to JOIN_S (s) to get
its message through. Delivered under the bus's lock, the second message has to wait until the
first is handed to every subscriber, so the join runs out and the order holds; delivered after
the lock was released (the defect), it overtakes the first."""

from __future__ import annotations

import threading
from typing import Any

import orjson

from app.bus import Bus

JOIN_S = 0.5
"""How long (s) a deliver callback lets the other publisher try to overtake."""


def _seq(data: bytes) -> int:
    return int(orjson.loads(data)["seq"])


def test_two_publishing_threads_reach_every_subscriber_in_seq_order() -> None:
    bus = Bus()
    seen: list[int] = []
    other = threading.Thread(target=lambda: bus.publish("s", {"type": "note"}))

    def first(data: bytes) -> None:  # subscribed first: it holds up the delivery of seq 1
        if _seq(data) == 1:
            other.start()
            other.join(JOIN_S)

    def second(data: bytes) -> None:
        seen.append(_seq(data))

    bus.subscribe("s", first, replay=False)
    bus.subscribe("s", second, replay=False)
    bus.publish("s", {"type": "approval"})
    other.join()
    assert seen == [1, 2]


def test_a_late_subscriber_gets_the_history_before_anything_new() -> None:
    bus = Bus()
    for _ in range(3):
        bus.publish("s", {"type": "status"})
    seen: list[int] = []
    other = threading.Thread(target=lambda: bus.publish("s", {"type": "approval"}))

    def late(data: bytes) -> None:
        if _seq(data) == 1:
            other.start()
            other.join(JOIN_S)
        seen.append(_seq(data))

    bus.subscribe("s", late, replay=True)
    other.join()
    assert seen == [1, 2, 3, 4]


def test_a_deliver_callback_may_publish() -> None:
    bus = Bus()
    got: list[dict[str, Any]] = []

    def echo(data: bytes) -> None:
        msg = orjson.loads(data)
        got.append(msg)
        if msg["type"] == "ping":
            bus.publish("s", {"type": "pong"})

    bus.subscribe("s", echo, replay=False)
    ping = threading.Thread(target=lambda: bus.publish("s", {"type": "ping"}), daemon=True)
    ping.start()
    ping.join(10.0)
    assert not ping.is_alive(), "publishing from a deliver callback deadlocked"
    assert [m["type"] for m in got] == ["ping", "pong"]


def test_a_new_run_of_seq_numbers_has_a_new_stream_id() -> None:
    """A viewer keeps its last seq per stream_id: within one channel the id stays, while a new
    process (a new Bus) or a channel created again after its eviction starts seq at 1 under a
    new id, so the viewer does not drop those messages as repeats."""
    got: list[dict[str, Any]] = []
    bus = Bus(max_channels=2)
    sub = bus.subscribe("s1", lambda d: got.append(orjson.loads(d)), replay=False)
    for i in range(3):
        bus.publish("s1", {"type": "status", "i": i})
    assert [m["seq"] for m in got] == [1, 2, 3] and len({m["stream_id"] for m in got}) == 1
    first = got[0]["stream_id"]
    restarted = orjson.loads(Bus().publish("s1", {"type": "status"}))
    assert restarted["seq"] == 1 and restarted["stream_id"] != first
    sub.close()  # a channel nobody watches can be evicted
    bus.publish("s2", {"type": "status"})
    bus.publish("s3", {"type": "status"})  # s1, the least recently used, is evicted
    again = orjson.loads(bus.publish("s1", {"type": "status"}))
    assert again["seq"] == 1 and again["stream_id"] != first
