"""Full sessions against the MuJoCo SimPlant (slow): success, and pre-trained vs random."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bus import Bus
from app.demo import create_virtual_patient, demo_spec
from app.session.manager import SessionManager
from app.storage.store import Store
from benchmarks.research.cohort import compare_starts
from sim.params import START_PARAMS


@pytest.fixture
def manager(tmp_path: Path) -> Iterator[SessionManager]:
    store = Store(tmp_path / "sim.db")
    m = SessionManager(store, Bus())
    yield m
    m.shutdown()
    store.close()


@pytest.mark.slow
def test_demo_session_reaches_success(manager: SessionManager) -> None:
    args = argparse.Namespace(
        patient="default", mode="level", seed=0, initial_policy="zero", policy_id=None
    )
    patient = create_virtual_patient(manager.store, "default")
    s = manager.create(demo_spec(patient["id"], args, 135), "test")
    manager.start(s["id"], "test")
    end = manager.wait(s["id"], 300)
    assert end["state"] == "succeeded", end
    assert end["update_index"] <= 135
    last = manager.store.list_updates(s["id"])[-1]
    for p, v in last["phases"].items():
        assert v["status"] == "success", (p, v)
        assert v["in_target_count"] >= 8
    # the tuned result reaches the patient: the knee keeps walking on the set in force at
    # the success (what the sim plant reports it holds), not on its safe set
    assert end["knee_params"] == last["params"] != START_PARAMS.to_mapping()
    ev = [e for e in manager.store.list_events(s["id"]) if e["kind"] == "succeeded"][-1]
    assert ev["details"]["knee_params"] == last["params"]
    assert "the knee keeps walking on: STF K" in ev["message"]
    opts = manager.deploy_options(s["id"])
    assert opts["deployable"] and opts["choices"]["tuned"]["params"] == last["params"]


@pytest.mark.slow
def test_pretrained_start_needs_fewer_updates(manager: SessionManager) -> None:
    presets = ["light_short", "heavy_tall", "steady"]
    runs = [compare_starts(manager, presets, seed=s) for s in (0, 1)]  # two data collections
    pre = [u for r in runs for u in r["pretrained"]["updates"]]
    rnd = [u for r in runs for u in r["random"]["updates"]]
    assert sum(pre) < sum(rnd), runs
    # Successes: pre-trained at most one session behind random. Since refused online
    # evaluations are retried (docs/research/tuning.md, fix 8) random succeeds in 6 of these 6
    # sessions; pre-trained in 5 (steady, seed 0: its STF peak flips to the heel-strike
    # bump at update ~40 and the pooled policy of two sessions does not bring it back).
    ok = [t for r in runs for t in r["pretrained"]["success"]]
    assert sum(ok) >= sum(t for r in runs for t in r["random"]["success"]) - 1, runs


@pytest.mark.slow
def test_same_seed_same_sim_session(manager: SessionManager) -> None:
    from app.demo import run_trial

    a = run_trial(manager, "default", 5, "zero", max_updates=8)
    b = run_trial(manager, "default", 5, "zero", max_updates=8)
    ua = [u["phases"] for u in manager.store.list_updates(a.session_id)]
    ub = [u["phases"] for u in manager.store.list_updates(b.session_id)]
    assert ua == ub and len(ua) == 8


@pytest.mark.slow
def test_harmonic_session_succeeds_on_the_default_patient(manager: SessionManager) -> None:
    """Every phase on the harmonic state, zero start: the session succeeds, and the knee
    profile, outside the normative band in the RMS sense at the start, ends at its edge or
    inside, measured on the stored cycles rather than on the tuner's own numbers (the rule
    judges the mean state of an update's 4 cycles, so the measure may differ by a little)."""
    from benchmarks.harmonic_sessions import final_profile_error, session

    r = session(manager, "default", 0, "harmonic")
    assert r["success"] and r["updates"] <= 135, r
    sid = r["session_id"]
    last = manager.store.list_updates(sid)[-1]
    assert all(v["status"] == "success" and len(v["x"]) == 4 for v in last["phases"].values())
    assert final_profile_error(manager.store, sid, "adult_natural", update=1)["rms_z"] > 1.1
    assert final_profile_error(manager.store, sid, "adult_natural")["rms_z"] <= 1.03, r
