"""Store: migrations from empty and idempotent, WAL, patients CRUD, typed bad-input errors."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from app.errors import ConflictError, InvalidInputError, NotFoundError
from app.storage.migrate import migrate, migration_files
from app.storage.store import Store


def test_migrations_from_empty_and_idempotent(tmp_path: Path) -> None:
    s = Store(tmp_path / "a.db")
    names = [p.name for p in migration_files()]
    assert s.applied == names and names[0].startswith("0001_")
    tables = set(s.connection().table_names())
    for t in (
        "patients",
        "sessions",
        "impedance_updates",
        "samples",
        "gait_cycles",
        "policies",
        "events",
        "audit",
        "jobs",
        "migrations",
    ):
        assert t in tables
    s.close()
    again = Store(tmp_path / "a.db")
    assert again.applied == []
    assert migrate(again.connection().conn) == []
    rows = again.rows("SELECT name FROM migrations ORDER BY name")
    assert [r["name"] for r in rows] == names
    mode = again.connection().execute("PRAGMA journal_mode").fetchone()[0]
    assert mode == "wal"
    again.close()


def test_failed_migration_rolls_back(tmp_path: Path) -> None:
    mdir = tmp_path / "m"
    mdir.mkdir()
    (mdir / "0001_ok.sql").write_text("CREATE TABLE a (x INTEGER);\n")
    (mdir / "0002_bad.sql").write_text(
        "CREATE TABLE b (x INTEGER);\nINSERT INTO nope VALUES (1);\n"
    )
    conn = sqlite3.connect(tmp_path / "m.db")
    with pytest.raises(sqlite3.OperationalError):
        migrate(conn, mdir)
    names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert "a" in names and "b" not in names
    assert [r[0] for r in conn.execute("SELECT name FROM migrations")] == ["0001_ok.sql"]


def test_patient_crud_and_errors(store: Store) -> None:
    p = store.create_patient({"name": "Ann", "side": "left", "body_mass_kg": 70.0})
    assert store.get_patient(p["id"])["name"] == "Ann"
    assert store.update_patient(p["id"], {"notes": "ok"})["notes"] == "ok"
    assert [x["id"] for x in store.list_patients()] == [p["id"]]
    with pytest.raises(InvalidInputError) as e:
        store.create_patient({"name": "B", "side": "middle"})
    assert e.value.field == "side" and "left or right" in str(e.value)
    with pytest.raises(InvalidInputError):
        store.create_patient({"name": "B", "height": 1.8})
    with pytest.raises(InvalidInputError):
        store.create_patient({"name": ""})
    with pytest.raises(NotFoundError):
        store.get_patient("nope")
    store.delete_patient(p["id"])
    with pytest.raises(NotFoundError):
        store.delete_patient(p["id"])


def test_delete_patient_with_sessions_is_refused(store: Store) -> None:
    from app.bus import Bus
    from app.session.manager import SessionManager

    p = store.create_patient({"name": "Ann"})
    SessionManager(store, Bus()).create({"patient_id": p["id"]}, "t")
    with pytest.raises(ConflictError):
        store.delete_patient(p["id"])
    assert store.get_patient(p["id"])


def test_transaction_rolls_back_on_error(store: Store) -> None:
    with pytest.raises(RuntimeError), store.transaction() as db:
        db.execute("INSERT INTO audit (ts, actor, action, target) VALUES (1, 'a', 'b', 'c')")
        raise RuntimeError("boom")
    assert store.list_audit() == []
    store.audit("me", "session.start", "s1", {"session_id": "s1"})
    assert [a["actor"] for a in store.list_audit("s1")] == ["me"]
