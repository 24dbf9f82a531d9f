"""Storage faults: empty and corrupt database files, a read-only data directory, a
full disk during a session, and the mode of new database files.

The full disk is simulated honestly on the real database file: SQLite's max_page_count
(Store.set_max_bytes) caps the file at its current size, so the next write that needs a new
page fails inside SQLite with SQLITE_FULL ("database or disk is full"), the same error and
the same code path as ENOSPC from the file system. Lifting the cap is "space is back".
The read-only directory is a real read-only mount (a tmpfs remounted read-only) inside a
private user and mount namespace (`unshare -rm`), so root's permission override does not
hide it and nothing outside the test sees the mount.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import pytest

from app.errors import StorageError, StorageFullError
from app.storage.store import Store
from tests.app.conftest import Harness
from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[3]


def test_an_empty_database_file_is_refused_with_its_path(tmp_path: Path) -> None:
    db = tmp_path / "kneetune.db"
    db.write_bytes(b"")
    with pytest.raises(StorageError) as e:
        Store(db)
    assert str(db) in e.value.message and "empty" in e.value.message and e.value.fix
    assert db.stat().st_size == 0  # nothing was written into it: no new admin, no schema


def test_a_corrupt_database_file_is_refused_with_its_path(tmp_path: Path) -> None:
    db = tmp_path / "kneetune.db"
    db.write_bytes(b"this is not a database" * 100)
    with pytest.raises(StorageError) as e:
        Store(db)
    assert str(db) in e.value.message and "not an SQLite database" in e.value.message
    good = tmp_path / "good.db"
    Store(good).close()
    raw = bytearray(good.read_bytes())
    raw[100:4096] = b"\xff" * (4096 - 100)  # header intact, schema page destroyed
    good.write_bytes(bytes(raw))
    with pytest.raises(StorageError) as e:
        Store(good)
    assert str(good) in e.value.message and "corrupt" in e.value.message


def test_the_cli_names_the_bad_database_without_a_traceback(tmp_path: Path) -> None:
    db = tmp_path / "kneetune.db"
    db.write_bytes(b"")
    env = {**os.environ, "KNEETUNE_DATA_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    for cmd in (["serve", "--no-viewer", "--port", "1"], ["create-admin", "--help"][:1]):
        r = subprocess.run(
            [sys.executable, "-m", "server", *cmd],
            env=env, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
        )  # fmt: skip
        if cmd[0] == "create-admin":
            continue
        assert r.returncode == 2, r.stderr
        assert str(db) in r.stderr and "Traceback" not in r.stderr


def test_new_database_files_are_private(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        s = Store(tmp_path / "new.db")
        s.create_patient({"name": "A"})
    finally:
        os.umask(old)
    for f in tmp_path.glob("new.db*"):  # the database and its WAL and shared-memory files
        assert stat.S_IMODE(f.stat().st_mode) == 0o600, f
    s.close()


def test_health_reports_a_full_database(tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from tests.server.conftest import make_app

    app = make_app(tmp_path)
    c = TestClient(app)
    assert c.get("/api/health").json()["storage"]["state"] == "ok"
    store = app.state.ctx.store
    store.set_max_bytes(tmp_path.joinpath("kneetune.db").stat().st_size)
    with pytest.raises(StorageFullError):
        for i in range(10_000):
            store.create_patient({"name": f"p{i}", "notes": "x" * 3000})
    r = c.get("/api/health")
    assert r.status_code == 503 and r.json() == {"ok": False, "storage": r.json()["storage"]}
    assert r.json()["storage"]["state"] == "full"
    store.set_max_bytes(None)
    store.create_patient({"name": "after"})
    assert c.get("/api/health").status_code == 200
    store.close()


_READ_ONLY = textwrap.dedent(
    """
    import sys
    from fastapi.testclient import TestClient
    from app.errors import StorageError
    from app.storage.store import Store
    from tests.server.conftest import make_app
    d = sys.argv[1]
    if sys.argv[2] == "make":
        Store(d + "/kneetune.db").close()
        raise SystemExit(0)
    if sys.argv[2] == "live":  # the directory turns read-only under a running store
        import subprocess
        s = Store(d + "/live.db")
        s.close()  # (a file open for writing would keep the remount from happening)
        subprocess.run(["mount", "-o", "remount,ro", d], check=True)
        print("HEALTH", s.health()["state"])
        try:
            s.create_patient({"name": "x"})
        except StorageError as e:
            print("WRITE", type(e).__name__)
        raise SystemExit(0)
    try:
        Store(d + "/kneetune.db")
    except StorageError as e:
        print("REFUSED", e.message)
    """
)


def test_a_read_only_data_directory_is_refused_at_start(tmp_path: Path) -> None:
    if shutil.which("unshare") is None or shutil.which("mount") is None:
        pytest.skip("needs unshare and mount (util-linux) for a real read-only mount")
    d = tmp_path / "ro"
    d.mkdir()
    script = tmp_path / "ro.py"
    script.write_text(_READ_ONLY)
    py = f"{sys.executable} {script} {d}"
    shell = f"mount -t tmpfs tmpfs {d} || exit 99; {py} make && {py} live && {py} check"
    r = subprocess.run(
        ["unshare", "-rm", "sh", "-c", shell],
        env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    if r.returncode == 99 or (r.returncode != 0 and "unshare" in r.stderr):
        pytest.skip(f"no private mount namespace here: {r.stderr.strip()[-200:]}")
    assert "REFUSED" in r.stdout, r.stdout + r.stderr
    assert "read-only" in r.stdout and str(d) in r.stdout
    assert "HEALTH read_only" in r.stdout  # /api/health's storage state
    assert "WRITE StorageError" in r.stdout  # a typed error (503), not a raw traceback


def _wait(pred: Callable[[], bool], timeout_s: float = 30.0) -> None:
    wait_for(pred, timeout_s, interval_s=0.02, what="the condition")


def test_a_full_disk_pauses_the_session_and_resume_loses_nothing(
    harness: Callable[..., Harness], tmp_path: Path
) -> None:
    h = harness(delay_s=0.005)
    s = h.manager.create(h.spec(max_updates=12, seed=4), "tester")
    sid = s["id"]
    h.manager.start(sid, "tester")
    _wait(lambda: h.store.get_session(sid)["update_index"] >= 2)
    h.store.set_max_bytes(h.store.path.stat().st_size)  # the disk is full from now on
    # the session view says so even where storage refused the state row itself
    _wait(lambda: h.manager.get(sid)["reason"] == "storage full")
    row = h.manager.get(sid)
    assert row["state"] == "paused"
    stuck = row["update_index"]
    assert h.store.health()["state"] == "full"
    w = h.manager._worker(sid)
    assert w is not None
    waited = w.control.waits  # the engine looks at its mailbox again and again, and waits on
    _wait(lambda: w.control.waits >= waited + 3)  # (nothing walks on, nothing is marked failed)
    assert h.store.get_session(sid)["update_index"] == stuck
    assert h.manager.get(sid)["state"] == "paused"
    h.manager.resume(sid, "tester")  # still full: it pauses again, keeping the update
    _wait(lambda: h.manager.get(sid)["reason"] == "storage full")
    h.store.set_max_bytes(None)  # space is back
    h.manager.resume(sid, "tester")
    end = h.manager.wait(sid, 120)
    assert end["state"] in ("succeeded", "failed") and end["reason"] != "storage full"
    ups = [u["update_index"] for u in h.store.list_updates(sid)]
    assert ups == list(range(1, end["update_index"] + 1))  # no update lost or doubled
    assert len(h.store.list_cycles(sid)) == 4 * len(ups)
    events = h.store.list_events(sid)
    assert not any("Storage" in e["message"] for e in events if e["kind"] == "failed")
    if end["state"] == "failed":
        assert end["reason"] == "max updates reached"
