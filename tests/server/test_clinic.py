"""The clinic visit through the REST API, with the real SessionManager and Store
and the scripted fake plant: notes, the report (PDF read back independently, HTML), start
from a previous session (parameters and learned policy), the visit comparison, approve mode
(explanations, edit, turning it off with a proposal waiting, the approval messages every tab
gets), clinical-terms adjustments through the override, the last-admin guard, the pairing
key length at create and state-aware error fixes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.session.specs import PAIRING_KEY_MIN_CHARS
from tests.pdftext import page_count, text
from tests.server.conftest import ADMIN, CLINICIAN, assert_problem, login, make_app
from tests.server.test_sessions import _factory, _spec, _wait


@pytest.fixture
def capp(tmp_path: Path) -> Iterator[FastAPI]:
    a = make_app(tmp_path, plant_factory=_factory)
    yield a
    a.state.ctx.manager.shutdown()
    a.state.ctx.store.close()


@pytest.fixture
def client(capp: FastAPI) -> TestClient:
    return login(TestClient(capp), CLINICIAN)


def _session(client: TestClient, name: str = "Ann Example", **kw: Any) -> dict[str, Any]:
    pid = client.post("/api/patients", json={"name": name}).json()["id"]
    r = client.post("/api/sessions", json=_spec(pid, **kw))
    assert r.status_code == 201, r.text
    return r.json()  # type: ignore[no-any-return]


def _run_until(client: TestClient, sid: str, updates: int) -> dict[str, Any]:
    client.post(f"/api/sessions/{sid}/start")
    return _wait(client, sid, lambda s: s["update_index"] >= updates or not s["live"])


def test_the_report_flags_a_parameter_at_its_limit(client: TestClient) -> None:
    from app.report.data import limit_history
    from app.session.plants import bounds_for
    from app.session.specs import SimPlantSpec
    from sim.params import DEFAULT_BOUNDS, START_PARAMS

    lo, hi = DEFAULT_BOUNDS.to_mapping()["STF"]["k_nm_per_deg"]
    start = START_PARAMS.to_mapping()
    start["STF"]["k_nm_per_deg"] = hi  # kept there: STF is not tuned
    s = _session(client, initial_params=start, max_updates=2, phases={"STF": {"tune": False}})
    _run_until(client, s["id"], 2)
    _wait(client, s["id"], lambda x: not x["live"])
    page = client.get(f"/api/sessions/{s['id']}/report.html").text.replace("&#x27;", "'")
    words = " ".join(text(client.get(f"/api/sessions/{s['id']}/report.pdf").content).split())
    row = (f"upper {hi:.3f} of [{lo:.3f}, {hi:.3f}]", "at the bound in",
           f"{hi:.3f} (ends at or near the bound)")  # fmt: skip
    for needle in row:
        assert needle in page, needle
        assert needle in words, needle
    # the start set is inside its ranges; a device's bounds are not stored: not checked
    assert limit_history(bounds_for(SimPlantSpec()), [(0, START_PARAMS.to_mapping())]) == []
    assert limit_history(None, [(0, start)]) is None


def test_notes_are_editable_and_audited(client: TestClient) -> None:
    sid = _session(client)["id"]
    r = client.post(f"/api/sessions/{sid}/notes", json={"text": "walks with a cane"})
    assert r.status_code == 201, r.text
    note = r.json()
    assert note["author"] == CLINICIAN[0] and note["edited_by"] is None
    r = client.patch(f"/api/sessions/{sid}/notes/{note['id']}", json={"text": "no cane today"})
    assert r.json()["text"] == "no cane today" and r.json()["edited_by"] == CLINICIAN[0]
    assert [n["text"] for n in client.get(f"/api/sessions/{sid}/notes").json()] == ["no cane today"]
    audit = [a for a in client.get(f"/api/sessions/{sid}/audit").json() if "note" in a["action"]]
    assert [a["action"] for a in audit] == ["session.note_add", "session.note_edit"]
    assert audit[1]["details"]["old_text"] == "walks with a cane"
    assert audit[1]["details"]["text"] == "no cane today"
    assert_problem(client.post(f"/api/sessions/{sid}/notes", json={"text": "   "}), 422)
    assert_problem(client.patch(f"/api/sessions/{sid}/notes/999", json={"text": "x"}), 404)


def test_report_pdf_and_html_show_the_visit(client: TestClient) -> None:
    from sim.params import DEFAULT_BOUNDS, START_PARAMS

    pid = client.post(
        "/api/patients", json={"name": "Zoë Report", "side": "left", "clinical": CLINICAL}
    ).json()["id"]
    client.post(f"/api/patients/{pid}/visits", json={"clinician": "Dr Mensah", "reason": "refit"})
    start = START_PARAMS.to_mapping()
    top_k = DEFAULT_BOUNDS.to_mapping()["STF"]["k_nm_per_deg"][1]
    start["STF"]["k_nm_per_deg"] = top_k  # starts at the top of its range
    s = client.post("/api/sessions", json=_spec(pid, initial_params=start)).json()
    sid = s["id"]
    _run_until(client, sid, 3)
    client.post(f"/api/sessions/{sid}/notes", json={"text": "socket fit checked"})
    ov = client.post(
        f"/api/sessions/{sid}/adjustments/preview", json={"name": "more_stance_flexion"}
    ).json()["params"]
    assert client.put(f"/api/sessions/{sid}/override", json={"params": ov}).status_code == 200
    _wait(client, sid, lambda x: x["params"] == ov)
    assert client.post(f"/api/sessions/{sid}/estop").json()["state"] == "estopped"
    events = client.get(f"/api/sessions/{sid}/events").json()
    safe = [e["details"]["knee_params"] for e in events if e["kind"] == "estop"][-1]
    r = client.get(f"/api/sessions/{sid}/report.pdf")
    assert r.status_code == 200 and r.headers["content-type"] == "application/pdf"
    pdf = r.content
    assert pdf.startswith(b"%PDF-")
    assert page_count(pdf) >= 2
    words = " ".join(text(pdf).split())
    for needle in ("θe initial → on the knee", "Left on the knee",
                   "its safe set, latched by the emergency stop"):  # fmt: skip
        assert needle in words, needle
    # the report's "on the knee" is the safe set the e-stop latched, not the override
    assert client.get(f"/api/sessions/{sid}").json()["knee_params"] == safe != ov
    html = client.get(f"/api/sessions/{sid}/report.html")
    assert html.status_code == 200 and html.headers["content-type"].startswith("text/html")
    page = html.text
    typed = f"STF: K {ov['STF']['k_nm_per_deg']:.3f} Nm/deg · θe {ov['STF']['theta_e_deg']:.2f} deg"
    for needle in ("Zoë Report", "EMERGENCY STOP", "socket fit checked",
                   "STF (stance flexion)", "parameters set by hand by clin", sid,
                   "Clinical record", "knee disarticulation", "K2: walks with low-level",
                   "ischial containment, carbon", "it does not model age (years)",
                   "Dr Mensah", "refit", "typed (override)", typed,
                   "What the knee was left on", "Limits reached", "at the bound",
                   "Visits over time", "Knee Gait Variable Score at the end",
                   "Baker R."):  # fmt: skip
        assert needle in words, needle
        assert needle.replace("&", "&amp;") in page.replace("&#x27;", "'"), needle
    assert f"upper {top_k:.3f}" in words  # the bound the STF stiffness sat on
    for ph, v in safe.items():  # left on the safe set the e-stop latched
        assert f"{v['k_nm_per_deg']:.3f}" in words, ph
    assert page.count("data:image/png;base64,") == 3 and "@media print" in page
    formats = [
        a["details"]["format"]
        for a in client.get(f"/api/sessions/{sid}/audit").json()
        if a["action"] == "session.report"
    ]
    assert formats == ["pdf", "html"]


def test_start_from_previous_session_and_its_learned_policy(
    capp: FastAPI, client: TestClient
) -> None:
    first = _session(client)
    sid = first["id"]
    _run_until(client, sid, 12)  # at least one policy update (batch of 10)
    client.post(f"/api/sessions/{sid}/stop")
    prev = client.get(f"/api/sessions/{sid}/start-from").json()
    last = client.get(f"/api/sessions/{sid}/updates").json()[-1]
    assert prev["initial_params"] == last["params"]
    assert set(prev["policy_phases"]) == {"STF", "STE", "SWF", "SWE"}
    pol = client.post(f"/api/sessions/{sid}/carry-policy")
    assert pol.status_code == 201, pol.text
    pid = pol.json()["policy_id"]
    phases = {p: {"initial_policy": "pretrained", "policy_id": pid} for p in prev["policy_phases"]}
    fake = {"kind": "device", "address": "ws://127.0.0.1:1", "pairing_key": "k" * 8}
    spec = _spec(  # the fake plant's bounds are not the sim's: it stands in for a device
        first["patient_id"], initial_params=prev["initial_params"], phases=phases, plant=fake
    )
    r = client.post("/api/sessions", json=spec)
    assert r.status_code == 201, r.text
    nxt = r.json()["id"]
    again = client.get(f"/api/sessions/{nxt}/start-from").json()
    assert again["plant"]["kind"] == "device" and "pairing_key" not in again["plant"]
    client.post(f"/api/sessions/{nxt}/start")
    _wait(client, nxt, lambda s: s["update_index"] >= 1)
    client.post(f"/api/sessions/{nxt}/pause")
    engine = capp.state.ctx.manager._worker(nxt).engine
    stored = capp.state.ctx.store.engine_state(sid)["phases"]
    for t in engine.tuners:  # the carried Q is the one the earlier session ended with
        np.testing.assert_array_equal(t.learner.H, np.asarray(stored[t.name]["learner"]["H"]))
    client.post(f"/api/sessions/{nxt}/stop")
    fresh = _session(client, name="New")["id"]
    assert_problem(client.post(f"/api/sessions/{fresh}/carry-policy"), 409)


def test_visit_comparison(client: TestClient) -> None:
    """Sessions of one day share a visit (a 1-update check is not a visit of its own); an
    explicitly opened visit takes the later sessions; each visit carries its result's
    target, knee set, profile and knee GVS, and one without a walked session carries the
    previous visit's target and knee set forward."""
    from tuner.gvs import band_gvs_deg, knee_gvs_deg
    from tuner.normative import load_curve

    a = _session(client)
    pid = a["patient_id"]
    _run_until(client, a["id"], 1)
    client.post(f"/api/sessions/{a['id']}/stop")
    b = client.post("/api/sessions", json=_spec(pid, mode="ramp_up")).json()
    _run_until(client, b["id"], 3)
    client.post(f"/api/sessions/{b['id']}/stop")
    assert a["visit_id"] == b["visit_id"]
    r = client.post(
        f"/api/patients/{pid}/visits", json={"clinician": "Dr Okafor", "reason": "socket refit"}
    )
    assert r.status_code == 201, r.text
    second = r.json()
    c = client.post("/api/sessions", json=_spec(pid, target_curve="adult_speed_S")).json()
    assert c["visit_id"] == second["id"]
    _run_until(client, c["id"], 2)
    client.post(f"/api/sessions/{c['id']}/stop")
    third = client.post(f"/api/patients/{pid}/visits", json={"reason": "review"}).json()
    assert third["clinician"] == CLINICIAN[0]
    d = client.post("/api/sessions", json=_spec(pid)).json()  # never walked
    v = client.get(f"/api/patients/{pid}/visits").json()
    assert len(v["pct"]) == 101
    assert [x["visit_id"] for x in v["visits"]] == [a["visit_id"], second["id"], third["id"]]
    first, two, last = v["visits"]
    assert [x["session_id"] for x in first["sessions"]] == [a["id"], b["id"]]
    assert first["result_session_id"] == b["id"] and first["updates"] >= 4
    assert two["clinician"] == "Dr Okafor" and two["reason"] == "socket refit"
    assert two["target_curve"] == "adult_speed_S" and first["target_curve"] == "adult_natural"
    for x in (first, two):
        res = next(s for s in x["sessions"] if s["session_id"] == x["result_session_id"])
        ups = client.get(f"/api/sessions/{res['session_id']}/updates").json()
        assert res["final_params"] == ups[-1]["params"]
        assert res["peak_error_deg"]["SWF"] == ups[-1]["phases"]["SWF"]["peak_error_deg"]
        events = client.get(f"/api/sessions/{res['session_id']}/events").json()
        knee = [e["details"]["knee_params"] for e in events if "knee_params" in e["details"]]
        assert x["knee_params"] == knee[-1]  # what the plant reported at the end
        assert len(x["profile_deg"]) == 101
        curve = load_curve(x["target_curve"])
        assert x["gvs_deg"] == pytest.approx(knee_gvs_deg(x["profile_deg"], curve))
        assert x["band_gvs_deg"] == pytest.approx(band_gvs_deg(curve))
        assert x["gvs_deg"] > 0
    assert last["carried_forward"] and last["sessions"][0]["session_id"] == d["id"]
    assert last["target_curve"] == two["target_curve"] and last["knee_params"] == two["knee_params"]
    assert last["gvs_deg"] is None and last["profile_deg"] is None
    # a session moves between visits of its patient only
    assert (
        client.put(f"/api/sessions/{d['id']}/visit", json={"visit_id": second["id"]}).json()["id"]
        == second["id"]
    )
    other = _session(client, name="Other")
    assert_problem(
        client.put(f"/api/sessions/{other['id']}/visit", json={"visit_id": second["id"]}), 409
    )
    edited = client.patch(f"/api/visits/{third['id']}", json={"reason": "gait review"}).json()
    assert edited["reason"] == "gait review"
    assert_problem(client.post(f"/api/patients/{pid}/visits", json={"visit_date": "2026-13-40"}),
                   422)  # fmt: skip
    audit = [a["action"] for a in capp_audit(client)]
    assert {"visit.create", "visit.update", "session.visit"} <= set(audit)
    assert_problem(client.get("/api/patients/nope/visits"), 404)


