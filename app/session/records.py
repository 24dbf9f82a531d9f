"""Rows and messages of one impedance update: what the engine commits and publishes.

commit_update() writes the update row, the completed samples, the gait cycles, the events,
the online policies and the resumable engine state in one transaction, so a crash either
keeps the whole update or none of it; the engine applies the next parameters only after it.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.bus import Bus
from app.clinic.wording import clinician_text
from app.session.observe import Observation
from app.session.phase_tuner import PhaseTuner
from app.session.specs import SessionSpec
from app.session.vocabulary import event_kind, session_state
from app.storage.jsoncol import dumps
from app.storage.store import Store, new_id
from plant.types import PHASES, GaitCycle, ImpedanceParams
from tuner.features import resample_cycle

log = logging.getLogger(__name__)


@dataclass
class Step:
    """The outcome of one update, made by app.session.decide.decide."""

    obs: Observation
    x: dict[str, np.ndarray] = field(default_factory=dict)
    u: dict[str, np.ndarray] = field(default_factory=dict)
    g: dict[str, float] = field(default_factory=dict)
    samples: dict[str, dict[str, Any] | None] = field(default_factory=dict)
    policy_updated: dict[str, bool] = field(default_factory=dict)
    events: list[tuple[str, str | None, str]] = field(default_factory=list)
    params: ImpedanceParams | None = None
    proposed: ImpedanceParams | None = None
    tuners: Sequence[PhaseTuner] = ()
    target_revision: int = 0  # the session target's revision the update was measured against
    reach: tuple[str, dict[str, Any]] | None = None  # an out_of_reach event: message, details
    model: dict[str, Any] | None = None  # the session model's step, when it proposed this one
    # back to the best walked set (app.session.decide back_to): best_update, best_cost,
    # recent_cost
    returned: dict[str, float | None] | None = None


def event(
    sid: str,
    k: int,
    kind: str,
    message: str,
    actor: str,
    phase: str | None = None,
    details: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """An events row (also the body of the published event message)."""
    return {
        "session_id": sid,
        "update_index": k,
        "kind": str(event_kind(kind)),
        "phase": phase,
        "actor": actor,
        "message": message,
        "details": details or {},
        "created_at": time.time(),
    }


def publish_event(bus: Bus, ev: dict[str, Any]) -> None:
    bus.publish(
        ev["session_id"],
        {
            "type": "event",
            "kind": ev["kind"],
            "phase": ev["phase"],
            "actor": ev["actor"],
            "message": ev["message"],
            "text": clinician_text(ev["kind"], ev["phase"], ev["message"], ev["actor"]),
            "update_index": ev["update_index"],
        },
    )


def set_state(
    store: Store,
    sid: str,
    state: str,
    reason: str | None,
    started: bool = False,
    ended: bool = False,
) -> None:
    fields: dict[str, Any] = {"state": str(session_state(state)), "reason": reason}
    now = time.time()
    if started:
        fields["started_at"] = now
    if ended:
        fields["ended_at"] = now
    with store.transaction() as db:
        store.set_session(db, sid, **fields)


def save_engine(store: Store, sid: str, snapshot: dict[str, Any]) -> None:
    with store.transaction() as db:
        store.set_session(db, sid, engine=snapshot)


def approve_update(
    store: Store, sid: str, k: int, params: ImpedanceParams, snapshot: dict[str, Any]
) -> None:
    """Record approved parameters as those applied after update k (before applying them)."""
    with store.transaction() as db:
        db.execute(
            "UPDATE impedance_updates SET params_json = ? "
            "WHERE session_id = ? AND update_index = ?",
            (dumps(params.to_mapping()), sid, k),
        )
        store.set_session(db, sid, engine=snapshot)


def phase_payload(step: Step, i: int) -> dict[str, Any]:
    """The per-phase body of an update (message and stored row alike)."""
    t = step.tuners[i]
    name = t.name
    o = step.obs
    assert step.params is not None
    learner = t.learner
    who = proposer(step, t)
    returned = step.returned if who == "best_set" else None
    return {
        "params": dict(
            zip(
                ("k_nm_per_deg", "theta_e_deg", "c_nms_per_deg"),
                step.params[name].as_tuple(),
                strict=True,
            )
        ),
        "peak_angle_deg": float(o.features.peak_angle_deg[i]),
        "peak_time_pct": 100.0 * float(o.features.peak_time_frac[i]),
        "peak_error_deg": float(o.peak_error_deg[i]),
        "time_error_pct": 100.0 * float(o.time_error_frac[i]),
        "x": step.x[name].tolist(),
        "u": step.u[name].tolist(),
        "cost": step.g[name],
        "in_target": bool(t.history[-1]),
        "in_target_count": t.in_target_count(),
        "window": 10,
        "status": t.status,
        "policy_updates": t.policy_updates,
        "policy_updated": bool(step.policy_updated.get(name, False)),
        "learning_active": None if learner is None else bool(learner.learning_active),
        "features": t.features,
        "proposer": who,
        "model": model_payload(step.model, name)
        if returned is None
        else {"kind": "best_set", **returned},
    }


def model_payload(model: dict[str, Any] | None, phase: str) -> dict[str, Any] | None:
    """The session model's step as one phase's row shows it: the step's figures and the
    phase's fitted and predicted errors."""
    if model is None:
        return None
    common = {k: v for k, v in model.items() if k != "phases"}
    return {**common, **model["phases"].get(phase, {})}


