"""Export a whole session (JSON, or CSV tables in a zip) and import it back losslessly.

Both formats carry the session row (spec and resumable engine state), its patient, the
parameter history (impedance_updates), samples, gait cycles, policies, events and audit
entries. JSON columns are embedded as JSON values in the .json export and as JSON text in
the CSVs; floats are written in shortest round-trip form, NULL as ``\\N`` in CSV (a text that
starts with a backslash gets one more), so an import
reproduces every stored value. import_session() validates everything first and writes in one
transaction under a new session id: a corrupted or forged file raises InvalidInputError (one
clear message naming the table, row and column) and leaves the database untouched.

Import is the way in for data written elsewhere, so it trusts nothing: every row of every
table is checked against the schema (columns, types, NOT NULL, finite numbers, valid
Unicode) and the meaning of its values (session states and modes, the spec, phases,
parameters, the JSON kind of each JSON column); duplicates (an update_index twice) are
refused by name; autoincrement ids are renumbered; imported audit rows are marked (actor
``imported:<actor>``, details.imported), so an import can add history but never forge it. A
zip is read member by member as a stream, each CSV parsed row by row, with a limit on the
uncompressed bytes (max_bytes), so a small zip that expands to hundreds of MB is refused after
reading at most max_bytes of it.
"""

from __future__ import annotations

import csv
import io
import math
import sqlite3
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import orjson

from app.errors import InvalidInputError
from app.storage.jsoncol import check_free_json, decode_row, dumps, loads
from app.storage.store import PATIENT_FIELDS, Store, new_id
from app.storage.visitstore import imported_visit
from plant.plausibility import GateContext, check_cycle
from plant.types import CYCLE_FLAGS, IMPLAUSIBLE, SAMPLE_RATE_HZ, GaitCycle
from tuner.state_registry import STATE_KINDS

FORMAT, VERSION = "kneetune-session", 1
TABLES = (
    "impedance_updates",
    "samples",
    "gait_cycles",
    "policies",
    "events",
    "audit",
    "session_targets",
)
_ORDER = {"impedance_updates": "update_index", "policies": "rowid"}
_DROP = {
    "samples": ("id",),
    "gait_cycles": ("id",),
    "events": ("id",),
    "audit": ("id",),
    "session_targets": ("id",),
}
OPTIONAL = frozenset({"session_targets"})
"""Sections an older export lacks (before migration 0006): imported as empty."""
NULL = "\\N"
# csv's default cell limit (128 KiB, process-wide) is below a long cycle's array; every cell
# is bounded by the import's byte budget (max_bytes) instead
csv.field_size_limit(1 << 30)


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


MAX_IMPORT_BYTES = 64 << 20
"""Default limit of an import in bytes: the JSON file, or the zip's members uncompressed."""
_MANIFEST_MAX_BYTES = 1 << 20
_SECTIONS = (("session", "sessions"), ("patient", "patients"), *[(t, t) for t in TABLES])
_RENUMBERED = ("samples", "gait_cycles", "events", "audit", "session_targets")  # new ids
SESSION_STATES = ("created", "running", "paused", "succeeded", "stopped", "failed", "interrupted")
_JSON_KIND: dict[tuple[str, str], tuple[type, ...]] = {
    ("patients", "data_json"): (dict,),
    ("patients", "clinical_json"): (dict,),
    ("sessions", "spec_json"): (dict,),
    ("sessions", "engine_json"): (dict,),
    ("impedance_updates", "phases_json"): (dict,),
    ("impedance_updates", "params_json"): (dict,),
    ("impedance_updates", "proposed_json"): (dict,),
    ("policies", "data_json"): (dict,),
    ("events", "details_json"): (dict,),
    ("audit", "details_json"): (dict,),
    ("session_targets", "target_json"): (dict,),
}
"""Kind of the decoded value of each JSON column (lists for the rest: arrays of samples)."""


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


