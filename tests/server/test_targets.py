"""The target routes (server/routes/targets.py) with the real app, store and fake plant: read
the normative default, change it with a reason (audited, published, drawn as the tuner uses
it), refuse values beyond the clinical limits naming the field, and refuse accepting an
achievable value that no diagnosis offered."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import orjson
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from tests.server.conftest import CLINICIAN, assert_problem, login, make_app
from tests.server.test_sessions import _factory, _spec


@pytest.fixture
def tapp(tmp_path: Path) -> Iterator[FastAPI]:
    a = make_app(tmp_path, plant_factory=_factory)
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


@pytest.fixture
def client(tapp: FastAPI) -> TestClient:
    return login(TestClient(tapp), CLINICIAN)


def _sid(client: TestClient) -> str:
    pid = client.post("/api/patients", json={"name": "Ann Example"}).json()["id"]
    r = client.post("/api/sessions", json=_spec(pid))
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_the_default_then_a_change_with_its_reason(client: TestClient, tapp: FastAPI) -> None:
    sid = _sid(client)
    v = client.get(f"/api/sessions/{sid}/target").json()
    assert v["revision"] == 0 and v["is_default"] and v["history"] == []
    assert v["out_of_reach"] is None
    swe = next(p for p in v["phases"] if p["phase"] == "SWE")
    assert swe["peak_tol_deg"] == 1.5 and swe["time_tol_pct"] == pytest.approx(3.0)
    assert v["limits"]["timing_offset_frac"] == {
        "low": -0.06, "high": 0.06, "unit": "fraction of the cycle"}  # fmt: skip
    body = {
        "target": {"SWE": {"timing_offset_frac": -0.04, "timing_tol_frac": 0.03}},
        "reason": "swing end accepted earlier",
        "preference": "swing feels slow",
    }
    r = client.put(f"/api/sessions/{sid}/target", json=body)
    assert r.status_code == 200, r.text
    v = r.json()
    assert v["revision"] == 1 and not v["is_default"]
    new = next(p for p in v["phases"] if p["phase"] == "SWE")
    assert new["peak_time_pct"] == pytest.approx(swe["peak_time_pct"] - 4.0)
    assert new["pct_range"] == pytest.approx([new["peak_time_pct"] - 3, new["peak_time_pct"] + 3])
    (h,) = v["history"]
    assert (h["author"], h["reason"], h["preference"]) == (
        CLINICIAN[0], "swing end accepted earlier", "swing feels slow")  # fmt: skip
    audit = client.get(f"/api/sessions/{sid}/audit").json()
    assert [a["actor"] for a in audit if a["action"] == "session.target_set"] == [CLINICIAN[0]]
    published = [orjson.loads(b) for b in tapp.state.ctx.bus.history(sid)]
    assert any(m.get("type") == "target" and m.get("revision") == 1 for m in published)


def test_out_of_limits_and_missing_reasons_are_problems(client: TestClient) -> None:
    sid = _sid(client)
    r = client.put(
        f"/api/sessions/{sid}/target",
        json={"target": {"STF": {"peak_tol_deg": 9.0}}, "reason": "wider"},
    )
    body = assert_problem(r, 422)
    # the schema carries the clinical limits: the field and the limit are named
    assert body["field"] == "target.STF.peak_tol_deg" and "3" in str(body["detail"]), body
    r = client.put(f"/api/sessions/{sid}/target", json={"target": {}, "reason": " "})
    assert_problem(r, 422)
    r = client.put(f"/api/sessions/{sid}/target", json={"target": {"XYZ": {}}, "reason": "typo"})
    assert assert_problem(r, 422)["field"] == "target.XYZ"  # the schema names the unknown phase
    r = client.post(f"/api/sessions/{sid}/target/accept-achievable", json={"reason": "ok"})
    assert_problem(r, 409)
    assert client.get(f"/api/sessions/{sid}/target").json()["history"] == []
