"""The viser 3D view: bound to 127.0.0.1, follows a sim session and moves the walker's bodies
from the poses of each walk (real SimPlant, as fast as possible)."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
from fastapi.testclient import TestClient

from server.background import free_port
from tests.server.conftest import CLINICIAN, login, make_app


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
        end = time.monotonic() + 60
        while viewer.frames_shown < 5 and time.monotonic() < end:
            time.sleep(0.1)
        assert viewer.frames_shown >= 5
        dev = {"kind": "device", "address": "ws://127.0.0.1:1", "pairing_key": "k" * 8}
        other = client.post("/api/sessions", json={**spec, "plant": dev}).json()["id"]
        assert client.get(f"/api/sessions/{other}/viewer").json()["url"] is None
