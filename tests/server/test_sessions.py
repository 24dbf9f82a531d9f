"""Session routes and the WebSocket stream against the real SessionManager and Store, with the
scripted fake plant of tests/fakes.py (fast, no MuJoCo)."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import orjson
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from tests.fakes import BOUNDS, FakePlant
from tests.server.conftest import CLINICIAN, assert_problem, login, make_app
from tests.waiting import wait_for


def _factory(spec: Any, patient: dict[str, Any], mode: str, seed: int, sid: str) -> FakePlant:
    return FakePlant(seed=seed, delay_s=0.03)


@pytest.fixture
def sapp(tmp_path: Path) -> Iterator[FastAPI]:
    a = make_app(tmp_path, plant_factory=_factory, plant_bounds=lambda spec: BOUNDS)
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


@pytest.fixture
def client(sapp: FastAPI) -> TestClient:
    return login(TestClient(sapp), CLINICIAN)


def _spec(pid: str, **kw: Any) -> dict[str, Any]:
    return {
        "patient_id": pid,
        "plant": {"kind": "sim", "preset": "default", "pace": None},
        "max_updates": 40,
        **kw,
    }


def _new_session(client: TestClient, **kw: Any) -> dict[str, Any]:
    pid = client.post("/api/patients", json={"name": "Ann"}).json()["id"]
    r = client.post("/api/sessions", json=_spec(pid, **kw))
    assert r.status_code == 201, r.text
    return r.json()  # type: ignore[no-any-return]


def _wait(client: TestClient, sid: str, pred: Any, timeout_s: float = 20.0) -> dict[str, Any]:
    def reached() -> dict[str, Any] | None:
        s = client.get(f"/api/sessions/{sid}").json()
        return s if pred(s) else None

    return wait_for(reached, timeout_s, interval_s=0.05, what=f"session {sid} to reach {pred}")


def test_bad_session_spec_is_422_and_stores_nothing(client: TestClient) -> None:
    pid = client.post("/api/patients", json={"name": "Ann"}).json()["id"]
    bad_params = {
        p: {"k_nm_per_deg": 1e6, "theta_e_deg": 0, "c_nms_per_deg": 0}
        for p in ("STF", "STE", "SWF", "SWE")
    }
    for spec, field in (
        (_spec(pid, mode="swimming"), "mode"),
        (_spec(pid, phases={"XYZ": {}}), "phases"),
        (_spec(pid, initial_params=bad_params), "initial_params"),
        (_spec(pid, max_updates=0), "max_updates"),
        (_spec(pid, plant={"kind": "rocket"}), "plant"),
    ):
        body = assert_problem(client.post("/api/sessions", json=spec), 422)
        assert field in (body["field"] or "") + body["detail"], body
    assert_problem(client.post("/api/sessions", json=_spec("no-such-patient")), 404)
    assert client.get("/api/sessions").json() == []


def test_the_api_refuses_research_variants_naming_the_field(client: TestClient) -> None:
    """A generated cohort patient, LSPI, a random initial policy and the experiment fields
    are the research harness's (benchmarks.research.variants), never a session option."""
    pid = client.post("/api/patients", json={"name": "Ann"}).json()["id"]
    for spec, field in (
        (_spec(pid, plant={"kind": "sim", "preset": "gen0_3", "pace": None}), "plant.preset"),
        (_spec(pid, phases={"STE": {"algorithm": "lspi"}}), "phases.STE.algorithm"),
        (_spec(pid, phases={"SWF": {"initial_policy": "random"}}), "phases.SWF.initial_policy"),
        (_spec(pid, timing="cycle"), "timing"),
        (_spec(pid, action_scaling="paper"), "action_scaling"),
    ):
        body = assert_problem(client.post("/api/sessions", json=spec), 422)
        assert body["field"] == field and "kneetune cohort" in body["fix"], body
    assert client.get("/api/sessions").json() == []
    catalog = client.get("/api/catalog").json()
    assert "algorithms" not in catalog and catalog["initial_policies"] == ["zero", "pretrained"]


