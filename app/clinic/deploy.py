"""Deploying the result (docs/dev/app.md "Deploying the result"): after a successful or stopped
session the clinician chooses what the knee keeps, reviewing the values first.

The choices (options()):
- `tuned`: the parameters in force at the end (an override included; a proposal still
  waiting is not part of them), as the plant reported it held them;
- `best`: the set walked during the best update seen: most tuned phases in target, then the
  lowest summed cost;
- `start`: the set the session started on (its `started` event; the spec's initial set).

The engine has already left the knee walking on the `tuned` set (plant.protocol.hold). The
manager's deploy() reaches the plant again, applies the chosen set, writes it as the knee's
everyday set where the device can store one (capability everyday_set), and records a
`deployed` event naming what the plant reports it holds and how long it lasts.
"""

from __future__ import annotations

from typing import Any, Final

from app.clinic.knee import CHOICES, LASTS
from app.clinic.visits import final_params
from app.errors import ConflictError, InvalidInputError
from app.paramtext import params_text
from app.storage.store import Store
from plant.protocol import EVERYDAY_SET, Plant, hold
from plant.types import ImpedanceParams

DEPLOYABLE: Final[tuple[str, ...]] = ("succeeded", "stopped")


def start_set(store: Store, sid: str) -> dict[str, dict[str, float]] | None:
    """The set the session started on: its first `started` event, else the spec's."""
    rows = store.rows(
        "SELECT details_json FROM events WHERE session_id = ? AND kind = 'started' "
        "ORDER BY id LIMIT 1",
        (sid,),
    )
    knee = (rows[0].get("details") or {}).get("knee_params") if rows else None
    if isinstance(knee, dict):
        return knee
    initial = store.get_session(sid)["spec"].get("initial_params")
    return initial if isinstance(initial, dict) else None


def end_set(store: Store, sid: str) -> dict[str, dict[str, float]] | None:
    """The set in force at the end (an override included): what the plant reported it held
    when the session succeeded or stopped."""
    rows = store.rows(
        "SELECT details_json FROM events WHERE session_id = ? AND kind IN ('succeeded', "
        "'stopped') ORDER BY id DESC LIMIT 1",
        (sid,),
    )
    knee = (rows[0].get("details") or {}).get("knee_params") if rows else None
    return knee if isinstance(knee, dict) else None


def best_set(
    store: Store, sid: str, start: dict[str, dict[str, float]] | None
) -> tuple[dict[str, dict[str, float]] | None, int | None]:
    """(the set walked in the best update, its index): most tuned phases in target, then the
    lowest summed cost; (None, None) before any update."""
    rows = store.rows(
        "SELECT update_index, phases_json, params_json FROM impedance_updates "
        "WHERE session_id = ? ORDER BY update_index",
        (sid,),
    )
    walked, best, best_k, best_key = start, None, None, None
    for r in rows:
        phases = r["phases"] or {}
        hits = sum(bool(v.get("in_target")) for v in phases.values())
        cost = sum(float(v.get("cost") or 0.0) for v in phases.values())
        key = (hits, -cost)
        if walked is not None and (best_key is None or key > best_key):
            best, best_k, best_key = walked, int(r["update_index"]), key
        walked = r["params"]  # applied after this update: walked in the next one
    return best, best_k


def options(store: Store, sid: str) -> dict[str, Any]:
    """The three choices with their values, for the review dialog."""
    start = start_set(store, sid)
    best, best_k = best_set(store, sid, start)
    tuned = end_set(store, sid) or final_params(store, sid)
    out: dict[str, Any] = {}
    for choice, params, k in (("tuned", tuned, None), ("best", best, best_k), ("start", start, 0)):
        if params is None:
            continue
        out[choice] = {
            "label": CHOICES[choice],
            "params": params,
            "update_index": k,
            "text": params_text(ImpedanceParams.from_mapping(params)),
        }
    return out


