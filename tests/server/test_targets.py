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
from tests.waiting import wait_for
from tuner.normative import load_curve, target_time_features
from tuner.target import CLINICAL_LIMITS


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


@pytest.fixture
def simapp(tmp_path: Path) -> Iterator[FastAPI]:
    a = make_app(tmp_path)  # the real sim plant
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


def _walking(client: TestClient, preset: str) -> str:
    pid = client.post("/api/patients", json={"name": "Sam Example"}).json()["id"]
    spec = {
        "patient_id": pid,
        "plant": {"kind": "sim", "preset": preset, "pace": 6.0, "use_patient_body": False},
        "max_updates": 200,
    }
    r = client.post("/api/sessions", json=spec)
    assert r.status_code == 201, r.text
    sid = str(r.json()["id"])
    assert client.post(f"/api/sessions/{sid}/start").status_code == 200
    wait_for(
        lambda: client.get(f"/api/sessions/{sid}").json()["update_index"] >= 3,
        60.0,
        interval_s=0.1,
        what="three updates walked",
    )
    return sid


def test_symmetry_with_the_sound_side_is_an_audited_target(simapp: FastAPI) -> None:
    client = login(TestClient(simapp), CLINICIAN)
    sid = _walking(client, "transfemoral_sound")
    r = client.post(f"/api/sessions/{sid}/target/symmetry", json={"note": "patient asked"})
    assert r.status_code == 200, r.text
    v = r.json()
    sym = v["symmetry"]
    assert v["revision"] == 1 and sym["n_cycles"] >= 4
    (h,) = v["history"]
    assert h["source"] == "symmetry" and h["author"] == CLINICIAN[0]
    assert h["reason"].startswith("symmetry with the sound side: sound knee over")
    assert h["reason"].endswith("; patient asked")
    for f in sym["clipped"]:
        assert f in h["reason"]  # every clipped field is named in the audit trail
    assert 0.3 < sym["sound_stance_frac"] < 0.8 and 0.3 < sym["prosthetic_stance_frac"] < 0.8
    assert f"stance {100 * sym['sound_stance_frac']:.1f} % sound" in h["reason"]
    normative = target_time_features(load_curve("adult_natural"))
    for i, name in enumerate(("STF", "STE", "SWF", "SWE")):
        want = sym["sound"][name]["peak_deg"] - normative.peak_angle_deg[i]
        lim = CLINICAL_LIMITS["peak_offset_deg"]
        got = v["target"][name]["peak_offset_deg"]
        assert got == pytest.approx(min(max(want, lim.low), lim.high))
        assert sym["wanted"][name]["peak_offset_deg"] == pytest.approx(want)
    assert client.get(f"/api/sessions/{sid}/target").json()["target"] == v["target"]
    audit = client.get(f"/api/sessions/{sid}/audit").json()
    assert [a["details"]["source"] for a in audit if a["action"] == "session.target_set"] == [
        "symmetry"
    ]
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    html = client.get(f"/api/sessions/{sid}/report.html")
    assert html.status_code == 200 and "symmetry with the sound side" in html.text


def test_symmetry_is_refused_without_sound_side_data(simapp: FastAPI) -> None:
    client = login(TestClient(simapp), CLINICIAN)
    sid = _walking(client, "default")
    r = client.post(f"/api/sessions/{sid}/target/symmetry", json={})
    body = assert_problem(r, 409)
    assert body["field"] == "sound_side" and "transfemoral_sound" in str(body["fix"]), body
    assert client.get(f"/api/sessions/{sid}/target").json()["history"] == []
    assert client.post(f"/api/sessions/{sid}/stop").status_code == 200
    r = client.post(f"/api/sessions/{sid}/target/symmetry", json={})
    assert assert_problem(r, 409)["field"] == "state"
