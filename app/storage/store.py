"""Durable storage of kneetune on SQLite (WAL) through sqlite-utils.

One database file; the schema comes from migrations/ (app.storage.migrate). Each thread gets its own
connection (``connection()``). Every read-then-write runs inside ``transaction()``, which opens
with BEGIN IMMEDIATE so two writers never interleave between their read and their write. The
session engine commits each impedance update (its samples, cycles, events and resumable engine
state) in one transaction before it applies the next parameters.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import sqlite_utils

from app.clinic.record import check_clinical, check_data_keys
from app.errors import (
    InvalidInputError,
    NotFoundError,
    StorageError,
    StorageFullError,
    StoredRowError,
)
from app.storage.jsoncol import check_free_json, decode_row, dumps, loads
from app.storage.lock import WriterLock
from app.storage.migrate import migrate
from app.storage.typed_rows import CycleRow, EventRow, SessionRow, SessionSummary, UpdateRow

PATIENT_FIELDS = (
    "name",
    "preset",
    "body_mass_kg",
    "height_m",
    "cadence_steps_per_min",
    "side",
    "notes",
    "data",
    "clinical",
)
SIDES = ("left", "right")
log = logging.getLogger("kneetune.storage")


def _row_name(row: dict[str, Any]) -> str:
    keys = ("id", "session_id", "update_index")
    return ", ".join(f"{k}={row[k]!r}" for k in keys if k in row) or "no id"


SQLITE_HEADER = b"SQLite format 3\x00"
DB_FILE_MODE = 0o600
"""Database files are created readable and writable by their owner only."""
_NO_PAGE_LIMIT = 4294967294  # SQLite's largest max_page_count
MIN_FREE_BYTES = 1 << 20
"""Below this much free space on the database's file system, health reports it full."""


def _is_full(e: sqlite3.Error) -> bool:
    code = getattr(e, "sqlite_errorcode", None)
    return code == sqlite3.SQLITE_FULL or "database or disk is full" in str(e)


def _is_read_only(e: sqlite3.Error) -> bool:
    code = getattr(e, "sqlite_errorcode", None)
    return (code is not None and code & 0xFF == sqlite3.SQLITE_READONLY) or "readonly" in str(e)


def writable_dir(directory: Path) -> bool:
    """Whether files can really be created in directory (a probe file, so that a read-only
    mount is seen even by root, for whom the permission bits do not count)."""
    probe = directory / f".kneetune-write-probe-{os.getpid()}-{threading.get_ident()}"
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, DB_FILE_MODE)
    except OSError:
        return False
    os.close(fd)
    probe.unlink(missing_ok=True)
    return True


def check_database_file(path: Path) -> None:
    """Refuse a database file that exists but is empty or not SQLite (StorageError naming
    the path); create a new one with mode 0600 when it does not exist."""
    fix_restore = "restore the file from a backup, or move it away to start a new database"
    if path.exists():
        size = path.stat().st_size
        if size == 0:
            raise StorageError(
                f"the database file {path} is empty (0 bytes): refusing to start a new, empty "
                "database in its place",
                field="database",
                fix=fix_restore,
            )
        with open(path, "rb") as f:
            head = f.read(len(SQLITE_HEADER))
        if head != SQLITE_HEADER:
            raise StorageError(
                f"the database file {path} is not an SQLite database (corrupt or another file)",
                field="database",
                fix=fix_restore,
            )
        return
    if not writable_dir(path.parent):
        raise StorageError(
            f"the data directory {path.parent} is read-only: cannot create {path.name}",
            field="database",
            fix="make the data directory writable, or set KNEETUNE_DATA_DIR to one that is",
        )
    fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, DB_FILE_MODE)
    os.close(fd)  # an empty file that SQLite fills on first use, with our mode


def new_id() -> str:
    """A fresh random object id (32 hex characters)."""
    return uuid.uuid4().hex


