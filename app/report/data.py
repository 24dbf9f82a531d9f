"""Everything the session report shows, gathered from storage into one plain dict.

Sections: identity (patient, session, visit, dates, duration, plant, mode, who ran it), the
patient's clinical record (app.clinic.record) and which of it the simulated walker does not model,
the knee profile at the start (first update) and at the end (last update) beside the
normative band and the target boxes, per phase the errors, updates to success, policy
updates and the initial and final parameters, what the knee was left on (as the plant
reported it), the parameters that reached or came near a bound of the plant, the cost curves,
the clinician actions (emergency stops, overrides, approvals, approve-mode changes: who and
when), every set of values approved, edited, typed or rejected, the notes, the session's
target and who set it, how a virtual twin chose the start, and the patient's visits over
time with the knee Gait Variable Score of each (tuner.gvs).
"""

from __future__ import annotations

from typing import Any

from app.clinic.deploy import start_set
from app.clinic.knee import knee_record
from app.clinic.notes import list_notes
from app.clinic.record import describe_unmodelled, display_rows
from app.clinic.visits import compare_visits, final_params, knee_left_on, mean_profile
from app.clinic.wording import NEAR_LIMIT_FRACTION, PHASE_NAMES, clinician_text, target_text
from app.storage import targets as stored_targets
from app.storage.store import Store
from plant.types import PARAM_NAMES, PHASES, ParamBounds
from tuner.gvs import CITATION as GVS_CITATION
from tuner.gvs import band_gvs_deg, knee_gvs_deg
from tuner.normative import CITATION, load_curve, target_time_features
from tuner.target import Target

ACTION_EVENTS = (
    "estop",
    "override",
    "approved",
    "rejected",
    "safety_reset",
    "fault",
    "link_lost",
    "started",
    "stopped",
    "paused",
    "resumed",
    "out_of_reach",
    "succeeded",
    "failed",
    "deployed",
    "estop_released",
)
ACTION_AUDIT = (
    "session.approve_mode",
    "session.note_add",
    "session.note_edit",
    "session.export",
    "session.report",
    "session.target_set",
)
"""Audit actions listed beside the events (the others are events already)."""
VALUE_EVENTS = {
    "approved": "approved",
    "rejected": "rejected",
    "override": "typed (override)",
}
"""Events that carry the 12 values a clinician decided on (details.params), and what the
report calls the decision ("approved" becomes "edited" when the values differ from the
proposal, details.proposed)."""
IN_FORCE_TEXT = "the parameters in force (the session has not ended)"
"""What the knee is on before the plant reported anything at an end (app.clinic.knee)."""


def target_boxes(curve_name: str) -> list[dict[str, Any]]:
    """Per phase: the normative peak (deg, % of cycle) and its target box (peak +/-
    1.5 deg, time +/- 3 % of the cycle): the default target's (tuner.target) boxes."""
    return stored_targets.describe(Target(), target_time_features(load_curve(curve_name)))


def _profile(store: Store, sid: str, k: int) -> list[float] | None:
    rows = store.rows(
        "SELECT flags_json, t_s_json, knee_angle_deg_json FROM gait_cycles "
        "WHERE session_id = ? AND update_index = ? ORDER BY id",
        (sid, k),
    )
    return mean_profile(rows)


def _initial_params(
    store: Store, sid: str, spec: dict[str, Any]
) -> dict[str, dict[str, float]] | None:
    started = start_set(store, sid)  # what the plant took at the start
    if started is not None:
        return started
    if spec.get("initial_params"):
        return spec["initial_params"]
    if (spec.get("plant") or {}).get("kind") == "sim":
        from sim.params import START_PARAMS

        return START_PARAMS.to_mapping()
    return None  # a device starts from its own safe set


def _plant_text(plant: dict[str, Any]) -> str:
    if plant.get("kind") != "sim":
        return f"device at {plant.get('address', '?')}"
    from app.session.simbody import describe_walker
    from app.session.specs import SimPlantSpec

    return "simulated walker: " + describe_walker(SimPlantSpec.model_validate(plant))


def _start_text(events: list[Any]) -> str | None:
    """How the session's start was chosen when a virtual twin chose it (app.session.twin),
    from its twin_ready event; None for a session without twin."""
    ready = [e for e in events if e["kind"] == "twin_ready"]
    if not ready:
        return None
    d = ready[-1]["details"] or {}
    if not d.get("accepted"):
        why = d.get("reason") or d.get("error") or "no result"
        return f"virtual twin not used ({why}): the entered initial parameters"
    pol = ", ".join(d.get("policy_phases") or []) or "none"
    return (
        f"virtual twin of the patient record: {d.get('evaluations')} parameter sets tried, "
        f"score {d.get('start_score')} -> {d.get('score')} (0 = in target with margin); "
        f"its set is the initial one; pre-trained on the twin: {pol}"
    )


def _bounds(plant: dict[str, Any]) -> ParamBounds | None:
    """The plant's bounds when known after the fact (a sim plant's; a device declares its
    own only while connected, and they are not stored with the session)."""
    if plant.get("kind") != "sim":
        return None
    from app.session.plants import bounds_for
    from app.session.specs import SimPlantSpec

    return bounds_for(SimPlantSpec.model_validate(plant))


