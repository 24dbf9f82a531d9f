"""The clinic visit in Debian's Chromium (Playwright) against the real dashboard and sim:
report download, notes, start from a previous session, the visit comparison and patient edit,
approve mode with explanations (and edit), approve mode turned off with a proposal waiting,
and a clinical-terms adjustment previewed and applied."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.pdftext import page_count, text
from tests.server.clinic_browser import (
    ARTIFACTS,
    PACED,
    SIZES,
    approve_session,
    browser,
    call,
    login_page,
    new_patient,
    new_session,
    run_session,
    server,
    wait_api,
)
from tests.server.conftest import CLINICIAN

pytestmark = pytest.mark.browser
FIXTURES = (browser, server)  # used by the tests below as fixtures


def test_report_download_is_a_pdf_with_the_patient(server: Any, browser: Any) -> None:
    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Ann Report", side="left", body_mass_kg=62)
    sid = new_session(page, base, pid, max_updates=5)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "failed")
    page.goto(f"{base}/#/sessions/{sid}")
    with page.expect_download() as dl:
        page.click("#report-pdf")
    pdf = Path(dl.value.path()).read_bytes()
    assert page_count(pdf) >= 2
    words = text(pdf)
    assert "Ann Report" in words and "62 kg" in words and "left side" in words
    with page.context.expect_page() as pop:
        page.click("#report-html")
    html = pop.value
    html.wait_for_load_state()
    assert "Ann Report" in html.locator("h1").inner_text()
    assert html.locator("img").count() == 3  # knee profile, cost, knee GVS over visits
    html.screenshot(path=str(ARTIFACTS / "report-html-desktop.png"), full_page=True)


def test_notes_are_added_and_edited(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    sid = new_session(page, base, new_patient(page, base, "Nora Notes"))
    page.goto(f"{base}/#/sessions/{sid}")
    page.fill("#note-text", "socket rubs on the left")
    page.click("#btn-note-add")
    expect(page.locator("#notes-list")).to_contain_text("socket rubs on the left")
    page.click("#notes-list li button:has-text('Edit')")
    page.fill("#notes-list textarea", "socket adjusted, no rubbing")
    page.click("#notes-list button:has-text('Save')")
    expect(page.locator("#notes-list")).to_contain_text("socket adjusted, no rubbing")
    expect(page.locator("#notes-list")).to_contain_text(f"edited by {CLINICIAN[0]}")
    page.click(".tab:has-text('Audit')")
    expect(page.locator("#audit-log")).to_contain_text("session.note_edit")


def test_start_from_previous_session(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Sam Second")
    first = new_session(page, base, pid)
    run_session(page, base, first, 12)
    final = call(page, "GET", f"{base}/api/sessions/{first}/updates")[-1]["params"]
    page.goto(f"{base}/#/patients/{pid}")
    page.click(f"#history tr[data-session-id='{first}'] button.start-from")
    expect(page.locator("#start-from-box")).to_contain_text(first[:8])
    form = page.locator("#new-session")
    # shown at display resolution (0.01 deg); the spec gets the exact value (below)
    shown = form.locator("input[name='SWF.theta_e_deg']").input_value()
    assert shown == f"{final['SWF']['theta_e_deg']:.2f}"
    page.check("#carry-policy")
    form.locator("select[name=pace]").select_option("0")
    form.locator("button[type=submit]").click()
    page.wait_for_url("**/#/sessions/*")
    new_sid = page.url.rsplit("/", 1)[1]
    spec = call(page, "GET", f"{base}/api/sessions/{new_sid}")["spec"]
    assert spec["initial_params"] == final
    pol = {p["policy_id"] for p in spec["phases"].values()}
    assert len(pol) == 1 and all(
        p["initial_policy"] == "pretrained" for p in spec["phases"].values()
    )


def test_visit_comparison(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Vera Visits", height_m=1.62, cadence_steps_per_min=100)
    run_session(page, base, new_session(page, base, pid), 3)
    page.goto(f"{base}/#/patients/{pid}")
    expect(page.locator("#visits-table tbody tr")).to_have_count(1)
    # a second appointment: opened in the UI, the next session joins it
    page.fill("#new-visit input[name=clinician]", "Dr Brandt")
    page.fill("#new-visit input[name=reason]", "new foot")
    page.click("#btn-new-visit")
    expect(page.locator("#visits-table tbody tr")).to_have_count(2)
    run_session(page, base, new_session(page, base, pid), 6)
    page.reload()  # the same address: a reload renders the card again
    expect(page.locator("#visits-table tbody tr")).to_have_count(2)
    expect(page.locator("#visits-plot canvas")).to_have_count(1)
    expect(page.locator("#visits-gvs canvas")).to_have_count(1)
    assert page.locator("#visits").get_attribute("data-visits") == "2"
    expect(page.locator("#visits-table")).to_contain_text("K · θe · C")
    second = page.locator("#visits-table tbody tr").nth(1)
    expect(second).to_contain_text("Dr Brandt · new foot")
    v = call(page, "GET", f"{base}/api/patients/{pid}/visits")["visits"]
    expect(second.locator("td.gvs")).to_contain_text(f"{v[1]['gvs_deg']:.1f} deg")
    # edit the patient in the UI
    page.click("#patient-edit summary")
    page.fill("#edit-patient input[name=body_mass_kg]", "71.5")
    page.select_option("#edit-patient select[name=side]", "left")
    form = page.locator("#edit-patient")
    form.locator("input[name='clinical.age_years']").fill("71")
    form.locator("select[name='clinical.amputation_level']").select_option("transfemoral")
    form.locator("select[name='clinical.k_level']").select_option("K2")
    form.locator("input[name='clinical.time_since_amputation_years']").fill("80")
    page.click("#btn-save-patient")  # more years since the amputation than of age: refused
    expect(page.locator(".toast.error")).to_contain_text("predate birth")
    form.locator("input[name='clinical.time_since_amputation_years']").fill("4.5")
    form.locator("input[name='clinical.knee_component']").fill("microprocessor knee")
    page.click("#btn-save-patient")
    expect(page.locator("h1")).to_contain_text("71.5 kg")
    p = call(page, "GET", f"{base}/api/patients/{pid}")
    assert p["body_mass_kg"] == 71.5 and p["side"] == "left" and p["height_m"] == 1.62
    assert p["clinical"] == {
        "age_years": 71,
        "amputation_level": "transfemoral",
        "k_level": "K2",
        "time_since_amputation_years": 4.5,
        "knee_component": "microprocessor knee",
    }
    page.click("#patient-edit summary")  # the saved record is shown back in the form
    expect(page.locator("#edit-patient select[name='clinical.k_level']")).to_have_value("K2")
    expect(page.locator("#walks")).to_contain_text("71.5 kg")
    expect(page.locator("#walks")).to_contain_text("left side")
    for size, (w, hgt) in SIZES.items():
        page.set_viewport_size({"width": w, "height": hgt})
        page.screenshot(path=str(ARTIFACTS / f"patient-{size}.png"), full_page=True)


def test_approve_with_explanation(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    sid = approve_session(page, base, "Alma Approve")
    box = page.locator("#proposed")
    expect(box).to_be_visible(timeout=30_000)
    expect(box.locator("#proposal-table tbody tr")).to_have_count(4)
    row = box.locator("#prop-SWF")
    expect(row).to_contain_text("swing flexion")
    expect(row.locator(".driver")).to_contain_text("error")
    # the tuner's status sits behind "Engineering"
    expect(box.locator("#proposal-engineering .badge").first).to_be_hidden()
    box.locator("#proposal-engineering summary").click()
    expect(box.locator("#proposal-engineering tbody tr").nth(2).locator(".badge")).to_have_text(
        "learning"
    )
    # what proposed it: the first updates are the phase policies' (the session model needs
    # 16 updates of the session's own first)
    expect(row.locator(".proposer")).to_have_text("this phase's learned policy (PICE)")
    expect(box).to_contain_text("→")
    page.screenshot(path=str(ARTIFACTS / "approve-explained-desktop.png"))
    k = call(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.click("#btn-approve")
    expect(page.locator("#event-log")).to_contain_text("proposal approved by", timeout=15_000)
    s = wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] > k)
    assert s["update_index"] > k
    # edit the next one: SWF θe +0.5 deg from the proposal
    expect(box).to_be_visible(timeout=30_000)
    page.click("#btn-edit-proposal")
    cell = page.locator("input[name='edit.SWF.theta_e_deg']")
    edited = round(float(cell.input_value()) + 0.5, 6)
    cell.fill(str(edited))
    k = call(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.click("#btn-approve-edited")
    expect(page.locator("#event-log")).to_contain_text("with edits", timeout=15_000)
    ups = call(page, "GET", f"{base}/api/sessions/{sid}/updates")
    assert ups[k - 1]["params"]["SWF"]["theta_e_deg"] == pytest.approx(edited)
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_approve_mode_off_with_a_pending_proposal(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    sid = approve_session(page, base, "Otto Off", plant=PACED)  # still running at the stop
    expect(page.locator("#proposed")).to_be_visible(timeout=30_000)
    k = call(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.uncheck("#approve-mode")
    dialog = page.locator("dialog#ask")
    expect(dialog).to_contain_text("A proposal is waiting")
    dialog.locator("button:has-text('Apply it')").click()
    expect(page.locator("#proposed")).to_be_hidden()
    s = wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= k + 3)
    assert s["approve_mode"] is False and s["reason"] != "awaiting approval"
    assert not page.locator("#approve-mode").is_checked()
    expect(page.locator("#event-log")).to_contain_text("proposal approved")
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_clinical_adjustment_previewed_and_applied(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    sid = new_session(page, base, new_patient(page, base, "Carl Clinical"), max_updates=200)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= 1)
    call(page, "POST", f"{base}/api/sessions/{sid}/pause")
    before = call(page, "GET", f"{base}/api/sessions/{sid}")["params"]
    page.goto(f"{base}/#/sessions/{sid}")
    page.click("#adjust summary")
    page.select_option("#adjust-name", "more_stance_flexion")
    expect(page.locator("#adjust-what")).to_contain_text("STF θe +1.5 deg")
    page.click("#btn-adjust-preview")
    table = page.locator("#adjust-table")
    expect(table).to_contain_text("θe (deg)")
    want = before["STF"]["theta_e_deg"] + 1.5
    expect(table).to_contain_text(f"{want:.2f}")
    assert table.locator("tbody tr").count() == 1
    page.screenshot(path=str(ARTIFACTS / "adjust-preview-desktop.png"))
    page.click("#btn-adjust-apply")
    expect(page.locator("#adjust-done")).to_be_visible()
    after = wait_api(
        page, f"{base}/api/sessions/{sid}",
        lambda s: s["params"]["STF"]["theta_e_deg"] != before["STF"]["theta_e_deg"],
    )  # fmt: skip
    assert after["params"]["STF"]["theta_e_deg"] == pytest.approx(want)
    assert after["params"]["SWF"] == before["SWF"]
    expect(page.locator("#event-log")).to_contain_text("parameters set by hand")
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")
