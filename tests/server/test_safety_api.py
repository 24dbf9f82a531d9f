"""The safety surface of the API: e-stop and its audited release, control requests for a
session this process does not run, the write-only pairing key, bounded spec numbers."""

from __future__ import annotations

import io
import zipfile
from typing import Any

from fastapi.testclient import TestClient

from app.storage.store import Store
from tests.fakes import START
from tests.server import test_sessions as ts
from tests.server.conftest import assert_problem
from tests.server.test_sessions import _new_session, _spec, _wait

sapp, client = ts.sapp, ts.client  # the fixtures of the session route tests (fake plants)

KEY = "maker-secret-pairing-key"


def test_estop_then_the_audited_release_showing_the_knees_safe_set(client: TestClient) -> None:
    sid = _new_session(client)["id"]
    client.post(f"/api/sessions/{sid}/start")
    _wait(client, sid, lambda s: s["update_index"] >= 1)
    r = client.post(f"/api/sessions/{sid}/estop")
    assert r.status_code == 200
    s = r.json()
    assert s["state"] == "estopped" and s["estop"]["confirmed"] is True
    assert s["estop"]["acked_at_wall_s"] > 0 and s["safety"]["latched"]
    shown = s["safety"]["release_params"]
    assert shown == START.to_mapping() == s["knee_params"]
    wrong = {p: dict(v) for p, v in shown.items()}
    wrong["STF"]["k_nm_per_deg"] += 1.0
    assert_problem(
        client.post(
            f"/api/sessions/{sid}/release-estop",
            json={"params": wrong, "latch": s["safety"]["latch"]},
        ),
        422,
    )
    assert client.get(f"/api/sessions/{sid}").json()["safety"]["latched"]
    latch = s["safety"]["latch"]
    assert isinstance(latch, str) and latch
    body = {"params": shown, "latch": latch}
    r = client.post(f"/api/sessions/{sid}/release-estop", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["safety"]["latch"] is None
    assert not r.json()["safety"]["latched"] and r.json()["state"] == "estopped"
    actions = [a["action"] for a in client.get(f"/api/sessions/{sid}/audit").json()]
    assert "session.estop" in actions and "session.release_estop" in actions
    assert_problem(client.post(f"/api/sessions/{sid}/release-estop", json=body), 409)


def test_control_of_a_session_this_process_does_not_run_is_never_2xx(
    client: TestClient, sapp: Any
) -> None:
    sid = _new_session(client)["id"]
    store: Store = sapp.state.ctx.store
    with store.transaction() as db:  # as another process running it would have written
        store.set_session(db, sid, state="running", owner_pid=999_999_999, owner_host="elsewhere")
    params = {"params": START.to_mapping()}
    for r in (
        client.post(f"/api/sessions/{sid}/estop"),
        client.post(f"/api/sessions/{sid}/pause"),
        client.post(f"/api/sessions/{sid}/stop"),
        client.put(f"/api/sessions/{sid}/override", json=params),
        client.post(f"/api/sessions/{sid}/approve"),
    ):
        body = assert_problem(r, 409)
        assert "not run by this process" in body["detail"] or "cannot" in body["detail"]
    kinds = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert "estop" not in kinds
    assert client.get(f"/api/sessions/{sid}").json()["state"] == "running"


def test_the_pairing_key_is_write_only(client: TestClient, sapp: Any) -> None:
    pid = client.post("/api/patients", json={"name": "Key"}).json()["id"]
    device = {"kind": "device", "address": "ws://127.0.0.1:9", "pairing_key": KEY}
    r = client.post("/api/sessions", json=_spec(pid, plant=device))
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    for body in (r.text, client.get(f"/api/sessions/{sid}").text):
        assert KEY not in body and "********" in body
    for body in (
        client.get("/api/sessions").text,
        client.get(f"/api/patients/{pid}/sessions").text,
    ):
        assert KEY not in body
    assert KEY.encode() not in client.get(f"/api/sessions/{sid}/export.json").content
    z = zipfile.ZipFile(io.BytesIO(client.get(f"/api/sessions/{sid}/export.zip").content))
    assert all(KEY.encode() not in z.read(n) for n in z.namelist())
    stored = sapp.state.ctx.store.get_session(sid)["spec"]["plant"]["pairing_key"]
    assert stored == KEY  # kept to reach the device


def test_spec_numbers_have_upper_bounds(client: TestClient) -> None:
    pid = client.post("/api/patients", json={"name": "Bounds"}).json()["id"]
    for plant in (
        {"kind": "device", "pairing_key": KEY, "timeout_s": 1e9},
        {"kind": "device", "pairing_key": KEY, "address": "http://x"},
        {"kind": "device", "pairing_key": "k" * 300},
        {"kind": "sim", "pace": 1e9},
    ):
        assert_problem(client.post("/api/sessions", json=_spec(pid, plant=plant)), 422)
    # looser than the installation's bound: a valid spec in conflict with the setting (409)
    assert_problem(client.post("/api/sessions", json=_spec(pid, safety_bound_deg=30.0)), 409)


def test_the_stop_capability_sends_the_estop_without_a_login_and_nothing_else(
    client: TestClient, sapp: Any
) -> None:
    """A page showing a live session keeps its e-stop when the login expired: the session's
    stop capability (header X-Kneetune-Stop) sends that session's e-stop, audited, and can do
    nothing else; a wrong one is refused."""
    sid = _new_session(client)["id"]
    other = _new_session(client)["id"]
    client.post(f"/api/sessions/{sid}/start")
    _wait(client, sid, lambda s: s["update_index"] >= 1)
    cap = client.get(f"/api/sessions/{sid}").json()["safety"]["stop_capability"]
    assert isinstance(cap, str) and len(cap) >= 24
    with TestClient(sapp) as expired:  # no cookie, no token: as after the login expired
        header = {"X-Kneetune-Stop": cap}
        assert_problem(expired.post(f"/api/sessions/{sid}/pause", headers=header), 401)
        assert_problem(expired.get(f"/api/sessions/{sid}", headers=header), 401)
        assert_problem(expired.post(f"/api/sessions/{other}/estop", headers=header), 403)
        bad = {"X-Kneetune-Stop": cap[:-2] + "xx"}
        assert_problem(expired.post(f"/api/sessions/{sid}/estop", headers=bad), 403)
        r = expired.post(f"/api/sessions/{sid}/estop", headers=header)
        assert r.status_code == 200, r.text
        assert r.json()["state"] == "estopped" and r.json()["estop"]["confirmed"] is True
    audit = client.get(f"/api/sessions/{sid}/audit").json()
    stops = [a for a in audit if a["action"] == "session.estop"]
    assert stops and stops[-1]["actor"].endswith("(stop capability)")
    assert client.get(f"/api/sessions/{other}").json()["state"] == "created"
