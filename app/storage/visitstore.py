"""Visits: the appointments that group a patient's sessions (table ``visits``, migration 0005).

A visit is one appointment of one patient: its calendar date (``visit_date``, YYYY-MM-DD,
the server's local date), the clinician and the reason. Every session belongs to exactly one
visit (``sessions.visit_id``):

- a new session joins the patient's latest visit dated today; when there is none, a visit
  dated today is opened for it, with the session's creator as clinician and no reason
  (session_visit). A short e-stop check, a re-run or a second try of the same morning
  therefore stay in the same appointment instead of each becoming a visit;
- the clinician opens a new visit explicitly (create_visit: date, clinician, reason), and
  every later session of that patient that day joins it;
- a session can be moved to another visit of the same patient (move_session), e.g. when two
  appointments fall on one day.

Creating, editing and moving are audited (visit.create, visit.update with the old and new
values, session.visit with the old and new visit). An imported session joins its patient's
visit on its own date (or a new one, reason "imported session").
"""

from __future__ import annotations

import datetime as dt
import time
from typing import Any

import sqlite_utils

from app.errors import ConflictError, InvalidInputError, NotFoundError
from app.storage.jsoncol import check_free_json
from app.storage.store import Store, new_id

MAX_CLINICIAN_CHARS = 120
MAX_REASON_CHARS = 500
VISIT_FIELDS = ("visit_date", "clinician", "reason")
BLANK = " \t\n\v\f\r\u00a0\u1680\u2028\u2029\u202f\u205f\u3000\ufeff" + "".join(
    chr(c) for c in range(0x2000, 0x200B)
)
"""White space as the API schema's pattern \\S counts it (ECMAScript): only these are
stripped, so that a name the schema accepts is never refused as blank here."""


def local_date(unix_s: float) -> str:
    """The server's local calendar date of a Unix time (s), as YYYY-MM-DD."""
    return dt.datetime.fromtimestamp(unix_s).date().isoformat()


def _checked(data: dict[str, Any]) -> dict[str, Any]:
    unknown = set(data) - set(VISIT_FIELDS)
    if unknown:
        name = sorted(unknown)[0]
        raise InvalidInputError(
            f"a visit has no field {name!r}", field=name, fix=f"use {', '.join(VISIT_FIELDS)}"
        )
    out: dict[str, Any] = {}
    if "visit_date" in data:
        v = data["visit_date"]
        try:
            day = dt.date.fromisoformat(v) if isinstance(v, str) and len(v) == 10 else None
        except ValueError:
            day = None
        if day is None:
            raise InvalidInputError(
                f"visit_date {str(v)[:40]!r} is not a calendar date",
                field="visit_date",
                fix="give the date as YYYY-MM-DD, e.g. 2026-03-14",
            )
        out["visit_date"] = day.isoformat()
    for key, most, fix in (
        ("clinician", MAX_CLINICIAN_CHARS, "give the clinician's name"),
        ("reason", MAX_REASON_CHARS, "say why the patient came (or leave it empty)"),
    ):
        if key not in data:
            continue
        v = data[key]
        if not isinstance(v, str):
            raise InvalidInputError(f"{key} must be text", field=key, fix=fix)
        text = check_free_json(v.strip(BLANK), field=key)
        if len(text) > most:
            raise InvalidInputError(
                f"{key} has {len(text)} characters", field=key, fix=f"keep it under {most}"
            )
        if key == "clinician" and not text:
            raise InvalidInputError("the clinician is missing", field=key, fix=fix)
        out[key] = text
    return out


def get_visit(store: Store, visit_id: str) -> dict[str, Any]:
    """One visit row; NotFoundError naming the id."""
    rows = store.rows("SELECT * FROM visits WHERE id = ?", (visit_id,))
    if not rows:
        raise NotFoundError(
            f"unknown visit {visit_id!r}", field="visit_id", fix="list the patient's visits first"
        )
    return rows[0]


