"""Session engine against the scripted FakePlant: the loop, storage, controls, safety."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import orjson
import pytest

from app.errors import ConflictError, InvalidInputError
from benchmarks.research.variants import VARIANTS
from plant.types import PHASES, ImpedanceParams, PhaseParams
from tests.app.conftest import Harness
from tests.fakes import BOUNDS, IDEAL, START
from tests.waiting import wait_for

H = Callable[..., Harness]


def _messages(h: Harness, sid: str) -> list[dict[str, Any]]:
    return [orjson.loads(b) for b in h.bus.history(sid)]


def test_session_stores_every_update(harness: H) -> None:
    h = harness()
    s = h.run(max_updates=20, seed=3)
    assert (s["state"], s["reason"], s["update_index"]) == ("failed", "max updates reached", 20)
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


def test_a_tunable_plant_is_tuned_to_success(harness: H) -> None:
    """Seed 0 on the fake plant, from its off-target START, succeeds well inside the limit;
    then every phase has 8 of its last 10 updates in target, and the final parameters put the
    plant's own noise-free peaks (its model, not the tuner's record) inside the target set."""
    from tuner.normative import load_curve, target_time_features
    from tuner.rules import TargetSet

    h = harness()
    s = h.run(max_updates=135, seed=0)
    k = s["update_index"]
    assert (s["state"], s["reason"]) == ("succeeded", f"success after {k} updates") and k < 135
    assert [e["kind"] for e in h.store.list_events(s["id"])][-1] == "succeeded"
    ups = h.store.list_updates(s["id"])
    for name in PHASES:
        assert sum(u["phases"][name]["in_target"] for u in ups[-10:]) >= 8, name
        assert ups[-1]["phases"][name]["status"] == "success"
    target = target_time_features(load_curve())
    peak_deg, time_frac = h.plants[0].peaks(ImpedanceParams.from_mapping(ups[-1]["params"]))
    first_deg, _ = h.plants[0].peaks(START)
    tol = TargetSet()
    assert np.abs(first_deg - target.peak_angle_deg).max() > 2 * tol.peak_deg  # a real task
    assert np.abs(peak_deg - target.peak_angle_deg).max() <= tol.peak_deg
    assert np.abs(time_frac - target.peak_time_frac).max() <= tol.duration_frac


def test_safety_reset_restores_initial_params(harness: H) -> None:
    """scope "all": every phase goes back to the safe (initial) set."""
    h = harness(script={3: {"peak_offset_deg": {"SWF": 15.0}}})
    s = h.run(VARIANTS["reset_all"], max_updates=5)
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
    plant, walked = h.plants[0], len(h.plants[0].walked)
    # Nothing walks while paused, yet the pause loop serves requests: overrides sent now are
    # applied and recorded at update k with no cycle walked (an engine that walked on, or left
    # its pause loop, would meet the next one only at the checkpoint after another update).
    for i, stiff in enumerate((4.5, 5.0)):
        other = START.replace_phase("STE", PhaseParams(stiff, 6.0, 0.05))
        h.manager.override(sid, other, "clin")
        ev = wait_for(
            lambda n=i + 1: [e for e in h.store.list_events(sid) if e["kind"] == "override"][
                n - 1 :
            ],
            10,
            what=f"override {i + 1} served while paused",
        )
        assert ev[0]["update_index"] == k and plant.params == other
        assert len(plant.walked) == walked and h.store.get_session(sid)["update_index"] == k
    h.manager.resume(sid, "clin")
    wait_for(lambda: h.store.get_session(sid)["update_index"] >= k + 2, 10, what="update k+2")
    assert plant.walked[walked] == other  # resumed under the parameters set while paused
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
        "session.override",
        "session.override",
        "session.resume",
        "session.stop",
    ]


def test_estop_latches_the_plant_at_once_until_released(harness: H) -> None:
    h = harness(delay_s=0.5)  # the worker is inside a long walk when the stop comes
    s = h.manager.create(h.spec(), "tester")
    h.manager.start(s["id"], "tester")
    plant = h.plants[0]
    wait_for(lambda: plant.in_walk, 10, what="the worker inside its first walk")
    out = h.manager.estop(s["id"], "clin")
    # latched while the worker is still inside its 0.5 s walk: estop did not wait for it
    assert plant.in_walk and plant.walked == [] and h.manager.get(s["id"])["live"]
    assert plant.latched and plant.estops == 1 and plant.params == START
    assert out["state"] == "estopped" and out["reason"] == "emergency stop"
    assert out["estop"]["confirmed"] is True
    h.manager.wait(s["id"], 5)
    # nothing applied, reset, stopped or released after the e-stop
    assert plant.params == START and plant.latched and plant.resets == 0
    assert plant.stops == 0 and plant.releases == 0
    got = h.manager.get(s["id"])
    assert got["state"] == "estopped" and got["safety"]["latched"]
    assert got["safety"]["release_params"] == START.to_mapping()
    assert got["knee_params"] == START.to_mapping()
    assert [e["kind"] for e in h.store.list_events(s["id"])][-1] == "estop"
    latch = got["safety"]["latch"]
    with pytest.raises(InvalidInputError):  # must confirm exactly what the knee gets
        h.manager.release_estop(s["id"], IDEAL, latch, "clin")
    assert plant.latched
    with pytest.raises(ConflictError):  # and the latch it saw
        h.manager.release_estop(s["id"], START, "an-older-latch", "clin")
    assert plant.latched
    h.manager.release_estop(s["id"], START, latch, "clin")
    assert not plant.latched and plant.releases == 1 and plant.stops == 1
    got = h.manager.get(s["id"])
    assert got["state"] == "estopped" and not got["safety"]["latched"]
    assert "session.release_estop" in [a["action"] for a in h.store.list_audit(s["id"])]
    with pytest.raises(ConflictError):
        h.manager.release_estop(s["id"], START, latch, "clin")


def test_link_loss_pauses_and_recovers(harness: H) -> None:
    h = harness(script={2: "link_lost"})
    s = h.manager.create(h.spec(max_updates=4), "tester")
    h.manager.start(s["id"], "tester")
    wait_for(lambda: h.store.get_session(s["id"])["reason"] == "link lost", 10, what="link lost")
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
    wait_for(lambda: h.store.get_session(s["id"])["reason"] == "link lost", 10, what="link lost")
    n_applied = len(h.plants[0].applied)
    h.plants[0].relink()
    end = h.manager.wait(s["id"], 10)
    assert end["update_index"] == 4
    ups = h.store.list_updates(s["id"])
    assert ImpedanceParams.from_mapping(ups[1]["params"]) in h.plants[0].applied[n_applied:]
    kinds = [e["kind"] for e in h.store.list_events(s["id"])]
    assert kinds.index("link_lost") < kinds.index("link_restored")


def test_a_plant_fault_latches_the_plant_and_ends_estopped(harness: H) -> None:
    h = harness(script={2: "fault"})
    s = h.run(max_updates=5)
    assert s["state"] == "estopped" and s["reason"] == "plant fault"
    p = h.plants[0]
    assert p.latched and p.estops == 1 and p.resets == 0 and p.stops == 0
    assert s["safety"]["latched"] and s["knee_params"] == START.to_mapping()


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


def test_resets_that_keep_coming_return_to_the_declared_safe_set(harness: H) -> None:
    """Safety resets return a phase to the session's start set; the third within 10 updates
    shows that set unsafe for this knee, so that reset and later ones return to the plant's
    declared safe set, and the reset's message says so."""
    declared = START
    start = IDEAL  # the session's start set, not the plant's declared safe set
    bad = {"peak_offset_deg": {"SWF": 15.0}}
    h = harness(script={3: bad, 5: bad, 7: bad, 9: bad})
    s = h.manager.create(h.spec(max_updates=9, initial_params=start.to_mapping()), "tester")
    h.manager.start(s["id"], "tester")
    s = h.manager.wait(s["id"], 120)
    ups = {u["update_index"]: u for u in h.store.list_updates(s["id"])}
    assert ups[3]["params"]["SWF"] == start.to_mapping()["SWF"]
    assert ups[5]["params"]["SWF"] == start.to_mapping()["SWF"]
    assert ups[7]["params"]["SWF"] == declared.to_mapping()["SWF"]
    assert ups[9]["params"]["SWF"] == declared.to_mapping()["SWF"]
    ev = {e["update_index"]: e for e in h.store.list_events(s["id"]) if e["kind"] == "safety_reset"}
    assert sorted(ev) == [3, 5, 7, 9]
    assert "declared safe set" in ev[7]["message"]
    assert ev[7]["message"].endswith("from now on")
    assert "declared safe set" not in ev[5]["message"] + ev[9]["message"]
    # a reset that changes no set says only what it reset (no note, nothing appended)
    assert ev[5]["message"].endswith("Nm s/deg") and ev[9]["message"].endswith("Nm s/deg")
    assert h.store.engine_state(s["id"])["reset_set"] == declared.to_mapping()