class _Budget:
    """Uncompressed bytes still allowed for this import."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes, self.left = max_bytes, max_bytes

    def take(self, n: int, what: str) -> None:
        self.left -= n
        if self.left < 0:
            raise _corrupt(
                f"{what} expands beyond the import limit of {self.max_bytes} bytes "
                "(a zip bomb, or a session too large for one import)",
                what,
            )


class _Counting(io.RawIOBase):
    """A readable stream charging every byte read to the budget (aborts past it)."""

    def __init__(self, inner: IO[bytes], budget: _Budget, what: str) -> None:
        self._inner, self._budget, self._what = inner, budget, what

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        data = self._inner.read(len(b))
        self._budget.take(len(data), self._what)
        b[: len(data)] = data
        return len(data)


def _csv_rows(z: zipfile.ZipFile, name: str, meta: dict[str, Any], budget: _Budget) -> Iterator:
    info = z.getinfo(f"{name}.csv")
    if info.file_size > budget.left:  # declared too large: refused before reading any of it
        budget.take(info.file_size, f"{name}.csv")
    raw = io.BufferedReader(_Counting(z.open(info), budget, f"{name}.csv"), 1 << 16)
    text = io.TextIOWrapper(raw, encoding="utf-8", errors="strict", newline="")
    reader = csv.reader(text)
    header = next(reader)
    if header != meta["columns"]:
        raise _corrupt(f"{name}.csv columns differ from the manifest", name)
    types = meta["types"]
    if not isinstance(types, dict):
        raise _corrupt(f"manifest types of {name} are malformed", name)
    for r in reader:
        yield {c: _typed(v, str(types.get(c, "TEXT")), f"{name}.{c}")
               for c, v in zip(header, r, strict=True)}  # fmt: skip


def _from_zip(f: IO[bytes], budget: _Budget) -> dict[str, Any]:
    try:
        z = zipfile.ZipFile(f)
        info = z.getinfo("manifest.json")
        if info.file_size > _MANIFEST_MAX_BYTES:
            raise _corrupt("manifest.json is too large", "manifest")
        manifest = orjson.loads(z.read(info))
        tables = manifest["tables"]
        names = {n for n, _ in _SECTIONS}
        if not isinstance(tables, dict) or not names - OPTIONAL <= set(tables) <= names:
            raise _corrupt("the manifest does not list the session's tables", "manifest")
        out: dict[str, Any] = {}
        for name, meta in tables.items():
            rows = list(_csv_rows(z, name, meta, budget))
            if len(rows) != meta["rows"]:
                raise _corrupt(f"{name}.csv has {len(rows)} rows, manifest says {meta['rows']}")
            if name in ("session", "patient") and len(rows) != 1:
                raise _corrupt(f"{name}.csv must hold exactly one row", name)
            out[name] = rows[0] if name in ("session", "patient") else rows
    except InvalidInputError:
        raise
    except (KeyError, ValueError, TypeError, StopIteration, zipfile.BadZipFile, OSError,
            csv.Error, EOFError, RuntimeError) as e:  # fmt: skip
        raise _corrupt(f"unreadable zip export ({type(e).__name__}: {e})") from None
    for name in OPTIONAL:
        out.setdefault(name, [])
    out["format"], out["version"] = manifest.get("format"), manifest.get("version")
    return out


def _from_json(data: bytes) -> dict[str, Any]:
    try:
        doc = orjson.loads(data)  # strict: no NaN, no lone surrogates, no invalid UTF-8
    except (ValueError, UnicodeDecodeError) as e:
        raise _corrupt(f"not JSON ({e})") from None
    if not isinstance(doc, dict):
        raise _corrupt("the document is not an object")
    out: dict[str, Any] = {"format": doc.get("format"), "version": doc.get("version")}
    try:
        for name, _ in _SECTIONS:
            value = doc.get(name, []) if name in OPTIONAL else doc[name]
            rows = [value] if name in ("session", "patient") else value
            if not isinstance(rows, list):
                raise _corrupt(f"section {name} is not a list", name)
            enc = []
            for r in rows:
                if not isinstance(r, dict):
                    raise _corrupt(f"a row of {name} is not an object", name)
                enc.append(
                    {
                        (f"{k}_json" if _is_json_col(name, k) else k): (
                            dumps(v) if _is_json_col(name, k) and v is not None else v
                        )
                        for k, v in r.items()
                    }
                )
            out[name] = enc[0] if name in ("session", "patient") else enc
    except KeyError as e:
        raise _corrupt(f"missing section {e}") from None
    except TypeError as e:  # a value dumps() cannot write back
        raise _corrupt(f"malformed section ({e})") from None
    return out


_JSON_COLS: dict[str, frozenset[str]] = {}


def _is_json_col(section: str, key: str) -> bool:
    return key != "id" and key in _JSON_COLS.get(section, frozenset())


def _load_json_cols(store: Store) -> None:
    for name, table in _SECTIONS:
        _JSON_COLS[name] = frozenset(c[:-5] for c in _columns(store, table) if c.endswith("_json"))


def _open(data: bytes | bytearray | str | Path, max_bytes: int) -> IO[bytes]:
    if isinstance(data, (bytes, bytearray)):
        if not data:
            raise _corrupt("empty upload")
        return io.BytesIO(bytes(data))
    path = Path(data)
    try:
        size = path.stat().st_size
    except OSError as e:
        raise InvalidInputError(
            f"cannot read {path}: {e.strerror}", field="file", fix="check the path"
        ) from None
    if size == 0:
        raise _corrupt(f"{path} is empty")
    if size > max_bytes:
        raise _corrupt(f"{path} is {size} bytes, above the import limit of {max_bytes} bytes")
    return open(path, "rb")


def import_session(
    store: Store, data: bytes | bytearray | str | Path, max_bytes: int = MAX_IMPORT_BYTES
) -> str:
    """Import an export (JSON or zip; bytes or a file path) as a new session; returns the new
    session id. At most max_bytes are read (the JSON file, or the zip's members
    uncompressed). InvalidInputError, with nothing stored, for anything that is not an
    unmodified export of a valid session."""
    if not isinstance(data, (bytes, bytearray, str, Path)):
        raise _corrupt("empty upload")
    _load_json_cols(store)
    with _open(data, max_bytes) as f:
        magic = f.read(2)
        f.seek(0)
        if magic == b"PK":
            doc = _from_zip(f, _Budget(max_bytes))
        else:
            raw = f.read(max_bytes + 1)
            if len(raw) > max_bytes:
                raise _corrupt(f"the file is above the import limit of {max_bytes} bytes")
            doc = _from_json(raw)
    if doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise _corrupt(
            f"format {doc.get('format')!r} version {doc.get('version')!r}; "
            f"expected {FORMAT!r} version {VERSION}",
            "format",
        )
    _validate(store, doc)
    sid = new_id()
    old = doc["session"]["id"]
    try:
        with store.transaction() as db:
            patient = doc["patient"]
            exists = db.execute("SELECT 1 FROM patients WHERE id = ?", (patient["id"],))
            if not exists.fetchone():
                store.insert(db, "patients", patient)
            session = {**doc["session"], "id": sid, "owner_pid": None, "owner_host": None}
            if session.get("state") in ("running", "paused"):  # no live worker here
                session["state"], session["reason"] = "interrupted", "imported"
            session["visit_id"] = imported_visit(store, db, session)
            store.insert(db, "sessions", session)
            for t in TABLES:
                for r in doc[t]:
                    row = {**r, "session_id": sid}
                    if t in _RENUMBERED:
                        row.pop("id", None)
                    if t == "policies":
                        row["id"] = new_id()
                    if t == "audit":
                        row = _mark_imported(row, old, sid)
                    store.insert(db, t, row)
    except sqlite3.IntegrityError as e:
        raise _corrupt(f"the file conflicts with stored data ({e})") from None
    store.audit("system", "session.import", sid, {"session_id": sid, "from": old})
    return sid


def _mark_imported(row: dict[str, Any], old: str, sid: str) -> dict[str, Any]:
    """An imported audit entry: actor "imported:<actor>" and details.imported, so it can
    never pass for an action taken on this installation."""
    details = loads(row.get("details_json")) or {}
    details["imported"] = {"from_session": old, "actor": row.get("actor")}
    out = {**row, "actor": f"imported:{row.get('actor')}", "details_json": dumps(details)}
    if out.get("target") == old:
        out["target"] = sid
    return out


def _check_cell(table: str, col: str, ctype: str, notnull: bool, v: Any, where: str) -> None:
    """One stored value against its column: NOT NULL, type, finite, valid Unicode, JSON."""
    if v is None:
        if notnull:
            raise _corrupt(f"{where} is missing", where)
        return
    if "INT" in ctype:
        if not isinstance(v, int) or isinstance(v, bool) or not -(2**63) <= v < 2**63:
            raise _corrupt(f"{where}={str(v)[:40]!r} is not an integer", where)
    elif "REAL" in ctype:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise _corrupt(f"{where}={str(v)[:40]!r} is not a finite number", where)
    elif not isinstance(v, str):
        raise _corrupt(f"{where} is not text", where)
    else:
        try:
            v.encode("utf-8")
        except UnicodeEncodeError:
            raise _corrupt(f"{where} is not valid Unicode", where) from None
    if col.endswith("_json"):
        try:
            value = loads(v)
            check_free_json(value, field=where, max_depth=32, max_bytes=1 << 30)
        except (ValueError, InvalidInputError) as e:
            raise _corrupt(f"{where} is not valid JSON ({e})", where) from None
        kinds = _JSON_KIND.get((table, col), (list,))
        if value is not None and not isinstance(value, kinds):
            want = " or ".join(k.__name__ for k in kinds).replace("dict", "an object")
            raise _corrupt(f"{where} must be {want.replace('list', 'an array')}", where)


def _validate(store: Store, doc: dict[str, Any]) -> None:
    """Every section present, every row against its table's schema, then the meaning."""
    for name, table in _SECTIONS:
        info = store.connection().execute(f"PRAGMA table_info({table})").fetchall()
        cols = {r[1]: ((r[2] or "TEXT").upper(), bool(r[3]) and r[4] is None) for r in info}
        rows = [doc[name]] if name in ("session", "patient") else doc[name]
        if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
            raise _corrupt(f"section {name} is malformed", name)
        for i, r in enumerate(rows):
            unknown = set(r) - set(cols)
            if unknown:
                raise _corrupt(f"{name} has unknown columns {sorted(unknown)}", name)
            for c, (ctype, required) in cols.items():
                if c == "session_id" or (c == "id" and table in _RENUMBERED):
                    continue  # replaced on import
                if required and c not in r:
                    raise _corrupt(f"{name}[{i}].{c} is missing", f"{name}.{c}")
                if c in r:
                    _check_cell(table, c, ctype, required, r[c], f"{name}[{i}].{c}")
    _validate_meaning(store, doc)