def capp_audit(client: TestClient) -> list[dict[str, Any]]:
    app = client.app
    return app.state.ctx.store.list_audit()  # type: ignore[attr-defined,no-any-return]


def test_proposal_explained_edited_and_approve_mode_turned_off(client: TestClient) -> None:
    sid = _session(client, approve_mode=True)["id"]
    client.post(f"/api/sessions/{sid}/start")
    s = _wait(client, sid, lambda s: s["proposal"] is not None)
    prop = s["proposal"]
    assert prop["params"] == s["proposed"] and prop["current"] == s["params"]
    for ph, e in prop["explanation"].items():
        assert e["status"] in ("learning", "deployed", "success", "reset", "fixed")
        assert e["driver"] in ("peak", "timing", "none")
        for p in e["params"]:
            assert p["current"] == s["params"][ph][p["name"]]
            assert p["proposed"] == s["proposed"][ph][p["name"]]
            assert p["change"] == pytest.approx(p["proposed"] - p["current"])
            assert p["unit"] in ("Nm/deg", "deg", "Nm s/deg")
    # edit: the clinician's values are applied, not the proposal
    edited = {ph: dict(v) for ph, v in s["proposed"].items()}
    edited["SWF"]["theta_e_deg"] = s["params"]["SWF"]["theta_e_deg"] + 0.25
    bad = {ph: dict(v) for ph, v in edited.items()}
    bad["SWF"]["k_nm_per_deg"] = 99.0
    assert_problem(client.post(f"/api/sessions/{sid}/approve", json={"params": bad}), 422)
    k = s["update_index"]
    assert client.post(f"/api/sessions/{sid}/approve", json={"params": edited}).status_code == 200
    s = _wait(client, sid, lambda s: s["update_index"] > k and s["proposal"] is not None)
    assert client.get(f"/api/sessions/{sid}/updates").json()[k - 1]["params"] == edited
    # off with a proposal waiting: must say what happens to it
    body = assert_problem(client.put(f"/api/sessions/{sid}/approve-mode", json={"on": False}), 409)
    assert body["field"] == "pending"
    waiting = s["proposed"]
    k = s["update_index"]
    r = client.put(f"/api/sessions/{sid}/approve-mode", json={"on": False, "pending": "approve"})
    assert r.status_code == 200 and r.json()["approve_mode"] is False
    s = _wait(client, sid, lambda s: s["update_index"] >= k + 2)  # runs on, never stalls
    assert s["proposal"] is None and s["state"] == "running"
    assert client.get(f"/api/sessions/{sid}/updates").json()[k - 1]["params"] == waiting
    # back on, then off with reject: the current parameters stay
    client.put(f"/api/sessions/{sid}/approve-mode", json={"on": True})
    s = _wait(client, sid, lambda s: s["proposal"] is not None)
    k, before = s["update_index"], s["params"]
    r = client.put(f"/api/sessions/{sid}/approve-mode", json={"on": False, "pending": "reject"})
    assert r.status_code == 200
    s = _wait(client, sid, lambda s: s["update_index"] >= k + 1)
    assert client.get(f"/api/sessions/{sid}/updates").json()[k - 1]["params"] == before
    events = client.get(f"/api/sessions/{sid}/events").json()
    kinds = [e["kind"] for e in events]
    assert kinds.count("approved") >= 2 and "rejected" in kinds
    # every decision records the values: approved and edited ones as applied, a rejected
    # proposal with the values kept and the values refused
    applied = {
        u["update_index"]: u["params"] for u in client.get(f"/api/sessions/{sid}/updates").json()
    }
    decided = [e for e in events if e["kind"] in ("approved", "rejected")]
    for e in decided:
        assert e["details"]["params"] == applied[e["update_index"]], e
    edits = [e for e in decided if "as edited" in e["message"]]
    assert len(edits) == 1 and edits[0]["details"]["params"] == edited
    assert edits[0]["details"]["proposed"] != edited
    rejected = [e for e in decided if e["kind"] == "rejected"]
    assert rejected[0]["details"]["params"] == before
    assert rejected[0]["details"]["proposed"] != before
    client.post(f"/api/sessions/{sid}/stop")


