"""Availability and integrity: each attack a hostile client can make, reproduced against the
real app, then the fix (a 4xx problem at the edge, nothing stored; bad rows skipped)."""

from __future__ import annotations

import json
import sqlite3

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from tests.server.conftest import assert_problem


def _raw_post(client: TestClient, url: str, text: str) -> object:
    return client.post(url, content=text.encode(), headers={"Content-Type": "application/json"})


def _nested(depth: int) -> dict[str, object]:
    d: dict[str, object] = {}
    for _ in range(depth):
        d = {"a": d}
    return d


@pytest.mark.parametrize(
    "body",
    [
        '{"name":"x","data":{"\\ud800":1}}',  # lone surrogate as a key
        '{"name":"x","data":{"k":"\\udfff"}}',  # and as a value
        '{"name":"x","data":{"k":NaN}}',
        '{"name":"x","data":{"k":Infinity}}',
        '{"name":"x","data":{"k":-Infinity}}',
        '{"name":"x","data":{"k":1e999}}',
        json.dumps({"name": "x", "data": _nested(256)}),
        json.dumps({"name": "x", "data": _nested(20)}),  # within the edge limit, above data's
        json.dumps({"name": "x", "data": {"k": "a" * 70_000}}),
        '{"name":"\\ud800"}',
    ],
    ids=["surrogate-key", "surrogate-value", "nan", "inf", "-inf", "1e999", "deep-256",
         "deep-20", "big", "surrogate-name"],
)  # fmt: skip
def test_free_form_json_is_checked_at_the_edge_and_nothing_is_stored(
    clinician: TestClient, body: str
) -> None:
    r = _raw_post(clinician, "/api/patients", body)
    problem = assert_problem(r, 422)
    assert problem["fix"]
    r = clinician.get("/api/patients")
    assert r.status_code == 200 and r.json() == []


def test_valid_unicode_and_numbers_still_round_trip(clinician: TestClient) -> None:
    data = {"emoji": "\U0001f9b5", "n": 1.5e300, "deep": _nested(10)}
    text = json.dumps({"name": "Åsa", "data": {**data, "pair": "_"}}).replace(
        '"_"',
        '"\\ud83e\\udeb5"',  # an escaped surrogate pair is one valid character
    )
    r = _raw_post(clinician, "/api/patients", text)
    assert r.status_code == 201, r.text  # type: ignore[attr-defined]
    assert r.json()["data"] == {**data, "pair": "\U0001fab5"}  # type: ignore[attr-defined]


def _bad_rows(app: FastAPI) -> None:
    """Rows a forged import or an old bug could leave behind, written past the Store."""
    db = sqlite3.connect(app.state.ctx.store.path)
    rows = [
        ("bad-surrogate", '{"\\ud800":1}'),  # decodes to a str that cannot be re-encoded
        ("bad-list", "[1, 2]"),  # data must be an object
        ("bad-text", "{not json"),
    ]
    for pid, data in rows:
        db.execute(
            "INSERT INTO patients (id, name, data_json, created_at, updated_at) "
            "VALUES (?, 'Bad', ?, 1, 1)",
            (pid, data),
        )
    db.execute(
        "INSERT INTO sessions (id, patient_id, mode, state, spec_json, created_at, updated_at) "
        "VALUES ('s-hacked', 'bad-list', 'level', 'hacked', '{}', 1, 1)"
    )
    db.commit()
    db.close()


def test_one_bad_row_never_breaks_a_list(app: FastAPI, clinician: TestClient,
                                         admin: TestClient) -> None:  # fmt: skip
    good = clinician.post("/api/patients", json={"name": "Good"}).json()
    _bad_rows(app)
    r = clinician.get("/api/patients")
    assert r.status_code == 200 and [p["id"] for p in r.json()] == [good["id"]]
    r = clinician.get("/api/sessions")
    assert r.status_code == 200 and r.json() == []
    for pid in ("bad-surrogate", "bad-list", "bad-text"):
        body = assert_problem(clinician.get(f"/api/patients/{pid}"), 409)
        assert body["code"] == "unreadable_row" and pid in body["detail"]
    assert clinician.get("/api/patients/bad-list/sessions").json() == []
    assert_problem(clinician.get("/api/sessions/s-hacked"), 409)
    # PATCH repairs a bad row, DELETE removes one
    r = clinician.patch("/api/patients/bad-text", json={"data": {"ok": True}})
    assert r.status_code == 200 and r.json()["data"] == {"ok": True}
    assert admin.delete("/api/patients/bad-surrogate").status_code == 204
    ids = {p["id"] for p in clinician.get("/api/patients").json()}
    assert ids == {good["id"], "bad-text"}


def test_blank_patient_name_is_refused(clinician: TestClient) -> None:
    p = clinician.post("/api/patients", json={"name": "Ann"}).json()
    for name in ("   ", "\t\n", ""):
        assert_problem(clinician.patch(f"/api/patients/{p['id']}", json={"name": name}), 422)
        assert_problem(clinician.post("/api/patients", json={"name": name}), 422)
    assert clinician.get(f"/api/patients/{p['id']}").json()["name"] == "Ann"
    assert len(clinician.get("/api/patients").json()) == 1


