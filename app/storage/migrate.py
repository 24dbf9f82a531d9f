"""Schema migrations: migrations/NNNN_name.sql applied in order, each in one transaction.

Applied migrations are recorded in the ``migrations`` table (name, applied_at); running again
applies only the new files, so migrate() is idempotent. Released files are never edited.
"""

from __future__ import annotations

import re
import sqlite3
import time
from pathlib import Path

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"
_NAME = re.compile(r"^(\d{4})_[a-z0-9_]+\.sql$")


def migration_files(directory: Path = MIGRATIONS_DIR) -> list[Path]:
    """The migration files in order of their 4-digit number; rejects duplicate numbers."""
    files = sorted(p for p in directory.glob("*.sql") if _NAME.match(p.name))
    numbers = [p.name[:4] for p in files]
    dupes = sorted({n for n in numbers if numbers.count(n) > 1})
    if dupes:
        raise RuntimeError(f"duplicate migration numbers {dupes} in {directory}: renumber them")
    return files


def _statements(sql: str) -> list[str]:
    """Split a migration into complete statements (sqlite3.complete_statement aware)."""
    out, buf = [], ""
    for line in sql.splitlines(keepends=True):
        buf += line
        if sqlite3.complete_statement(buf):
            if buf.strip():
                out.append(buf)
            buf = ""
    if buf.strip() and not all(
        ln.strip().startswith("--") or not ln.strip() for ln in buf.splitlines()
    ):
        raise RuntimeError("migration ends with an incomplete SQL statement")
    return out


def migrate(conn: sqlite3.Connection, directory: Path = MIGRATIONS_DIR) -> list[str]:
    """Apply pending migrations in order; returns the names applied now (empty if none)."""
    conn.execute(
        "CREATE TABLE IF NOT EXISTS migrations (name TEXT PRIMARY KEY, applied_at REAL NOT NULL)"
    )
    if conn.in_transaction:
        conn.commit()
    applied_now: list[str] = []
    for path in migration_files(directory):
        conn.execute("BEGIN IMMEDIATE")
        try:
            done = conn.execute("SELECT 1 FROM migrations WHERE name = ?", (path.name,)).fetchone()
            if done:
                conn.execute("COMMIT")
                continue
            for stmt in _statements(path.read_text()):
                conn.execute(stmt)
            conn.execute(
                "INSERT INTO migrations (name, applied_at) VALUES (?, ?)", (path.name, time.time())
            )
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        applied_now.append(path.name)
    return applied_now