def test_session_lifecycle_stream_and_audit(sapp: FastAPI, client: TestClient) -> None:
    s = _new_session(client)
    sid = s["id"]
    assert s["state"] == "created"
    assert_problem(client.post(f"/api/sessions/{sid}/pause"), 409)
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        seen: dict[str, dict[str, Any]] = {}
        seqs = []
        while not {"status", "cycle", "update"} <= set(seen):
            msg = orjson.loads(ws.receive_bytes())
            seen.setdefault(msg["type"], msg)
            seqs.append(msg["seq"])
        assert seqs == sorted(seqs) and seqs[0] == 1  # the late joiner got the history first
    cycle, update = seen["cycle"], seen["update"]
    assert len(cycle["pct"]) == len(cycle["knee_angle_deg"]) == 101
    assert set(update["phases"]) == {"STF", "STE", "SWF", "SWE"}
    assert client.post(f"/api/sessions/{sid}/pause").json()["state"] == "paused"
    params = client.get("/api/catalog").json()["start_params"]
    params["SWF"]["k_nm_per_deg"] = 1e6
    body = assert_problem(client.put(f"/api/sessions/{sid}/override", json={"params": params}), 422)
    assert "SWF" in body["detail"]
    assert client.post(f"/api/sessions/{sid}/resume").status_code == 200
    _wait(client, sid, lambda s: s["state"] == "running")
    r = client.put(f"/api/sessions/{sid}/approve-mode", json={"on": True})
    assert r.status_code == 200
    after = client.post(f"/api/sessions/{sid}/estop").json()
    assert after["state"] == "estopped" and after["reason"] == "emergency stop"
    assert after["estop"]["confirmed"] is True and after["safety"]["latched"] is True
    assert_problem(client.post(f"/api/sessions/{sid}/start"), 409)
    kinds = [e["kind"] for e in client.get(f"/api/sessions/{sid}/events").json()]
    assert "estop" in kinds
    actions = [a["action"] for a in client.get(f"/api/sessions/{sid}/audit").json()]
    for a in (
        "session.create",
        "session.start",
        "session.pause",
        "session.resume",
        "session.approve_mode",
        "session.estop",
    ):
        assert a in actions
    assert all(a["actor"] == CLINICIAN[0] for a in client.get(f"/api/sessions/{sid}/audit").json())
    ups = client.get(f"/api/sessions/{sid}/updates").json()
    assert ups and ups[0]["update_index"] >= 1
    hist = client.get(f"/api/patients/{s['patient_id']}/sessions").json()
    assert [h["id"] for h in hist] == [sid]
    _check_exports(client, sid)


def _check_exports(client: TestClient, sid: str) -> None:
    r = client.get(f"/api/sessions/{sid}/export.json")
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    assert sid.encode() in r.content and b"session.estop" in r.content  # audit included
    r = client.get(f"/api/sessions/{sid}/export.zip")
    assert r.status_code == 200
    names = zipfile.ZipFile(io.BytesIO(r.content)).namelist()
    assert names and all(n.endswith((".csv", ".json")) for n in names)
    r = client.get(f"/api/sessions/{sid}/export.rrd")
    assert r.status_code == 200 and r.content[:4] == b"RRF2"
    assert_problem(client.get("/api/sessions/nope/export.json"), 404)


def test_stream_unknown_session_and_foreign_origin(client: TestClient) -> None:
    with client.websocket_connect("/api/sessions/nope/stream") as ws:
        with pytest.raises(WebSocketDisconnect) as e:
            ws.receive_bytes()
    assert e.value.code == 4404
    s = _new_session(client)
    headers = {"origin": "http://evil.example"}
    with client.websocket_connect(f"/api/sessions/{s['id']}/stream", headers=headers) as ws:
        with pytest.raises(WebSocketDisconnect) as e:
            ws.receive_bytes()
    assert e.value.code == 4403


