"""One writer per database: an exclusive advisory lock on a file beside the SQLite file.

A server, demo or CLI command that writes takes WriterLock(db_path) before it opens the
database for writing; a second one on the same database refuses to start with
DatabaseLockedError, naming the PID of the process holding it. The lock is fcntl.flock on
`<db>.lock` (released by the kernel when the holder exits, even on SIGKILL); the holder's
PID is written into the file for the message.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from app.errors import ConflictError


class DatabaseLockedError(ConflictError):
    """Another process holds the writer lock of this database."""


def lock_path(db_path: Path) -> Path:
    """The lock file of a database: `<db>.lock` in the same directory."""
    return db_path.with_name(db_path.name + ".lock")


class WriterLock:
    """Hold the exclusive writer lock of `db_path` from construction until release()."""

    def __init__(self, db_path: str | Path) -> None:
        self.path = lock_path(Path(db_path))
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise DatabaseLockedError(
                f"the database {Path(db_path)} is in use by another kneetune process "
                f"(PID {holder}); one writer per database",
                field="data_dir",
                fix=f"stop process {holder} first, or use another KNEETUNE_DATA_DIR",
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        os.fsync(fd)
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        """Release the lock (idempotent)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