def test_every_tab_gets_approval_messages(client: TestClient) -> None:
    sid = _session(client, approve_mode=True)["id"]
    client.post(f"/api/sessions/{sid}/start")
    s = _wait(client, sid, lambda s: s["proposal"] is not None)

    def approvals(ws: Any, pred: Any) -> dict[str, Any]:
        while True:
            msg = orjson.loads(ws.receive_bytes())
            if msg["type"] == "approval" and pred(msg):
                return msg  # type: ignore[no-any-return]

    with (
        client.websocket_connect(f"/api/sessions/{sid}/stream") as tab1,
        client.websocket_connect(f"/api/sessions/{sid}/stream") as tab2,
    ):
        for tab in (tab1, tab2):  # both learn of the waiting proposal (history replay)
            m = approvals(tab, lambda m: m["proposal"] is not None)
            assert m["proposal"]["update_index"] == s["update_index"]
        assert client.post(f"/api/sessions/{sid}/approve").status_code == 200
        for tab in (tab1, tab2):
            m = approvals(tab, lambda m: m["decision"] == "approve")
            assert m["proposal"] is None and m["actor"] == CLINICIAN[0]
        client.put(f"/api/sessions/{sid}/approve-mode", json={"on": False, "pending": "approve"})
        for tab in (tab1, tab2):
            assert approvals(tab, lambda m: m["approve_mode"] is False)["approve_mode"] is False
    client.post(f"/api/sessions/{sid}/stop")


