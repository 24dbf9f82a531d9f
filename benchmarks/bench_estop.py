"""Emergency-stop latency through the dashboard: request -> stop acknowledged by the plant.

The dashboard runs as its own process (`python -m server serve`, benchmarks.bench_server's
Dashboard) with 8 simulated sessions walking at real time (pace 1.0). Each measurement
e-stops one running session over HTTP (bearer token) and starts a replacement, so that 8
keep running. The figure is the wall time from sending the request to the plant's
acknowledgment of the latched stop (`estop.acked_at_wall_s` of the reply, stamped by the
server right after plant.emergency_stop() returned; same host clock), and the full HTTP
round trip. Two conditions: quiet, and during a burst of 40 concurrent anonymous logins
(unknown usernames, so that every one costs a full argon2 verification) sent just before.
Goal: p99 <= 100 ms in both.
"""

from __future__ import annotations

import asyncio
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from benchmarks.bench_server import Dashboard

RUNNING = 8
N_QUIET = 25
N_BURST = 20
BURST = 40
BURST_LEAD_S = 0.15  # the burst is in flight (hashing) when the e-stop is sent


def _pct(x: list[float], q: float) -> float:
    return round(float(np.percentile(np.asarray(x) * 1e3, q)), 2)


def _wait_running(d: Dashboard, sid: str, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        s = d.http.get(f"/api/sessions/{sid}").json()
        if s["state"] == "running":
            return
        time.sleep(0.05)
    raise RuntimeError(f"session {sid} did not start running")


def _burst(base: str, n: int, done: threading.Event, statuses: list[int]) -> None:
    async def main() -> None:
        async with httpx.AsyncClient(base_url=base, timeout=120.0) as c:

            async def one() -> None:
                who = {"username": f"nobody-{uuid.uuid4().hex[:8]}", "password": "wrong-pw-123"}
                r = await c.post("/api/auth/token", json=who)
                statuses.append(r.status_code)

            await asyncio.gather(*(one() for _ in range(n)))

    asyncio.run(main())
    done.set()


def _topped_up(d: Dashboard, running: list[str], seed: int) -> tuple[list[str], int]:
    """The sessions still running (a session may have succeeded meanwhile), topped up to
    RUNNING with new ones; returns them and the last seed used."""
    alive = [s for s in running if d.http.get(f"/api/sessions/{s}").json()["state"] == "running"]
    while len(alive) < RUNNING:
        seed += 1
        new = d.new_session(seed)
        d.start(new)
        _wait_running(d, new)
        alive.append(new)
    return alive, seed


def _estop(d: Dashboard, sid: str) -> tuple[float, float]:
    t_send = time.time()
    r = d.http.post(f"/api/sessions/{sid}/estop")
    t_reply = time.time()
    r.raise_for_status()
    est = r.json()["estop"]
    if not est["confirmed"]:
        raise RuntimeError(f"e-stop of {sid} not confirmed: {r.text}")
    return est["acked_at_wall_s"] - t_send, t_reply - t_send


def run() -> dict[str, object]:
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="kneetune-bench-estop-") as tmp:
        d = Dashboard(Path(tmp))
        try:
            seed = 500
            running: list[str] = []
            for _ in range(RUNNING):
                sid = d.new_session(seed := seed + 1)
                d.start(sid)
                running.append(sid)
            for sid in running:
                _wait_running(d, sid)
            time.sleep(3.0)  # all 8 walking (each past its first cycles)
            results: dict[str, tuple[list[float], list[float]]] = {}
            burst_status: list[int] = []
            burst_s: list[float] = []
            for cond, n in (("quiet", N_QUIET), ("burst", N_BURST)):
                ack: list[float] = []
                rtt: list[float] = []
                for _ in range(n):
                    running, seed = _topped_up(d, running, seed)
                    sid = running.pop(0)
                    done = threading.Event()
                    t_b = time.monotonic()
                    if cond == "burst":
                        threading.Thread(
                            target=_burst, args=(d.base, BURST, done, burst_status), daemon=True
                        ).start()
                        time.sleep(BURST_LEAD_S)
                    a, h = _estop(d, sid)
                    ack.append(a)
                    rtt.append(h)
                    if cond == "burst":
                        if not done.wait(300):
                            raise RuntimeError("login burst did not finish")
                        burst_s.append(time.monotonic() - t_b)
                results[cond] = (ack, rtt)
            for sid in running:
                d.stop(sid)
            for cond, (ack, rtt) in results.items():
                out[f"estop_{cond}_ack_p50_ms"] = _pct(ack, 50)
                out[f"estop_{cond}_ack_p99_ms"] = _pct(ack, 99)
                out[f"estop_{cond}_ack_max_ms"] = _pct(ack, 100)
                out[f"estop_{cond}_http_p50_ms"] = _pct(rtt, 50)
                out[f"estop_{cond}_http_p99_ms"] = _pct(rtt, 99)
                out[f"estop_{cond}_n"] = len(ack)
                out[f"estop_{cond}_ack_slowest_ms"] = [round(a * 1e3, 1) for a in sorted(ack)[-3:]]
                out[f"estop_{cond}_ack_over_100ms"] = int(np.sum(np.asarray(ack) > 0.1))
            out["burst_logins"] = BURST
            out["burst_duration_p50_s"] = round(float(np.median(burst_s)), 2)
            out["burst_statuses"] = sorted(set(burst_status))
            out["sessions_running"] = RUNNING
        finally:
            d.close()
    return out


if __name__ == "__main__":
    print(run())
