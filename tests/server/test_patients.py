"""Patients CRUD through the real Store, the catalog and the normative curve routes."""

from __future__ import annotations

from pathlib import Path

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


def test_harmonic_target_is_what_the_ui_draws(clinician: TestClient) -> None:
    """The knee plot of a harmonic session draws normative.harmonic (static/js/plots.js):
    that curve is the harmonic state's target (state exactly zero) and its band edge is
    the band rule's edge (RMS z-score 1), for every curve."""
    import numpy as np

    from benchmarks.research.whole_cycle import band_rms, cycle_state
    from tuner.harmonic import window_states
    from tuner.normative import CURVE_NAMES, load_curve

    for name in CURVE_NAMES:
        drawn = clinician.get(f"/api/normative/{name}").json()["harmonic"]
        curve = load_curve(name)
        target = np.asarray(drawn["target_deg"])
        assert drawn["pct"] == curve.pct.tolist()
        np.testing.assert_allclose(cycle_state(target, curve), 0.0, atol=1e-12)
        labels = np.searchsorted([13, 59, 73], curve.pct, side="right")
        np.testing.assert_allclose(window_states(target, labels, curve), 0.0, atol=1e-12)
        for edge in (drawn["band_lo_deg"], drawn["band_hi_deg"]):
            np.testing.assert_allclose(band_rms(edge, curve, phase=labels), 1.0, rtol=1e-12)
        off = target + 0.5 * (np.asarray(drawn["band_hi_deg"]) - target)  # half an SD
        assert 0.0 < 0.5 * float(cycle_state(off, curve) @ cycle_state(off, curve)) < 1.0
    js = (Path(__file__).parents[2] / "static" / "js" / "plots.js").read_text()
    assert "normative.harmonic.target_deg" in js and "normative.harmonic.band_hi_deg" in js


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