def test_adjustment_preview_stays_inside_the_bounds(client: TestClient) -> None:
    sid = _session(client)["id"]
    assert_problem(
        client.post(f"/api/sessions/{sid}/adjustments/preview", json={"name": "stiffer_stance"}),
        409,
    )  # not running: nothing to adjust
    client.post(f"/api/sessions/{sid}/start")
    client.post(f"/api/sessions/{sid}/pause")
    cur = client.get(f"/api/sessions/{sid}").json()["params"]
    r = client.post(
        f"/api/sessions/{sid}/adjustments/preview", json={"name": "stiffer_stance", "steps": 5}
    ).json()
    assert r["current"] == cur
    bounds = client.get("/api/catalog").json()["bounds"]
    for ph in ("STF", "STE"):
        want = min(cur[ph]["k_nm_per_deg"] * 1.2**5, bounds[ph]["k_nm_per_deg"][1])
        assert r["params"][ph]["k_nm_per_deg"] == pytest.approx(want)
    assert {d["phase"] for d in r["differences"]} == {"STF", "STE"}
    assert r["params"]["SWF"] == cur["SWF"] and r["params"]["SWE"] == cur["SWE"]
    assert_problem(
        client.post(f"/api/sessions/{sid}/adjustments/preview", json={"name": "nope"}), 422
    )
    names = {a["name"] for a in client.get("/api/adjustments").json()}
    assert {"more_stance_flexion", "softer_terminal_impact", "faster_swing_extension"} <= names
    client.post(f"/api/sessions/{sid}/stop")


