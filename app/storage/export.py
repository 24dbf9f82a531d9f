"""Export a whole session (JSON, or CSV tables in a zip) and import it back losslessly.

Both formats carry the session row (spec and resumable engine state), its patient, the
parameter history (impedance_updates), samples, gait cycles, policies, events and audit
entries. JSON columns are embedded as JSON values in the .json export and as JSON text in
the CSVs; floats are written in shortest round-trip form, NULL as ``\\N`` in CSV (a text that
starts with a backslash gets one more), so an import
reproduces every stored value. import_session() validates everything first and writes in one
transaction under a new session id: a corrupted file raises InvalidInputError and leaves the
database untouched.
"""

from __future__ import annotations

import csv
import io
import zipfile
from typing import Any

import orjson

from app.errors import InvalidInputError
from app.storage.jsoncol import decode_row, dumps, loads
from app.storage.store import Store, new_id

FORMAT, VERSION = "kneetune-session", 1
TABLES = ("impedance_updates", "samples", "gait_cycles", "policies", "events", "audit")
_ORDER = {"impedance_updates": "update_index", "policies": "rowid"}
_DROP = {"samples": ("id",), "gait_cycles": ("id",), "events": ("id",), "audit": ("id",)}
NULL = "\\N"


def _columns(store: Store, table: str) -> dict[str, str]:
    info = store.connection().execute(f"PRAGMA table_info({table})").fetchall()
    return {r[1]: (r[2] or "TEXT").upper() for r in info}


def _raw(store: Store, sid: str) -> dict[str, Any]:
    """The session's rows exactly as stored, per table."""
    session = store.raw_rows("sessions", "id = ?", (sid,), "id")
    if not session:
        store.get_session(sid)  # raises NotFoundError
    patient = store.raw_rows("patients", "id = ?", (session[0]["patient_id"],), "id")
    row = dict(session[0])
    from app.session.specs import redact_spec

    row["spec_json"] = dumps(redact_spec(loads(row["spec_json"])))  # no device pairing key
    out: dict[str, Any] = {"session": row, "patient": patient[0]}
    for t in TABLES:
        rows = store.raw_rows(t, "session_id = ?", (sid,), _ORDER.get(t, "id"))
        out[t] = [{k: v for k, v in r.items() if k not in _DROP.get(t, ())} for r in rows]
    return out


def export_json(store: Store, sid: str) -> bytes:
    """The session as one JSON document (JSON columns embedded as values)."""
    raw = _raw(store, sid)
    doc: dict[str, Any] = {"format": FORMAT, "version": VERSION}
    doc["session"] = decode_row(raw["session"])
    doc["patient"] = decode_row(raw["patient"])
    for t in TABLES:
        doc[t] = [decode_row(r) for r in raw[t]]
    return dumps(doc).encode()


def _cell(v: Any) -> str:
    if v is None:
        return NULL
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str) and v.startswith("\\"):  # keep text apart from the NULL marker
        return "\\" + v
    return str(v)


def export_zip(store: Store, sid: str) -> bytes:
    """The session as CSV tables (one per table) plus manifest.json, in a zip."""
    raw = _raw(store, sid)
    buf = io.BytesIO()
    manifest: dict[str, Any] = {"format": FORMAT, "version": VERSION, "tables": {}}
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, table in (
            ("session", "sessions"),
            ("patient", "patients"),
            *[(t, t) for t in TABLES],
        ):
            rows = [raw[name]] if name in ("session", "patient") else raw[name]
            cols = [c for c in _columns(store, table) if c not in _DROP.get(table, ())]
            manifest["tables"][name] = {
                "table": table,
                "columns": cols,
                "types": _columns(store, table),
                "rows": len(rows),
            }
            s = io.StringIO()
            w = csv.writer(s, lineterminator="\n")
            w.writerow(cols)
            for r in rows:
                w.writerow([_cell(r.get(c)) for c in cols])
            z.writestr(f"{name}.csv", s.getvalue())
        z.writestr("manifest.json", orjson.dumps(manifest, option=orjson.OPT_INDENT_2))
    return buf.getvalue()


def _corrupt(what: str, field: str | None = None) -> InvalidInputError:
    return InvalidInputError(
        f"corrupted import file: {what}",
        field=field,
        fix="export the session again and import the unmodified file",
    )


def _typed(value: str, kind: str, where: str) -> Any:
    if value == NULL:
        return None
    if value.startswith("\\\\"):
        return value[1:]
    try:
        if "INT" in kind:
            return int(value)
        if "REAL" in kind:
            return float(value)
    except ValueError:
        raise _corrupt(f"{where}: {value[:40]!r} is not a {kind}", where) from None
    return value