def test_a_session_that_drifts_goes_back_to_its_best_set(harness: H) -> None:
    """From update 21 on the STF peak is 8 deg off, one update high and the next low (inside
    the 12 deg safety bound, and nothing a learner can correct): the cost rises. Once the
    best set walked is 20 updates old and the last 10 updates' median cost is more than twice
    its, the phases still out of target go back to that set, a step the proposal panel
    explains."""
    script = {k: {"peak_offset_deg": {"STF": 8.0 if k % 2 else -8.0}} for k in range(21, 61)}
    h = harness(script=script)
    s = h.run(max_updates=60, seed=2)
    ups = {u["update_index"]: u for u in h.store.list_updates(s["id"])}
    back = [
        k for k, u in ups.items() if any(v["proposer"] == "best_set" for v in u["phases"].values())
    ]
    assert back, "the session never went back to its best set"
    k = back[0]
    why = next(v["model"] for v in ups[k]["phases"].values() if v["proposer"] == "best_set")
    b = int(why["best_update"])
    assert b <= 20 and k - b >= 20 and why["recent_cost"] > 2 * why["best_cost"]
    walked = START.to_mapping() if b == 1 else ups[b - 1]["params"]  # the set update b walked
    for ph, v in ups[k]["phases"].items():
        if v["proposer"] == "best_set":
            assert ups[k]["params"][ph] == walked[ph]
    from app.clinic.explain import proposer_text

    row = next(v for v in ups[k]["phases"].values() if v["proposer"] == "best_set")
    assert f"update {b}" in proposer_text(row)
    h2 = harness(script=script)
    s2 = h2.run(max_updates=60, seed=2, return_to_best=False)
    assert not any(
        v["proposer"] == "best_set"
        for u in h2.store.list_updates(s2["id"])
        for v in u["phases"].values()
    )