def test_many_viewers_get_the_same_bytes(sapp: FastAPI, client: TestClient) -> None:
    s = _new_session(client)
    bus = sapp.state.ctx.bus
    sockets = [client.websocket_connect(f"/api/sessions/{s['id']}/stream") for _ in range(3)]
    entered = [ws.__enter__() for ws in sockets]
    try:
        first = [ws.receive_bytes() for ws in entered]  # the "created" status from history
        sent = bus.publish(
            s["id"],
            {"type": "event", "kind": "fault", "phase": None, "actor": "system", "message": "test"},
        )
        got = [ws.receive_bytes() for ws in entered]
        assert len(set(first)) == 1 and all(g == sent for g in got)
    finally:
        for ws in sockets:
            ws.__exit__(None, None, None)


def test_slow_viewer_is_closed_not_waited_for(sapp: FastAPI, client: TestClient) -> None:
    """A viewer whose queue overflows is closed with 1013; publishing never blocks."""
    s = _new_session(client)
    bus = sapp.state.ctx.bus
    sapp.state.ctx.server.stream_queue_messages = 16
    with client.websocket_connect(f"/api/sessions/{s['id']}/stream") as ws:
        ws.receive_bytes()
        for i in range(500):  # returns although nobody reads: the callback only schedules
            bus.publish(s["id"], {"type": "event", "kind": "fault", "message": str(i)})
        codes = []
        with pytest.raises(WebSocketDisconnect) as e:
            for _ in range(600):
                codes.append(orjson.loads(ws.receive_bytes())["seq"])
        assert e.value.code == 1013


def test_pretrain_job_api(client: TestClient) -> None:
    body = assert_problem(client.post("/api/pretrain", json={"phases": ["XX"]}), 422)
    assert "XX" in body["detail"]
    r = client.post("/api/pretrain", json={"patient_ids": ["nobody"], "mode": "level"})
    assert r.status_code == 202, r.text
    jid = r.json()["id"]

    def ended() -> dict[str, Any] | None:
        job = client.get(f"/api/pretrain/{jid}").json()
        return None if job["state"] in ("queued", "running") else job

    job = wait_for(ended, 20, what="the pretrain job to end")
    assert job["state"] == "failed" and job["error"]  # no samples: the job says so
    assert client.get("/api/policies").json() == []
    assert_problem(client.get("/api/pretrain/nope"), 404)


def test_approve_mode_waits_for_the_clinician(client: TestClient) -> None:
    s = _new_session(client, approve_mode=True)
    sid = s["id"]
    assert_problem(client.post(f"/api/sessions/{sid}/approve"), 409)  # not running
    client.post(f"/api/sessions/{sid}/start")
    s = _wait(client, sid, lambda s: s["proposed"] is not None)
    held, proposed = s["update_index"], s["proposed"]
    assert client.post(f"/api/sessions/{sid}/approve").status_code == 200
    # a 200 means done: the approval is recorded and the proposal is the parameter history's
    approved = [e for e in _events(client, sid) if e["kind"] == "approved"]
    assert [e["update_index"] for e in approved] == [held]
    assert client.get(f"/api/sessions/{sid}/updates").json()[held - 1]["params"] == proposed
    s = _wait(client, sid, lambda s: s["update_index"] > held and s["proposed"] is not None)
    assert client.post(f"/api/sessions/{sid}/reject").status_code == 200
    rejected = [e for e in _events(client, sid) if e["kind"] == "rejected"]
    assert [e["update_index"] for e in rejected] == [s["update_index"]]
    client.post(f"/api/sessions/{sid}/stop")
    # nothing was walked while the proposal waited: the next update's first cycle ended after
    # the clinician's approval
    doc = client.get(f"/api/sessions/{sid}/export.json").json()
    ends = [c["t_end_wall_s"] for c in doc["gait_cycles"] if c["update_index"] == held + 1]
    assert len(ends) == 4 and min(ends) > approved[0]["created_at"]


def _events(client: TestClient, sid: str) -> list[dict[str, Any]]:
    return client.get(f"/api/sessions/{sid}/events").json()  # type: ignore[no-any-return]