def limit_history(
    bounds: ParamBounds | None, history: list[tuple[int, dict[str, Any]]]
) -> list[dict[str, Any]] | None:
    """Per phase and parameter that reached ("at") or came within NEAR_LIMIT_FRACTION of its
    range ("near") a bound in any parameter set of history ((update index, mapping) pairs,
    in order): the bound, how many sets and the first update, and the last set's value and
    whether it ends there. None when the bounds are not known."""
    if bounds is None:
        return None
    lo, hi = bounds.arrays()
    out = []
    for i, p in enumerate(PHASES):
        for j, name in enumerate(PARAM_NAMES):
            span = float(hi[i, j] - lo[i, j])
            for side, bound in (("lower", float(lo[i, j])), ("upper", float(hi[i, j]))):
                hits = []
                for k, params in history:
                    v = float(((params or {}).get(p) or {}).get(name, float("nan")))
                    gap = abs(v - bound)
                    if gap <= NEAR_LIMIT_FRACTION * span:
                        hits.append((k, v, "at" if gap <= 1e-9 * max(span, 1.0) else "near"))
                if not hits:
                    continue
                last_v = float(((history[-1][1] or {}).get(p) or {}).get(name, float("nan")))
                out.append(
                    {
                        "phase": p,
                        "param": name,
                        "side": side,
                        "bound": bound,
                        "range": [float(lo[i, j]), float(hi[i, j])],
                        "sets": len(hits),
                        "first_update": hits[0][0],
                        "reached": any(h[2] == "at" for h in hits),
                        "final_value": last_v,
                        "ends_there": abs(last_v - bound) <= NEAR_LIMIT_FRACTION * span,
                    }
                )
    return out


def decisions(events: list[Any]) -> list[dict[str, Any]]:
    """Every set of values a clinician approved, edited, typed or rejected, with the values
    applied (or kept, for a rejection) and the proposal's values where there was one."""
    out = []
    for e in events:
        what = VALUE_EVENTS.get(e["kind"])
        d = e.get("details") or {}
        if what is None or not d.get("params"):
            continue
        if e["kind"] == "approved" and d.get("proposed") and d["proposed"] != d["params"]:
            what = "edited and approved"
        out.append(
            {
                "when": e["created_at"],
                "who": e["actor"],
                "what": what,
                "update_index": e["update_index"],
                "params": d["params"],
                "proposed": d.get("proposed"),
            }
        )
    return out


def visits_over_time(store: Store, patient_id: str) -> list[dict[str, Any]]:
    """The patient's visits for the report: date, clinician, reason, sessions, updates,
    outcome and the knee GVS with its band (compare_visits without the curves)."""
    keep = [
        *("visit_id", "visit_date", "clinician", "reason", "updates", "succeeded"),
        *("carried_forward", "target_curve", "gvs_deg", "band_gvs_deg", "knee_params"),
    ]
    rows = []
    for v in compare_visits(store, patient_id)["visits"]:
        row = {k: v[k] for k in keep}
        row["sessions"] = [x["session_id"] for x in v["sessions"]]
        rows.append(row)
    return rows


