"""The clinician's target of each session (tuner.target), stored as audited revisions.

Each change writes one revision of table session_targets (migration 0006: the whole target,
who, when, why, the patient's own words) and one audit entry (session.target_set, with the
old and the new target) in the same transaction. The latest revision is the session's
target; without one the session uses the normative default. The engine reads the latest
revision before each update, so a change takes effect at the next update and the update's
record names the revision it was measured against.

A new session of a patient starts from the last target of that patient's latest earlier
session that has one (carry_forward: revision 1, source "carried").
"""

from __future__ import annotations

import time
from typing import Any

import sqlite_utils

from app.errors import ConflictError, InvalidInputError
from app.storage.jsoncol import dumps
from app.storage.store import Store
from tuner.features import PHASES, TimeFeatures
from tuner.normative import load_curve, target_time_features
from tuner.state_registry import DEFAULT_STATE_KIND, state_kind
from tuner.target import Target, TargetError

MAX_REASON_CHARS = 500
SOURCES = ("clinician", "carried", "achievable", "default", "symmetry")
_CHANGEABLE = ("created", "running", "paused", "interrupted")


def _text(value: str | None, field: str, required: bool) -> str | None:
    t = "" if value is None else str(value).strip()
    if not t:
        if required:
            raise InvalidInputError(
                f"the {field} is empty",
                field=field,
                fix="say why the target changes (e.g. the patient's preference)",
            )
        return None
    if len(t) > MAX_REASON_CHARS:
        raise InvalidInputError(
            f"the {field} has {len(t)} characters",
            field=field,
            fix=f"keep it under {MAX_REASON_CHARS}",
        )
    return t


def parse_target(mapping: dict[str, Any] | None) -> Target:
    """A Target from its stored or posted mapping; InvalidInputError naming the field."""
    try:
        return Target.from_mapping(mapping)
    except TargetError as e:
        raise InvalidInputError(e.message, field=e.field, fix=e.fix) from None
    except TypeError as e:
        raise InvalidInputError(
            f"the target is malformed ({e})",
            field="target",
            fix="give {phase: {field: number}}",
        ) from None


def history(store: Store, session_id: str) -> list[dict[str, Any]]:
    """The session's target revisions, oldest first (each with its decoded target)."""
    store.get_session(session_id)
    return store.rows(
        "SELECT * FROM session_targets WHERE session_id = ? ORDER BY revision", (session_id,)
    )


def current(store: Store, session_id: str) -> tuple[Target, int]:
    """The session's target and its revision (0: no revision, the normative default)."""
    rows = store.rows(
        "SELECT revision, target_json FROM session_targets WHERE session_id = ? "
        "ORDER BY revision DESC LIMIT 1",
        (session_id,),
    )
    if not rows:
        return Target(), 0
    return parse_target(rows[0]["target"]), int(rows[0]["revision"])


def _insert(
    store: Store,
    db: sqlite_utils.Database,
    session_id: str,
    target: Target,
    *,
    source: str,
    author: str,
    reason: str,
    preference: str | None,
    update_index: int,
    old: Target | None,
) -> int:
    rev = int(
        db.execute(
            "SELECT coalesce(max(revision), 0) FROM session_targets WHERE session_id = ?",
            (session_id,),
        ).fetchone()[0]
    )
    now = time.time()
    store.insert(
        db,
        "session_targets",
        {
            "session_id": session_id,
            "revision": rev + 1,
            "target_json": dumps(target.to_mapping()),
            "source": source,
            "author": author,
            "reason": reason,
            "preference": preference,
            "update_index": update_index,
            "created_at": now,
        },
    )
    store.insert(
        db,
        "audit",
        {
            "ts": now,
            "actor": author,
            "action": "session.target_set",
            "target": session_id,
            "session_id": session_id,
            "details_json": dumps(
                {
                    "session_id": session_id,
                    "revision": rev + 1,
                    "source": source,
                    "reason": reason,
                    "preference": preference,
                    "old": None if old is None else old.to_mapping(),
                    "new": target.to_mapping(),
                }
            ),
        },
    )
    return rev + 1


