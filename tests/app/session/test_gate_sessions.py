"""Property tests: random, short, long, NaN, huge and out-of-order gait cycles fed through a
whole session, in process (the sim path: the engine with a plant that reports them) and over
the device link (the emulator serving that plant, DeviceLinkPlant, the engine). The session
never fails or crashes on them, and no such cycle reaches features or a learner: each is
stored flagged implausible (or refused at the protocol already), every cycle kept in an
update passes the gate, and the stored session exports and imports again."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.bus import Bus
from app.device.emulator import DeviceEmulator
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.export import export_json, export_zip, import_session
from app.storage.store import Store
from plant.plausibility import GateContext, check_cycle
from plant.types import IMPLAUSIBLE, GaitCycle
from tests.app.device.conftest import KEY
from tests.fakes import IDEAL, START, Craft, CraftedPlant
from tests.waiting import wait_for

SENTINEL_BW_N = 1234.5  # body weight marking a crafted cycle in the store


def _mark(c: GaitCycle, **kw: Any) -> GaitCycle:
    return dataclasses.replace(c, body_weight_n=SENTINEL_BW_N, **kw)


def _short(k: int) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        return _mark(c, t_s=c.t_s[:k], knee_angle_deg=c.knee_angle_deg[:k],
                     knee_velocity_deg_s=c.knee_velocity_deg_s[:k], load_n=c.load_n[:k],
                     phase=c.phase[:k], duration_s=max(k, 1) / 200.0)  # fmt: skip

    return f


def _long(times: int) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        n = c.n_samples * times
        t = c.t_s[0] + np.arange(n) / 200.0
        return _mark(c, t_s=t, knee_angle_deg=np.tile(c.knee_angle_deg, times),
                     knee_velocity_deg_s=np.tile(c.knee_velocity_deg_s, times),
                     load_n=np.tile(c.load_n, times), phase=np.tile(c.phase, times),
                     duration_s=n / 200.0)  # fmt: skip

    return f


def _poison(channel: str, at: float, value: float) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        a = np.asarray(getattr(c, channel), dtype=np.float64).copy()
        a[int(at * (a.size - 1))] = value
        return _mark(c, **{channel: a})

    return f


def _out_of_order(back_s: float) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        return _mark(c, t_s=c.t_s - back_s)

    return f


def _random(seed: int, n: int) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        rng = np.random.default_rng(seed)
        scale = 10.0 ** rng.uniform(-2, 6)
        return _mark(c, t_s=np.cumsum(rng.uniform(-0.01, 0.02, n)),
                     knee_angle_deg=rng.normal(0, scale, n),
                     knee_velocity_deg_s=rng.normal(0, scale, n),
                     load_n=rng.normal(0, scale, n),
                     phase=rng.integers(0, 4, n).astype(np.int8),
                     duration_s=float(rng.uniform(-1, 100)))  # fmt: skip

    return f


def crafts(wire: bool) -> st.SearchStrategy[Craft]:
    """Bad cycles; over the wire no NaN (JSON has none: the protocol refuses it earlier) and
    no frame over 1 MiB."""
    channels = st.sampled_from(["t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n"])
    # strictly outside every range (the load range ends at 1e4 N, inclusive)
    huge = st.floats(1e4, 1e300, exclude_min=True) | st.floats(-1e300, -1e4, exclude_max=True)
    bad_value = huge if wire else huge | st.sampled_from([np.nan, np.inf, -np.inf])
    return st.one_of(
        st.integers(1, 39).map(_short),
        st.integers(10, 13 if wire else 60).map(_long),
        st.builds(
            _poison,
            st.sampled_from(["knee_angle_deg", "knee_velocity_deg_s", "load_n"]),
            st.floats(0, 1),
            huge,
        ),
        st.builds(_poison, channels, st.floats(0, 1), bad_value),
        st.floats(20.0, 1e5).map(_out_of_order),  # before the last plausible cycle ended
        st.builds(_random, st.integers(0, 2**32 - 1), st.integers(40, 600)),
    )


def _until(pred: Callable[[], bool], timeout_s: float, what: str) -> None:
    wait_for(pred, timeout_s, interval_s=0.02, what=what)


def _drive(mgr: SessionManager, store: Store, sid: str, plant: CraftedPlant) -> None:
    """Resume whenever the gate paused the session, until every crafted cycle was walked and a
    normal update followed; then stop. The session must never end by itself."""
    k0: int | None = None

    def walked_past_the_crafts() -> bool:
        nonlocal k0
        s = store.get_session(sid)
        assert s["state"] not in ("failed", "estopped", "stopped", "succeeded"), s
        if s["state"] == "paused" and s["reason"] != "link lost":
            mgr.resume(sid, "tester")
        if plant.remaining() == 0:
            k0 = s["update_index"] if k0 is None else k0
            return bool(s["update_index"] > k0)
        return False

    wait_for(walked_past_the_crafts, 120, interval_s=0.02, what="a normal update after the crafts")
    assert mgr.stop(sid, "tester")["state"] == "stopped"


def _check_store(store: Store, sid: str, n_crafted: int | None) -> None:
    rows = store.list_cycles(sid)
    crafted = [r for r in rows if r["body_weight_n"] == SENTINEL_BW_N]
    assert all(IMPLAUSIBLE in r["flags"] for r in crafted)  # stored flagged, never unflagged
    if n_crafted is not None:
        assert len(crafted) == n_crafted
    kinds = [e["kind"] for e in store.list_events(sid)]
    assert "failed" not in kinds and "estop" not in kinds
    # every cycle of a committed update passes the gate: nothing implausible was learned from
    committed = {u["update_index"] for u in store.list_updates(sid)}
    for r in rows:
        if r["update_index"] in committed and IMPLAUSIBLE not in r["flags"]:
            c = GaitCycle(0, np.asarray(r["t_s"], float), np.asarray(r["knee_angle_deg"], float),
                          np.asarray(r["knee_velocity_deg_s"], float),
                          np.asarray(r["load_n"], float), np.asarray(r["phase"], np.int8),
                          r["duration_s"])  # fmt: skip
            assert check_cycle(c, GateContext()) == [], r["cycle_index"]
            assert r["body_weight_n"] != SENTINEL_BW_N
    # what the live path stored passes the import's checks, which are the same rules
    for export in (export_json, export_zip):
        new = import_session(store, export(store, sid))
        assert len(store.list_cycles(new)) == len(rows)


def _session(
    tmp: Path, plant: CraftedPlant, spec: dict[str, Any], factory: Any, n_crafted: int | None
) -> None:
    """Run one session over `plant` through the bad cycles, then check the store."""
    store = Store(tmp / "k.db")
    mgr = SessionManager(store, Bus(history=2000), Settings(link_poll_s=0.02), factory)
    try:
        pid = store.create_patient({"name": "Gate"})["id"]
        sid = mgr.create({"patient_id": pid, "max_updates": 500, **spec}, "tester")["id"]
        mgr.start(sid, "tester")
        _drive(mgr, store, sid, plant)
        _check_store(store, sid, n_crafted)
    finally:
        mgr.shutdown()
        store.close()


@settings(max_examples=10, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=st.lists(crafts(wire=False), min_size=1, max_size=8))
def test_bad_cycles_through_the_sim_path_never_fail_a_session(
    tmp_path_factory: Any, bad: list[Craft]
) -> None:
    plant = CraftedPlant(list(bad), seed=1)
    spec = {"initial_params": START.to_mapping()}
    _session(tmp_path_factory.mktemp("gate"), plant, spec, lambda *_: plant, len(bad))


@settings(max_examples=5, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=st.lists(crafts(wire=True), min_size=1, max_size=5))
def test_bad_cycles_over_the_device_link_never_fail_a_session(
    tmp_path_factory: Any, bad: list[Craft]
) -> None:
    plant = CraftedPlant(list(bad), seed=1, delay_s=0.02, armed=False)
    emu = DeviceEmulator(plant, KEY).start()
    device = {"kind": "device", "address": emu.address, "pairing_key": KEY}
    spec = {"initial_params": IDEAL.to_mapping(), "plant": device}
    try:  # some never arrive (refused on the wire, walked under another seq): no count
        _session(tmp_path_factory.mktemp("gate-dev"), plant, spec, None, None)
    finally:
        emu.close()


def _forward(jump_s: float) -> Craft:
    def f(c: GaitCycle) -> GaitCycle:
        return _mark(c, t_s=c.t_s + jump_s)

    return f


def test_one_forward_clock_jump_costs_one_cycle_and_the_session_never_pauses(
    tmp_path: Path,
) -> None:
    """A cycle with t_s jumped 1e6 s ahead is rejected on its own; the correct cycles after it
    are judged against the last plausible one, so the session tunes on without a pause."""
    plant = CraftedPlant([_forward(1e6)], skip=6, seed=1, delay_s=0.02)
    store = Store(tmp_path / "k.db")
    mgr = SessionManager(store, Bus(history=2000), Settings(link_poll_s=0.02), lambda *_: plant)
    try:
        pid = store.create_patient({"name": "Glitch"})["id"]
        spec = {"patient_id": pid, "max_updates": 500, "initial_params": START.to_mapping()}
        sid = mgr.create(spec, "tester")["id"]
        mgr.start(sid, "tester")
        k0: list[int] = []

        def two_updates_after_the_jump() -> bool:
            s = store.get_session(sid)
            assert s["state"] in ("created", "running"), s
            if plant.remaining() == 0 and not k0:
                k0.append(s["update_index"])
            return bool(k0) and s["update_index"] >= k0[0] + 2

        wait_for(two_updates_after_the_jump, 120, interval_s=0.02, what="updates after the jump")
        mgr.stop(sid, "tester")
        events = [e for e in store.list_events(sid) if e["kind"] == "implausible_cycle"]
        assert len(events) == 1, events
        assert "jumped forward" in events[0]["message"]
        _check_store(store, sid, 1)
    finally:
        mgr.shutdown()
        store.close()