def gather(store: Store, sid: str) -> dict[str, Any]:
    """The report's content (see the module docstring)."""
    s = store.get_session(sid)
    spec = s["spec"]
    patient = store.get_patient(s["patient_id"])
    updates = store.list_updates(sid)
    events = store.list_events(sid)
    audit = store.list_audit(sid)
    started_by = next((e["actor"] for e in events if e["kind"] == "started"), s["created_by"])
    end = s["ended_at"] or (updates[-1]["created_at"] if updates else None)
    started = s["started_at"]
    duration_s = (end - started) if (end and started) else None
    target = stored_targets.current(store, sid)[0]  # the one the tuner used last
    success_at: dict[str, int | None] = dict.fromkeys(PHASES)
    for e in events:
        if e["kind"] == "phase_success" and e["phase"] in success_at:
            success_at[e["phase"]] = success_at[e["phase"]] or e["update_index"]
    last = updates[-1]["phases"] if updates else {}
    first = updates[0]["phases"] if updates else {}
    init = _initial_params(store, sid, spec)
    knee = knee_record(store, sid)
    # what the plant reported the knee was left on (a deployment, the set kept at a stop or
    # success, the safe set after a failure or an e-stop); the tuner's last set before any end
    fin = knee["knee_params"] if knee is not None else final_params(store, sid)
    phases = []
    for p in PHASES:
        lp, fp = last.get(p) or {}, first.get(p) or {}
        phases.append(
            {
                "phase": p,
                "name": PHASE_NAMES[p],
                "tuned": (spec.get("phases") or {}).get(p, {}).get("tune", True),
                "first_peak_error_deg": fp.get("peak_error_deg"),
                "first_time_error_pct": fp.get("time_error_pct"),
                "peak_error_deg": lp.get("peak_error_deg"),
                "time_error_pct": lp.get("time_error_pct"),
                "target_text": target_text(
                    lp.get("peak_error_deg"),
                    lp.get("time_error_pct"),
                    target.phase(p).peak_tol_deg,
                    100.0 * target.phase(p).timing_tol_frac,
                    p,
                ),
                "status": lp.get("status"),
                "in_target_count": lp.get("in_target_count"),
                "updates_to_success": success_at[p],
                "policy_updates": lp.get("policy_updates", 0),
                "initial": None if init is None else init.get(p),
                "final": None if fin is None else fin.get(p),
            }
        )
    actions: list[dict[str, Any]] = [
        {
            "when": e["created_at"],
            "who": e["actor"],
            "what": e["kind"],
            "text": clinician_text(e["kind"], e["phase"], e["message"], e["actor"]),
            "update_index": e["update_index"],
        }
        for e in events
        if e["kind"] in ACTION_EVENTS
    ]
    actions += [
        {
            "when": a["ts"],
            "who": a["actor"],
            "what": a["action"].removeprefix("session."),
            "text": _audit_text(a),
            "update_index": None,
        }
        for a in audit
        if a["action"] in ACTION_AUDIT
    ]
    actions.sort(key=lambda r: r["when"])
    curve = spec.get("target_curve", "adult_natural")
    nc = load_curve(curve)
    plant = spec.get("plant") or {}
    left = knee_left_on(store, dict(s))
    history: list[tuple[int, dict[str, Any]]] = [(0, init)] if init else []
    history += [(u["update_index"], u["params"]) for u in updates]
    history += [(e["update_index"], e["details"]["params"]) for e in events
                if e["kind"] == "override" and (e.get("details") or {}).get("params")]  # fmt: skip
    history.sort(key=lambda h: h[0])
    if left["params"] and left["source"] == "deployed":  # a safe set is the plant's own
        history.append((len(updates), left["params"]))
    profile_end = _profile(store, sid, updates[-1]["update_index"]) if updates else None
    visit = store.rows("SELECT * FROM visits WHERE id = ?", (s["visit_id"],))
    record = patient.get("clinical") or {}
    return {
        "patient": patient,
        "session": s,
        "visit": visit[0] if visit else None,
        "clinical": display_rows(record),
        "not_modelled": describe_unmodelled(record) if plant.get("kind") == "sim" else [],
        # one record of what the knee holds: the plant's report (app.clinic.knee) with its
        # words, or the parameters in force while the session has not ended
        "knee_left_on": {
            "params": left["params"],
            "source": left["source"],
            "text": IN_FORCE_TEXT if knee is None else knee["text"],
        },
        "limit_history": limit_history(_bounds(plant), history),
        "decisions": decisions(events),
        "gvs": {
            "gvs_deg": None if profile_end is None else knee_gvs_deg(profile_end, nc),
            "band_gvs_deg": band_gvs_deg(nc),
            "citation": GVS_CITATION,
        },
        "visits": visits_over_time(store, s["patient_id"]),
        "plant_text": _plant_text(spec.get("plant") or {}),
        "start_text": _start_text(events),
        "mode": spec.get("mode", s["mode"]),
        "started_by": started_by,
        "duration_s": duration_s,
        "n_updates": len(updates),
        "curve": {
            "name": nc.name,
            "pct": nc.pct.tolist(),
            "mean_deg": nc.mean_deg.tolist(),
            "sd_deg": nc.sd_deg.tolist(),
            "targets": stored_targets.describe(target, target_time_features(nc)),
            "citation": CITATION,
        },
        "profile_start": _profile(store, sid, updates[0]["update_index"]) if updates else None,
        "profile_end": profile_end,
        "phases": phases,
        "costs": {
            p: [(u["update_index"], (u["phases"].get(p) or {}).get("cost")) for u in updates]
            for p in PHASES
        },
        "policy_marks": {
            p: [
                u["update_index"]
                for u in updates
                if (u["phases"].get(p) or {}).get("policy_updated")
            ]
            for p in PHASES
        },
        "actions": actions,
        "notes": list_notes(store, sid),
        "target_history": stored_targets.history(store, sid),
    }


AUDIT_TEXT = {
    "note_add": "added a note",
    "note_edit": "edited a note",
    "report": "downloaded this report ({format})",
    "export": "exported the session data ({format})",
}
"""The report's sentence for an audited action ({format}: the file format it produced)."""


def _audit_text(a: dict[str, Any]) -> str:
    d = a.get("details") or {}
    act = a["action"].removeprefix("session.")
    if act == "target_set":
        pref = f' (patient: "{d["preference"]}")' if d.get("preference") else ""
        return (
            f"set the target, revision {d.get('revision')} ({d.get('source')}): "
            f"{d.get('reason')}{pref}"
        )
    if act == "approve_mode":
        on = "on" if d.get("on") else "off"
        pend = d.get("pending")
        done = {
            "approve": "the waiting proposal applied",
            "reject": "the waiting proposal rejected",
        }
        return f"approve mode turned {on}" + (f" ({done[pend]})" if pend in done else "")
    text = AUDIT_TEXT.get(act)
    return act if text is None else text.format(format=d.get("format", "?"))