def list_visits(store: Store, patient_id: str) -> list[dict[str, Any]]:
    """The patient's visits, oldest first (date, then creation)."""
    store.get_patient(patient_id)
    return store.rows(
        "SELECT * FROM visits WHERE patient_id = ? ORDER BY visit_date, created_at, id",
        (patient_id,),
    )


def _insert(
    store: Store, db: sqlite_utils.Database, patient_id: str, fields: dict[str, Any], actor: str
) -> str:
    now = time.time()
    vid = new_id()
    row = {
        "id": vid,
        "patient_id": patient_id,
        "visit_date": fields.get("visit_date") or local_date(now),
        "clinician": fields.get("clinician") or actor,
        "reason": fields.get("reason", ""),
        "created_by": actor,
        "created_at": now,
        "updated_at": now,
    }
    store.insert(db, "visits", row)
    return vid


def create_visit(
    store: Store, patient_id: str, fields: dict[str, Any], actor: str
) -> dict[str, Any]:
    """Open a visit (date defaults to today, clinician to the actor); audited."""
    checked = _checked(fields)
    with store.transaction() as db:
        store.get_patient(patient_id)
        vid = _insert(store, db, patient_id, checked, actor)
    store.audit(actor, "visit.create", f"visit:{vid}", {"patient_id": patient_id, **checked})
    return get_visit(store, vid)


def update_visit(store: Store, visit_id: str, fields: dict[str, Any], actor: str) -> dict[str, Any]:
    """Change a visit's date, clinician or reason; audited with the old and new values."""
    checked = _checked(fields)
    with store.transaction() as db:
        old = get_visit(store, visit_id)
        changed = {k: v for k, v in checked.items() if old[k] != v}
        if changed:
            db.table("visits").update(visit_id, changed | {"updated_at": time.time()})
    if changed:
        store.audit(
            actor,
            "visit.update",
            f"visit:{visit_id}",
            {"old": {k: old[k] for k in changed}, "new": changed},
        )
    return get_visit(store, visit_id)


def _latest_on(db: sqlite_utils.Database, patient_id: str, day: str) -> str | None:
    row = db.execute(
        "SELECT id FROM visits WHERE patient_id = ? AND visit_date = ? "
        "ORDER BY created_at DESC, id DESC LIMIT 1",
        (patient_id, day),
    ).fetchone()
    return None if row is None else str(row[0])


def session_visit(
    store: Store, db: sqlite_utils.Database, patient_id: str, actor: str, at_s: float
) -> str:
    """Inside the caller's transaction: the visit a session created at at_s (Unix s) joins,
    the patient's latest visit dated that day, else a new one (see the module docstring)."""
    day = local_date(at_s)
    found = _latest_on(db, patient_id, day)
    return found or _insert(store, db, patient_id, {"visit_date": day, "clinician": actor}, actor)


def move_session(store: Store, session_id: str, visit_id: str, actor: str) -> dict[str, Any]:
    """Put a session into another visit of its patient; audited (old and new visit)."""
    with store.transaction() as db:
        s = store.get_session(session_id)
        v = get_visit(store, visit_id)
        if v["patient_id"] != s["patient_id"]:
            raise ConflictError(
                f"visit {visit_id!r} belongs to another patient",
                field="visit_id",
                fix="choose one of this patient's visits",
            )
        old = s.get("visit_id")
        db.table("sessions").update(session_id, {"visit_id": visit_id, "updated_at": time.time()})
    store.audit(
        actor,
        "session.visit",
        session_id,
        {"session_id": session_id, "old_visit_id": old, "visit_id": visit_id},
    )
    return v


def imported_visit(store: Store, db: sqlite_utils.Database, session: dict[str, Any]) -> str:
    """Inside the import's transaction: the visit an imported session joins, its patient's
    latest visit on the session's own date, else a new one (reason "imported session")."""
    day = local_date(float(session["created_at"]))
    found = _latest_on(db, session["patient_id"], day)
    if found:
        return found
    clinician = str(session.get("created_by") or "imported")
    fields = {"visit_date": day, "clinician": clinician, "reason": "imported session"}
    return _insert(store, db, session["patient_id"], fields, "system")