def test_the_last_admin_cannot_demote_or_deactivate_themselves(capp: FastAPI) -> None:
    admin = login(TestClient(capp), ADMIN)
    me = admin.get("/api/auth/me").json()
    body = assert_problem(admin.patch(f"/api/users/{me['id']}", json={"role": "clinician"}), 409)
    assert "last active admin" in body["detail"] and body["fix"]
    assert_problem(admin.patch(f"/api/users/{me['id']}", json={"active": False}), 409)
    assert admin.get("/api/auth/me").json()["role"] == "admin"
    other = admin.post(
        "/api/users", json={"username": "boss2", "password": "boss-password-2", "role": "admin"}
    ).json()
    # with another admin, one's own account is still not demoted or deactivated here ...
    for change in ({"role": "clinician"}, {"active": False}):
        body = assert_problem(admin.patch(f"/api/users/{me['id']}", json=change), 409)
        assert "your own account" in body["detail"] and body["field"] in change
    assert admin.get("/api/auth/me").json()["role"] == "admin"
    # ... the other admin does it
    admin2 = login(TestClient(capp), ("boss2", "boss-password-2"))
    r = admin2.patch(f"/api/users/{me['id']}", json={"role": "clinician"})
    assert r.status_code == 200 and r.json()["role"] == "clinician"
    body = assert_problem(admin2.patch(f"/api/users/{other['id']}", json={"active": False}), 409)
    assert "last active admin" in body["detail"]


