"""The dashboard a clinician trusts, in Debian's Chromium (Playwright): two tabs in sync
(approve checkbox, proposal, notes, logout), the last-admin guard and the error toast at
logout, phone and tablet layouts with the EMERGENCY STOP in view (focus ring, Alt+S, a second
press), plain language and form checks, and the 3D view without viser's developer panels.
Screenshots of the main views at 1440x900, 1024x768 and 390x844 go to test-artifacts/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.server.clinic_browser import (
    ARTIFACTS,
    PACED,
    SIZES,
    approve_session,
    browser,
    call,
    live_session,
    log_out,
    login_page,
    new_patient,
    new_session,
    run_session,
    server,
    wait_api,
    wait_true,
)
from tests.server.conftest import ADMIN, CLINICIAN, make_app
from tests.serving import serve_in_thread

pytestmark = pytest.mark.browser
FIXTURES = (browser, server)  # used by the tests below as fixtures


def test_two_tabs_stay_in_sync(server: Any, browser: Any) -> None:
    """Both tabs end on the same checkbox and proposal however the server's request thread
    and the session's worker interleave their `approval` messages (app.bus delivers in seq
    order; SessionEngine.publish_approval computes and publishes under one lock)."""
    from playwright.sync_api import expect

    base, app = server
    ctx = browser()
    a = login_page(ctx, base)
    # paced (4x real time, about 1 s an update): with approve mode off the session walks on
    # by itself and must not reach success before the test turns approve mode on again
    sid = approve_session(a, base, "Tess Tabs", plant=PACED)
    b = ctx.new_page()
    b.goto(f"{base}/#/sessions/{sid}")
    for tab in (a, b):
        expect(tab.locator("#proposed")).to_be_visible(timeout=30_000)
    shown = b.locator("#proposed h2").inner_text()
    a.click("#btn-approve")
    # no stale proposal in b: it is hidden, or already the next one (a later update)
    expect(b.locator("#proposed h2")).not_to_have_text(shown, timeout=10_000)
    for tab in (a, b):
        expect(tab.locator("#proposed")).to_be_visible(timeout=30_000)
    shown = a.locator("#proposed h2").inner_text()
    b.click("#btn-reject")
    expect(a.locator("#proposed h2")).not_to_have_text(shown, timeout=10_000)
    expect(a.locator("#event-log")).to_contain_text("proposal rejected")
    expect(a.locator("#proposed")).to_be_visible(timeout=30_000)
    a.uncheck("#approve-mode")
    a.locator("dialog#ask button:has-text('Reject it')").click()
    expect(b.locator("#approve-mode")).not_to_be_checked(timeout=10_000)
    expect(b.locator("#proposed")).to_be_hidden()
    # the worker has decided and moved on: no stale proposal arrives in b after that
    wait_api(a, f"{base}/api/sessions/{sid}", lambda s: not (s["proposal"] or s["approve_mode"]))
    expect(b.locator("#event-log li.ev-rejected")).to_have_count(2)  # b's and this one
    expect(b.locator("#proposed")).to_be_hidden()
    expect(b.locator("#approve-mode")).not_to_be_checked()
    a.check("#approve-mode")
    expect(b.locator("#approve-mode")).to_be_checked(timeout=10_000)
    b.fill("#note-text", "seen in both tabs")
    b.click("#btn-note-add")
    expect(a.locator("#notes-list")).to_contain_text("seen in both tabs")
    # logging out in one tab stops the other's stream and shows it the login; with the
    # session still running it asks first
    a.click("#logout")
    expect(a.locator("dialog#ask")).to_contain_text("still running")
    a.click("dialog#ask button:has-text('Log out anyway')")
    expect(b.locator("#login-message")).to_contain_text("logged out in another tab")
    cycles = b.evaluate("Number(document.getElementById('live-root')?.dataset.cycles || -1)")
    assert cycles == -1  # the live view is gone, and the server has closed both streams:
    wait_true(a, lambda: len(app.state.ctx.streams) == 0, "every stream of the login closed")
    expect(b.locator("#toast")).to_be_hidden()
    call(a, "POST", f"{base}/api/auth/login", {"username": CLINICIAN[0], "password": CLINICIAN[1]})
    call(a, "POST", f"{base}/api/sessions/{sid}/stop")


def test_last_admin_guard_in_the_users_page(server: Any, browser: Any) -> None:
    """Straight after the login (whose own redirect to the patient list is still loading) the
    admin opens the users page: it stays (main.js route: an older route never mounts over a
    newer one), and the only admin can neither demote nor deactivate themselves."""
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base, ADMIN)
    page.goto(f"{base}/#/users")
    sel = page.locator(f"select[name='role-{ADMIN[0]}']")
    sel.select_option("clinician")
    expect(page.locator("#toast")).to_contain_text("last active admin")
    expect(page.locator(f"select[name='role-{ADMIN[0]}']")).to_have_value("admin")
    page.uncheck(f"input[name='active-{ADMIN[0]}']")
    expect(page.locator(f"input[name='active-{ADMIN[0]}']")).to_be_checked()
    assert call(page, "GET", f"{base}/api/auth/me")["role"] == "admin"
    # the error toast does not survive into the next user's screen
    log_out(page)
    expect(page.locator("#toast")).to_be_hidden()
    page.fill("input[name=username]", CLINICIAN[0])
    page.fill("input[name=password]", CLINICIAN[1])
    page.click("form.login button[type=submit]")
    expect(page.locator("#whoami")).to_contain_text(CLINICIAN[0])
    expect(page.locator("#toast")).to_be_hidden()


def test_phone_and_tablet_layouts(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser("phone"), base)
    sid = live_session(page, base)
    pid = call(page, "GET", f"{base}/api/sessions/{sid}")["patient_id"]
    for size in ("phone", "tablet", "desktop"):
        w, hgt = SIZES[size]
        for width in [360, w] if size == "phone" else [w]:
            page.set_viewport_size({"width": width, "height": hgt})
            page.goto(f"{base}/#/sessions/{sid}")
            expect(page.locator("#proposed")).to_be_visible(timeout=30_000)
            expect(page.locator("#card-SWF .badge")).not_to_have_text("waiting")
            for scroll in (0, 100_000):  # top and bottom of the page
                page.evaluate(f"window.scrollTo(0, {scroll})")
                box = page.locator("#btn-estop").bounding_box()
                assert box is not None
                assert box["x"] >= 0 and box["y"] >= 0, (size, width, box)
                assert box["x"] + box["width"] <= width and box["y"] + box["height"] <= hgt
            scroll_w = page.evaluate("document.documentElement.scrollWidth")
            assert scroll_w <= width, (size, width, scroll_w)  # no sideways scroll
        page.evaluate("window.scrollTo(0, 0)")
        if size == "tablet":  # the phase cards sit beside the knee profile
            knee = page.locator(".area-knee").bounding_box()
            cards = page.locator(".area-cards").bounding_box()
            assert knee and cards and cards["x"] >= knee["x"] + knee["width"] - 1
            assert cards["y"] < knee["y"] + knee["height"]
        page.screenshot(path=str(ARTIFACTS / f"live-{size}.png"))
        page.goto(f"{base}/#/patients")
        page.screenshot(path=str(ARTIFACTS / f"patients-{size}.png"))
        page.goto(f"{base}/#/patients/{pid}")
        page.wait_for_selector("#new-session")
        assert page.evaluate("document.documentElement.scrollWidth") <= w
    # the e-stop: a clear focus ring and its documented shortcut
    page.goto(f"{base}/#/sessions/{sid}")
    estop = page.locator("#btn-estop")
    expect(estop).to_have_attribute("aria-keyshortcuts", "Alt+S")
    page.keyboard.press("Tab")
    estop.focus()
    ring = page.evaluate("getComputedStyle(document.getElementById('btn-estop')).outlineWidth")
    assert ring == "4px"
    page.keyboard.press("Alt+S")
    expect(page.locator("#state")).to_have_text("estopped", timeout=15_000)
    # a second press is not an error: the session is already stopped
    estop.click()
    toast = page.locator("#toast")
    expect(toast).to_contain_text("already stopped")
    assert "error" not in (toast.get_attribute("class") or "")


def test_plain_language_and_form_checks(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Pia Plain", side="left", cadence_steps_per_min=96)
    sid = new_session(page, base, pid, max_updates=40)
    run_session(page, base, sid, 25)
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#session-title")).to_contain_text("Pia Plain")
    expect(page.locator("#session-title")).to_contain_text("simulated walker 'default'")
    expect(page.locator("#session-title")).to_contain_text("left side")
    expect(page.locator("#card-STF")).to_contain_text("stance flexion")
    # the tuner's own events show on request only
    tuner_event = page.locator("#event-log li.ev-policy_update").first
    expect(tuner_event).to_be_hidden()
    page.check("#show-tuner-events")
    expect(tuner_event).to_be_visible()
    expect(page.locator("#event-log")).to_contain_text("the tuner improved its policy")
    assert "deactivated: deactivated" not in page.locator("#event-log").inner_text()
    page.goto(f"{base}/#/patients/{pid}")
    legend = page.locator("#option-legend")
    expect(legend).to_contain_text("peak angle and its timing")
    expect(legend).not_to_contain_text("LSPI")  # a research baseline, not offered
    expect(legend).to_contain_text("start from a policy learned offline")
    expect(page.locator("#walks")).to_contain_text("left side, 96 steps/min")
    # a too-short pairing key is refused at Create, not at Start
    form = page.locator("#new-session")
    form.locator("select[name=plant_kind]").select_option("device")
    form.locator("input[name=pairing_key]").fill("short")
    form.locator("button[type=submit]").click()
    expect(form.locator(".error")).to_contain_text("at least 8")
    assert page.url.endswith(f"#/patients/{pid}")
    # the pre-training message survives the page's re-render
    page.click("#btn-pretrain")
    expect(page.locator("#pretrain-info")).to_contain_text("ready", timeout=60_000)
    expect(page.locator("#pretrain-info")).to_contain_text("ready")
    # stop asks first and says it is final
    s2 = new_session(page, base, pid, max_updates=500, plant=PACED)  # still running at Stop
    call(page, "POST", f"{base}/api/sessions/{s2}/start")
    page.goto(f"{base}/#/sessions/{s2}")
    page.click("#btn-stop")
    expect(page.locator("dialog#ask")).to_contain_text("final")
    page.click("dialog#ask button:has-text('Keep running')")
    assert call(page, "GET", f"{base}/api/sessions/{s2}")["state"] == "running"
    page.click("#btn-stop")
    page.click("dialog#ask button:has-text('Stop for good')")
    expect(page.locator("#state")).to_have_text("stopped", timeout=15_000)
    expect(page.locator("#btn-resume")).to_be_disabled()


def test_3d_view_hides_the_viser_developer_panels(tmp_path: Path, browser: Any) -> None:
    from playwright.sync_api import expect

    from tests.serving import free_port

    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with serve_in_thread(app) as base:
        page = login_page(browser(), base)
        paced = {"kind": "sim", "preset": "default", "pace": 2.0}
        sid = new_session(page, base, new_patient(page, base, "Willa Walker"), plant=paced)
        page.goto(f"{base}/#/sessions/{sid}")
        page.click("#btn-start")
        frame = page.frame_locator("#viewer iframe")
        expect(frame.locator("body")).to_contain_text("kneetune walker", timeout=30_000)
        expect(frame.locator("body")).to_contain_text(f"session {sid[:8]}")
        body = frame.locator("body").inner_text()
        for dev in ("Save Canvas", "Dev Settings", "Share"):
            assert dev not in body, dev
        viewer = app.state.ctx.viewer
        wait_api(page, f"{base}/api/sessions/{sid}", lambda s: viewer.frames_shown > 30)
        page.locator("#viewer").scroll_into_view_if_needed()
        page.locator("#viewer").screenshot(path=str(ARTIFACTS / "viewer-desktop.png"))
        page.click("#btn-stop")
        page.click("dialog#ask button:has-text('Stop for good')")
        expect(page.locator("#state")).to_have_text("stopped", timeout=30_000)
    app.state.ctx.store.close()


def test_the_virtual_twin_is_offered_and_its_result_shown(server: Any, browser: Any) -> None:
    """The form offers the twin start; the live view shows the twin's result once its
    background search ended, and the session starts from the twin's set."""
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Tom Twin", body_mass_kg=82.0, height_m=1.80, side="right",
                      cadence_steps_per_min=104)  # fmt: skip
    twin = {"evaluations": 13, "ensemble": 1, "pretrain": False}
    sid = new_session(page, base, pid, max_updates=3, approve_mode=True, twin=twin)
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#twin-info")).to_be_visible()
    expect(page.locator("#twin-info")).to_contain_text("Virtual twin done", timeout=120_000)
    s = wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["twin"]["state"] == "done")
    assert s["twin"]["accepted"], s["twin"]
    assert s["spec"]["initial_params"] == s["twin"]["params"]
    expect(page.locator("#event-log")).to_contain_text("virtual twin")
    page.goto(f"{base}/#/patients/{pid}")  # the new-session form offers it
    expect(page.locator("label:has(input[name=twin])")).to_contain_text("virtual twin")
