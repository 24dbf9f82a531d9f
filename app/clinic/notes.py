"""Session notes: what the clinician writes about a visit, editable and audited.

Each note belongs to one session. Adding or editing a note writes the note and an audit
entry (old and new text, who, when) in the same transaction, so the history of every note
can be read back from the audit log (GET /api/sessions/{id}/audit).
"""

from __future__ import annotations

import time
from typing import Any

from app.errors import InvalidInputError, NotFoundError
from app.storage.jsoncol import dumps
from app.storage.store import Store

MAX_NOTE_CHARS = 4000


def _text(text: str) -> str:
    t = str(text).strip()
    if not t:
        raise InvalidInputError("the note is empty", field="text", fix="write something")
    if len(t) > MAX_NOTE_CHARS:
        raise InvalidInputError(
            f"the note has {len(t)} characters", field="text", fix=f"keep it under {MAX_NOTE_CHARS}"
        )
    return t


def _audit_row(actor: str, action: str, sid: str, details: dict[str, Any]) -> dict[str, Any]:
    return {
        "ts": time.time(),
        "actor": actor,
        "action": action,
        "target": sid,
        "session_id": sid,
        "details_json": dumps({"session_id": sid, **details}),
    }


def list_notes(store: Store, session_id: str) -> list[dict[str, Any]]:
    """The session's notes, oldest first."""
    store.get_session(session_id)
    return store.rows("SELECT * FROM session_notes WHERE session_id = ? ORDER BY id", (session_id,))


def get_note(store: Store, session_id: str, note_id: int) -> dict[str, Any]:
    rows = store.rows(
        "SELECT * FROM session_notes WHERE id = ? AND session_id = ?", (note_id, session_id)
    )
    if not rows:
        raise NotFoundError(
            f"session {session_id!r} has no note {note_id}",
            field="note_id",
            fix="list the session's notes first",
        )
    return rows[0]


def add_note(store: Store, session_id: str, text: str, author: str) -> dict[str, Any]:
    """Add a note (audited as session.note_add)."""
    t = _text(text)
    store.get_session(session_id)
    now = time.time()
    with store.transaction() as db:
        nid = store.insert(
            db,
            "session_notes",
            {
                "session_id": session_id,
                "text": t,
                "author": author,
                "edited_by": None,
                "created_at": now,
                "updated_at": now,
            },
        )
        store.insert(
            db,
            "audit",
            _audit_row(author, "session.note_add", session_id, {"note_id": nid, "text": t}),
        )
    assert nid is not None
    return get_note(store, session_id, nid)


def edit_note(
    store: Store, session_id: str, note_id: int, text: str, editor: str
) -> dict[str, Any]:
    """Change a note's text (audited as session.note_edit with the old and the new text)."""
    t = _text(text)
    with store.transaction() as db:
        old = get_note(store, session_id, note_id)
        if old["text"] != t:
            db.table("session_notes").update(
                note_id, {"text": t, "edited_by": editor, "updated_at": time.time()}
            )
            store.insert(
                db,
                "audit",
                _audit_row(
                    editor,
                    "session.note_edit",
                    session_id,
                    {"note_id": note_id, "old_text": old["text"], "text": t},
                ),
            )
    return get_note(store, session_id, note_id)
