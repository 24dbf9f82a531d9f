"""The clinic visit in Debian's Chromium (Playwright) against the real dashboard: uvicorn in
a thread, a temporary SQLite file and the MuJoCo sim as plant (unpaced, so an update takes
a fraction of a second). One test per item of issue 13's test list, plus the UI bugs it
lists; screenshots of the main views at 1440x900, 1024x768 and 390x844 go to test-artifacts/.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from server.background import serve_in_thread
from tests.pdftext import page_count, text
from tests.server.conftest import ADMIN, CLINICIAN, make_app
from tests.server.test_browser import ARGS, ARTIFACTS, CHROMIUM

pytestmark = pytest.mark.browser
SIZES = {"desktop": (1440, 900), "tablet": (1024, 768), "phone": (390, 844)}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, FastAPI]]:
    app: FastAPI = make_app(tmp_path_factory.mktemp("clinic-browser"))
    with serve_in_thread(app) as url:
        yield url, app
    app.state.ctx.manager.shutdown()
    app.state.ctx.store.close()


@pytest.fixture
def browser() -> Iterator[Callable[..., Any]]:
    """browser(size) opens a fresh persistent Chromium context; every page error fails."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    dirs: list[str] = []
    errors: list[str] = []
    with sync_playwright() as pw:
        contexts: list[Any] = []

        def open_(size: str = "desktop") -> Any:
            w, hgt = SIZES[size]
            d = tempfile.mkdtemp(prefix="kneetune-chromium-")
            dirs.append(d)
            ctx = pw.chromium.launch_persistent_context(
                d, executable_path=CHROMIUM, args=ARGS, headless=True,
                viewport={"width": w, "height": hgt}, accept_downloads=True,
            )  # fmt: skip
            ctx.on("page", lambda p: p.on("pageerror", lambda e: errors.append(str(e))))
            contexts.append(ctx)
            return ctx

        yield open_
        for c in contexts:
            c.close()
    for d in dirs:
        shutil.rmtree(d, ignore_errors=True)
    assert not errors, errors


def _login(ctx: Any, base: str, who: tuple[str, str] = CLINICIAN) -> Any:
    from playwright.sync_api import expect

    page = ctx.pages[0] if ctx.pages else ctx.new_page()
    page.goto(base)
    page.fill("input[name=username]", who[0])
    page.fill("input[name=password]", who[1])
    page.click("form.login button[type=submit]")
    expect(page.locator("#whoami")).to_contain_text(who[0])
    return page


def _patient(page: Any, base: str, name: str, **fields: Any) -> str:
    r = page.request.post(f"{base}/api/patients", data={"name": name, **fields})
    assert r.ok, r.text()
    return str(r.json()["id"])


def _session(page: Any, base: str, pid: str, **spec: Any) -> str:
    body = {"patient_id": pid, "plant": {"kind": "sim", "preset": "default", "pace": None},
            "max_updates": 30, **spec}  # fmt: skip
    r = page.request.post(f"{base}/api/sessions", data=body)
    assert r.ok, r.text()
    return str(r.json()["id"])


def _api(page: Any, method: str, url: str, data: Any = None) -> Any:
    r = page.request.fetch(url, method=method, data=data)
    assert r.ok, r.text()
    return r.json()


def _wait_api(page: Any, url: str, pred: Callable[[Any], bool], timeout_ms: int = 60_000) -> Any:
    """Poll a JSON route until pred holds (a condition with a deadline, not a sleep)."""
    deadline = page.evaluate("Date.now()") + timeout_ms
    while True:
        got = _api(page, "GET", url)
        if pred(got):
            return got
        assert page.evaluate("Date.now()") < deadline, f"condition never held: {got}"
        page.wait_for_timeout(100)


def _run(page: Any, base: str, sid: str, updates: int) -> None:
    _api(page, "POST", f"{base}/api/sessions/{sid}/start")
    _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= updates)
    _api(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_report_download_is_a_pdf_with_the_patient(server: Any, browser: Any) -> None:
    base, _ = server
    page = _login(browser(), base)
    pid = _patient(page, base, "Ann Report", side="left", body_mass_kg=62)
    sid = _session(page, base, pid, max_updates=5)
    _api(page, "POST", f"{base}/api/sessions/{sid}/start")
    _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "failed")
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
    assert html.locator("img").count() == 2
    html.screenshot(path=str(ARTIFACTS / "report-html-desktop.png"), full_page=True)


