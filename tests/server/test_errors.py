"""One problem shape for every error; bad input is a 4xx (never 500) and changes nothing."""

from __future__ import annotations

import json

from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.server.conftest import assert_problem


def test_unknown_route_and_method(clinician: TestClient, anon: TestClient) -> None:
    assert assert_problem(anon.get("/api/nothing-here"), 404)["code"] == "not_found"
    assert assert_problem(clinician.put("/api/patients"), 405)["code"] == "method_not_allowed"
    assert_problem(clinician.get("/api/patients/does-not-exist"), 404)


def test_validation_names_the_field(clinician: TestClient) -> None:
    body = assert_problem(clinician.post("/api/patients", json={"name": "A", "height_m": 9}), 422)
    assert body["field"] == "height_m" and body["fix"]
    assert "body." not in body["detail"] and "height (m) must be at most" in body["detail"]
    body = assert_problem(clinician.post("/api/patients", json={"nme": "typo"}), 422)
    assert "nme" in body["detail"] or any("nme" in e["field"] for e in body["errors"])
    body = assert_problem(clinician.post("/api/patients", json={"name": "A", "preset": "zz"}), 422)
    assert "default" in body["detail"]  # lists the presets


def test_malformed_json_is_422(clinician: TestClient) -> None:
    r = clinician.post(
        "/api/patients", content=b"{not json", headers={"Content-Type": "application/json"}
    )
    assert_problem(r, 422)


def test_oversized_body_is_413(tmp_path: object, clinician: TestClient) -> None:
    big = json.dumps({"name": "x", "notes": "a" * 3_000_000})
    body = assert_problem(
        clinician.post("/api/patients", content=big, headers={"Content-Type": "application/json"}),
        413,
    )
    assert body["code"] == "too_large"

    def chunks():  # no Content-Length: counted while read
        yield b'{"name": "x", "notes": "'
        for _ in range(40):
            yield b"a" * 100_000
        yield b'"}'

    r = clinician.post(
        "/api/patients", content=chunks(), headers={"Content-Type": "application/json"}
    )
    assert_problem(r, 413)
    assert clinician.get("/api/patients").json() == []


def test_rejected_update_changes_nothing(clinician: TestClient) -> None:
    p = clinician.post("/api/patients", json={"name": "Ann", "body_mass_kg": 70}).json()
    for bad in (
        {"body_mass_kg": -1},
        {"side": "middle"},
        {"name": ""},
        {"unknown": 1},
        {"body_mass_kg": "heavy"},
    ):
        assert_problem(clinician.patch(f"/api/patients/{p['id']}", json=bad), 422)
    assert clinician.get(f"/api/patients/{p['id']}").json() == p


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.dictionaries(
        st.sampled_from(
            ["name", "preset", "side", "body_mass_kg", "height_m", "notes", "data", "extra"]
        ),
        st.one_of(
            st.none(),
            st.integers(-(10**6), 10**6),
            st.floats(),
            st.text(max_size=20),
            st.lists(st.integers(), max_size=3),
        ),
        max_size=6,
    )
)
def test_patient_fuzz_never_500(app: FastAPI, clinician: TestClient, body: dict) -> None:
    before = clinician.get("/api/patients").json()
    r = clinician.post(
        "/api/patients",
        content=json.dumps(body, allow_nan=True),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code in (201, 422), r.text
    after = clinician.get("/api/patients").json()
    assert len(after) == len(before) + (1 if r.status_code == 201 else 0)


_json = st.recursive(
    st.one_of(
        st.none(), st.booleans(), st.integers(-(10**12), 10**12), st.floats(), st.text(max_size=12)
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=12), inner, max_size=4)
    ),
    max_leaves=12,
)
_spec_keys = st.sampled_from(
    [
        "patient_id",
        "plant",
        "mode",
        "target_curve",
        "initial_params",
        "phases",
        "max_updates",
        "approve_mode",
        "seed",
    ]
)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.dictionaries(_spec_keys, _json, max_size=6),
    st.dictionaries(st.text(max_size=5), _json, max_size=3),
)
def test_session_and_override_fuzz_never_500(
    clinician: TestClient, spec: dict, override: dict
) -> None:
    r = clinician.post(
        "/api/sessions",
        content=json.dumps(spec, allow_nan=True),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code in (404, 422), r.text
    r = clinician.put(
        "/api/sessions/x/override",
        content=json.dumps(override, allow_nan=True),
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code in (404, 422), r.text
    assert clinician.get("/api/sessions").json() == []


def test_validation_messages_are_for_people(admin: TestClient) -> None:
    """No echo of a password, no `body.` prefix, the limit in words."""
    secret = "short-pw"
    body = assert_problem(
        admin.post("/api/users", json={"username": "newbie", "password": secret}), 422
    )
    assert secret not in json.dumps(body)
    assert "body." not in json.dumps(body)
    assert body["field"] == "password"
    assert body["detail"].startswith("password needs at least")
