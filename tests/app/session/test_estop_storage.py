"""The e-stop never waits on storage and never lies: with the database locked by another
process, or on a full file system (a small tmpfs), the reply comes from the plant's
acknowledgment, the session shows estopped and its rows waiting, and the event and audit row
are written once storage allows (never lost)."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bus import Bus
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store
from tests.fakes import START, FakePlant
from tests.waiting import wait_for

HOLD_LOCK = """
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
sys.stdin.read()
c.execute("ROLLBACK")
"""


def _running(store: Store, plant: FakePlant) -> tuple[SessionManager, str]:
    mgr = SessionManager(store, Bus(history=500), Settings(link_poll_s=0.02), lambda *_: plant)
    pid = store.create_patient({"name": "Storage"})["id"]
    spec = {"patient_id": pid, "max_updates": 500, "initial_params": START.to_mapping()}
    sid = mgr.create(spec, "clin")["id"]
    mgr.start(sid, "clin")
    wait_for(lambda: store.get_session(sid)["update_index"] >= 1, 30, what="update 1")
    return mgr, sid


def _stored(store: Store, sid: str) -> bool:
    kinds = [e["kind"] for e in store.list_events(sid)]
    audit = [a["action"] for a in store.list_audit(sid)]
    return "estop" in kinds and "session.estop" in audit


def _estop_answers_from_the_knee(mgr: SessionManager, sid: str, plant: FakePlant) -> None:
    out = mgr.estop(sid, "clin")
    assert out["estop"]["confirmed"] is True and plant.latched
    assert out["state"] == "estopped" and out["safety"]["latched"]
    assert out["safety"]["storage"] is not None and out["safety"]["storage"]["pending"] >= 1
    wait_for(lambda: mgr.storage_status()["stalled"], 10, what="storage trouble reported")
    assert mgr.get(sid)["state"] == "estopped"  # from memory until stored


def test_estop_with_the_database_locked_by_another_process(tmp_path: Path) -> None:
    store = Store(tmp_path / "k.db")
    plant = FakePlant(seed=2, delay_s=0.01)
    mgr, sid = _running(store, plant)
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD_LOCK, str(tmp_path / "k.db")],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        _estop_answers_from_the_knee(mgr, sid, plant)
        assert not _stored(store, sid)
    finally:
        assert holder.stdin is not None
        holder.stdin.close()
        holder.wait(10)
    wait_for(lambda: _stored(store, sid), 60, what="the e-stop's rows written after the lock")
    assert mgr.get(sid)["safety"]["storage"] is None and not mgr.storage_status()["pending"]
    assert store.get_session(sid)["state"] == "estopped"
    mgr.shutdown()
    store.close()


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 3 MiB tmpfs (root only), unmounted afterwards."""
    mnt = tmp_path / f"tmpfs-{uuid.uuid4().hex[:6]}"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _fill(path: Path) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o600)
    try:
        with contextlib.suppress(OSError):
            while True:
                os.write(fd, b"\0" * 65536)
    finally:
        os.close(fd)


def test_estop_on_a_full_disk(small_disk: Path) -> None:
    store = Store(small_disk / "k.db")
    plant = FakePlant(seed=2, delay_s=0.01)
    mgr, sid = _running(store, plant)
    filler = small_disk / "filler"
    _fill(filler)
    try:
        _estop_answers_from_the_knee(mgr, sid, plant)
    finally:
        filler.unlink()
    wait_for(lambda: _stored(store, sid), 60, what="the e-stop's rows written after space freed")
    assert store.get_session(sid)["state"] == "estopped"
    mgr.shutdown()
    store.close()