def test_short_pairing_key_is_refused_at_create(client: TestClient) -> None:
    from app.device.protocol import pairing_key_bytes

    pid = client.post("/api/patients", json={"name": "D"}).json()["id"]
    dev = {"kind": "device", "address": "ws://127.0.0.1:1"}
    short = "k" * (PAIRING_KEY_MIN_CHARS - 1)
    r = client.post("/api/sessions", json=_spec(pid, plant={**dev, "pairing_key": short}))
    body = assert_problem(r, 422)
    assert "pairing_key" in (body["field"] or "") + body["detail"]
    with pytest.raises(ValueError):  # the same limit as the device link's
        pairing_key_bytes(short)
    ok = "k" * PAIRING_KEY_MIN_CHARS
    pairing_key_bytes(ok)
    assert (
        client.post("/api/sessions", json=_spec(pid, plant={**dev, "pairing_key": ok})).status_code
        == 201
    )
    assert client.get("/api/catalog").json()["pairing_key_min_chars"] == PAIRING_KEY_MIN_CHARS


def test_error_fixes_fit_the_state(client: TestClient) -> None:
    sid = _session(client)["id"]
    client.post(f"/api/sessions/{sid}/start")
    client.post(f"/api/sessions/{sid}/stop")
    for call in (
        client.post(f"/api/sessions/{sid}/start"),
        client.post(f"/api/sessions/{sid}/resume"),
        client.put(
            f"/api/sessions/{sid}/override",
            json={"params": client.get("/api/catalog").json()["start_params"]},
        ),
    ):
        body = assert_problem(call, 409)
        assert "press resume" not in body["fix"].lower()
        assert "create a new session" in body["fix"]


def test_events_carry_clinician_text(client: TestClient) -> None:
    sid = _session(client)["id"]
    client.post(f"/api/sessions/{sid}/start")
    with client.websocket_connect(f"/api/sessions/{sid}/stream") as ws:
        while True:
            msg = orjson.loads(ws.receive_bytes())
            if msg["type"] == "event":
                break
    assert msg["text"]
    client.post(f"/api/sessions/{sid}/stop")


CLINICAL = {
    "age_years": 71,
    "sex": "female",
    "amputation_level": "knee_disarticulation",
    "etiology": "vascular",
    "k_level": "K2",
    "time_since_amputation_years": 2.5,
    "residual_limb_length_cm": 38.0,
    "socket": "ischial containment, carbon",
    "suspension": "elevated_vacuum",
    "knee_component": "microprocessor knee",
    "foot_component": "energy-storing foot",
    "notes": "walks with a cane outdoors",
}