def proposer(step: Step, t: PhaseTuner) -> str:
    """What chose this phase's next parameters: "safety_reset", "best_set" (back to the
    session's best walked set, tuner.rules.back_to_best), "session_model" (all 12
    parameters, tuner.session_model), "hold" (successful, or not tuned) or "policy" (its
    PICE learner)."""
    if t.last_reset:
        return "safety_reset"
    if step.returned is not None and t.tune and not t.success:
        return "best_set"
    if step.model is not None:
        return "session_model"
    if not t.tune or t.success or t.learner is None:
        return "hold"
    return "policy"


def cycle_end_wall_s(cycles: Sequence[GaitCycle], walk_end_wall_s: float) -> list[float]:
    """Wall time (Unix s) at which each cycle ended: the walk returned when the last one did;
    earlier ones ended earlier by their plant-time difference (exact for real-time plants)."""
    if not cycles:
        return []
    last = float(cycles[-1].t_s[-1])
    return [walk_end_wall_s - (last - float(c.t_s[-1])) for c in cycles]


def _finite(x: Any) -> float:
    """x as a float, 0.0 when it is not a finite number (NOT NULL columns; such a cycle is
    flagged implausible and its raw arrays are kept, NaN and inf as null)."""
    try:
        v = float(x)
    except (TypeError, ValueError, OverflowError):
        return 0.0
    return v if np.isfinite(v) else 0.0


def _cycle_row(sid: str, k: int, c: GaitCycle, t_end: float) -> dict[str, Any]:
    return {
        "session_id": sid,
        "update_index": k,
        "cycle_index": int(c.index),
        "duration_s": _finite(c.duration_s),
        "flags_json": dumps(sorted(c.flags)),
        "t_s_json": dumps(c.t_s),
        "knee_angle_deg_json": dumps(c.knee_angle_deg),
        "knee_velocity_deg_s_json": dumps(c.knee_velocity_deg_s),
        "load_n_json": dumps(c.load_n),
        "phase_json": dumps(np.asarray(c.phase).tolist()),
        "body_weight_n": _finite(c.body_weight_n),
        "t_end_wall_s": t_end,
    }


def commit_update(
    store: Store,
    sid: str,
    patient_id: str,
    spec: SessionSpec,
    k: int,
    step: Step,
    cycles: Sequence[GaitCycle],
    snapshot: dict[str, Any],
    cycle_ends_wall_s: Sequence[float] | None = None,
) -> None:
    """Write the whole update in one BEGIN IMMEDIATE transaction.

    cycle_ends_wall_s: wall time (Unix s) at which each cycle was reported; estimated from
    the plant's timestamps when absent.
    """
    now = time.time()
    phases = {t.name: phase_payload(step, i) for i, t in enumerate(step.tuners)}
    assert step.params is not None
    with store.transaction() as db:
        store.insert(
            db,
            "impedance_updates",
            {
                "session_id": sid,
                "update_index": k,
                "phases_json": dumps(phases),
                "params_json": dumps(step.params.to_mapping()),
                "proposed_json": None
                if step.proposed is None
                else dumps(step.proposed.to_mapping()),
                "created_at": now,
            },
        )
        for t in step.tuners:
            s = step.samples.get(t.name)
            if s is None:
                continue
            store.insert(
                db,
                "samples",
                {
                    "session_id": sid,
                    "patient_id": patient_id,
                    "mode": spec.mode,
                    "phase": t.name,
                    "update_index": k,
                    "features": t.features,
                    "x_json": dumps(s["x"]),
                    "u_json": dumps(s["u"]),
                    "g": float(s["g"]),
                    "x_next_json": dumps(s["x_next"]),
                    "u_next_json": None if s["u_next"] is None else dumps(s["u_next"]),
                    "usable": int(bool(s["usable"])),
                    "created_at": now,
                },
            )
            if step.policy_updated.get(t.name) and t.learner is not None:
                store.insert(
                    db,
                    "policies",
                    {
                        "id": new_id(),
                        "kind": "online",
                        "session_id": sid,
                        "phase": t.name,
                        "update_index": k,
                        "iteration": t.policy_updates,
                        "data_json": dumps(
                            {
                                "H": np.asarray(getattr(t.learner, "H", None)).tolist(),
                                "features": t.features,
                            }
                        ),
                        "created_at": now,
                    },
                )
        ends = cycle_end_wall_s(cycles, now) if cycle_ends_wall_s is None else cycle_ends_wall_s
        for c, t_end in zip(cycles, ends, strict=True):
            store.insert(db, "gait_cycles", _cycle_row(sid, k, c, t_end))
        for kind, phase, message in step.events:
            store.add_event(db, event(sid, k, kind, message, "tuner", phase))
        if step.reach is not None:
            text, found = step.reach
            store.add_event(db, event(sid, k, "out_of_reach", text, "tuner", None, found))
        store.set_session(db, sid, update_index=k, engine=snapshot)