def _validate_meaning(store: Store, doc: dict[str, Any]) -> None:
    from app.session.specs import MODES, stored_spec
    from plant.types import PHASES

    s, p = doc["session"], doc["patient"]
    if s.get("state") not in SESSION_STATES:
        state = str(s.get("state"))[:40]
        raise _corrupt(f"session.state {state!r} is not a session state", "session.state")
    if s.get("mode") not in MODES:
        raise _corrupt(f"session.mode {str(s.get('mode'))[:40]!r} is not a mode", "session.mode")
    try:
        spec = stored_spec(loads(s["spec_json"]))
    except Exception as e:
        raise _corrupt(f"session spec invalid ({type(e).__name__})", "session.spec") from None
    if s.get("patient_id") != p.get("id") or spec.patient_id != p.get("id"):
        raise _corrupt("session and patient do not match", "session.patient_id")
    if not store.exists("patients", "id", p.get("id")):
        try:
            store._patient_row(
                {k: v for k, v in decode_row(p).items() if k in PATIENT_FIELDS}, partial=False
            )
        except InvalidInputError as e:
            raise _corrupt(f"patient: {e.message}", f"patient.{e.field}") from None
    _validate_update_indices(doc)
    seen: set[Any] = set()
    for i, u in enumerate(doc["impedance_updates"]):
        if u["update_index"] in seen:
            raise _corrupt(f"update_index {u['update_index']} appears twice", "impedance_updates")
        seen.add(u["update_index"])
        for col in ("params_json", "proposed_json"):
            _in_envelope(u.get(col), f"impedance_updates[{i}].{col[:-5]}", col == "params_json")
    engine = loads(s.get("engine_json")) or {}
    for part in ("params", "proposed"):
        if engine.get(part) is not None:
            _in_envelope(dumps(engine[part]), f"session.engine.{part}", True)
    initial = spec.initial()
    if initial is not None:
        _in_envelope(dumps(initial.to_mapping()), "session.spec.initial_params", True)
    from app.session.manager import patient_period_s

    gate = GateContext(
        period_s=patient_period_s(spec, decode_row(p)),
        sample_rate_hz=SAMPLE_RATE_HZ if spec.plant.kind == "sim" else float("nan"),
    )
    _validate_cycles(doc, gate)
    keys: set[tuple[Any, Any]] = set()
    for r in doc["samples"]:
        if r["phase"] not in PHASES or r["features"] not in STATE_KINDS:
            raise _corrupt(f"sample phase {r['phase']!r} / features {r['features']!r}", "samples")
        key = (r["phase"], r["update_index"])
        if key in keys:
            raise _corrupt(f"sample {key} appears twice", "samples")
        keys.add(key)
    for r in doc["policies"]:
        if r["kind"] not in ("online", "offline"):
            raise _corrupt(f"policy kind {r['kind']!r}", "policies.kind")