@pytest.mark.parametrize("uid", ["99999999999999999999999", "9223372036854775808", "0", "-1"])
def test_huge_or_non_positive_user_id_is_a_422(admin: TestClient, uid: str) -> None:
    assert_problem(admin.patch(f"/api/users/{uid}", json={"display_name": "x"}), 422)


def test_largest_user_id_is_a_404(admin: TestClient) -> None:
    assert_problem(admin.patch(f"/api/users/{2**53 - 1}", json={"display_name": "x"}), 404)


def _device(address: str, pairing_key: str = "pairing-key-1") -> dict[str, object]:
    """A session spec change to a device plant at address."""
    return {"plant": {"kind": "device", "address": address, "pairing_key": pairing_key}}


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"target_curve": "../../etc/passwd"}, "target_curve"),
        ({"target_curve": "adult_natural.csv"}, "target_curve"),
        (_device("file:///etc/passwd"), "address"),
        (_device("http://127.0.0.1:8765"), "address"),
        (_device("ws://evil host/"), "address"),
        (_device(f"ws://{'k' * 64}.local:8765"), "address"),
        (_device("ws://" + ".".join(["k" * 63] * 4) + "/"), "address"),
        (_device("ws://knee..local"), "address"),
        (_device("ws://-knee.local"), "address"),
        (_device("ws://192.168.1.300:8765"), "address"),
        (_device("ws://knee:99999"), "address"),
        (_device("ws://[::1]:8765"), "address"),
        (_device("ws://127.0.0.1:8765", "short"), "pairing_key"),
        ({"plant": {"kind": "sim", "pace": 1e-300}}, "pace"),
        ({"plant": {"kind": "sim", "pace": 0}}, "pace"),
        ({"plant": {"kind": "sim", "pace": 1e300}}, "pace"),
        ({"plant": {"kind": "sim", "preset": ""}}, "preset"),
        ({"phases": {"XYZ": {}}}, "phases"),
        ({"phases": {"STF": {"action_scale": [0, 1, 1]}}}, "action_scale"),
    ],
    ids=["traversal", "file-name", "file-url", "http-url", "space-host", "label-64",
         "host-255", "empty-label", "hyphen-label", "ipv4-300", "port-99999", "ipv6",
         "short-key",
         "pace-1e-300", "pace-0", "pace-huge", "preset-empty", "unknown-phase", "scale-zero"],
)  # fmt: skip
def test_session_specs_are_validated_at_create(
    clinician: TestClient, change: dict[str, object], field: str
) -> None:
    pid = clinician.post("/api/patients", json={"name": "Ann"}).json()["id"]
    body = assert_problem(clinician.post("/api/sessions", json={"patient_id": pid, **change}), 422)
    assert field in json.dumps(body["errors"]) + str(body["field"])
    assert clinician.get("/api/sessions").json() == []


def test_a_session_stored_under_older_address_rules_stays_readable(
    app: FastAPI, clinician: TestClient
) -> None:
    """The address rule applies when a session is created; one stored before it (a label of
    64 characters) is listed and shown, and starting it is one clear 409, not a retry loop."""
    pid = clinician.post("/api/patients", json={"name": "Ann"}).json()["id"]
    sid = clinician.post("/api/sessions", json={"patient_id": pid, **_device("ws://knee")}).json()[
        "id"
    ]
    store = app.state.ctx.store
    spec = json.loads(store.raw_rows("sessions", "id = ?", (sid,), "id")[0]["spec_json"])
    spec["plant"]["address"] = f"ws://{'k' * 64}.local:8765"
    with store.transaction() as db:
        db.execute("UPDATE sessions SET spec_json = ? WHERE id = ?", (json.dumps(spec), sid))
    assert [s["id"] for s in clinician.get("/api/sessions").json()] == [sid]
    assert clinician.get(f"/api/sessions/{sid}").status_code == 200
    body = assert_problem(clinician.post(f"/api/sessions/{sid}/start"), 409)
    assert "plant.address" in body["detail"], body
    assert clinician.get(f"/api/sessions/{sid}").json()["state"] == "created"


def test_wss_device_addresses_are_accepted(clinician: TestClient) -> None:
    pid = clinician.post("/api/patients", json={"name": "Ann"}).json()["id"]
    for address in (
        "ws://127.0.0.1:8765",
        "wss://knee-0042.local:443/link",
        "ws://knee",
        "ws://knee:65535/",
        f"ws://{'k' * 63}.local.",
        "ws://" + ".".join(["k" * 63] * 3 + ["k" * 61]),  # 253 characters
    ):
        r = clinician.post("/api/sessions", json={"patient_id": pid, **_device(address)})
        assert r.status_code == 201, r.text
