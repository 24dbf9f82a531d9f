"""Dashboard benchmarks: stream latency to 10 viewers, and concurrent real-time sim sessions.

The dashboard runs as its own process (`python -m server serve`, as `make run` starts it) on a
temporary database, so the measuring clients do not compete with it for the GIL.

1. Latency: one simulated session at real-time pace with 10 WebSocket viewers; for every
   `cycle` message, receipt wall time minus its `t_cycle_end_s` (the end of the gait cycle
   as stamped by the engine). Goal p99 <= 50 ms.
2. Concurrency: N simulated sessions at real-time pace (pace 1.0) at once, one viewer each;
   a session keeps pace when its simulated gait time over the measuring window is at least
   95 % of the wall time between its first and last update. N goes 8, 16, 24, 32 (4 and 6
   if 8 fails); the figure is the largest N at which every session kept pace (goal >= 8).

Note: the engine publishes a update's 4 cycle messages together once the update is committed
and stamps `t_cycle_end_s` then, so the latency measured is from that stamp (end of the
update's last cycle plus feature, tuner and storage work) to receipt.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import orjson
from websockets.asyncio.client import connect

from app.accounts import Accounts
from app.storage.store import Store
from tests.serving import free_port

ROOT = Path(__file__).resolve().parents[1]
USER, PASSWORD = "bench", "bench-password-123"
KEEP_PACE = 0.95


class Dashboard:
    """A `python -m server serve` subprocess on a temporary data directory."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        store = Store(tmp / "kneetune.db")
        Accounts(store).create_user(USER, PASSWORD, role="clinician")
        store.close()
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "KNEETUNE_DATA_DIR": str(tmp), "KNEETUNE_VIEWER_ENABLED": "false"}
        self.log = open(tmp / "server.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server", "serve", "--port", str(self.port), "--no-viewer"],
            cwd=ROOT,
            env=env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        self.http = httpx.Client(base_url=self.base, timeout=30.0)
        end = time.monotonic() + 60
        while True:
            try:
                if self.http.get("/api/health").status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > end or self.proc.poll() is not None:
                raise RuntimeError(f"dashboard did not start: {(tmp / 'server.log').read_text()}")
            time.sleep(0.2)
        r = self.http.post("/api/auth/token", json={"username": USER, "password": PASSWORD})
        r.raise_for_status()
        self.token = r.json()["token"]
        self.http.headers["Authorization"] = f"Bearer {self.token}"
        self.patient = self.http.post("/api/patients", json={"name": "bench"}).json()["id"]

    def new_session(self, seed: int) -> str:
        spec = {
            "patient_id": self.patient,
            "seed": seed,
            "max_updates": 135,
            "plant": {"kind": "sim", "preset": "default", "pace": 1.0},
        }
        r = self.http.post("/api/sessions", json=spec)
        r.raise_for_status()
        return str(r.json()["id"])

    def start(self, sid: str) -> None:
        self.http.post(f"/api/sessions/{sid}/start").raise_for_status()

    def stop(self, sid: str) -> None:
        self.http.post(f"/api/sessions/{sid}/estop")

    def ws_url(self, sid: str) -> str:
        return f"ws://127.0.0.1:{self.port}/api/sessions/{sid}/stream"

    def close(self) -> None:
        self.http.close()
        self.proc.terminate()
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


async def _viewer(url: str, token: str, until: float, out: list[tuple[str, float, dict]]) -> None:
    async with connect(
        url, additional_headers={"Authorization": f"Bearer {token}"}, max_size=None
    ) as ws:
        while time.time() < until:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.1, until - time.time()))
            except TimeoutError:
                break
            now = time.time()
            msg = orjson.loads(raw)
            if msg.get("type") in ("cycle", "update"):
                out.append((msg["type"], now, msg))


def _latency(d: Dashboard, viewers: int, window_s: float) -> dict[str, Any]:
    sid = d.new_session(seed=1)
    got: list[tuple[str, float, dict]] = []
    start = time.time()

    async def main() -> None:
        until = start + window_s
        tasks = [
            asyncio.create_task(_viewer(d.ws_url(sid), d.token, until, got)) for _ in range(viewers)
        ]
        await asyncio.sleep(0.5)
        d.start(sid)
        await asyncio.gather(*tasks)

    asyncio.run(main())
    d.stop(sid)
    lat = (
        np.array(
            [
                now - m["t_cycle_end_s"]
                for t, now, m in got
                if t == "cycle" and m["t_wall_s"] >= start
            ]
        )
        * 1000.0
    )
    if lat.size == 0:
        raise RuntimeError("no cycle message reached the viewers")
    return {
        "latency_viewers": viewers,
        "latency_cycle_messages": int(lat.size),
        "latency_p50_ms": round(float(np.percentile(lat, 50)), 2),
        "latency_p99_ms": round(float(np.percentile(lat, 99)), 2),
        "latency_max_ms": round(float(lat.max()), 2),
    }


def _pace(d: Dashboard, n: int, window_s: float, warmup_s: float) -> list[float]:
    """Real-time ratio (simulated gait s per wall s) of each of n concurrent sessions."""
    sids = [d.new_session(seed=100 + i) for i in range(n)]
    got: dict[str, list[tuple[str, float, dict]]] = {s: [] for s in sids}
    t0 = time.time()

    async def main() -> None:
        until = t0 + warmup_s + window_s
        tasks = [asyncio.create_task(_viewer(d.ws_url(s), d.token, until, got[s])) for s in sids]
        await asyncio.sleep(0.3)
        for s in sids:
            d.start(s)
        await asyncio.gather(*tasks)

    asyncio.run(main())
    for s in sids:
        d.stop(s)
    ratios = []
    for s in sids:
        updates = [(now, m) for t, now, m in got[s] if t == "update" and now >= t0 + warmup_s]
        cycles = {m["update_index"]: [] for _, m in updates}
        for t, _, m in got[s]:
            if t == "cycle" and m["update_index"] in cycles:
                cycles[m["update_index"]].append(m["duration_s"])
        if len(updates) < 2:
            ratios.append(0.0)
            continue
        wall = updates[-1][0] - updates[0][0]
        sim = sum(sum(cycles[m["update_index"]]) for _, m in updates[1:])
        ratios.append(sim / wall if wall > 0 else 0.0)
    return ratios


def run() -> dict[str, object]:
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory(prefix="kneetune-bench-") as tmp:
        d = Dashboard(Path(tmp))
        try:
            out |= _latency(d, viewers=10, window_s=40.0)
            sustained = 0
            tried: dict[str, float] = {}
            for n in (8, 16, 24, 32):
                ratios = _pace(d, n, window_s=25.0, warmup_s=8.0)
                tried[str(n)] = round(min(ratios), 3)
                if min(ratios) < KEEP_PACE:
                    break
                sustained = n
            if sustained == 0:
                for n in (4, 6):
                    ratios = _pace(d, n, window_s=25.0, warmup_s=8.0)
                    tried[str(n)] = round(min(ratios), 3)
                    if min(ratios) >= KEEP_PACE:
                        sustained = n
            out["realtime_sessions_sustained"] = sustained
            out["realtime_min_pace_ratio_by_sessions"] = tried
            out["cpu_count"] = os.cpu_count()
        finally:
            d.close()
    return out


if __name__ == "__main__":
    print(run())
