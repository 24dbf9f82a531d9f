"""The Target card in Debian's Chromium (Playwright) against the real dashboard: the
normative target drawn on the knee plot, a per-phase edit with the reason and the patient's
words (stored, listed, and redrawn exactly as the tuner uses it), the out-of-reach banner
with "accept the achievable value as the target", and "Match the sound side" (refused on a
session that is not walking, an audited symmetry revision on a walking transfemoral_sound)."""

from __future__ import annotations

from typing import Any

import pytest

from app.session import records
from tests.server.clinic_browser import (
    browser,
    call,
    login_page,
    new_patient,
    new_session,
    server,
    wait_api,
)

pytestmark = pytest.mark.browser
FIXTURES = (browser, server)  # used by the tests below as fixtures
DRAWN = "document.getElementById('knee-plot').drawnTarget"


def test_the_target_is_edited_and_drawn_as_the_tuner_uses_it(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, app = server
    page = login_page(browser(), base)
    sid = new_session(page, base, new_patient(page, base, "Tara Target"))
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#target-revision")).to_have_text("(normative)")
    page.wait_for_function(f"{DRAWN} && ({DRAWN}.targets || []).length === 4")
    page.click("#target summary")
    page.fill("#target-SWE-timing_offset_frac", "-4")
    page.fill("#target-STF-peak_tol_deg", "2")
    page.fill("#target-reason", "accept an earlier swing end")
    page.fill("#target-preference", "swing feels slow")
    page.click("#btn-target-save")
    expect(page.locator("#target-revision")).to_have_text("(revision 1)")
    expect(page.locator("#target-history")).to_contain_text('patient: "swing feels slow"')
    view = call(page, "GET", f"{base}/api/sessions/{sid}/target")
    assert view["target"]["SWE"]["timing_offset_frac"] == pytest.approx(-0.04)
    assert view["target"]["STF"]["peak_tol_deg"] == 2.0
    page.wait_for_function(f"{DRAWN}.targets.find((t) => t.phase === 'STF').peak_tol_deg === 2")
    drawn = page.evaluate(DRAWN)["targets"]
    for api_box, box in zip(view["phases"], drawn, strict=True):
        assert box["pct_range"] == pytest.approx(api_box["pct_range"])
        assert box["deg_range"] == pytest.approx(api_box["deg_range"])

    # an out-of-reach diagnosis of this revision (as the engine stores it) shows its banner
    found = {
        "diagnosed_at_update": 33, "target_revision": 1,
        "unreachable": [{"phase": "SWE", "feature": "timing", "target": 92.7,
                         "achievable": 91.0, "tolerance": 3.0, "unit": "% of the cycle",
                         "direction": "early"}],
        "cause": "timing_shift", "explanation": "the peaks all come early",
        "choices": ["accept_achievable", "stop"],
    }  # fmt: skip
    store = app.state.ctx.store
    with store.transaction() as db:
        store.add_event(db, records.event(sid, 33, "out_of_reach", "out of reach", "tuner",
                                          None, found))  # fmt: skip
    page.reload()
    expect(page.locator("#out-of-reach")).to_contain_text("nearest achievable 91.0")
    expect(page.locator("#out-of-reach")).to_contain_text("the peaks all come early")
    page.click("#btn-accept-achievable")
    expect(page.locator("#target-revision")).to_have_text("(revision 2)")
    expect(page.locator("#out-of-reach")).to_have_count(0)
    view = call(page, "GET", f"{base}/api/sessions/{sid}/target")
    assert view["history"][-1]["source"] == "achievable"
    swe = next(p for p in view["phases"] if p["phase"] == "SWE")
    assert swe["peak_time_pct"] == pytest.approx(91.0)

    # "Match the sound side" on a session that is not walking: refused, the target unchanged
    page.click("#btn-target-symmetry")
    expect(page.locator("#toast")).to_contain_text("is not walking in this server")
    expect(page.locator("#toast")).to_contain_text("Fix: start or resume the session")
    expect(page.locator("#target-revision")).to_have_text("(revision 2)")


def test_match_the_sound_side_sets_an_audited_symmetry_target(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    plant = {"kind": "sim", "preset": "transfemoral_sound", "pace": 6.0}
    sid = new_session(page, base, new_patient(page, base, "Sol Sound"), plant=plant,
                      max_updates=200)  # fmt: skip
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= 3)
    page.goto(f"{base}/#/sessions/{sid}")
    page.click("#target summary")
    page.fill("#target-reason", "patient asked for an even gait")
    page.click("#btn-target-symmetry")
    expect(page.locator("#toast")).to_contain_text("Target set to match the sound side")
    expect(page.locator("#target-revision")).to_have_text("(revision 1)")
    expect(page.locator("#target-history")).to_contain_text("symmetry with the sound side")
    expect(page.locator("#target-history")).to_contain_text("patient asked for an even gait")
    view = call(page, "GET", f"{base}/api/sessions/{sid}/target")
    assert view["history"][-1]["source"] == "symmetry"
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")