def set_target(
    store: Store,
    session_id: str,
    target: Target,
    author: str,
    reason: str,
    preference: str | None = None,
    source: str = "clinician",
) -> dict[str, Any]:
    """Store a new revision of the session's target (audited); returns the revision row.

    Refused (ConflictError) once the session has ended: its record keeps the target it
    was tuned to.
    """
    why = _text(reason, "reason", required=True)
    assert why is not None
    pref = _text(preference, "preference", required=False)
    if source not in SOURCES:
        raise InvalidInputError(
            f"unknown target source {source!r}", field="source", fix=f"use one of {SOURCES}"
        )
    with store.transaction() as db:
        row = store.get_session(session_id)
        if row["state"] not in _CHANGEABLE:
            raise ConflictError(
                f"session {session_id!r} is {row['state']}: its target is part of its record",
                field="state",
                fix="start a new session of the patient; it starts from this target",
            )
        harmonic = [
            name
            for name, opt in (row["spec"].get("phases") or {}).items()
            if not state_kind(opt.get("features", DEFAULT_STATE_KIND)).peak_timing
        ]
        if harmonic and not target.is_default:
            raise InvalidInputError(
                f"{', '.join(harmonic)} tune the harmonic state against the whole normative "
                "curve: a peak or timing target does not apply to them",
                field="target",
                fix="use time features for a phase whose peak or timing target you set",
            )
        curve = row["spec"].get("target_curve") or "adult_natural"
        times = target.absolute(target_time_features(load_curve(curve))).peak_time_frac
        for name, t in zip(PHASES, times, strict=True):
            if not 0.0 < t < 1.0:
                raise InvalidInputError(
                    f"{name}'s target time would be {100 * t:.1f} % of the cycle",
                    field=f"{name}.timing_offset_frac",
                    fix="keep the target time inside the cycle (0-100 %)",
                )
        old, _ = current(store, session_id)
        rev = _insert(
            store,
            db,
            session_id,
            target,
            source=source,
            author=author,
            reason=why,
            preference=pref,
            update_index=int(row["update_index"]),
            old=old,
        )
    return store.rows(
        "SELECT * FROM session_targets WHERE session_id = ? AND revision = ?", (session_id, rev)
    )[0]


def carry_forward(
    store: Store, db: sqlite_utils.Database, session_id: str, patient_id: str, actor: str
) -> int | None:
    """Inside the caller's transaction: give a new session the last target of the patient's
    latest earlier session that has one. Returns the revision written, None when there was
    none to carry (the normative default then holds)."""
    prev = db.execute(
        "SELECT t.session_id, t.target_json FROM session_targets t "
        "JOIN sessions s ON s.id = t.session_id "
        "WHERE s.patient_id = ? AND s.id != ? "
        "ORDER BY s.created_at DESC, t.revision DESC LIMIT 1",
        (patient_id, session_id),
    ).fetchone()
    if prev is None:
        return None
    from app.storage.jsoncol import loads

    target = parse_target(loads(prev[1]))
    return _insert(
        store,
        db,
        session_id,
        target,
        source="carried",
        author=actor,
        reason=f"carried from the patient's previous session {prev[0]}",
        preference=None,
        update_index=0,
        old=None,
    )


def describe(target: Target, normative: TimeFeatures) -> list[dict[str, Any]]:
    """Per phase the numbers a clinician reads and the plot draws: the target peak (deg) and
    time (% of the cycle) with their tolerances, the normative values and the offsets."""
    absolute = target.absolute(normative)
    out = []
    for i, name in enumerate(PHASES):
        p = target.phases[i]
        deg = float(absolute.peak_angle_deg[i])
        pct = 100.0 * float(absolute.peak_time_frac[i])
        tol_pct = 100.0 * p.timing_tol_frac
        out.append(
            {
                "phase": name,
                "peak_angle_deg": deg,
                "peak_time_pct": pct,
                "peak_tol_deg": p.peak_tol_deg,
                "time_tol_pct": tol_pct,
                "deg_range": [deg - p.peak_tol_deg, deg + p.peak_tol_deg],
                "pct_range": [pct - tol_pct, pct + tol_pct],
                "normative_peak_angle_deg": float(normative.peak_angle_deg[i]),
                "normative_peak_time_pct": 100.0 * float(normative.peak_time_frac[i]),
                "peak_offset_deg": p.peak_offset_deg,
                "timing_offset_pct": 100.0 * p.timing_offset_frac,
            }
        )
    return out
