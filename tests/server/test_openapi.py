"""An honest schema: problem+json errors and statuses documented, securitySchemes,
links to the state-changing session routes, and a correct Allow header on 405 (the full
schemathesis run is tests/server/test_fuzz.py)."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import assert_problem


def test_405_lists_every_method_of_the_path(clinician: TestClient) -> None:
    pid = clinician.post("/api/patients", json={"name": "Ann"}).json()["id"]
    for method, path, allow in (
        ("OPTIONS", f"/api/patients/{pid}", "DELETE, GET, HEAD, PATCH"),
        ("PUT", f"/api/patients/{pid}", "DELETE, GET, HEAD, PATCH"),
        ("OPTIONS", "/api/patients", "GET, HEAD, POST"),
        ("DELETE", "/api/sessions", "GET, HEAD, POST"),
        ("GET", "/api/sessions/x/start", "POST"),
    ):
        r = clinician.request(method, path)
        assert_problem(r, 405)
        assert r.headers["allow"] == allow, (method, path)


def test_the_schema_documents_errors_auth_and_links(anon: TestClient) -> None:
    doc = anon.get("/openapi.json").json()
    schemes = doc["components"]["securitySchemes"]
    assert schemes["bearerAuth"] == {**schemes["bearerAuth"], "type": "http", "scheme": "bearer"}
    ops = {op["operationId"].split("_api_")[0]: op for p in doc["paths"].values()
           for op in p.values()}  # fmt: skip
    assert ops["login"]["security"] == [] and ops["health"]["security"] == []
    assert {"bearerAuth": []} in ops["list_patients"]["security"]
    for name, op in ops.items():
        for status, resp in op["responses"].items():
            if int(status) >= 400 and name != "health":
                assert list(resp["content"]) == ["application/problem+json"], (name, status)
        assert "503" in op["responses"], name
    assert {"400", "401", "422", "429"} <= set(ops["token"]["responses"])
    links = ops["create_session"]["responses"]["201"]["links"]
    for target in ("start", "approve", "reject", "override", "approve_mode", "estop"):
        assert links[target]["parameters"] == {"session_id": "$response.body#/id"}
    body_link = ops["create_patient"]["responses"]["201"]["links"]["create_session"]
    assert body_link["requestBody"] == {"patient_id": "$response.body#/id"}
    curve = ops["normative"]["parameters"][0]["schema"]
    assert "adult_natural" in curve["enum"]
