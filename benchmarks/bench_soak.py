"""Soak benchmark: memory stays flat over many sessions ("memory grows for the life
of the process").

A fresh subprocess (so that nothing else this run did is counted) builds the dashboard app
(server.main.create_app, 3D view off, a temporary database) and runs 100 simulated sessions
through its SessionManager in rounds of 5 concurrent sessions, each walking the real MuJoCo
SimPlant for 6 impedance updates (24 gait cycles, as fast as possible). Figures:

- rss_after_10_mib / rss_after_100_mib: the process's resident set size (VmRSS of
  /proc/self/status, MiB) after 10 and after 100 ended sessions (a gc.collect() before each
  reading; no malloc trimming);
- rss_growth_10_to_100_mib: their difference; the goal is <= 50 MiB on a 2-core machine;
- workers_held / bus_channels: SessionManager worker entries and bus channels still held
  after the 100 (the manager releases ended sessions; the bus keeps at most max_channels);
- sessions_per_s: throughput of the run.

Run alone: `python -m benchmarks soak` (or `python -m benchmarks.bench_soak`).
"""

from __future__ import annotations

import gc
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SESSIONS, FIRST, ROUND = 100, 10, 5
UPDATES_PER_SESSION = 6
GOAL_MIB = 50.0


def rss_mib() -> float:
    """Resident set size of this process in MiB (VmRSS)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS in /proc/self/status")


def _child() -> dict[str, Any]:
    from app.settings import Settings
    from server.config import ServerSettings
    from server.main import create_app

    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(data_dir=Path(tmp), db_path=Path(tmp) / "soak.db")
        app = create_app(settings, ServerSettings(viewer_enabled=False))
        ctx = app.state.ctx
        pid = ctx.store.create_patient({"name": "Soak", "preset": "default"})["id"]
        spec = {
            "patient_id": pid,
            "max_updates": UPDATES_PER_SESSION,
            "plant": {"kind": "sim", "preset": "default", "pace": None},
        }
        readings: dict[int, float] = {}
        states: dict[str, int] = {}
        t0 = time.perf_counter()
        done = 0
        while done < SESSIONS:
            sids = []
            for i in range(ROUND):
                s = ctx.manager.create({**spec, "seed": done + i}, "soak")
                ctx.manager.start(s["id"], "soak")
                sids.append(s["id"])
            for sid in sids:
                st = ctx.manager.wait(sid, 300)["state"]
                states[st] = states.get(st, 0) + 1
            done += ROUND
            if done in (FIRST, SESSIONS):
                end = time.monotonic() + 10  # worker threads release after wait() returns
                while ctx.manager.live_workers() and time.monotonic() < end:
                    time.sleep(0.01)
                gc.collect()
                readings[done] = rss_mib()
        wall = time.perf_counter() - t0
        out = {
            "sessions": SESSIONS,
            "updates_per_session": UPDATES_PER_SESSION,
            "concurrent": ROUND,
            "rss_after_10_mib": round(readings[FIRST], 1),
            "rss_after_100_mib": round(readings[SESSIONS], 1),
            "rss_growth_10_to_100_mib": round(readings[SESSIONS] - readings[FIRST], 1),
            "goal_growth_mib": GOAL_MIB,
            "workers_held": ctx.manager.live_workers(),
            "bus_channels": ctx.bus.channels(),
            "bus_max_channels": ctx.bus.max_channels,
            "end_states": states,
            "sessions_per_s": round(SESSIONS / wall, 2),
        }
        ctx.manager.shutdown()
        ctx.store.close()
    return out


def run() -> dict[str, Any]:
    """Run the soak in a fresh subprocess and return its figures."""
    root = Path(__file__).resolve().parents[1]
    r = subprocess.run(
        [sys.executable, "-m", "benchmarks.bench_soak", "--child"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=3600,
        stdin=subprocess.DEVNULL,
    )
    if r.returncode != 0:
        raise RuntimeError(f"soak child failed ({r.returncode}): {r.stderr[-2000:]}")
    res: dict[str, Any] = json.loads(r.stdout.strip().splitlines()[-1])
    res["within_goal"] = res["rss_growth_10_to_100_mib"] <= GOAL_MIB
    return res


if __name__ == "__main__":
    if "--child" in sys.argv:
        print(json.dumps(_child()), flush=True)
    else:
        print(json.dumps(run(), indent=2))