def test_clinical_record_is_validated_and_editable(client: TestClient) -> None:
    r = client.post("/api/patients", json={"name": "Rosa", "clinical": CLINICAL})
    assert r.status_code == 201, r.text
    p = r.json()
    assert p["clinical"] == CLINICAL
    assert client.get(f"/api/patients/{p['id']}").json()["clinical"] == CLINICAL
    for bad, field in (
        ({"age_years": 0}, "age_years"),
        ({"age_years": 200}, "age_years"),
        ({"k_level": "K5"}, "k_level"),
        ({"amputation_level": "below_knee"}, "amputation_level"),
        ({"residual_limb_length_cm": -3}, "residual_limb_length_cm"),
        ({"suspension": "glue"}, "suspension"),
        ({"shoe_size": 9}, "shoe_size"),
    ):
        body = assert_problem(
            client.post("/api/patients", json={"name": "X", "clinical": bad}), 422
        )
        assert field in str(body), (bad, body)
    body = assert_problem(
        client.post(
            "/api/patients",
            json={"name": "X", "clinical": {"age_years": 30, "time_since_amputation_years": 31}},
        ),
        409,  # each field is valid; together they contradict each other
    )
    assert "predate birth" in body["detail"]
    assert body["field"] == "clinical.time_since_amputation_years"
    # the free-form data no longer holds unchecked body values
    for key in ("mass_kg", "height_m", "age"):
        body = assert_problem(
            client.post("/api/patients", json={"name": "X", "data": {key: -5}}), 422
        )
        assert key in str(body)
    body = assert_problem(client.post("/api/patients", json={"name": "X", "height_m": 9}), 422)
    assert "height_m" in str(body)
    # JSON Schema's integer: 50.0 is a whole number of years, 50.5 is not
    r = client.post("/api/patients", json={"name": "W", "clinical": {"age_years": 50.0}})
    assert r.status_code == 201 and r.json()["clinical"] == {"age_years": 50}
    body = assert_problem(
        client.post("/api/patients", json={"name": "W", "clinical": {"age_years": 50.5}}), 422
    )
    assert "age_years" in str(body)
    # PATCH replaces the whole record; null leaves it; {} clears it
    r = client.patch(f"/api/patients/{p['id']}", json={"clinical": {"k_level": "K3"}})
    assert r.status_code == 200 and r.json()["clinical"] == {"k_level": "K3"}
    r = client.patch(f"/api/patients/{p['id']}", json={"clinical": None, "notes": "x"})
    assert r.json()["clinical"] == {"k_level": "K3"}
    assert client.patch(f"/api/patients/{p['id']}", json={"clinical": {}}).json()["clinical"] == {}
    assert client.get(f"/api/patients/{p['id']}").json()["clinical"] == {}
    store = client.app.state.ctx.store  # type: ignore[attr-defined]
    changes = [a["details"]["clinical"] for a in store.list_audit() if "clinical" in a["details"]]
    assert changes[0] == {"old": CLINICAL, "new": {"k_level": "K3"}}
    assert changes[-1] == {"old": {"k_level": "K3"}, "new": {}}


def test_c3d_export_route_reads_back(client: TestClient, tmp_path: Path) -> None:
    import ezc3d

    sid = _session(client)["id"]
    assert_problem(client.get(f"/api/sessions/{sid}/export.c3d"), 409)  # nothing walked yet
    _run_until(client, sid, 2)
    client.post(f"/api/sessions/{sid}/stop")
    r = client.get(f"/api/sessions/{sid}/export.c3d")
    assert r.status_code == 200 and r.headers["content-disposition"].endswith('.c3d"')
    path = tmp_path / "s.c3d"
    path.write_bytes(r.content)
    c = ezc3d.c3d(str(path))
    cycles = client.app.state.ctx.store.list_cycles(sid)  # type: ignore[attr-defined]
    assert len(cycles) >= 2
    assert len(c["parameters"]["KNEETUNE"]["CYCLE_FRAME"]["value"]) == len(cycles)
    assert "Foot Strike" in list(c["parameters"]["EVENT"]["LABELS"]["value"])
    one = client.get(f"/api/sessions/{sid}/export.c3d", params={"update": 1})
    assert one.status_code == 200 and "-update-0001.c3d" in one.headers["content-disposition"]
    path.write_bytes(one.content)
    frames = ezc3d.c3d(str(path))["parameters"]["KNEETUNE"]["UPDATE_INDEX"]["value"]
    assert set(frames) == {1}
    assert_problem(client.get(f"/api/sessions/{sid}/export.c3d", params={"update": 99}), 409)
    z = client.get(f"/api/sessions/{sid}/export.c3d.zip")
    assert z.status_code == 200 and z.headers["content-type"] == "application/zip"
    import io
    import zipfile

    with zipfile.ZipFile(io.BytesIO(z.content)) as zf:
        assert zf.namelist()[:2] == ["update-0001.c3d", "update-0002.c3d"]
    formats = [
        a["details"]["format"]
        for a in client.get(f"/api/sessions/{sid}/audit").json()
        if a["action"] == "session.export"
    ]
    assert formats == ["c3d", "c3d", "c3d.zip"]
