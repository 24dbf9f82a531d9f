"""The viser 3D view: bound to 127.0.0.1, follows a sim session and moves the walker's bodies
from the poses of each walk (real SimPlant, as fast as possible)."""

from __future__ import annotations

from pathlib import Path

import httpx
from fastapi.testclient import TestClient

from server.background import free_port
from tests.server.conftest import CLINICIAN, login, make_app
from tests.waiting import wait_for


def test_viewer_follows_a_sim_session(tmp_path: Path) -> None:
    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with TestClient(app) as raw:
        client = login(raw, CLINICIAN)
        viewer = app.state.ctx.viewer
        assert viewer is not None and viewer.url.startswith("http://127.0.0.1:")
        assert httpx.get(viewer.url, timeout=10).status_code == 200
        pid = client.post("/api/patients", json={"name": "V"}).json()["id"]
        spec = {
            "patient_id": pid,
            "max_updates": 2,
            "plant": {"kind": "sim", "preset": "default", "pace": None},
        }
        sid = client.post("/api/sessions", json=spec).json()["id"]
        assert client.get(f"/api/sessions/{sid}/viewer").json()["url"] == viewer.url
        assert viewer.session_id == sid
        assert client.post(f"/api/sessions/{sid}/start").status_code == 200
        wait_for(lambda: viewer.frames_shown >= 5, 60, interval_s=0.1, what="5 frames shown")
        dev = {"kind": "device", "address": "ws://127.0.0.1:1", "pairing_key": "k" * 8}
        other = client.post("/api/sessions", json={**spec, "plant": dev}).json()["id"]
        assert client.get(f"/api/sessions/{other}/viewer").json()["url"] is None


def test_pose_tap_streams_each_cycle_while_it_is_walked() -> None:
    """Paced: one offer per cycle, with that cycle's own frames at the paced rate, made
    before the tap's real-time wait for the cycle (so the view plays it while it is walked);
    stop() ends the wait at once."""
    import threading

    from app.session.specs import SimPlantSpec
    from server.pose_tap import POSE_RATE_HZ, tapping_factory

    offers: list[tuple[int, float]] = []
    offered = threading.Event()

    class Sink:
        def offer(self, session_id: str, bodies: list[str], frames: object, rate_hz: float) -> None:
            offers.append((len(frames), rate_hz))  # type: ignore[arg-type]
            offered.set()

    make = tapping_factory(lambda: Sink())
    fast = make(SimPlantSpec(pace=None), {}, "level", 0, "s1")
    cycles = fast.walk(2)
    assert [n for n, _ in offers] == [len(c.poses) for c in cycles]  # type: ignore[arg-type]
    assert {r for _, r in offers} == {POSE_RATE_HZ}
    offers.clear()
    offered.clear()
    slow = make(SimPlantSpec(pace=0.001), {}, "level", 0, "s2")  # a cycle would take ~20 min
    got: list[object] = []
    t = threading.Thread(target=lambda: got.extend(slow.walk(3)))
    t.start()
    assert offered.wait(60)
    slow.stop()
    t.join(60)
    assert not t.is_alive() and len(got) == 1 and len(offers) == 1
    assert offers[0][1] == POSE_RATE_HZ * 0.001
