"""The pure parts of the clinic visit: proposal explanations against the quadratic-form
oracle, clinical-terms adjustments against their documented table, plain-language texts,
and the patient record mapped onto the sim walker."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.clinic.adjust import ADJUSTMENTS, preview
from app.clinic.explain import explain_phase
from app.clinic.wording import clinician_text, phase_label, target_text
from app.errors import ConflictError, InvalidInputError
from app.session.plants import make_plant
from app.session.simbody import body_of, describe_walker, with_patient_body
from app.session.specs import SessionSpec, SimPlantSpec
from plant.types import PARAM_NAMES, PHASES, ImpedanceParams
from sim.params import DEFAULT_BOUNDS, START_PARAMS
from sim.patients import PRESETS
from tests.waiting import wait_for


def _m(phase: str) -> dict[str, float]:
    return dict(zip(PARAM_NAMES, START_PARAMS[phase].as_tuple(), strict=True))


def test_predicted_cost_decrease_is_q_at_zero_minus_q_at_u() -> None:
    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 5))
    h = a @ a.T
    x, u = np.array([0.4, -0.2]), np.array([0.3, -0.5, 0.1])
    row = {"x": x.tolist(), "u": u.tolist(), "status": "learning", "features": "time",
           "peak_error_deg": 3.2, "time_error_pct": -1.0, "in_target": False}  # fmt: skip
    cur = _m("STF")
    prop = {**cur, "theta_e_deg": cur["theta_e_deg"] + 0.5}
    e = explain_phase("STF", row, cur, prop, h)
    hxu, huu = h[:2, 2:], h[2:, 2:]
    assert e["predicted_cost_decrease"] == pytest.approx(-(2 * x @ hxu @ u + u @ huu @ u))
    assert e["driver"] == "peak" and e["learned"] and e["changed"]
    th = next(p for p in e["params"] if p["name"] == "theta_e_deg")
    assert th["change"] == pytest.approx(0.5) and th["unit"] == "deg"
    timing = explain_phase("STF", {**row, "x": [0.1, -0.9]}, cur, cur, np.zeros((5, 5)))
    assert timing["driver"] == "timing" and not timing["learned"] and not timing["changed"]
    assert timing["predicted_cost_decrease"] == 0.0
    hit = explain_phase("STF", {**row, "in_target": True}, cur, cur, None)
    assert hit["driver"] == "none" and hit["predicted_cost_decrease"] is None


def test_a_session_model_step_names_its_model_and_its_predicted_errors() -> None:
    """The proposal panel says which model proposed a step: a session-model step (all 12
    parameters, tuner.session_model) shows the errors it fits and predicts, not the phase
    Q's effect, which rates only the phase's own action."""
    h = np.eye(5)
    model = {"kind": "session_model", "samples": 40, "trust_radius_pct": 8.0,
             "fitted_peak_error_deg": 2.25, "fitted_time_error_pct": -4.5,
             "predicted_peak_error_deg": 0.6, "predicted_time_error_pct": -2.1}  # fmt: skip
    row = {"x": [0.4, -0.2], "u": [0.3, -0.5, 0.1], "status": "learning", "features": "time",
           "peak_error_deg": 2.3, "time_error_pct": -4.4, "in_target": False,
           "proposer": "session_model", "model": model}  # fmt: skip
    cur = _m("SWE")
    e = explain_phase("SWE", row, cur, {**cur, "c_nms_per_deg": cur["c_nms_per_deg"] + 0.01}, h)
    assert e["proposer"] == "session_model" and e["predicted_cost_decrease"] is None
    assert "latest 40 updates" in e["proposer_text"]
    assert "+2.2 -> +0.6 deg" in e["proposer_text"] and "-4.5 -> -2.1 %" in e["proposer_text"]
    own = explain_phase("SWE", {**row, "proposer": "policy", "model": None}, cur, cur, h)
    assert own["proposer_text"] == "this phase's learned policy (PICE)"
    assert own["predicted_cost_decrease"] == pytest.approx(-(0.09 + 0.25 + 0.01))


def test_a_return_to_the_best_set_says_which_update_and_why() -> None:
    """A "best_set" step (tuner.rules.back_to_best) names the update it goes back to and
    the costs that triggered it, and has no learned-Q effect."""
    why = {"kind": "best_set", "best_update": 12.0, "best_cost": 0.41, "recent_cost": 1.9}
    row = {"x": [0.4, -0.2], "u": [0.3, -0.5, 0.1], "status": "learning", "features": "time",
           "peak_error_deg": 2.3, "time_error_pct": -4.4, "in_target": False,
           "proposer": "best_set", "model": why}  # fmt: skip
    cur = _m("STE")
    e = explain_phase("STE", row, cur, {**cur, "k_nm_per_deg": cur["k_nm_per_deg"] + 1}, np.eye(5))
    assert e["proposer"] == "best_set" and e["predicted_cost_decrease"] is None
    assert "update 12, cost 0.41" in e["proposer_text"] and "1.90" in e["proposer_text"]
    resets = explain_phase("STE", {**row, "model": {**why, "recent_cost": None}}, cur, cur, None)
    assert "most of the last 10 updates broke the safety bound" in resets["proposer_text"]


@pytest.mark.parametrize("name", sorted(ADJUSTMENTS))
def test_each_adjustment_changes_only_its_documented_values(name: str) -> None:
    adj = ADJUSTMENTS[name]
    r = preview(name, START_PARAMS, DEFAULT_BOUNDS)
    touched = {(c.phase, c.param) for c in adj.changes}
    for d in r["differences"]:
        assert (d["phase"], d["param"]) in touched
    for c in adj.changes:
        before = START_PARAMS[c.phase].as_tuple()[PARAM_NAMES.index(c.param)]
        want = before + c.amount if c.op == "add" else before * c.amount
        lo, hi = DEFAULT_BOUNDS.arrays()
        i, j = PHASES.index(c.phase), PARAM_NAMES.index(c.param)
        assert r["params"][c.phase][c.param] == pytest.approx(np.clip(want, lo[i, j], hi[i, j]))
    assert not DEFAULT_BOUNDS.violations(ImpedanceParams.from_mapping(r["params"]))


def test_adjustment_directions_and_bounds() -> None:
    more = preview("more_stance_flexion", START_PARAMS, DEFAULT_BOUNDS)["params"]
    less = preview("less_stance_flexion", START_PARAMS, DEFAULT_BOUNDS)["params"]
    assert less["STF"]["theta_e_deg"] < START_PARAMS["STF"].theta_e_deg < more["STF"]["theta_e_deg"]
    far = preview("more_heel_rise", START_PARAMS, DEFAULT_BOUNDS, steps=5)
    assert far["params"]["SWF"]["theta_e_deg"] == 68.0  # 55 + 15 held at the upper bound
    assert far["clamped"] == ["SWF theta_e_deg held at its upper bound 68"]
    with pytest.raises(InvalidInputError):
        preview("more_heel_rise", START_PARAMS, DEFAULT_BOUNDS, steps=0)


def test_plain_language() -> None:
    msg = (
        "STF online learning deactivated: deactivated: cost slope 95% interval below zero "
        "(upper -0.00325)"
    )
    assert clinician_text("early_stop", "STF", msg) == (
        "learning paused for STF (stance flexion): its cost is steadily falling"
    )
    assert phase_label("SWE") == "SWE (swing extension)"
    assert target_text(0.4, 1.0, 1.5, 3.0) == "in target"
    assert target_text(-3.5, 1.0, 1.5, 3.0) == "too little flexion: out by 2.0 deg"
    assert "late by 2.0 %" in target_text(0.0, 5.0, 1.5, 3.0)
    # extension phases are judged at their fullest extension: no "flexion" there
    assert (
        target_text(-3.5, 1.0, 1.5, 3.0, "SWE") == "straightens too far: 2.0 deg beyond the target"
    )
    assert target_text(3.5, 1.0, 1.5, 3.0, "STE") == (
        "does not straighten enough: 2.0 deg more bent than the target"
    )
    assert (
        target_text(0.0, -5.0, 1.5, 3.0, "SWE") == "fullest extension early by 2.0 % of the cycle"
    )
    assert target_text(0.0, 5.0, 1.5, 3.0, "SWF") == "flexion peak late by 2.0 % of the cycle"
    assert clinician_text("estop", None, "x", "clin").startswith("EMERGENCY STOP by clin")


def test_the_patient_walks_with_their_body() -> None:
    rec = {"body_mass_kg": 62.0, "height_m": 1.6, "side": "left", "cadence_steps_per_min": 100.0}
    spec = SessionSpec(patient_id="p", plant=SimPlantSpec(preset="heavy_tall", pace=None))
    filled = with_patient_body(spec, rec)
    assert isinstance(filled.plant, SimPlantSpec) and filled.plant.body is not None
    plant = make_plant(filled.plant)
    try:
        person = plant.patient  # type: ignore[attr-defined]
        assert (person.body_mass_kg, person.height_m, person.side) == (62.0, 1.6, "left")
        assert person.cadence_steps_per_min == 100.0
        assert person.knee_scale == PRESETS["heavy_tall"].knee_scale  # gait style kept
    finally:
        plant.stop()
    assert "62 kg" in describe_walker(filled.plant) and "left side" in describe_walker(filled.plant)
    partial = body_of("default", {"side": "left"})
    assert partial.side == "left" and partial.body_mass_kg == PRESETS["default"].body_mass_kg
    assert partial.from_patient == ["side"]
    with pytest.raises(ConflictError, match="body_mass_kg"):
        body_of("default", {"body_mass_kg": 30.0})
    off = SessionSpec(patient_id="p", plant=SimPlantSpec(use_patient_body=False))
    assert with_patient_body(off, rec).plant.body is None  # type: ignore[union-attr]
    assert "as defined" in describe_walker(SimPlantSpec(use_patient_body=False))


def test_approve_mode_off_never_leaves_a_proposal_waiting(harness: Any) -> None:
    """Approve mode turned off at any moment (here straight into the engine's mailbox, as if
    the manager had seen no proposal yet): the session runs on, whether the change reaches
    the engine before it proposes (no proposal) or while the proposal waits (applied, with an
    event saying why)."""

    h = harness(delay_s=0.01)
    s = h.manager.create(h.spec(approve_mode=True, max_updates=40), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    w = h.manager._worker(sid)
    assert w is not None
    w.control.set(approve_mode=False)
    wait_for(lambda: h.manager.get(sid)["update_index"] >= 4, 60, what="4 updates")
    got = h.manager.get(sid)
    assert got["update_index"] >= 4 and got["proposal"] is None
    assert got["approve_mode"] is False
    msgs = [e["message"] for e in h.store.list_events(sid) if e["kind"] == "approved"]
    assert all("turned off" in m for m in msgs)
    h.manager.stop(sid, "tester")
