"""Clear end states, in Debian's Chromium: the success banner words what the plant reports it
holds (knee_params), a failure names each blocking phase and feature with a likely cause and
what to try, a parameter at its limit is flagged in the phase card and the end banner, and
after an emergency stop is released the page says the session has ended and a new one is
needed (no stale "latched" banner). Plain language: the tuner's internals sit behind
"Engineering", the edit boxes hold values at display resolution, and approve mode off says
what to watch for."""

from __future__ import annotations

import re
from typing import Any

import pytest

from tests.server.clinic_browser import (
    ARTIFACTS,
    PACED,
    SIZES,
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
DIGITS = {"k_nm_per_deg": 3, "theta_e_deg": 2, "c_nms_per_deg": 4}
PHASES = ("STF", "STE", "SWF", "SWE")


def _rounded(params: dict[str, dict[str, float]]) -> list[list[str]]:
    return [[f"{params[ph][n]:.{d}f}" for n, d in DIGITS.items()] for ph in PHASES]


def _table(page: Any, sel: str) -> list[list[str]]:
    """The values of a phase x parameter table, without the limit notes under them."""
    return [
        [c.split("\n")[0].strip() for c in row.locator("td").all_inner_texts()]
        for row in page.locator(f"{sel} tbody tr").all()
    ]


def test_success_names_what_the_knee_holds(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    cat = call(page, "GET", f"{base}/api/catalog")
    pid = new_patient(page, base, "Sue Success")
    sid = new_session(page, base, pid, initial_params=cat["near_target_params"], max_updates=80)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    s = wait_api(
        page, f"{base}/api/sessions/{sid}", lambda s: s["state"] in ("succeeded", "failed")
    )
    assert s["state"] == "succeeded", s["reason"]
    page.goto(f"{base}/#/sessions/{sid}")
    end = page.locator("#end-state")
    expect(end).to_be_visible()
    expect(end).to_have_class(re.compile("end-ok"))
    knee = s["knee_params"]
    assert _table(page, "#end-params") == _rounded(knee)  # what the plant reports
    tuned = call(page, "GET", f"{base}/api/sessions/{sid}/updates")[-1]["params"]
    page.screenshot(path=str(ARTIFACTS / "end-success.png"))
    safe = (s["safety"] or {}).get("release_params") or cat["start_params"]  # the sim's safe set
    if _rounded(knee) == _rounded(tuned):
        title = "Tuning done: these settings are now on the knee"
    elif _rounded(knee) == _rounded(safe):  # the banner does not claim the tuned set
        title = "Tuning done, but the knee is on its safe set, not on the tuned settings"
    else:
        title = "Tuning done: the knee holds the settings below"
    expect(end.locator("h2")).to_have_text(title)
    if _rounded(knee) != _rounded(tuned):  # the tuned set is shown beside it, named as such
        assert _table(page, "#end-tuned") == _rounded(tuned)
    expect(end).to_contain_text(f"after {s['update_index']} updates")


def test_failure_names_the_blocking_phase_and_the_limit(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    cat = call(page, "GET", f"{base}/api/catalog")
    lo, hi = cat["bounds"]["STF"]["k_nm_per_deg"]
    start = {ph: dict(v) for ph, v in cat["start_params"].items()}
    start["STF"]["k_nm_per_deg"] = hi  # at the top of its range, and kept there (not tuned)
    pid = new_patient(page, base, "Fay Fail")
    sid = new_session(
        page, base, pid, initial_params=start, max_updates=3, phases={"STF": {"tune": False}},
        plant=PACED,
    )  # fmt: skip
    page.goto(f"{base}/#/sessions/{sid}")
    card_k = page.locator("#card-STF dd[data-param=k_nm_per_deg]")
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    # the live view flags it in the phase card
    expect(card_k).to_have_class(re.compile("at-limit"), timeout=30_000)
    expect(card_k).to_contain_text("at the upper limit")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "failed")
    expect(page.locator("#end-state")).to_be_visible(timeout=15_000)
    end = page.locator("#end-state")
    expect(end.locator("h2")).to_have_text("Tuning ended without success after 3 updates")
    last = call(page, "GET", f"{base}/api/sessions/{sid}/updates")[-1]["phases"]
    blocking = [ph for ph in PHASES if last[ph]["status"] not in ("success", "fixed")]
    blocking = [ph for ph in blocking if not last[ph]["in_target"]]
    items = end.locator("#end-blockers li")
    named = {t.split(" ", 1)[0] for t in items.all_inner_texts()}
    assert named == set(blocking), (named, last)
    for text in items.all_inner_texts():
        assert "Likely cause:" in text and "Try:" in text, text
    page.screenshot(path=str(ARTIFACTS / "end-failure.png"))
    # the limit: flagged in the banner, with its range
    expect(end.locator("#end-limits")).to_contain_text(
        f"STF K (Nm/deg) {hi:.3f} (at the upper limit of [{lo:g}, {hi:g}])"
    )
    tuned = call(page, "GET", f"{base}/api/sessions/{sid}/updates")[-1]["params"]
    assert tuned["STF"]["k_nm_per_deg"] == hi


def test_after_a_release_the_page_says_a_new_session_is_needed(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Rita Release")
    sid = new_session(page, base, pid, plant=PACED, max_updates=500)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#state")).to_have_text("running", timeout=30_000)
    page.click("#btn-estop")
    end = page.locator("#end-state")
    expect(end.locator("h2")).to_have_text("Emergency stop: the knee is latched", timeout=15_000)
    expect(page.locator("#banners .banner-estop")).to_have_count(1)
    page.click("#btn-release")
    page.click("#btn-release-confirm")
    expect(end.locator("h2")).to_have_text(
        "Emergency stop released: this session has ended", timeout=15_000
    )
    expect(end).to_contain_text("start a new session")
    page.screenshot(path=str(ARTIFACTS / "end-released.png"))
    expect(page.locator("#banners .banner-estop")).to_have_count(0)  # no stale "latched"
    expect(page.locator("#btn-estop")).to_contain_text("EMERGENCY STOP")
    # the same after a reload: the stored events replay the release
    page.reload()
    expect(end.locator("h2")).to_have_text("Emergency stop released: this session has ended")
    expect(page.locator("#banners .banner-estop")).to_have_count(0)
    expect(page.locator("#end-next")).to_have_attribute("href", f"#/patients/{pid}")


def test_clinical_language_first(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Cleo Clinic")
    page.goto(f"{base}/#/patients/{pid}")
    form = page.locator("#new-session")
    engineering = ("seed", "STF.features", "STF.initial_policy")
    for hidden in [f"[name='{n}']" for n in engineering]:
        expect(form.locator(hidden)).to_be_hidden()
    expect(form.locator("select[name=mode] option[value=ramp_up]")).to_have_text(
        "walking up a 5 deg ramp"
    )
    form.locator("#session-engineering summary").click()
    expect(form.locator("select[name='STF.features']")).to_be_visible()
    # research baselines (LSPI, a random initial policy) are not the clinician's to choose
    expect(form.locator("[name='STF.algorithm']")).to_have_count(0)
    expect(form.locator("select[name='STF.initial_policy'] option[value=random]")).to_have_count(0)
    # the live view: no cost, Q or policy updates outside "Engineering"
    sid = new_session(page, base, pid, plant=PACED, max_updates=500, approve_mode=True)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#proposed")).to_be_visible(timeout=30_000)
    for part in (".live-head", ".phase-cards", "#proposed"):
        shown = page.locator(part).inner_text()
        for word in ("cost", "policy upd", "learned Q", "Q(x", "deployed", "learning"):
            assert word not in shown, (part, word)
    page.click("#proposal-engineering summary")
    expect(page.locator("#proposal-engineering")).to_contain_text("learned Q")
    # the edit boxes hold values at display resolution
    page.click("#btn-edit-proposal")
    page.click("#override summary")
    for sel in ("#proposal-editor input", "#override input.num"):
        for v in page.locator(sel).evaluate_all("els => els.map((e) => e.value)"):
            assert len(v.split(".")[-1]) <= 4, (sel, v)
    # approve mode off: what to watch for
    expect(page.locator("#watch-box")).to_be_hidden()
    page.uncheck("#approve-mode")
    page.click("dialog#ask button:has-text('Reject it')")
    expect(page.locator("#watch-box")).to_be_visible()
    expect(page.locator("#watch-box")).to_contain_text("Step in")
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_the_phone_shows_the_phase_options_whole(server: Any, browser: Any) -> None:
    """On a 390 px phone the per-phase options stack one block per phase: every select is
    inside the screen, with no sideways scroll of the page or of the table."""
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser("phone"), base)
    page.goto(f"{base}/#/patients/{new_patient(page, base, 'Pip Phone')}")
    page.click("#session-engineering summary")
    table = page.locator("#phase-options")
    expect(table).to_be_visible()
    width = SIZES["phone"][0]
    for box in [s.bounding_box() for s in table.locator("select").all()]:
        assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width, box
    assert table.evaluate("t => t.parentElement.scrollWidth <= t.parentElement.clientWidth")
    assert page.evaluate("document.documentElement.scrollWidth") <= width
    page.screenshot(path=str(ARTIFACTS / "phase-options-phone.png"), full_page=True)