def _from_zip(data: bytes) -> dict[str, Any]:
    try:
        z = zipfile.ZipFile(io.BytesIO(data))
        manifest = orjson.loads(z.read("manifest.json"))
        out: dict[str, Any] = {}
        for name, meta in manifest["tables"].items():
            text = z.read(f"{name}.csv").decode()
            reader = csv.reader(io.StringIO(text))
            header = next(reader)
            if header != meta["columns"]:
                raise _corrupt(f"{name}.csv columns differ from the manifest", name)
            rows = [
                {
                    c: _typed(v, meta["types"].get(c, "TEXT"), f"{name}.{c}")
                    for c, v in zip(header, r, strict=True)
                }
                for r in reader
            ]
            if len(rows) != meta["rows"]:
                raise _corrupt(f"{name}.csv has {len(rows)} rows, manifest says {meta['rows']}")
            out[name] = rows[0] if name in ("session", "patient") else rows
    except InvalidInputError:
        raise
    except (KeyError, ValueError, TypeError, StopIteration, zipfile.BadZipFile, OSError) as e:
        raise _corrupt(f"unreadable zip export ({type(e).__name__}: {e})") from None
    out["format"], out["version"] = manifest.get("format"), manifest.get("version")
    return out


def _from_json(data: bytes) -> dict[str, Any]:
    try:
        doc = loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise _corrupt(f"not JSON ({e})") from None
    if not isinstance(doc, dict):
        raise _corrupt("the document is not an object")
    out: dict[str, Any] = {"format": doc.get("format"), "version": doc.get("version")}
    try:
        for name in ("session", "patient", *TABLES):
            value = doc[name]
            rows = [value] if name in ("session", "patient") else value
            enc = []
            for r in rows:
                enc.append(
                    {
                        (f"{k}_json" if k not in ("id",) and _is_json_col(name, k) else k): (
                            dumps(v) if _is_json_col(name, k) and v is not None else v
                        )
                        for k, v in r.items()
                    }
                )
            out[name] = enc[0] if name in ("session", "patient") else enc
    except (KeyError, TypeError, AttributeError, IndexError) as e:
        raise _corrupt(f"missing or malformed section ({type(e).__name__}: {e})") from None
    return out


_JSON_COLS: dict[str, frozenset[str]] = {}


def _is_json_col(section: str, key: str) -> bool:
    return key in _JSON_COLS.get(section, frozenset())


def _load_json_cols(store: Store) -> None:
    for name, table in (
        ("session", "sessions"),
        ("patient", "patients"),
        *[(t, t) for t in TABLES],
    ):
        _JSON_COLS[name] = frozenset(c[:-5] for c in _columns(store, table) if c.endswith("_json"))


def import_session(store: Store, data: bytes) -> str:
    """Import an export (JSON or zip) as a new session; returns the new session id."""
    if not isinstance(data, (bytes, bytearray)) or not data:
        raise _corrupt("empty upload")
    _load_json_cols(store)
    doc = _from_zip(bytes(data)) if data[:2] == b"PK" else _from_json(bytes(data))
    if doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise _corrupt(
            f"format {doc.get('format')!r} version {doc.get('version')!r}; "
            f"expected {FORMAT!r} version {VERSION}",
            "format",
        )
    _validate(store, doc)
    sid = new_id()
    old = doc["session"]["id"]
    with store.transaction() as db:
        patient = doc["patient"]
        exists = db.execute("SELECT 1 FROM patients WHERE id = ?", (patient["id"],)).fetchone()
        if not exists:
            store.insert(db, "patients", patient)
        session = {**doc["session"], "id": sid}
        if session.get("state") in ("running", "paused"):  # no live worker here
            session["state"], session["reason"] = "interrupted", "imported"
        store.insert(db, "sessions", session)
        for t in TABLES:
            for r in doc[t]:
                row = {**r, "session_id": sid}
                if t == "policies":
                    row["id"] = new_id()
                if t == "audit" and row.get("target") == old:
                    row["target"] = sid
                store.insert(db, t, row)
    store.audit("system", "session.import", sid, {"session_id": sid, "from": old})
    return sid


def _validate(store: Store, doc: dict[str, Any]) -> None:
    """Every section present with known columns and parseable JSON columns."""
    from app.session.specs import SessionSpec

    for name, table in (
        ("session", "sessions"),
        ("patient", "patients"),
        *[(t, t) for t in TABLES],
    ):
        cols = set(_columns(store, table))
        rows = [doc[name]] if name in ("session", "patient") else doc[name]
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise _corrupt(f"section {name} is malformed", name)
        for r in rows:
            unknown = set(r) - cols
            if unknown:
                raise _corrupt(f"{name} has unknown columns {sorted(unknown)}", name)
            for c, v in r.items():
                if c.endswith("_json") and v is not None:
                    try:
                        loads(v)
                    except ValueError:
                        raise _corrupt(f"{name}.{c} is not valid JSON", f"{name}.{c}") from None
    try:
        SessionSpec.model_validate(loads(doc["session"]["spec_json"]))
    except Exception as e:
        raise _corrupt(f"session spec invalid ({type(e).__name__})", "session.spec") from None
    if not store.rows("SELECT 1 FROM patients WHERE id = ?", (doc["patient"].get("id"),)):
        if not doc["patient"].get("name"):
            raise _corrupt("patient has no name", "patient.name")
    if doc["session"].get("patient_id") != doc["patient"].get("id"):
        raise _corrupt("session and patient do not match", "session.patient_id")