def _in_envelope(text: str | None, where: str, required: bool) -> None:
    """A stored parameter set: all 12 finite values, inside the envelope of every knee plant
    (plant.types.ENVELOPE; the session's own plant is not known on import)."""
    from plant.types import ENVELOPE, ImpedanceParams, PlantError

    if text is None and not required:
        return
    try:
        params = ImpedanceParams.from_mapping(loads(text))
    except (PlantError, ValueError, TypeError, KeyError, AttributeError) as e:
        raise _corrupt(f"{where}: parameters invalid ({e})", where) from None
    bad = ENVELOPE.violations(params)
    if bad:
        raise _corrupt(
            f"{where}: parameters outside what any knee plant accepts: {'; '.join(bad)}", where
        )


_FIRST_INDEX = {"session": 0, "impedance_updates": 1, "samples": 0, "gait_cycles": 0,
                "policies": 0, "events": 0}  # fmt: skip
"""Lowest update_index a live session writes per section (its first committed update is 1;
cycles, samples, events and policies name the update they belong to, 0 before the first)."""


def _validate_update_indices(doc: dict[str, Any]) -> None:
    for name, first in _FIRST_INDEX.items():
        rows = [doc[name]] if name == "session" else doc[name]
        for i, r in enumerate(rows):
            k = r.get("update_index")
            if k is not None and k < first:
                where = name if name == "session" else f"{name}[{i}]"
                raise _corrupt(
                    f"{where}.update_index={k}: a session numbers its updates from 1 (0 before "
                    "the first), never below",
                    f"{where}.update_index",
                )