def cycle_message(k: int, c: GaitCycle, t_end_wall_s: float) -> dict[str, Any]:
    """The `cycle` message of docs/dev/stream-messages.md (profile resampled to 101 points)."""
    pct = np.linspace(0.0, 100.0, 101)
    z = np.linspace(0.0, 1.0, c.n_samples)
    ph = np.asarray(c.phase)[np.clip(np.searchsorted(z, pct / 100.0), 0, c.n_samples - 1)]
    return {
        "type": "cycle",
        "update_index": k,
        "cycle_index": int(c.index),
        "duration_s": float(c.duration_s),
        "flags": sorted(c.flags),
        "pct": pct,
        "knee_angle_deg": resample_cycle(c.knee_angle_deg, 101, c.t_s),
        "phase": ph.astype(int),
        "t_cycle_end_s": t_end_wall_s,
    }


def publish_cycle(bus: Bus, sid: str, k: int, c: GaitCycle, t_end_wall_s: float) -> None:
    """Publish one gait cycle as soon as the plant reports it (display only; the tuner's
    sample is committed with the whole update). A cycle that cannot be drawn is skipped."""
    try:
        msg = cycle_message(k, c, t_end_wall_s)
    except Exception as e:  # display only: no cycle content may end a session
        log.warning("cycle %s not published: %s", c.index, e)
        return
    bus.publish(sid, msg)


def flag_cycle(c: GaitCycle, flag: str) -> GaitCycle:
    """The same cycle with one more flag."""
    return dataclasses.replace(c, flags=c.flags | {flag})


def store_cycle(store: Store, sid: str, k: int, c: GaitCycle, t_end_wall_s: float) -> None:
    """Store one cycle on its own (an implausible one: it never joins an update)."""
    with store.transaction() as db:
        store.insert(db, "gait_cycles", _cycle_row(sid, k, c, t_end_wall_s))


def publish_safety(bus: Bus, sid: str, linked: bool, latched: bool, confirmed: bool | None) -> None:
    """The `safety` message of docs/dev/stream-messages.md: the link / latch indicator."""
    bus.publish(
        sid,
        {
            "type": "safety",
            "link": "linked" if linked else "lost",
            "latched": bool(latched),
            "confirmed": confirmed,
        },
    )


def publish_update(bus: Bus, sid: str, k: int, step: Step) -> None:
    """Publish the update and event messages of a committed update (its cycles went live)."""
    assert step.params is not None
    bus.publish(
        sid,
        {
            "type": "update",
            "update_index": k,
            "phases": {t.name: phase_payload(step, i) for i, t in enumerate(step.tuners)},
            "params": step.params.to_mapping(),
            "proposed": None if step.proposed is None else step.proposed.to_mapping(),
            "target_revision": step.target_revision,
        },
    )
    if step.reach is not None:
        text, found = step.reach
        publish_event(bus, event(sid, k, "out_of_reach", text, "tuner", None, found))
    for kind, phase, message in step.events:
        bus.publish(
            sid,
            {
                "type": "event",
                "kind": kind,
                "phase": phase,
                "actor": "tuner",
                "message": message,
                "text": clinician_text(kind, phase, message, "tuner"),
                "update_index": k,
            },
        )


__all__ = [
    "PHASES",
    "Step",
    "commit_update",
    "event",
    "publish_cycle",
    "publish_event",
    "publish_update",
    "save_engine",
    "set_state",
]
