"""Patients CRUD through the real Store, the catalog and the normative curve routes."""

from __future__ import annotations

from fastapi.testclient import TestClient

from tests.server.conftest import assert_problem


def test_patient_crud_and_audit(app: object, clinician: TestClient, admin: TestClient) -> None:
    r = clinician.post(
        "/api/patients",
        json={"name": "Ann", "preset": "light_short", "side": "left", "body_mass_kg": 55.0},
    )
    assert r.status_code == 201
    p = r.json()
    assert p["name"] == "Ann" and p["preset"] == "light_short" and p["id"]
    assert clinician.get("/api/patients").json() == [p]
    r = clinician.patch(f"/api/patients/{p['id']}", json={"notes": "left TF", "height_m": 1.6})
    assert r.json()["notes"] == "left TF" and r.json()["height_m"] == 1.6
    assert r.json()["name"] == "Ann"
    assert clinician.get(f"/api/patients/{p['id']}/sessions").json() == []
    assert admin.delete(f"/api/patients/{p['id']}").status_code == 204
    assert_problem(clinician.get(f"/api/patients/{p['id']}"), 404)
    actions = [a["action"] for a in app.state.ctx.store.list_audit()]  # type: ignore[attr-defined]
    assert {"patient.create", "patient.update", "patient.delete"} <= set(actions)


def test_catalog_and_normative(clinician: TestClient) -> None:
    cat = clinician.get("/api/catalog").json()
    assert cat["phases"] == ["STF", "STE", "SWF", "SWE"]
    assert "default" in cat["presets"] and "adult_natural" in cat["curves"]
    lo, hi = cat["bounds"]["SWF"]["k_nm_per_deg"]
    assert lo <= cat["start_params"]["SWF"]["k_nm_per_deg"] <= hi
    n = clinician.get("/api/normative/adult_natural").json()
    assert len(n["pct"]) == len(n["mean_deg"]) == len(n["sd_deg"]) == 101
    assert [t["phase"] for t in n["targets"]] == cat["phases"]
    swf = n["targets"][2]
    assert swf["deg_range"][1] - swf["deg_range"][0] == 2 * cat["target"]["peak_deg"]
    assert 55 < swf["peak_angle_deg"] < 70 and "Bovi" in n["citation"]
    assert_problem(clinician.get("/api/normative/no_such_curve"), 404)


def test_openapi_docs_are_local_and_typed(anon: TestClient) -> None:
    html = anon.get("/docs").text
    assert "/static/vendor/swagger-ui/swagger-ui-bundle.js" in html and "cdn" not in html
    assert anon.get("/static/vendor/swagger-ui/swagger-ui-bundle.js").status_code == 200
    schemas = anon.get("/openapi.json").json()["components"]["schemas"]
    for name in (
        "PatientIn",
        "PatientOut",
        "SessionSpec",
        "SessionDetail",
        "Problem",
        "Credentials",
        "OverrideIn",
    ):
        assert name in schemas
    assert anon.get("/").headers["content-type"].startswith("text/html")
