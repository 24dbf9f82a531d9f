"""Kill -9 a process mid-session, then resume in another: no committed sample is lost."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from app.bus import Bus
from app.session.manager import SessionManager
from app.storage.store import Store
from tests.fakes import FakePlant
from tests.waiting import wait_for

ROOT = Path(__file__).resolve().parents[2]


def test_kill_then_resume_loses_no_sample(tmp_path: Path) -> None:
    db = tmp_path / "crash.db"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.app.crash_worker", str(db), "40"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        sid = proc.stdout.readline().strip()
        store = Store(db)
        wait_for(lambda: store.get_session(sid)["update_index"] >= 10, 60, what="update 10")
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    k = store.get_session(sid)["update_index"]
    assert 10 <= k < 40
    before = store.list_samples(sid)
    assert len(before) == (k - 1) * 4  # every committed update's samples are there
    assert [u["update_index"] for u in store.list_updates(sid)] == list(range(1, k + 1))

    mgr = SessionManager(store, Bus(), plant_factory=lambda *a: FakePlant(seed=99))
    assert store.get_session(sid)["state"] == "interrupted"
    mgr.resume(sid, "tester")
    end = mgr.wait(sid, 60)
    n = end["update_index"]
    assert (n == 40 and end["state"] == "failed") or (k < n <= 40 and end["state"] == "succeeded")
    after = store.list_samples(sid)
    assert after[: len(before)] == before
    assert len(after) == (n - 1) * 4  # the transition across the crash is formed too
    assert [u["update_index"] for u in store.list_updates(sid)] == list(range(1, n + 1))
    kinds = [e["kind"] for e in store.list_events(sid)]
    assert "interrupted" in kinds and "resumed_after_crash" in kinds
    mgr.shutdown()
    store.close()