def test_notes_are_added_and_edited(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    sid = _session(page, base, _patient(page, base, "Nora Notes"))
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
    page = _login(browser(), base)
    pid = _patient(page, base, "Sam Second")
    first = _session(page, base, pid)
    _run(page, base, first, 12)
    final = _api(page, "GET", f"{base}/api/sessions/{first}/updates")[-1]["params"]
    page.goto(f"{base}/#/patients/{pid}")
    page.click(f"#history tr[data-session-id='{first}'] button.start-from")
    expect(page.locator("#start-from-box")).to_contain_text(first[:8])
    form = page.locator("#new-session")
    assert float(form.locator("input[name='SWF.theta_e_deg']").input_value()) == pytest.approx(
        final["SWF"]["theta_e_deg"]
    )
    page.check("#carry-policy")
    form.locator("select[name=pace]").select_option("0")
    form.locator("button[type=submit]").click()
    page.wait_for_url("**/#/sessions/*")
    new_sid = page.url.rsplit("/", 1)[1]
    spec = _api(page, "GET", f"{base}/api/sessions/{new_sid}")["spec"]
    assert spec["initial_params"] == final
    pol = {p["policy_id"] for p in spec["phases"].values()}
    assert len(pol) == 1 and all(
        p["initial_policy"] == "pretrained" for p in spec["phases"].values()
    )


def test_visit_comparison(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    pid = _patient(page, base, "Vera Visits", height_m=1.62, cadence_steps_per_min=100)
    for n in (3, 6):
        _run(page, base, _session(page, base, pid), n)
    page.goto(f"{base}/#/patients/{pid}")
    expect(page.locator("#visits-table tbody tr")).to_have_count(2)
    expect(page.locator("#visits-plot canvas")).to_have_count(1)
    assert page.locator("#visits").get_attribute("data-visits") == "2"
    expect(page.locator("#visits-table")).to_contain_text("K · θe · C")
    # edit the patient in the UI
    page.click("#patient-edit summary")
    page.fill("#edit-patient input[name=body_mass_kg]", "71.5")
    page.select_option("#edit-patient select[name=side]", "left")
    page.click("#btn-save-patient")
    expect(page.locator("h1")).to_contain_text("71.5 kg")
    p = _api(page, "GET", f"{base}/api/patients/{pid}")
    assert p["body_mass_kg"] == 71.5 and p["side"] == "left" and p["height_m"] == 1.62
    expect(page.locator("#walks")).to_contain_text("71.5 kg")
    expect(page.locator("#walks")).to_contain_text("left side")
    for size, (w, hgt) in SIZES.items():
        page.set_viewport_size({"width": w, "height": hgt})
        page.screenshot(path=str(ARTIFACTS / f"patient-{size}.png"), full_page=True)


def _approve_session(page: Any, base: str, name: str) -> str:
    sid = _session(page, base, _patient(page, base, name), approve_mode=True, max_updates=60)
    _api(page, "POST", f"{base}/api/sessions/{sid}/start")
    page.goto(f"{base}/#/sessions/{sid}")
    return sid


def test_approve_with_explanation(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    sid = _approve_session(page, base, "Alma Approve")
    box = page.locator("#proposed")
    expect(box).to_be_visible(timeout=30_000)
    expect(box.locator("#proposal-table tbody tr")).to_have_count(4)
    row = box.locator("#prop-SWF")
    expect(row).to_contain_text("swing flexion")
    expect(row.locator(".driver")).to_contain_text("error")
    expect(row.locator(".badge")).to_have_text("learning")
    expect(box).to_contain_text("→")
    page.screenshot(path=str(ARTIFACTS / "approve-explained-desktop.png"))
    k = _api(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.click("#btn-approve")
    expect(page.locator("#event-log")).to_contain_text("proposal approved by", timeout=15_000)
    s = _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] > k)
    assert s["update_index"] > k
    # edit the next one: SWF θe +0.5 deg from the proposal
    expect(box).to_be_visible(timeout=30_000)
    page.click("#btn-edit-proposal")
    cell = page.locator("input[name='edit.SWF.theta_e_deg']")
    edited = round(float(cell.input_value()) + 0.5, 6)
    cell.fill(str(edited))
    k = _api(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.click("#btn-approve-edited")
    expect(page.locator("#event-log")).to_contain_text("with edits", timeout=15_000)
    ups = _api(page, "GET", f"{base}/api/sessions/{sid}/updates")
    assert ups[k - 1]["params"]["SWF"]["theta_e_deg"] == pytest.approx(edited)
    _api(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_approve_mode_off_with_a_pending_proposal(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    sid = _approve_session(page, base, "Otto Off")
    expect(page.locator("#proposed")).to_be_visible(timeout=30_000)
    k = _api(page, "GET", f"{base}/api/sessions/{sid}")["update_index"]
    page.uncheck("#approve-mode")
    dialog = page.locator("dialog#ask")
    expect(dialog).to_contain_text("A proposal is waiting")
    dialog.locator("button:has-text('Apply it')").click()
    expect(page.locator("#proposed")).to_be_hidden()
    s = _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= k + 3)
    assert s["approve_mode"] is False and s["reason"] != "awaiting approval"
    assert not page.locator("#approve-mode").is_checked()
    expect(page.locator("#event-log")).to_contain_text("proposal approved")
    _api(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_clinical_adjustment_previewed_and_applied(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    sid = _session(page, base, _patient(page, base, "Carl Clinical"), max_updates=200)
    _api(page, "POST", f"{base}/api/sessions/{sid}/start")
    _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["update_index"] >= 1)
    _api(page, "POST", f"{base}/api/sessions/{sid}/pause")
    before = _api(page, "GET", f"{base}/api/sessions/{sid}")["params"]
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
    after = _wait_api(
        page, f"{base}/api/sessions/{sid}",
        lambda s: s["params"]["STF"]["theta_e_deg"] != before["STF"]["theta_e_deg"],
    )  # fmt: skip
    assert after["params"]["STF"]["theta_e_deg"] == pytest.approx(want)
    assert after["params"]["SWF"] == before["SWF"]
    expect(page.locator("#event-log")).to_contain_text("parameters set by hand")
    _api(page, "POST", f"{base}/api/sessions/{sid}/stop")


def test_two_tabs_stay_in_sync(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    ctx = browser()
    a = _login(ctx, base)
    sid = _approve_session(a, base, "Tess Tabs")
    b = ctx.new_page()
    b.goto(f"{base}/#/sessions/{sid}")
    for tab in (a, b):
        expect(tab.locator("#proposed")).to_be_visible(timeout=30_000)
    a.click("#btn-approve")
    expect(b.locator("#proposed")).to_be_hidden(timeout=10_000)  # no stale proposal in b
    for tab in (a, b):
        expect(tab.locator("#proposed")).to_be_visible(timeout=30_000)
    b.click("#btn-reject")
    expect(a.locator("#proposed")).to_be_hidden(timeout=10_000)
    expect(a.locator("#event-log")).to_contain_text("proposal rejected")
    expect(a.locator("#proposed")).to_be_visible(timeout=30_000)
    a.uncheck("#approve-mode")
    a.locator("dialog#ask button:has-text('Reject it')").click()
    expect(b.locator("#approve-mode")).not_to_be_checked(timeout=10_000)
    expect(b.locator("#proposed")).to_be_hidden()
    a.check("#approve-mode")
    expect(b.locator("#approve-mode")).to_be_checked(timeout=10_000)
    b.fill("#note-text", "seen in both tabs")
    b.click("#btn-note-add")
    expect(a.locator("#notes-list")).to_contain_text("seen in both tabs")
    # logging out in one tab stops the other's stream and shows it the login
    a.click("#logout")
    expect(b.locator("#login-message")).to_contain_text("logged out in another tab")
    cycles = b.evaluate("Number(document.getElementById('live-root')?.dataset.cycles || -1)")
    assert cycles == -1  # the live view (and its stream) is gone
    expect(b.locator("#toast")).to_be_hidden()
    _api(a, "POST", f"{base}/api/auth/login", {"username": CLINICIAN[0], "password": CLINICIAN[1]})
    _api(a, "POST", f"{base}/api/sessions/{sid}/stop")


def test_last_admin_guard_in_the_users_page(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base, ADMIN)
    page.goto(f"{base}/#/users")
    sel = page.locator(f"select[name='role-{ADMIN[0]}']")
    sel.select_option("clinician")
    expect(page.locator("#toast")).to_contain_text("last active admin")
    expect(page.locator(f"select[name='role-{ADMIN[0]}']")).to_have_value("admin")
    page.uncheck(f"input[name='active-{ADMIN[0]}']")
    expect(page.locator(f"input[name='active-{ADMIN[0]}']")).to_be_checked()
    assert _api(page, "GET", f"{base}/api/auth/me")["role"] == "admin"
    # the error toast does not survive into the next user's screen
    page.click("#logout")
    expect(page.locator("#toast")).to_be_hidden()
    page.fill("input[name=username]", CLINICIAN[0])
    page.fill("input[name=password]", CLINICIAN[1])
    page.click("form.login button[type=submit]")
    expect(page.locator("#whoami")).to_contain_text(CLINICIAN[0])
    expect(page.locator("#toast")).to_be_hidden()


def _live_session(page: Any, base: str) -> str:
    pid = _patient(page, base, "Lina Layout", side="left", body_mass_kg=64, height_m=1.66)
    sid = _session(page, base, pid, approve_mode=True, max_updates=200)
    _api(page, "POST", f"{base}/api/sessions/{sid}/start")
    _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["proposal"] is not None)
    return sid


def test_phone_and_tablet_layouts(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser("phone"), base)
    sid = _live_session(page, base)
    pid = _api(page, "GET", f"{base}/api/sessions/{sid}")["patient_id"]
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
    expect(page.locator("#state")).to_have_text("stopped", timeout=15_000)
    # a second press is not an error: the session is already stopped
    estop.click()
    toast = page.locator("#toast")
    expect(toast).to_contain_text("already stopped")
    assert "error" not in (toast.get_attribute("class") or "")


def test_plain_language_and_form_checks(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = _login(browser(), base)
    pid = _patient(page, base, "Pia Plain", side="left", cadence_steps_per_min=96)
    sid = _session(page, base, pid, max_updates=40)
    _run(page, base, sid, 25)
    page.goto(f"{base}/#/sessions/{sid}")
    expect(page.locator("#session-title")).to_contain_text("Pia Plain")
    expect(page.locator("#session-title")).to_contain_text("simulated walker 'default'")
    expect(page.locator("#session-title")).to_contain_text("left side")
    expect(page.locator("#card-STF")).to_contain_text("stance flexion")
    expect(page.locator("#event-log")).to_contain_text("the tuner improved its policy")
    assert "deactivated: deactivated" not in page.locator("#event-log").inner_text()
    page.goto(f"{base}/#/patients/{pid}")
    legend = page.locator("#option-legend")
    expect(legend).to_contain_text("PICE")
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
    s2 = _session(page, base, pid, max_updates=500)
    _api(page, "POST", f"{base}/api/sessions/{s2}/start")
    page.goto(f"{base}/#/sessions/{s2}")
    page.click("#btn-stop")
    expect(page.locator("dialog#ask")).to_contain_text("final")
    page.click("dialog#ask button:has-text('Keep running')")
    assert _api(page, "GET", f"{base}/api/sessions/{s2}")["state"] == "running"
    page.click("#btn-stop")
    page.click("dialog#ask button:has-text('Stop for good')")
    expect(page.locator("#state")).to_have_text("stopped", timeout=15_000)
    expect(page.locator("#btn-resume")).to_be_disabled()


def test_3d_view_hides_the_viser_developer_panels(tmp_path: Path, browser: Any) -> None:
    from playwright.sync_api import expect

    from server.background import free_port

    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    with serve_in_thread(app) as base:
        page = _login(browser(), base)
        paced = {"kind": "sim", "preset": "default", "pace": 2.0}
        sid = _session(page, base, _patient(page, base, "Willa Walker"), plant=paced)
        page.goto(f"{base}/#/sessions/{sid}")
        page.click("#btn-start")
        frame = page.frame_locator("#viewer iframe")
        expect(frame.locator("body")).to_contain_text("kneetune walker", timeout=30_000)
        expect(frame.locator("body")).to_contain_text(f"session {sid[:8]}")
        body = frame.locator("body").inner_text()
        for dev in ("Save Canvas", "Dev Settings", "Share"):
            assert dev not in body, dev
        viewer = app.state.ctx.viewer
        _wait_api(page, f"{base}/api/sessions/{sid}", lambda s: viewer.frames_shown > 30)
        page.locator("#viewer").scroll_into_view_if_needed()
        page.locator("#viewer").screenshot(path=str(ARTIFACTS / "viewer-desktop.png"))
        page.click("#btn-stop")
        page.click("dialog#ask button:has-text('Stop for good')")
        expect(page.locator("#state")).to_have_text("stopped", timeout=30_000)
    app.state.ctx.store.close()
