"""Session engine against the scripted FakePlant: the loop, storage, controls, safety."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import orjson
import pytest

from app.errors import ConflictError, InvalidInputError
from plant.types import PHASES, ImpedanceParams
from tests.app.conftest import Harness
from tests.fakes import BOUNDS, START

H = Callable[..., Harness]


def _messages(h: Harness, sid: str) -> list[dict[str, Any]]:
    return [orjson.loads(b) for b in h.bus.history(sid)]


def test_session_stores_every_update(harness: H) -> None:
    h = harness()
    s = h.run(max_updates=20, seed=3)
    assert s["state"] in ("failed", "succeeded") and s["update_index"] == 20
    sid = s["id"]
    ups = h.manager.store.list_updates(sid)
    assert [u["update_index"] for u in ups] == list(range(1, 21))
    samples = h.store.list_samples(sid)
    assert len(samples) == 19 * 4  # the first update only opens the transitions
    cycles = h.store.list_cycles(sid)
    assert len(cycles) == 20 * 4
    ends = [c["t_end_wall_s"] for c in cycles]  # wall time each cycle was reported
    assert ends == sorted(ends)
    live = [m for m in _messages(h, sid) if m["type"] == "cycle"]  # published as each ended
    assert [m["t_cycle_end_s"] for m in live] == ends
    first_update = next(i for i, m in enumerate(_messages(h, sid)) if m["type"] == "update")
    assert [m["type"] for m in _messages(h, sid)[:first_update]].count("cycle") == 4
    for u in ups:  # every applied parameter set is inside the plant's bounds
        from plant.types import ImpedanceParams

        assert BOUNDS.violations(ImpedanceParams.from_mapping(u["params"])) == []
    plant = h.plants[0]
    assert all(BOUNDS.violations(p) == [] for p in plant.applied)
    kinds = [m["type"] for m in _messages(h, sid)]
    assert kinds.count("update") == 20 and kinds.count("cycle") == 80
    upd = next(m for m in _messages(h, sid) if m["type"] == "update")
    assert set(upd["phases"]) == set(PHASES)
    assert {"params", "peak_error_deg", "time_error_pct", "x", "u", "cost", "status"} <= set(
        upd["phases"]["STF"]
    )


def test_same_seed_same_session(harness: H) -> None:
    a, b = harness(), harness()
    sa, sb = a.run(max_updates=16, seed=5), b.run(max_updates=16, seed=5)
    ua = [u["phases"] for u in a.store.list_updates(sa["id"])]
    ub = [u["phases"] for u in b.store.list_updates(sb["id"])]
    assert ua == ub


def test_safety_reset_restores_initial_params(harness: H) -> None:
    """scope "all": every phase goes back to the safe (initial) set."""
    h = harness(script={3: {"peak_offset_deg": {"SWF": 15.0}}})
    s = h.run(max_updates=5, safety_reset="all")
    ev = [e for e in h.store.list_events(s["id"]) if e["kind"] == "safety_reset"]
    assert len(ev) == 1 and ev[0]["phase"] == "SWF" and ev[0]["update_index"] == 3
    u3 = h.store.list_updates(s["id"])[2]
    assert u3["params"] == START.to_mapping()
    assert all(p["status"] == "reset" for p in u3["phases"].values())
    s4 = [x for x in h.store.list_samples(s["id"]) if x["update_index"] == 4]
    assert all(x["usable"] == 0 for x in s4)  # the reset is not a policy action


def test_safety_reset_of_one_phase_keeps_the_others(harness: H) -> None:
    """Default scope "phase": only the violating phase is reset, the others keep tuning; a
    phase violating again right after its reset resets every phase."""
    h = harness(script={3: {"peak_offset_deg": {"SWF": 15.0}}})
    s = h.run(max_updates=5)
    u3 = h.store.list_updates(s["id"])[2]
    assert u3["params"]["SWF"] == START.to_mapping()["SWF"]
    assert u3["phases"]["SWF"]["status"] == "reset"
    assert {p for p, v in u3["phases"].items() if v["status"] == "reset"} == {"SWF"}
    s4 = {x["phase"]: x["usable"] for x in h.store.list_samples(s["id"]) if x["update_index"] == 4}
    assert s4 == {"STF": 1, "STE": 1, "SWF": 0, "SWE": 1}
    h2 = harness(
        script={3: {"peak_offset_deg": {"SWF": 15.0}}, 4: {"peak_offset_deg": {"SWF": 15.0}}}
    )
    s2 = h2.run(max_updates=5)
    u4 = h2.store.list_updates(s2["id"])[3]
    assert u4["params"] == START.to_mapping()
    assert all(p["status"] == "reset" for p in u4["phases"].values())


def test_pause_resume_and_stop(harness: H) -> None:
    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(max_updates=135), "tester")
    sid = s["id"]
    with pytest.raises(ConflictError):
        h.manager.pause(sid, "tester")
    h.manager.start(sid, "tester")
    paused = h.manager.pause(sid, "clin")
    assert paused["state"] == "paused"
    k = paused["update_index"]
    time.sleep(0.1)
    assert h.store.get_session(sid)["update_index"] == k  # nothing happens while paused
    h.manager.resume(sid, "clin")
    deadline = time.time() + 10
    while h.store.get_session(sid)["update_index"] < k + 2 and time.time() < deadline:
        time.sleep(0.01)
    assert h.store.get_session(sid)["update_index"] >= k + 2
    end = h.manager.stop(sid, "clin")
    assert end["state"] == "stopped" and h.plants[0].stopped
    events = h.store.list_events(sid)
    kinds = [e["kind"] for e in events]
    assert kinds[:1] == ["started"] and {"paused", "resumed", "stopped"} <= set(kinds)
    assert events[0]["actor"] == "tester"  # who pressed start, not "system"
    actions = [a["action"] for a in h.store.list_audit(sid)]
    assert actions == [
        "session.create",
        "session.start",
        "session.pause",
        "session.resume",
        "session.stop",
    ]


def test_estop_resets_to_safe_at_once(harness: H) -> None:
    h = harness(delay_s=0.5)  # the worker is inside a long walk when the stop comes
    s = h.manager.create(h.spec(), "tester")
    h.manager.start(s["id"], "tester")
    time.sleep(0.1)
    plant = h.plants[0]
    before, walks = plant.resets, plant.walk_calls
    out = h.manager.estop(s["id"], "clin")
    # reset while the worker is still inside its 0.5 s walk: estop did not wait for it
    assert plant.walk_calls == walks and h.manager.get(s["id"])["live"]
    assert plant.resets == before + 1 and plant.params == START
    assert out["state"] == "stopped" and out["reason"] == "emergency stop"
    h.manager.wait(s["id"], 5)
    assert plant.params == START and plant.stopped  # nothing applied after the e-stop
    assert h.store.get_session(s["id"])["state"] == "stopped"
    assert [e["kind"] for e in h.store.list_events(s["id"])][-1] == "estop"


def test_link_loss_pauses_and_recovers(harness: H) -> None:
    h = harness(script={2: "link_lost"})
    s = h.manager.create(h.spec(max_updates=4), "tester")
    h.manager.start(s["id"], "tester")
    deadline = time.time() + 5
    while h.store.get_session(s["id"])["reason"] != "link lost" and time.time() < deadline:
        time.sleep(0.01)
    assert h.store.get_session(s["id"])["state"] == "paused"
    h.plants[0].relink()
    end = h.manager.wait(s["id"], 10)
    kinds = [e["kind"] for e in h.store.list_events(s["id"])]
    assert "link_lost" in kinds and "link_restored" in kinds
    assert end["update_index"] == 4


def test_link_lost_while_applying(harness: H) -> None:
    h = harness(script={("apply", 2): "link_lost"})
    s = h.manager.create(h.spec(max_updates=4), "tester")
    h.manager.start(s["id"], "tester")
    deadline = time.time() + 5
    while h.store.get_session(s["id"])["reason"] != "link lost" and time.time() < deadline:
        time.sleep(0.01)
    n_applied = len(h.plants[0].applied)
    h.plants[0].relink()
    end = h.manager.wait(s["id"], 10)
    assert end["update_index"] == 4
    ups = h.store.list_updates(s["id"])
    assert ImpedanceParams.from_mapping(ups[1]["params"]) in h.plants[0].applied[n_applied:]
    kinds = [e["kind"] for e in h.store.list_events(s["id"])]
    assert kinds.index("link_lost") < kinds.index("link_restored")


def test_fault_fails_session_safely(harness: H) -> None:
    h = harness(script={2: "fault"})
    s = h.run(max_updates=5)
    assert s["state"] == "failed" and s["reason"] == "plant fault"
    assert h.plants[0].resets >= 1


def test_bad_input_is_typed(harness: H) -> None:
    h = harness()
    with pytest.raises(InvalidInputError) as e:
        h.manager.create(h.spec(phases={"XYZ": {"tune": True}}), "t")
    assert e.value.field == "phases" and "STF" in str(e.value)
    bad = START.to_mapping()
    bad["SWF"]["k_nm_per_deg"] = 99.0
    created = h.manager.create(h.spec(initial_params=bad), "t")  # plant bounds known at start
    with pytest.raises(InvalidInputError) as e:
        h.manager.start(created["id"], "t")
    assert "SWF.k_nm_per_deg" in str(e.value) and h.plants[-1].applied == []
    assert h.store.get_session(created["id"])["state"] == "created"
    from app.bus import Bus
    from app.session.manager import SessionManager

    with pytest.raises(InvalidInputError) as e:  # sim bounds are checked at create already
        SessionManager(h.store, Bus()).create(h.spec(initial_params=bad), "t")
    assert e.value.field == "initial_params"
    with pytest.raises(InvalidInputError) as e:
        h.manager.create(h.spec(plant={"kind": "sim", "preset": "nobody"}), "t")
    assert e.value.field == "plant.preset" and "default" in str(e.value)
    from app.errors import NotFoundError

    with pytest.raises(NotFoundError):
        h.manager.create({"patient_id": "nobody"}, "t")
