"""The clinician's target in a running session (app.storage.targets, the engine): the tuner
measures against the session's target from the update after a change, every change is
audited, an ended session's target is its record, and the next visit starts from it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from app.bus import Bus
from app.errors import ConflictError, InvalidInputError
from app.session import reach
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage import targets
from app.storage.store import Store
from benchmarks.research.variants import VARIANTS
from plant.types import ImpedanceParams
from tests.fakes import START, FakePlant
from tests.waiting import wait_for
from tuner.normative import load_curve, target_time_features
from tuner.target import Target

WHOLE_CYCLE = VARIANTS["whole_cycle"]
"""These tests measure peak times as plain fractions of the cycle (_errors_against)."""

NORMATIVE = target_time_features(load_curve("adult_natural"))


def _errors_against(row: dict[str, Any], target: Target) -> tuple[np.ndarray, np.ndarray]:
    """Expected (peak error deg, timing error %) of a stored update against target."""
    a = target.absolute(NORMATIVE)
    ph = row["phases"]
    names = ("STF", "STE", "SWF", "SWE")
    peak = np.array([ph[p]["peak_angle_deg"] for p in names]) - a.peak_angle_deg
    time = np.array([ph[p]["peak_time_pct"] for p in names]) - 100.0 * a.peak_time_frac
    return peak, time


def test_a_target_set_before_start_is_what_every_update_is_measured_against(
    harness: Callable[..., Any],
) -> None:
    h = harness()
    s = h.manager.create(h.spec(max_updates=4, seed=2), "tester", WHOLE_CYCLE)
    t = Target().with_phase("SWE", timing_offset_frac=-0.04).with_phase("STF", peak_tol_deg=3.0)
    row = targets.set_target(h.store, s["id"], t, "clin", "swing feels slow", "swing feels slow")
    assert row["revision"] == 1 and row["preference"] == "swing feels slow"
    h.manager.start(s["id"], "tester")
    h.manager.wait(s["id"], 120)
    ups = h.store.list_updates(s["id"])
    assert len(ups) == 4
    for u in ups:
        peak, time = _errors_against(u, t)
        got_peak = [u["phases"][p]["peak_error_deg"] for p in ("STF", "STE", "SWF", "SWE")]
        got_time = [u["phases"][p]["time_error_pct"] for p in ("STF", "STE", "SWF", "SWE")]
        np.testing.assert_allclose(got_peak, peak, atol=1e-9)
        np.testing.assert_allclose(got_time, time, atol=1e-9)
        stf = u["phases"]["STF"]
        assert stf["in_target"] == (
            abs(stf["peak_error_deg"]) <= 3.0 and abs(stf["time_error_pct"]) <= 3.0 + 1e-9
        )
    audit = [a for a in h.store.list_audit(s["id"]) if a["action"] == "session.target_set"]
    assert len(audit) == 1 and audit[0]["actor"] == "clin"
    assert audit[0]["details"]["new"]["SWE"]["timing_offset_frac"] == -0.04
    assert audit[0]["details"]["reason"] == "swing feels slow"
    # ended: the target is the session's record
    with pytest.raises(ConflictError) as e:
        targets.set_target(h.store, s["id"], Target(), "clin", "too late")
    assert "new session" in e.value.fix


def test_a_change_while_running_takes_effect_at_the_next_update(
    harness: Callable[..., Any],
) -> None:
    h = harness()
    s = h.manager.create(h.spec(max_updates=3, seed=4, approve_mode=True), "t", WHOLE_CYCLE)
    sid = s["id"]
    h.manager.start(sid, "t")
    wait_for(lambda: h.manager.get(sid)["proposal"] is not None, timeout_s=60)
    t = Target().with_phase("SWF", peak_offset_deg=2.0, peak_tol_deg=2.5)
    targets.set_target(h.store, sid, t, "clin", "knee clears the floor better")
    h.manager.approve(sid, "t")
    wait_for(lambda: h.store.get_session(sid)["update_index"] >= 2, timeout_s=60)
    ups = h.store.list_updates(sid)
    first, second = ups[0], ups[1]
    np.testing.assert_allclose(
        first["phases"]["SWF"]["peak_error_deg"], _errors_against(first, Target())[0][2]
    )
    np.testing.assert_allclose(
        second["phases"]["SWF"]["peak_error_deg"], _errors_against(second, t)[0][2]
    )
    ev = [e for e in h.store.list_events(sid) if e["kind"] == "target_changed"]
    assert len(ev) == 1 and ev[0]["update_index"] == 1 and ev[0]["details"]["revision"] == 1
    h.manager.stop(sid, "t")


def test_the_next_visit_starts_from_the_last_target_and_others_from_the_default(
    harness: Callable[..., Any],
) -> None:
    h = harness()
    first = h.manager.create(h.spec(max_updates=2), "tester")["id"]
    t1 = Target().with_phase("SWE", timing_offset_frac=-0.04)
    t2 = t1.with_phase("SWE", timing_tol_frac=0.04)
    targets.set_target(h.store, first, t1, "clin", "first try")
    targets.set_target(h.store, first, t2, "clin", "wider")
    second = h.manager.create(h.spec(max_updates=2), "tester")["id"]
    got, rev = targets.current(h.store, second)
    assert got == t2 and rev == 1
    (row,) = targets.history(h.store, second)
    assert row["source"] == "carried" and first in row["reason"]
    other = h.store.create_patient({"name": "Other Patient"})
    third = h.manager.create({**h.spec(max_updates=2), "patient_id": other["id"]}, "t")["id"]
    assert targets.current(h.store, third) == (Target(), 0)
    assert targets.history(h.store, third) == []


def test_bad_changes_name_the_field(harness: Callable[..., Any]) -> None:
    h = harness()
    sid = h.manager.create(h.spec(max_updates=2), "tester")["id"]
    with pytest.raises(InvalidInputError) as e:
        targets.parse_target({"SWE": {"timing_offset_frac": -0.2}})
    assert e.value.field == "SWE.timing_offset_frac" and "-0.06" in e.value.fix
    with pytest.raises(InvalidInputError) as e:
        targets.set_target(h.store, sid, Target(), "clin", "   ")
    assert e.value.field == "reason"
    late = Target().with_phase("SWE", timing_offset_frac=0.05)  # 96.7 % + 5 %: past the cycle
    with pytest.raises(InvalidInputError) as e:
        targets.set_target(h.store, sid, late, "clin", "later swing end")
    assert e.value.field == "SWE.timing_offset_frac" and "inside the cycle" in e.value.fix
    harm = h.manager.create(
        h.spec(max_updates=2, phases={"SWE": {"features": "harmonic"}}), "tester"
    )["id"]
    with pytest.raises(InvalidInputError) as e:
        targets.set_target(h.store, harm, Target().with_phase("SWE", peak_tol_deg=2.0), "c", "x")
    assert e.value.field == "target" and "SWE" in e.value.message
    assert targets.history(h.store, harm) == [] and targets.history(h.store, sid) == []


class EarlySwingEnd(FakePlant):
    """The fake knee whose SWE minimum comes at 94.2-95.8 % of the cycle whatever its
    impedance (damping moves it by 1.6 %), its angle held between 0 and 7 deg."""

    def peaks(self, params: ImpedanceParams) -> tuple[np.ndarray, np.ndarray]:
        peak, tfrac = super().peaks(params)
        swe = params["SWE"]
        tfrac[3] = 0.95 + 0.2 * (swe.c_nms_per_deg - 0.04)
        peak[3] = float(np.clip(3.8 + 0.3 * (swe.theta_e_deg - 4.0), 0.0, 7.0))
        return peak, tfrac


def test_an_unreachable_timing_is_said_within_40_updates_and_can_be_accepted(
    store: Store,
) -> None:
    # a target at normative - 6 % +/- 2 % (90.7 %) is out of reach of EarlySwingEnd, late.
    # Only SWE is tuned, from a random policy with wide steps, so that within 40 updates
    # its parameters are walked over the share of their ranges the diagnosis asks for.
    m = SessionManager(
        store,
        Bus(history=100),
        Settings(link_poll_s=0.02),
        plant_factory=lambda spec, patient, mode, seed, sid: EarlySwingEnd(seed=seed),
    )
    patient = store.create_patient({"name": "Test Patient"})
    phases: dict[str, Any] = {p: {"tune": False} for p in ("STF", "STE", "SWF")}
    phases["SWE"] = {"action_scale": [0.5, 10.0, 0.03]}
    spec = {"patient_id": patient["id"], "initial_params": START.to_mapping(),
            "max_updates": 135, "seed": 1, "phases": phases}  # fmt: skip
    variant = replace(WHOLE_CYCLE, random_policy=("SWE",))
    try:
        _unreachable_then_accepted(m, store, m.create(spec, "t", variant)["id"])
    finally:
        m.shutdown()


def _unreachable_then_accepted(m: SessionManager, store: Store, sid: str) -> None:
    t = Target().with_phase("SWE", timing_offset_frac=-0.06, timing_tol_frac=0.02)
    targets.set_target(store, sid, t, "clin", "try an earlier swing end")
    m.start(sid, "t")

    def found() -> dict[str, Any] | None:
        ev = [e for e in store.list_events(sid) if e["kind"] == "out_of_reach"]
        return ev[0] if ev else None

    ev = wait_for(found, timeout_s=90, what="an out_of_reach event")
    assert ev["update_index"] <= 40
    d = ev["details"]
    assert d["diagnosed_at_update"] == ev["update_index"] and d["target_revision"] == 1
    (swe,) = d["unreachable"]
    assert (swe["phase"], swe["feature"], swe["direction"]) == ("SWE", "timing", "late")
    assert swe["target"] == pytest.approx(100.0 * (NORMATIVE.peak_time_frac[3] - 0.06))
    assert 93.0 <= swe["achievable"] <= 95.8  # the knee's earliest is 94.2 %
    assert d["choices"] == ["accept_achievable", "stop"] and d["explanation"]
    assert "Accept the achievable value" in ev["message"]
    row = reach.accept_achievable(store, sid, "clin", "accept what the knee can do")
    assert row["source"] == "achievable" and row["revision"] == 2
    new, _ = targets.current(store, sid)
    got = 100.0 * (NORMATIVE.peak_time_frac[3] + new.phase("SWE").timing_offset_frac)
    assert got == pytest.approx(swe["achievable"])
    assert new.phase("SWE").timing_tol_frac == 0.02  # the tolerance stays the clinician's
    with pytest.raises(ConflictError):  # the diagnosis spoke of revision 1
        reach.accept_achievable(store, sid, "clin", "again")
    audit = [a for a in store.list_audit(sid) if a["action"] == "session.target_set"]
    assert [a["details"]["source"] for a in audit] == ["clinician", "achievable"]
    m.stop(sid, "t")


def test_the_target_survives_export_and_import_and_older_exports_still_import(
    harness: Callable[..., Any],
) -> None:
    import orjson

    from app.storage.export import export_json, export_zip, import_session

    h = harness()
    sid = h.manager.create(h.spec(max_updates=2), "tester")["id"]
    t = Target().with_phase("SWF", peak_offset_deg=-2.0, peak_tol_deg=2.0)
    targets.set_target(h.store, sid, t, "clin", "less knee flexion in swing", "trips less")
    for data in (export_json(h.store, sid), export_zip(h.store, sid)):
        new = import_session(h.store, data)
        assert targets.current(h.store, new) == (t, 1)
        (row,) = targets.history(h.store, new)
        assert (row["author"], row["preference"]) == ("clin", "trips less")
    old = orjson.loads(export_json(h.store, sid))
    del old["session_targets"]  # an export from before the target existed
    new = import_session(h.store, orjson.dumps(old))
    assert targets.current(h.store, new) == (Target(), 0)


def test_the_report_shows_the_target_the_tuner_used_and_who_set_it(
    harness: Callable[..., Any],
) -> None:
    from app.report.data import gather
    from app.report.html import render_html

    h = harness()
    s = h.manager.create(h.spec(max_updates=3, seed=2), "tester", WHOLE_CYCLE)
    t = Target().with_phase("SWE", timing_offset_frac=-0.04, timing_tol_frac=0.04)
    targets.set_target(h.store, s["id"], t, "clin", "accept an earlier swing end", "slow swing")
    h.manager.start(s["id"], "tester")
    h.manager.wait(s["id"], 120)
    r = gather(h.store, s["id"])
    swe = next(b for b in r["curve"]["targets"] if b["phase"] == "SWE")
    assert swe["peak_time_pct"] == pytest.approx(100.0 * (NORMATIVE.peak_time_frac[3] - 0.04))
    assert swe["time_tol_pct"] == pytest.approx(4.0)
    html = render_html(r)
    assert "<h2>Target</h2>" in html and "accept an earlier swing end" in html
    assert "slow swing" in html and "set the target, revision 1 (clinician)" in html


def test_the_watch_rebuilds_the_walked_samples_from_the_stored_updates(
    harness: Callable[..., Any],
) -> None:
    # what a resumed session's diagnosis starts from: the parameters each update was walked
    # under (the fake knee records them) and its measured peaks
    from app.session.reach import ReachWatch
    from tests.fakes import BOUNDS

    h = harness()
    out = h.run(WHOLE_CYCLE, max_updates=6, seed=3)
    w = ReachWatch.of(h.store, out["id"], BOUNDS, START)
    walked = h.plants[0].walked
    per = len(walked) // 6
    assert len(w.params) == 6
    for k, u in enumerate(h.store.list_updates(out["id"])):
        np.testing.assert_array_equal(w.params[k], walked[k * per].to_array().ravel())
        assert w.peaks[k][3] == u["phases"]["SWE"]["peak_angle_deg"]
    assert w.reported_revision is None