KEPT_MAX_SAMPLES = 1 << 17
"""Most samples of a cycle kept flagged `implausible`: a device frame (1 MiB) cannot carry
more (each sample is 5 numbers), and the simulation never walks one as long."""


def _cycle_of(r: dict[str, Any], flags: list[Any]) -> GaitCycle:
    import numpy as np

    def arr(col: str, dtype: type) -> Any:
        return np.asarray(loads(r[col]), dtype=dtype)

    return GaitCycle(
        index=r["cycle_index"],
        t_s=arr("t_s_json", float),
        knee_angle_deg=arr("knee_angle_deg_json", float),
        knee_velocity_deg_s=arr("knee_velocity_deg_s_json", float),
        load_n=arr("load_n_json", float),
        phase=arr("phase_json", float),
        duration_s=r["duration_s"],
        flags=frozenset(str(f) for f in flags),
        body_weight_n=r["body_weight_n"],
    )


def _session_rate_hz(cycles: list[GaitCycle]) -> float:
    """The sample rate (Hz) a device session's cycles share: the median sample interval of
    all of them (a device declares one rate per connection; it is not stored)."""
    import numpy as np

    steps = [float(np.median(np.diff(c.t_s))) for c in cycles if c.t_s.size > 1]
    step = float(np.median(steps)) if steps else float("nan")
    return 1.0 / step if np.isfinite(step) and step > 0 else SAMPLE_RATE_HZ


