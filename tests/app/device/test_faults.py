"""Fault injection: a whole tuning session through the proxy and the emulator while frames
are dropped, delayed, duplicated and corrupted, the link goes silent, and the emulator is
killed and restarted. Tuning pauses, no out-of-bounds command reaches the wire, no sample is
lost, and the session resumes by itself."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import orjson
import pytest

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.device.plant import DeviceLinkPlant
from app.device.proxy import FaultProxy
from app.errors import ConflictError
from app.session.manager import SessionManager
from app.session.plants import make_plant
from app.settings import Settings
from app.storage.store import Store
from plant.protocol import Plant
from plant.types import ImpedanceParams, PhaseParams
from tests.app.device.conftest import CYCLE_DELAY_S, KEY
from tests.app.session.test_words_equal_state import matches
from tests.fakes import BOUNDS, START, FakePlant
from tests.paramwords import parse_values
from tests.waiting import wait_for

NOISE = {"drop_p": 0.06, "duplicate_p": 0.06, "corrupt_p": 0.06, "delay_p": 0.06, "delay_s": 0.03}
UPDATES = 20


def test_session_survives_link_faults(tmp_path: Path) -> None:
    fakes = [FakePlant(seed=1, delay_s=CYCLE_DELAY_S)]
    emus = [DeviceEmulator(fakes[0], KEY).start()]
    port = emus[0].port
    proxy = FaultProxy(emus[0].address, seed=11).start()
    proxy.set(**NOISE)
    plants: list[DeviceLinkPlant] = []

    def factory(spec: Any, patient: Any, mode: str, seed: int, sid: str) -> Plant:
        p = make_plant(spec, patient, mode, seed, sid)
        assert isinstance(p, DeviceLinkPlant)
        plants.append(p)
        return p

    store, bus = Store(tmp_path / "k.db"), Bus(history=20000)
    mgr = SessionManager(store, bus, Settings(link_poll_s=0.05), plant_factory=factory)
    statuses: list[dict[str, Any]] = []
    try:
        patient = store.create_patient({"name": "Device Patient", "side": "right"})
        spec = {
            "patient_id": patient["id"], "initial_params": START.to_mapping(), "seed": 4,
            "max_updates": UPDATES,
            "plant": {"kind": "device", "address": proxy.address, "pairing_key": KEY},
        }  # fmt: skip
        sid = mgr.create(spec, "tester")["id"]
        bus.subscribe(sid, lambda b: statuses.append(orjson.loads(b)))
        mgr.start(sid, "tester")
        k = lambda: store.get_session(sid)["update_index"]  # noqa: E731
        paused = lambda: store.get_session(sid)["state"] == "paused"  # noqa: E731

        # 1. heartbeat loss: the proxy swallows everything while the device walks on
        wait_for(lambda: k() >= 5, 60, interval_s=0.02, what="update 5")
        proxy.set(blackhole=True)
        wait_for(paused, 10, interval_s=0.02, what="pause on heartbeat loss")
        assert store.get_session(sid)["reason"] == "link lost"
        paused_at, n_events = k(), len(store.list_events(sid))
        walked = emus[0].walker.snapshot()["next_cycle"]
        wait_for(
            lambda: emus[0].walker.snapshot()["next_cycle"] >= walked + 8,
            30,
            what="the device walking 8 cycles into the outage (replayed after it)",
        )
        healed_at = time.time()  # Unix s, like the event rows
        proxy.set(**NOISE)

        # 2. the emulator is killed mid-session and restarted on the same port
        wait_for(lambda: k() >= paused_at + 5, 60, interval_s=0.02, what="progress after relink")
        # the engine held until the link was really back, and tuning did not advance while it
        # was lost: restored at the same update, the next update committed only after that
        restored = [e for e in store.list_events(sid)[n_events:] if e["kind"] == "link_restored"]
        assert restored[0]["update_index"] == paused_at
        assert restored[0]["created_at"] >= healed_at
        assert store.list_updates(sid)[paused_at]["created_at"] >= restored[0]["created_at"]
        with pytest.raises(ConflictError, match="outside"):  # an override out of bounds
            mgr.override(sid, START.replace_phase("SWF", PhaseParams(0.9, 50.0, 0.01)), "doc")
        emus[0].close()
        wait_for(paused, 10, interval_s=0.02, what="pause on emulator death")
        wait_for(
            lambda: proxy.log.counts["upstream_unreachable"] >= 1,
            10,
            what="the client reconnecting to the dead device, in vain",
        )
        fakes.append(FakePlant(seed=2, delay_s=CYCLE_DELAY_S))
        emus.append(DeviceEmulator(fakes[1], KEY, port=port).start())

        s = mgr.wait(sid, 120)
    finally:
        mgr.shutdown()
        proxy.close()
        for e in emus:
            e.close()
        store.close()

    assert s["state"] in ("failed", "succeeded") and s["update_index"] >= UPDATES - 1
    n = s["update_index"]
    kinds = [e["kind"] for e in store_events(tmp_path, sid)]
    assert kinds.count("link_lost") >= 2 and kinds.count("link_restored") >= 2
    assert any(m.get("state") == "paused" and m.get("reason") == "link lost" for m in statuses)
    # no sample lost: every update stored, contiguous, each from a full walk of 4 cycles
    st = Store(tmp_path / "k.db")
    ups = [u["update_index"] for u in st.list_updates(sid)]
    assert ups == list(range(1, n + 1))
    assert len(st.list_cycles(sid)) == 4 * n
    st.close()
    # no out-of-bounds command on the wire, at either emulator, or at either knee
    assert proxy.log.param_sets, "the proxy saw the parameter sets"
    for msg in proxy.log.param_sets:
        assert BOUNDS.violations(ImpedanceParams.from_mapping(msg["params"])) == []
    for e in emus:
        assert not [r for r in e.log.refused if r[1] == "OUT_OF_BOUNDS"]
    for f in fakes:
        assert f.applied and all(BOUNDS.violations(p) == [] for p in f.applied)
    # each "parameters re-applied" names the set the knees then took (words equal state)
    taken = [p for f in fakes for p in f.applied]
    for e in store_events(tmp_path, sid):
        if e["kind"] == "link_restored":
            named = parse_values(e["message"])
            assert set(named) == {"STF", "STE", "SWF", "SWE"}, e["message"]
            assert any(matches(named, p) for p in taken), e["message"]
    # the faults really happened and were rejected by the receivers
    c = proxy.log.counts
    for kind in ("dropped", "duplicated", "corrupted", "delayed"):
        assert c[f"d2c_{kind}"] > 0 and c[f"c2d_{kind}"] > 0, kind
    stats = plants[0].stats()
    assert stats["rejected_BAD_TAG"] > 0 and stats["rejected_DUPLICATE"] > 0
    assert stats["device_reboots"] == 1 and stats["link_losses"] >= 2
    assert stats.get("cycles_lost", 0) == 0, "every cycle walked on one boot was delivered"
    rejected = {code for e in emus for code, _ in e.log.rejected}
    assert {"BAD_TAG", "DUPLICATE"} <= rejected
    report = {"proxy": dict(c), "client": stats, "updates": n, "events": kinds.count("link_lost")}
    print("FAULT-INJECTION", orjson.dumps(report).decode())


def store_events(tmp_path: Path, sid: str) -> list[dict[str, Any]]:
    st = Store(tmp_path / "k.db")
    try:
        return st.list_events(sid)
    finally:
        st.close()
