"""The viser 3D view: bound to 127.0.0.1, follows a sim session and moves the walker's bodies
from the poses of each walk (real SimPlant, as fast as possible)."""

from __future__ import annotations

from pathlib import Path

import httpx
import viser
from fastapi.testclient import TestClient

from tests.server.conftest import CLINICIAN, login, make_app
from tests.serving import free_port
from tests.waiting import wait_for


def test_viewer_follows_a_sim_session(tmp_path: Path) -> None:
    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with TestClient(app) as raw:
        client = login(raw, CLINICIAN)
        viewer = app.state.ctx.viewer
        assert viewer is not None and viewer.url.startswith("http://127.0.0.1:")
        assert httpx.get(viewer.url, timeout=10).status_code == 404  # no token, no page
        pid = client.post("/api/patients", json={"name": "V"}).json()["id"]
        spec = {
            "patient_id": pid,
            "max_updates": 2,
            "plant": {"kind": "sim", "preset": "default", "pace": None},
        }
        sid = client.post("/api/sessions", json=spec).json()["id"]
        url = client.get(f"/api/sessions/{sid}/viewer").json()["url"]
        assert url.startswith(viewer.origin + "/t/")
        assert httpx.get(url, timeout=10).status_code == 200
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
    from server.viewer.pose_feed import POSE_RATE_HZ, tapping_factory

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
    slow = make(SimPlantSpec(pace=0.05), {}, "level", 0, "s2")  # a cycle would take ~20 s
    got: list[object] = []
    t = threading.Thread(target=lambda: got.extend(slow.walk(3)))
    t.start()
    assert offered.wait(60)
    slow.stop()
    t.join(60)
    assert not t.is_alive() and len(got) == 1 and len(offers) == 1
    assert offers[0][1] == POSE_RATE_HZ * 0.05


def test_viewer_refuses_without_a_token_or_from_a_foreign_origin(tmp_path: Path) -> None:
    """The view on its own port needs the session's token and refuses a cross-origin WebSocket."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with TestClient(app) as raw:
        client = login(raw, CLINICIAN)
        viewer = app.state.ctx.viewer
        assert viewer is not None
        pid = client.post("/api/patients", json={"name": "V"}).json()["id"]
        sid = client.post("/api/sessions", json={"patient_id": pid}).json()["id"]
        assert TestClient(app).get(f"/api/sessions/{sid}/viewer").status_code == 401
        url = client.get(f"/api/sessions/{sid}/viewer").json()["url"]
        ws_url = url.replace("http://", "ws://").rstrip("/")
        page = httpx.get(url, timeout=10)
        assert page.status_code == 200 and page.headers["x-content-type-options"] == "nosniff"
        bare = viewer.origin.replace("http://", "ws://")
        forged = ws_url.rsplit("/", 1)[0] + "/not-a-token"
        for target, origin, status in (
            (bare, viewer.origin, 404),  # no token
            (forged, viewer.origin, 404),  # a guessed token
            (ws_url, "http://evil.example", 403),  # a foreign page holding the token
            (ws_url, None, 403),  # no Origin: not the iframe
        ):
            headers = {"Origin": origin} if origin else {}
            try:
                with connect(target, additional_headers=headers, open_timeout=5, proxy=None):
                    raise AssertionError(f"{target} from {origin} was accepted")
            except InvalidStatus as e:
                assert e.response.status_code == status
        with connect(ws_url, origin=viewer.origin, open_timeout=5, proxy=None,  # type: ignore[arg-type]
                     subprotocols=[f"viser-v{viser.__version__}"]) as ws:  # type: ignore[list-item]  # fmt: skip
            assert ws.protocol is not None  # the iframe's own origin with the token: accepted
        viewer.guard.revoke_all()
        assert httpx.get(url, timeout=10).status_code == 404