class Store:
    """The kneetune database: migrations on open, per-thread connections, typed accessors."""

    def __init__(
        self, db_path: str | Path, writer: bool = False, max_bytes: int | None = None
    ) -> None:
        """Open (or create, mode 0600) the database and apply migrations. Raises
        StorageError naming the path for an empty, corrupt or unwritable database.
        writer=True takes the database's writer lock (app.storage.lock) first, for the
        server, the demo and writing CLI commands; it raises DatabaseLockedError when another
        process holds it and is released by close(). max_bytes caps the database's size
        (SQLite max_page_count); writes past it fail like a full disk (StorageFullError)."""
        self.path = Path(db_path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer_lock = WriterLock(self.path) if writer else None
        self._local = threading.local()
        self._all: list[sqlite3.Connection] = []
        self._lock = threading.Lock()
        self._max_bytes = max_bytes
        self._limit_version = 0
        self.last_write_error: str | None = None  # "full" | "read_only" until a write succeeds
        created = not self.path.exists()
        check_database_file(self.path)
        try:
            db = self.connection()
            db.execute("PRAGMA journal_mode=WAL")
            self.applied = migrate(db.conn)
        except sqlite3.DatabaseError as e:
            self.close()
            if not writable_dir(self.path.parent):
                raise StorageError(
                    f"the data directory {self.path.parent} is read-only: the database "
                    f"{self.path} cannot be opened for writing ({e})",
                    field="database",
                    fix="make the data directory writable, or set KNEETUNE_DATA_DIR to one that is",
                ) from None
            if _is_read_only(e):
                raise StorageError(
                    f"the database {self.path} is read-only ({e})",
                    field="database",
                    fix="make the data directory and the database file writable",
                ) from None
            raise StorageError(
                f"the database file {self.path} is corrupt ({e})",
                field="database",
                fix="restore the file from a backup, or move it away to start a new database",
            ) from None
        if not created and not writable_dir(self.path.parent):
            self.close()
            raise StorageError(
                f"the data directory {self.path.parent} is read-only: the database "
                f"{self.path} could be read but not written",
                field="database",
                fix="make the data directory writable, or set KNEETUNE_DATA_DIR to one that is",
            )

    # -- size limit and health --------------------------------------------------------
    def set_max_bytes(self, max_bytes: int | None) -> None:
        """Change the size cap (None: no cap); every thread's connection picks it up on
        its next use."""
        with self._lock:
            self._max_bytes = max_bytes
            self._limit_version += 1

    def _apply_limit(self, db: sqlite_utils.Database) -> None:
        if getattr(self._local, "limit_version", 0) == self._limit_version:
            return
        self._local.limit_version = self._limit_version
        pages = _NO_PAGE_LIMIT
        if self._max_bytes is not None:
            page_size = int(db.conn.execute("PRAGMA page_size").fetchone()[0])
            pages = max(1, self._max_bytes // page_size)
        db.conn.execute(f"PRAGMA max_page_count = {int(pages)}")

    def health(self) -> dict[str, Any]:
        """Storage state for /api/health: state ok | read_only | full | unavailable, the
        path, the free space of its file system in bytes and the last write failure."""
        out: dict[str, Any] = {"path": str(self.path), "state": "ok"}
        try:
            out["free_bytes"] = shutil.disk_usage(self.path.parent).free
            conn = self.connection().conn
            conn.execute("SELECT count(*) FROM migrations").fetchone()
            pages, limit, spare = (
                int(conn.execute(f"PRAGMA {p}").fetchone()[0])
                for p in ("page_count", "max_page_count", "freelist_count")
            )
        except (OSError, sqlite3.Error) as e:
            state = "unavailable" if writable_dir(self.path.parent) else "read_only"
            return {**out, "state": state, "detail": str(e)}
        out["last_write_error"] = self.last_write_error
        if not writable_dir(self.path.parent) or not os.access(self.path, os.W_OK):
            out["state"] = "read_only"
        elif out["free_bytes"] < MIN_FREE_BYTES or limit - pages + spare < 2:
            out["state"] = "full"
        return out

    def _write_failed(self, e: BaseException) -> BaseException:
        """Translate a failed write into the typed storage error (others unchanged)."""
        full = isinstance(e, sqlite3.Error) and _is_full(e)
        if full or (isinstance(e, OSError) and e.errno == errno.ENOSPC):
            self.last_write_error = "full"
            return StorageFullError(
                f"storage full: the database {self.path} cannot grow ({e})",
                field="database",
                fix="free disk space (or raise the size limit), then resume",
            )
        if isinstance(e, sqlite3.Error) and (
            _is_read_only(e) or not writable_dir(self.path.parent)
        ):
            self.last_write_error = "read_only"
            return StorageError(
                f"the database {self.path} is read-only ({e})",
                field="database",
                fix="make the data directory and the database file writable",
            )
        return e

    # -- connections and transactions -------------------------------------------------
    def connection(self) -> sqlite_utils.Database:
        """The calling thread's sqlite-utils Database (opened on first use)."""
        db: sqlite_utils.Database | None = getattr(self._local, "db", None)
        if db is None:
            conn = sqlite3.connect(str(self.path), timeout=30.0, check_same_thread=True)
            try:
                conn.execute("PRAGMA busy_timeout=30000")
                conn.execute("PRAGMA foreign_keys=ON")
                conn.execute("PRAGMA synchronous=FULL")
            except sqlite3.Error:
                conn.close()  # never keep a half-opened connection
                raise
            db = sqlite_utils.Database(conn)
            self._local.db = db
            with self._lock:
                self._all.append(conn)
        self._apply_limit(db)
        return db

    @contextmanager
    def transaction(self) -> Iterator[sqlite_utils.Database]:
        """BEGIN IMMEDIATE ... COMMIT (ROLLBACK on any error); nested use is a savepoint."""
        try:
            db = self.connection()
        except sqlite3.Error as e:  # the file cannot even be opened (read-only directory)
            raise self._write_failed(e) from None
        if db.conn.in_transaction:
            with db.atomic():
                yield db
            return
        try:
            db.conn.execute("BEGIN IMMEDIATE")
        except sqlite3.Error as e:
            raise self._write_failed(e) from None
        try:
            yield db
            db.conn.execute("COMMIT")
        except BaseException as e:
            if db.conn.in_transaction:
                db.conn.execute("ROLLBACK")
            err = self._write_failed(e)
            if err is e:
                raise
            raise err from None
        self.last_write_error = None

    def release(self) -> None:
        """Close the calling thread's connection (worker threads call this as they end)."""
        db: sqlite_utils.Database | None = getattr(self._local, "db", None)
        if db is None:
            return
        self._local.db = None
        with self._lock:
            if db.conn in self._all:
                self._all.remove(db.conn)
        db.conn.close()

    def close(self) -> None:
        """Close every connection this Store opened (any thread)."""
        with self._lock:
            conns, self._all = self._all, []
        for conn in conns:
            try:
                conn.close()
            except sqlite3.ProgrammingError:
                pass
        self._local = threading.local()
        if self.writer_lock is not None:
            self.writer_lock.release()

    def rows(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> list[dict[str, Any]]:
        """Query rows as decoded dicts (``*_json`` columns parsed). A row whose JSON cannot
        be decoded is skipped and logged, so one bad row never breaks a list."""
        out = []
        for r in self.connection().query(sql, params):
            try:
                out.append(decode_row(r))
            except (ValueError, TypeError, UnicodeDecodeError) as e:
                log.error("skipped an unreadable stored row (%s): %s", _row_name(r), e)
        return out

    def _one(self, table: str, key: str, value: Any, what: str, fix: str) -> dict[str, Any]:
        """The one row of table whose key column equals value: NotFoundError when there is
        none, StoredRowError (naming it) when it exists but cannot be decoded."""
        rows = self.rows(f"SELECT * FROM {table} WHERE {key} = ?", (value,))
        if rows:
            return rows[0]
        if self.connection().execute(f"SELECT 1 FROM {table} WHERE {key} = ?", (value,)).fetchone():
            raise StoredRowError(
                f"the stored {what} {value!r} cannot be read (corrupt data)",
                field=f"{what}_id",
                fix="delete it, or restore it from an export; the server log names the fault",
            )
        raise NotFoundError(f"unknown {what} {value!r}", field=f"{what}_id", fix=fix)

    def exists(self, table: str, key: str, value: Any) -> bool:
        """Whether a row with this key exists (without decoding it)."""
        sql = f"SELECT 1 FROM {table} WHERE {key} = ?"
        return self.connection().execute(sql, (value,)).fetchone() is not None

    def raw_rows(self, table: str, where: str, params: tuple[Any, ...], order: str) -> list[dict]:
        """Rows exactly as stored (no decoding), for export."""
        return list(self.connection().table(table).rows_where(where, params, order_by=order))

    def insert(self, db: sqlite_utils.Database, table: str, row: dict[str, Any]) -> int | None:
        """Insert one already-encoded row inside the caller's transaction; returns rowid."""
        return db.table(table).insert(row).last_rowid

    # -- patients ---------------------------------------------------------------------
    def _patient_row(self, data: dict[str, Any], partial: bool) -> dict[str, Any]:
        unknown = set(data) - set(PATIENT_FIELDS) - {"id"}
        if unknown:
            raise InvalidInputError(
                f"unknown patient field(s) {sorted(unknown)}",
                field=sorted(unknown)[0],
                fix=f"use only {', '.join(PATIENT_FIELDS)}",
            )
        if (not partial or "name" in data) and not str(data.get("name") or "").strip():
            raise InvalidInputError("patient name is missing", field="name", fix="give a name")
        for key in ("name", "preset", "side", "notes"):
            if data.get(key) is not None:
                check_free_json(data[key], field=key)
        if "side" in data and data["side"] is not None and data["side"] not in SIDES:
            raise InvalidInputError(
                f"side {data['side']!r} is not valid", field="side", fix="use left or right"
            )
        for key, lo, hi in (
            ("body_mass_kg", 20.0, 250.0),
            ("height_m", 1.0, 2.3),
            ("cadence_steps_per_min", 40.0, 160.0),
        ):
            v = data.get(key)
            if v is not None and not (isinstance(v, (int, float)) and lo <= v <= hi):
                raise InvalidInputError(
                    f"{key}={v!r} is out of range", field=key, fix=f"give a number in [{lo}, {hi}]"
                )
        row = {k: data[k] for k in PATIENT_FIELDS if k in data and k not in ("data", "clinical")}
        if "data" in data:
            if not isinstance(data["data"], dict):
                raise InvalidInputError("data must be an object", field="data", fix="send {}")
            check_data_keys(data["data"])
            row["data_json"] = dumps(check_free_json(data["data"], field="data"))
        if data.get("clinical") is not None:
            row["clinical_json"] = dumps(check_clinical(data["clinical"]))
        return row

    def create_patient(self, data: dict[str, Any]) -> dict[str, Any]:
        """Validate and insert a patient; returns it (with its new id)."""
        row = self._patient_row(data, partial=False)
        now = time.time()
        row |= {"id": data.get("id") or new_id(), "created_at": now, "updated_at": now}
        row.setdefault("notes", "")
        row.setdefault("data_json", "{}")
        row.setdefault("clinical_json", "{}")
        with self.transaction() as db:
            self.insert(db, "patients", row)
        return self.get_patient(row["id"])

    def get_patient(self, patient_id: str) -> dict[str, Any]:
        return self._one("patients", "id", patient_id, "patient", "list patients first")

    def _require(self, table: str, value: str, what: str) -> None:
        if not self.exists(table, "id", value):
            raise NotFoundError(
                f"unknown {what} {value!r}", field=f"{what}_id", fix=f"list {what}s first"
            )

    def list_patients(self) -> list[dict[str, Any]]:
        return self.rows("SELECT * FROM patients ORDER BY created_at, id")

    def update_patient(self, patient_id: str, data: dict[str, Any]) -> dict[str, Any]:
        row = self._patient_row(data, partial=True)
        row.pop("id", None)
        with self.transaction() as db:
            self._require("patients", patient_id, "patient")
            if row:
                db.table("patients").update(patient_id, row | {"updated_at": time.time()})
        return self.get_patient(patient_id)

    def delete_patient(self, patient_id: str) -> None:
        """Delete a patient without sessions (their data is never lost silently)."""
        with self.transaction() as db:
            self._require("patients", patient_id, "patient")
            n = db.execute("SELECT count(*) FROM sessions WHERE patient_id = ?", (patient_id,))
            if n.fetchone()[0]:
                from app.errors import ConflictError

                raise ConflictError(
                    f"patient {patient_id!r} has sessions",
                    field="patient_id",
                    fix="export and delete the sessions first, or keep the patient",
                )
            # its visits hold no session (a session blocks the deletion): opened, never used
            db.execute("DELETE FROM visits WHERE patient_id = ?", (patient_id,))
            db.execute("DELETE FROM patients WHERE id = ?", (patient_id,))

    # -- audit and events -------------------------------------------------------------
    def audit(
        self, actor: str, action: str, target: str, details: dict[str, Any] | None = None
    ) -> None:
        """Append one audit entry (who did what to which object)."""
        details = details or {}
        sid = details.get("session_id") or (target if action.startswith("session.") else None)
        with self.transaction() as db:
            self.insert(
                db,
                "audit",
                {
                    "ts": time.time(),
                    "actor": actor,
                    "action": action,
                    "target": target,
                    "session_id": sid,
                    "details_json": dumps(details),
                },
            )

    def list_audit(self, session_id: str | None = None) -> list[dict[str, Any]]:
        if session_id is None:
            return self.rows("SELECT * FROM audit ORDER BY id")
        return self.rows("SELECT * FROM audit WHERE session_id = ? ORDER BY id", (session_id,))

    def add_event(self, db: sqlite_utils.Database, event: dict[str, Any]) -> None:
        """Insert an event row inside the caller's transaction."""
        row = dict(event)
        row["details_json"] = dumps(row.pop("details", {}) or {})
        row.setdefault("created_at", time.time())
        self.insert(db, "events", row)

    def list_events(self, session_id: str) -> list[EventRow]:
        self._require("sessions", session_id, "session")
        rows = self.rows("SELECT * FROM events WHERE session_id = ? ORDER BY id", (session_id,))
        return cast(list[EventRow], rows)

    # -- sessions ---------------------------------------------------------------------
    def get_session(self, session_id: str, with_engine: bool = False) -> SessionRow:
        row = self._one("sessions", "id", session_id, "session", "list sessions first")
        if not with_engine:
            row.pop("engine", None)
        return cast(SessionRow, row)

    def list_sessions(self, patient_id: str | None = None) -> list[SessionSummary]:
        cols = "id, patient_id, visit_id, mode, state, reason, update_index, created_by, "
        cols += "created_at, updated_at, started_at, ended_at"
        if patient_id is None:
            rows = self.rows(f"SELECT {cols} FROM sessions ORDER BY created_at, id")
        else:
            rows = self.rows(
                f"SELECT {cols} FROM sessions WHERE patient_id = ? ORDER BY created_at, id",
                (patient_id,),
            )
        return cast(list[SessionSummary], rows)

    def set_session(self, db: sqlite_utils.Database, session_id: str, **fields: Any) -> None:
        """Update session columns inside the caller's transaction (``engine`` is JSON)."""
        row = {k: v for k, v in fields.items() if k != "engine"}
        if "engine" in fields:
            row["engine_json"] = dumps(fields["engine"])
        row["updated_at"] = time.time()
        db.table("sessions").update(session_id, row)

    def list_updates(self, session_id: str) -> list[UpdateRow]:
        self._require("sessions", session_id, "session")
        rows = self.rows(
            "SELECT * FROM impedance_updates WHERE session_id = ? ORDER BY update_index",
            (session_id,),
        )
        return cast(list[UpdateRow], rows)

    def list_cycles(self, session_id: str) -> list[CycleRow]:
        self._require("sessions", session_id, "session")
        rows = self.rows(
            "SELECT * FROM gait_cycles WHERE session_id = ? ORDER BY id", (session_id,)
        )
        return cast(list[CycleRow], rows)

    def list_samples(
        self,
        session_id: str | None = None,
        *,
        patient_ids: list[str] | None = None,
        session_ids: list[str] | None = None,
        mode: str | None = None,
        phase: str | None = None,
        usable_only: bool = False,
    ) -> list[dict[str, Any]]:
        """Samples filtered by session(s), patient(s), mode and phase, in storage order."""
        where, params = ["1=1"], []
        if session_id is not None:
            session_ids = [session_id]
        for col, values in (("session_id", session_ids), ("patient_id", patient_ids)):
            if values is not None:
                where.append(f"{col} IN ({','.join('?' * len(values))})" if values else "0=1")
                params += list(values)
        if mode is not None:
            where.append("mode = ?")
            params.append(mode)
        if phase is not None:
            where.append("phase = ?")
            params.append(phase)
        if usable_only:
            where.append("usable = 1")
        return self.rows(
            f"SELECT * FROM samples WHERE {' AND '.join(where)} ORDER BY id", tuple(params)
        )

    # -- policies and jobs ------------------------------------------------------------
    def get_policy(self, policy_id: str) -> dict[str, Any]:
        return self._one(
            "policies",
            "id",
            policy_id,
            "policy",
            "pre-train a policy first or pick one from the policy list",
        )

    def list_policies(
        self, session_id: str | None = None, kind: str | None = None
    ) -> list[dict[str, Any]]:
        where, params = ["1=1"], []
        if session_id is not None:
            where.append("session_id = ?")
            params.append(session_id)
        if kind is not None:
            where.append("kind = ?")
            params.append(kind)
        sql = f"SELECT * FROM policies WHERE {' AND '.join(where)} ORDER BY rowid"
        return self.rows(sql, tuple(params))

    def put_job(self, job_id: str, **fields: Any) -> None:
        """Create or update a background job row."""
        now = time.time()
        row = {k: v for k, v in fields.items() if k not in ("params", "result")}
        for k in ("params", "result"):
            if k in fields:
                row[f"{k}_json"] = dumps(fields[k])
        with self.transaction() as db:
            exists = db.execute("SELECT 1 FROM jobs WHERE id = ?", (job_id,)).fetchone()
            if exists:
                db.table("jobs").update(job_id, row | {"updated_at": now})
            else:
                row.setdefault("params_json", "{}")
                self.insert(db, "jobs", row | {"id": job_id, "created_at": now, "updated_at": now})

    def get_job(self, job_id: str) -> dict[str, Any]:
        return self._one("jobs", "id", job_id, "job", "list jobs first")

    def engine_state(self, session_id: str) -> Any:
        """The resumable engine state stored with the last committed update (or None)."""
        row = (
            self.connection()
            .execute("SELECT engine_json FROM sessions WHERE id = ?", (session_id,))
            .fetchone()
        )
        return loads(row[0]) if row and row[0] is not None else None
