"""Emergency-stop reply latency when storage is in trouble: the database locked by another
process (`BEGIN EXCLUSIVE` held in a subprocess), against a free database.

Each trial runs a simulated session (MuJoCo, SessionManager in process), e-stops it once it
committed its first update, and times SessionManager.estop() (call -> reply, ms). Under the
lock the reply answers from the plant's acknowledgment after at most ESTOP_WRITE_WAIT_S (s) of
waiting for its rows (app.session.journal keeps them); the figure `locked_rows_written_s` is
how long after the lock ended the e-stop's event and audit row were stored.
`python -m benchmarks estop_storage`.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from app.bus import Bus
from app.session.manager import SessionManager
from app.settings import Settings
from app.storage.store import Store

TRIALS = 8
HOLD_LOCK = """
import sqlite3, sys
c = sqlite3.connect(sys.argv[1], isolation_level=None)
c.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
sys.stdin.read()
c.execute("ROLLBACK")
"""


def _stored(store: Store, sid: str) -> bool:
    kinds = [e["kind"] for e in store.list_events(sid)]
    return "estop" in kinds and "session.estop" in [a["action"] for a in store.list_audit(sid)]


def _trial(tmp: Path, i: int, locked: bool) -> tuple[float, float | None]:
    """(reply ms, s from the lock's end to the rows stored, or None when not locked)."""
    store = Store(tmp / f"k{i}-{int(locked)}.db")
    mgr = SessionManager(store, Bus(history=200), Settings(link_poll_s=0.02))
    try:
        pid = store.create_patient({"name": "Bench"})["id"]
        spec = {"patient_id": pid, "max_updates": 200, "seed": i,
                "plant": {"kind": "sim", "preset": "default", "pace": None}}  # fmt: skip
        sid = mgr.create(spec, "bench")["id"]
        mgr.start(sid, "bench")
        end = time.monotonic() + 120
        while store.get_session(sid)["update_index"] < 1 and time.monotonic() < end:
            time.sleep(0.01)
        holder = None
        if locked:
            holder = subprocess.Popen(
                [sys.executable, "-c", HOLD_LOCK, str(store.path)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
        t0 = time.perf_counter()
        out = mgr.estop(sid, "bench")
        reply_ms = (time.perf_counter() - t0) * 1e3
        assert out["estop"]["confirmed"] and out["state"] == "estopped"
        written_s = None
        if holder is not None:
            time.sleep(0.5)  # the lock held a while after the reply
            assert holder.stdin is not None
            holder.stdin.close()
            holder.wait(10)
            t1 = time.perf_counter()
            while not _stored(store, sid) and time.perf_counter() - t1 < 60:
                time.sleep(0.01)
            written_s = time.perf_counter() - t1
        return reply_ms, written_s
    finally:
        mgr.shutdown()
        store.close()


def run() -> dict[str, object]:
    free, locked, written = [], [], []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for i in range(TRIALS):
            free.append(_trial(tmp, i, False)[0])
            ms, w = _trial(tmp, i, True)
            locked.append(ms)
            assert w is not None
            written.append(w)

    def p(x: list[float], q: float) -> float:
        return round(float(np.percentile(np.asarray(x), q)), 2)

    return {
        "trials": TRIALS,
        "free_reply_ms_p50": p(free, 50),
        "free_reply_ms_max": round(max(free), 2),
        "locked_reply_ms_p50": p(locked, 50),
        "locked_reply_ms_max": round(max(locked), 2),
        "locked_rows_written_s_max": round(max(written), 3),
    }