def _validate_cycles(doc: dict[str, Any], gate: GateContext) -> None:
    """Every gait cycle by the live gate's rules (plant.plausibility, docs/device-protocol.md
    section 6.1), each judged on its own: a cycle the session used must pass them in the
    gate's context (the patient's stride period, as the session engine has it; the sample
    rate, or when it is not finite the rate the session's cycles share); one flagged
    `implausible` was refused live and is kept as a record (never used), so only its size is
    bounded. A cycle (update, index) stored twice is refused."""
    seen: dict[tuple[Any, Any], int] = {}
    used: list[tuple[int, GaitCycle]] = []
    for i, r in enumerate(doc["gait_cycles"]):
        where = f"gait_cycles[{i}]"
        key = (r["update_index"], r["cycle_index"])
        if key in seen:
            raise _corrupt(
                f"{where}: cycle {key[1]} of update {key[0]} appears twice (also "
                f"gait_cycles[{seen[key]}])",
                f"{where}.cycle_index",
            )
        seen[key] = i
        flags = loads(r["flags_json"])
        unknown = [f for f in flags if f not in CYCLE_FLAGS]
        if unknown:
            raise _corrupt(f"{where}.flags: unknown {unknown}; a cycle carries a subset of "
                           f"{list(CYCLE_FLAGS)}", f"{where}.flags")  # fmt: skip
        n = max(len(loads(r[c])) for c in _CYCLE_ARRAYS)
        if n > KEPT_MAX_SAMPLES:
            raise _corrupt(f"{where}: {n} samples, more than any plant sends", f"{where}.t_s")
        if IMPLAUSIBLE in flags:
            continue
        try:
            used.append((i, _cycle_of(r, flags)))
        except (TypeError, ValueError) as e:
            raise _corrupt(f"{where}: samples are not numbers ({e})", f"{where}.t_s") from None
    if not math.isfinite(gate.sample_rate_hz):
        gate = GateContext(gate.period_s, _session_rate_hz([c for _, c in used]))
    for i, c in used:
        reasons = check_cycle(c, gate)
        if reasons:
            raise _corrupt(
                f"gait_cycles[{i}] (cycle {c.index}) breaks the rules every used cycle meets "
                f"(docs/device-protocol.md section 6.1): {'; '.join(reasons)}",
                f"gait_cycles[{i}]",
            )


_CYCLE_ARRAYS = ("t_s_json", "knee_angle_deg_json", "knee_velocity_deg_s_json", "load_n_json",
                 "phase_json")  # fmt: skip
