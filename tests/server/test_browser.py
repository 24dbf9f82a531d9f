"""Browser test: Debian's Chromium through Playwright against the real dashboard (uvicorn in a
thread, temporary SQLite file, the MuJoCo sim as plant): log in, create a patient, start a sim
session, watch the knee and cost plots update, pause, emergency stop, export. A screenshot of
the live view is saved to test-artifacts/live-session.png."""

from __future__ import annotations

import json
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from tests.server.conftest import CLINICIAN, make_app
from tests.serving import serve_in_thread
from tests.waiting import wait_for

pytestmark = pytest.mark.browser

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture
def base_url(tmp_path: Path) -> Iterator[str]:
    app: FastAPI = make_app(tmp_path)
    with serve_in_thread(app) as url:
        yield url
    app.state.ctx.store.close()


def _updates(page: object) -> int:
    return int(page.evaluate("Number(document.getElementById('live-root').dataset.updates || 0)"))  # type: ignore[attr-defined]


def _cycles(page: object) -> int:
    return int(page.evaluate("Number(document.getElementById('live-root').dataset.cycles || 0)"))  # type: ignore[attr-defined]


def open_new_patient(page: Any, base_url: str, name: str, preset: str | None = None) -> None:
    """Log in as the clinician, create a patient and open its page (the new-session form)."""
    from playwright.sync_api import expect

    page.goto(base_url)
    page.fill("input[name=username]", CLINICIAN[0])
    page.fill("input[name=password]", CLINICIAN[1])
    page.click("form.login button[type=submit]")
    expect(page.locator("#whoami")).to_contain_text(CLINICIAN[0])
    page.fill("#new-patient input[name=name]", name)
    if preset is not None:
        page.select_option("#new-patient select[name=preset]", preset)
    page.click("#new-patient button[type=submit]")
    page.click(f"#view a:has-text('{name}')")


def test_clinician_runs_a_sim_session_in_the_browser(base_url: str) -> None:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    from playwright.sync_api import expect, sync_playwright

    ARTIFACTS.mkdir(exist_ok=True)
    profile = tempfile.mkdtemp(prefix="kneetune-chromium-")
    errors: list[str] = []
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                args=ARGS,
                headless=True,
                viewport={"width": 1440, "height": 900},
                accept_downloads=True,
            )
            page = ctx.new_page()
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on(  # the security headers must not block any part of the page
                "console",
                lambda m: errors.append(m.text) if "Content Security Policy" in m.text else None,
            )
            open_new_patient(page, base_url, "Ann Example", preset="default")
            form = page.locator("#new-session")
            expect(form.locator(".bounds").first).to_contain_text("[")  # bounds shown
            form.locator("select[name=pace]").select_option("4")
            form.locator("button[type=submit]").click()

            page.wait_for_selector("#btn-start:not([disabled])")
            page.click("#btn-start")
            expect(page.locator("#state")).to_have_text("running", timeout=30_000)
            count = "() => Number(document.getElementById('live-root').dataset.{} || 0) >= {}"
            page.wait_for_function(count.format("cycles", 4), timeout=60_000)
            page.wait_for_function(count.format("updates", 3), timeout=90_000)
            expect(page.locator("#cycle-info")).to_contain_text("cycle")
            expect(page.locator("#card-SWF .badge")).not_to_have_text("waiting")
            assert page.locator("#knee-plot canvas").count() == 1
            assert page.locator("#cost-plot canvas").count() == 1
            page.screenshot(path=str(ARTIFACTS / "live-session.png"))

            page.click("#btn-pause")
            expect(page.locator("#state")).to_have_text("paused", timeout=30_000)
            paused_at, cycles_at = _updates(page), _cycles(page)
            # nothing walks while paused, yet the paused engine serves an override at once:
            # it is logged with no cycle or update streamed since the pause
            page.click("#override summary")
            theta = page.locator("input[name='ov.STF.theta_e_deg']")
            theta.fill(str(round(float(theta.input_value()) + 0.1, 4)))  # a small change
            page.click("#btn-override")
            page.click("#btn-override-confirm")  # the review: current -> new, then apply
            expect(page.locator("#event-log li.ev-override")).to_have_count(1, timeout=15_000)
            assert (_updates(page), _cycles(page)) == (paused_at, cycles_at)

            page.click("#btn-estop")
            expect(page.locator("#state")).to_have_text("estopped", timeout=15_000)
            expect(page.locator("#event-log")).to_contain_text("EMERGENCY STOP by")
            expect(page.locator("#safety-indicator")).to_have_text("LATCHED")
            expect(page.locator("#banners")).to_contain_text("latched")
            expect(page.locator("#card-STF .badge")).to_have_text("at knee (safe set)")
            page.click("#btn-release")  # shows what the knee will be set to first
            expect(page.locator("#release-params")).to_contain_text("STF")
            page.click("#btn-release-confirm")
            expect(page.locator("#btn-release")).to_be_hidden(timeout=15_000)
            expect(page.locator("#event-log")).to_contain_text("emergency stop released")

            with page.expect_download() as dl:
                page.click("#export-json")
            path = dl.value.path()
            doc = json.loads(Path(path).read_text())
            assert "estop" in json.dumps(doc)
            at = {e["kind"]: e["update_index"] for e in doc["events"]}
            assert at["paused"] == at["override"] == at["estop"] == paused_at
            page.screenshot(path=str(ARTIFACTS / "after-estop.png"))
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert not errors, errors