def chosen_set(store: Store, sid: str, choice: str, shown: ImpedanceParams) -> ImpedanceParams:
    """The set of `choice`, refused unless the session can deploy and `shown` (what the
    review showed the clinician) equals it."""
    state = store.get_session(sid)["state"]
    if state not in DEPLOYABLE:
        raise ConflictError(
            f"session {sid!r} is {state}: only a succeeded or stopped session deploys a set",
            field="state",
            fix="after an emergency stop the knee keeps its safe set until it is released; "
            "start a new session to tune again",
        )
    if choice not in CHOICES:
        raise InvalidInputError(
            f"unknown choice {choice!r}", field="choice", fix=f"use one of {', '.join(CHOICES)}"
        )
    opts = options(store, sid)
    if choice not in opts:
        raise ConflictError(
            f"session {sid!r} has no {CHOICES[choice]} yet",
            field="choice",
            fix="choose another set",
        )
    params = ImpedanceParams.from_mapping(opts[choice]["params"])
    if shown != params:
        raise InvalidInputError(
            f"the values shown are not the session's {CHOICES[choice]}: nothing deployed",
            field="params",
            fix="reload the session, review the values again and confirm",
        )
    return params


def put_on_knee(plant: Plant, params: ImpedanceParams) -> tuple[ImpedanceParams, str, Any]:
    """Apply `params`, store them as the everyday set where the plant can, and leave the knee
    walking on them. Returns (what the plant reports it holds, how long it lasts (a LASTS
    key), the everyday set the plant reports it stored or None)."""
    bad = plant.describe().bounds.violations(params)
    if bad:
        raise ConflictError(
            "the set is outside this knee's bounds: " + "; ".join(bad),
            field="params",
            fix="choose another set",
        )
    plant.apply(params)
    desc = plant.describe()
    stored = None
    if EVERYDAY_SET in desc.capabilities:
        stored = plant.store_everyday(params)
    held = hold(plant, params)
    if stored is not None:
        lasts = "everyday"
    elif desc.kind == "sim":
        lasts = "simulation"
    else:
        lasts = "until_power_off"
    return held, lasts, stored


def deployed_message(label: str, chosen: ImpedanceParams, held: ImpedanceParams, lasts: str) -> str:
    """The `deployed` event's text: what the knee holds (as the plant reports it)."""
    if held == chosen:
        return f"the knee keeps the {label}: {params_text(held)}; {LASTS[lasts]}"
    return (
        f"the knee did not confirm the {label}; it holds: {params_text(held)}; deploy again "
        "once the knee is linked"
    )


def last_deployed_sim(store: Store, patient_id: str) -> dict[str, dict[str, float]] | None:
    """What the patient's simulated knee was last left on by a deployment (a new simulated
    session starts from it), or None."""
    rows = store.rows(
        "SELECT e.details_json FROM events e JOIN sessions s ON s.id = e.session_id "
        "WHERE s.patient_id = ? AND e.kind = 'deployed' ORDER BY e.id DESC",
        (patient_id,),
    )
    for r in rows:
        d = r.get("details") or {}
        if d.get("lasts") == "simulation" and isinstance(d.get("knee_params"), dict):
            knee: dict[str, dict[str, float]] = d["knee_params"]
            return knee
    return None


def expected_lasts(store: Store, sid: str) -> str | None:
    """How long a deployed set will last on this session's knee (a LASTS key), from what the
    plant declared when the session started; None when unknown."""
    rows = store.rows(
        "SELECT details_json FROM events WHERE session_id = ? AND kind = 'started' "
        "ORDER BY id DESC LIMIT 1",
        (sid,),
    )
    d = (rows[0].get("details") or {}) if rows else {}
    kind, caps = d.get("plant_kind"), d.get("capabilities")
    if kind is None or not isinstance(caps, list):
        return None
    if EVERYDAY_SET in caps:
        return "everyday"
    return "simulation" if kind == "sim" else "until_power_off"
