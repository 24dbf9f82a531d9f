"""Memory: an ended session's worker (thread, plant, engine) and its bus history are
released, and the bus keeps a bounded number of channels (the soak figures are measured by
benchmarks/bench_soak.py, not asserted here)."""

from __future__ import annotations

import gc
import weakref
from typing import Any

from app.bus import Bus
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from tests.fakes import START, FakePlant
from tests.waiting import wait_for


def test_ended_sessions_release_their_worker_plant_and_history(store: Store) -> None:
    plants: list[weakref.ref[FakePlant]] = []

    def factory(spec: Any, patient: Any, mode: str, seed: int, sid: str) -> FakePlant:
        p = FakePlant(seed=seed)
        plants.append(weakref.ref(p))
        return p

    bus = Bus(history=600, max_channels=8, retired_history=4)
    mgr = SessionManager(store, bus, Settings(), plant_factory=factory)
    pid = store.create_patient({"name": "P"})["id"]
    spec = {"patient_id": pid, "initial_params": START.to_mapping(), "max_updates": 3}
    sids = []
    for seed in range(20):
        sid = mgr.create({**spec, "seed": seed}, "t")["id"]
        mgr.start(sid, "t")
        mgr.wait(sid, 60)
        sids.append(sid)
    wait_for(lambda: mgr.live_workers() == 0, 10, what="every worker thread ended")
    gc.collect()
    assert [r() for r in plants] == [None] * 20  # every plant was freed
    assert bus.channels() <= 8
    assert 0 < len(bus.history(sids[-1])) <= 4  # the last status is kept for a late viewer
    assert mgr.get(sids[-1])["state"] == "failed" and not mgr.get(sids[-1])["live"]


def test_a_retired_channel_still_serves_its_subscribers_and_a_resumed_session() -> None:
    bus = Bus(history=10, max_channels=2, retired_history=1)
    got: list[bytes] = []
    sub = bus.subscribe("a", got.append)
    for i in range(5):
        bus.publish("a", {"type": "status", "i": i})
    bus.retire("a")
    assert len(bus.history("a")) == 1
    for name in ("b", "c", "d"):
        bus.publish(name, {"type": "status"})
    assert bus.history("a")  # subscribed: never evicted
    bus.publish("a", {"type": "status", "i": 5})
    assert len(got) == 6 and len(bus.history("a")) == 2
    sub.close()
    bus.publish("e", {"type": "status"})
    bus.publish("f", {"type": "status"})
    assert bus.history("a") == [] and bus.channels() == 2
