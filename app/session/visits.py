"""Visits over time: a session's final parameters and learned policy carried into the next
session, and the comparison of a patient's visits.

final_params() are the parameters applied after the last committed update (an approved or
edited proposal included; a waiting one not), else the session's initial parameters.
carry_policy() stores the session's learned Q of every tuned phase as a policy set of kind
"session" (same shape as an offline pre-trained set: data.phases[phase] = {H, constant,
features}), so a new session can start from it with initial_policy "pretrained".
compare_visits() gives, per session of a patient: date, state, updates needed, final
parameters, what the plant reported the knee was left on (`knee`: app.session.knee) and the
mean knee profile of its last update (101 points, % of the cycle).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from app.errors import ConflictError
from app.session.knee import knee_record
from app.storage.jsoncol import dumps
from app.storage.store import Store, new_id
from plant.types import PHASES
from tuner.features import resample_cycle

PROFILE_POINTS = 101


def final_params(store: Store, sid: str) -> dict[str, dict[str, float]] | None:
    """Parameters in force at the end of the session (see module docstring)."""
    rows = store.rows(
        "SELECT params_json FROM impedance_updates WHERE session_id = ? "
        "ORDER BY update_index DESC LIMIT 1",
        (sid,),
    )
    if rows:
        return rows[0]["params"]
    spec = store.get_session(sid)["spec"]
    return spec.get("initial_params")


def start_from(store: Store, sid: str) -> dict[str, Any]:
    """What a new session needs to continue from sid: its final parameters, its spec's
    plant, mode and phase options, and whether a learned policy can be carried over."""
    s = store.get_session(sid)
    spec = s["spec"]
    state = store.engine_state(sid) or {}
    learned = [p for p, d in (state.get("phases") or {}).items() if d.get("learner")]
    plant = {k: v for k, v in (spec.get("plant") or {}).items() if k != "pairing_key"}
    return {
        "session_id": sid,
        "patient_id": s["patient_id"],
        "initial_params": final_params(store, sid),
        "mode": spec.get("mode"),
        "target_curve": spec.get("target_curve"),
        "plant": plant,  # a device's pairing key is never sent back
        "phases": spec.get("phases"),
        "policy_phases": learned,
    }


def carry_policy(store: Store, sid: str, actor: str) -> str:
    """Store the session's final learned Q per tuned phase as a "session" policy set and
    return its id (ConflictError when the session has not learned anything yet)."""
    s = store.get_session(sid)
    state = store.engine_state(sid) or {}
    phases: dict[str, Any] = {}
    for p, d in (state.get("phases") or {}).items():
        learner = d.get("learner")
        if not learner:
            continue
        features = (s["spec"].get("phases") or {}).get(p, {}).get("features", "time")
        phases[p] = {
            "H": learner["H"],
            "constant": float(learner.get("constant", 0.0)),
            "features": features,
            "policy_updates": int(learner.get("policy_updates", 0)),
        }
    if not phases:
        raise ConflictError(
            f"session {sid!r} has no learned policy yet",
            field="session_id",
            fix="start from its final parameters only, or run at least one update first",
        )
    pid = new_id()
    with store.transaction() as db:
        store.insert(
            db,
            "policies",
            {
                "id": pid,
                "kind": "session",
                "session_id": sid,
                "phase": None,
                "update_index": s["update_index"],
                "iteration": max(v["policy_updates"] for v in phases.values()),
                "data_json": dumps(
                    {"phases": phases, "name": f"final policy of session {sid[:8]}"}
                ),
                "created_at": time.time(),
            },
        )
    store.audit(actor, "policy.carry", pid, {"session_id": sid})
    return pid


def last_profile(store: Store, sid: str) -> list[float] | None:
    """Mean knee angle (deg, 101 points over the cycle) of the unflagged cycles of the
    session's last walked update (all of its cycles when every one is flagged)."""
    rows = store.rows(
        "SELECT update_index, flags_json, t_s_json, knee_angle_deg_json FROM gait_cycles "
        "WHERE session_id = ? AND update_index = (SELECT max(update_index) FROM gait_cycles "
        "WHERE session_id = ?) ORDER BY id",
        (sid, sid),
    )
    return mean_profile(rows)


def mean_profile(rows: list[dict[str, Any]]) -> list[float] | None:
    """Mean of decoded gait_cycles rows resampled to PROFILE_POINTS (clean cycles first)."""
    if not rows:
        return None
    clean = [r for r in rows if not r.get("flags")] or rows
    curves = [
        resample_cycle(np.asarray(r["knee_angle_deg"]), PROFILE_POINTS, np.asarray(r["t_s"]))
        for r in clean
    ]
    return [float(v) for v in np.mean(curves, axis=0)]


def compare_visits(store: Store, patient_id: str) -> dict[str, Any]:
    """Every session of the patient, oldest first, with what the visit page compares."""
    store.get_patient(patient_id)
    visits = []
    for s in store.list_sessions(patient_id):
        sid = s["id"]
        ups = store.rows(
            "SELECT update_index, phases_json FROM impedance_updates WHERE session_id = ? "
            "ORDER BY update_index DESC LIMIT 1",
            (sid,),
        )
        last = ups[0]["phases"] if ups else {}
        visits.append(
            {
                "session_id": sid,
                "created_at": s["created_at"],
                "mode": s["mode"],
                "state": s["state"],
                "reason": s["reason"],
                "updates": s["update_index"],
                "succeeded": s["state"] == "succeeded",
                "final_params": final_params(store, sid),
                # what the plant reported the knee was left on (deployed, kept, or safe)
                "knee": knee_record(store, sid),
                "peak_error_deg": {p: (last.get(p) or {}).get("peak_error_deg") for p in PHASES},
                "profile_deg": last_profile(store, sid),
            }
        )
    return {
        "patient_id": patient_id,
        "pct": np.linspace(0, 100, PROFILE_POINTS).tolist(),
        "visits": visits,
    }