def test_an_override_typed_while_updates_stream_is_applied_exactly(base_url: str) -> None:
    """Live updates never overwrite a field being edited; an empty field is refused on that
    field (nothing is sent); what is applied equals what was typed; a large change needs an
    explicit confirmation."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    import httpx
    from playwright.sync_api import expect, sync_playwright

    profile = tempfile.mkdtemp(prefix="kneetune-chromium-")
    errors: list[str] = []
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=ARGS, headless=True,
                viewport={"width": 1440, "height": 900},
            )  # fmt: skip
            page = ctx.new_page()
            page.on("pageerror", lambda e: errors.append(str(e)))
            open_new_patient(page, base_url, "Otto Override")
            form = page.locator("#new-session")
            form.locator("select[name=pace]").select_option("4")
            form.locator("input[name='SWE.theta_e_deg']").fill("")  # empty: refused, never 0
            form.locator("button[type=submit]").click()
            expect(form.locator("p.error")).to_contain_text("SWE")
            assert form.locator("input[name='SWE.theta_e_deg'].invalid").count() == 1
            assert "#/sessions/" not in page.url
            form.locator("input[name='SWE.theta_e_deg']").fill("10")
            form.locator("button[type=submit]").click()
            page.wait_for_selector("#btn-start:not([disabled])")
            sid = page.url.rsplit("/", 1)[-1]
            page.click("#btn-start")
            count = "() => Number(document.getElementById('live-root').dataset.updates || 0) >= {}"
            page.wait_for_function(count.format(2), timeout=90_000)
            page.click("#override summary")
            k = page.locator("input[name='ov.STF.k_nm_per_deg']")
            k.fill("8")
            theta = page.locator("input[name='ov.SWE.theta_e_deg']")
            theta.fill("")
            seen = _updates(page)
            page.wait_for_function(count.format(seen + 2), timeout=90_000)  # updates streamed
            assert k.input_value() == "8" and theta.input_value() == ""  # not overwritten
            page.click("#btn-override")
            expect(page.locator("#override-error")).to_contain_text("SWE")
            assert page.locator("input[name='ov.SWE.theta_e_deg'].invalid").count() == 1
            assert page.locator("#override-confirm").is_hidden()
            theta.fill("10.25")
            page.click("#btn-override")
            expect(page.locator("#override-confirm")).to_contain_text("→")
            confirm = page.locator("#btn-override-confirm")
            expect(confirm).to_be_disabled()  # STF K 5 -> 8 is 30 % of its range
            page.check("#override-large-ok")
            confirm.click()
            expect(page.locator("#toast")).to_contain_text("Override applied")
            cookies = {c["name"]: c["value"] for c in ctx.cookies()}
            with httpx.Client(base_url=base_url, cookies=cookies) as api:
                audit = [a for a in api.get(f"/api/sessions/{sid}/audit").json()
                         if a["action"] == "session.override"]  # fmt: skip
                assert len(audit) == 1  # the refused attempt sent nothing
                sent = audit[0]["details"]["params"]
                assert sent["STF"]["k_nm_per_deg"] == 8.0
                assert sent["SWE"]["theta_e_deg"] == 10.25
                applied = wait_for(
                    lambda: next((e for e in api.get(f"/api/sessions/{sid}/events").json()
                                  if e["kind"] == "override"), None),
                    30, interval_s=0.1, what="the override event",
                )  # fmt: skip
                assert applied["details"]["params"] == sent
                api.post(f"/api/sessions/{sid}/stop")
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert not errors, errors


def test_the_3d_view_works_in_its_iframe_under_the_csp(tmp_path: Path) -> None:
    """The security headers (CSP, frame-ancestors) and the viewer's token must not
    break the viser iframe: its page loads, its WebSocket connects, no CSP violation."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    from tests.serving import free_port

    app = make_app(tmp_path, viewer_enabled=True, viewer_port=free_port())
    profile = tempfile.mkdtemp(prefix="kneetune-chromium-")
    console: list[str] = []
    try:
        with serve_in_thread(app) as url, sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=ARGS, headless=True,
                viewport={"width": 1440, "height": 900},
            )  # fmt: skip
            page = ctx.new_page()
            page.on("console", lambda m: console.append(m.text))
            open_new_patient(page, url, "Viewer Test")
            page.locator("#new-session button[type=submit]").click()
            page.wait_for_selector("#viewer iframe", timeout=30_000)
            src = page.locator("#viewer iframe").get_attribute("src") or ""
            assert "/t/" in src  # the per-session token handed to the iframe
            viewer = app.state.ctx.viewer
            page.frame_locator("#viewer iframe").locator("canvas").first.wait_for(timeout=60_000)
            # viser's client connects its WebSocket from inside the frame
            wait_for(viewer.server.get_clients, 60, interval_s=0.1, what="viser's WebSocket")
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
        app.state.ctx.store.close()
    violations = [m for m in console if "Content Security Policy" in m or "Refused" in m]
    assert not violations, violations
