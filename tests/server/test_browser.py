"""Browser test: Debian's Chromium through Playwright against the real dashboard (uvicorn in a
thread, temporary SQLite file, the MuJoCo sim as plant): log in, create a patient, start a sim
session, watch the knee and cost plots update, pause, emergency stop, export. A screenshot of
the live view is saved to test-artifacts/live-session.png."""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI

from server.background import serve_in_thread
from tests.server.conftest import CLINICIAN, make_app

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
            page.goto(base_url)
            page.fill("input[name=username]", CLINICIAN[0])
            page.fill("input[name=password]", CLINICIAN[1])
            page.click("form.login button[type=submit]")
            expect(page.locator("#whoami")).to_contain_text(CLINICIAN[0])

            page.fill("#new-patient input[name=name]", "Ann Example")
            page.select_option("#new-patient select[name=preset]", "default")
            page.click("#new-patient button[type=submit]")
            page.click("#view a:has-text('Ann Example')")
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
            paused_at = _updates(page)
            page.wait_for_timeout(1500)
            assert _updates(page) == paused_at  # nothing walks while paused

            page.click("#btn-estop")
            expect(page.locator("#state")).to_have_text("stopped", timeout=15_000)
            expect(page.locator("#event-log")).to_contain_text("estop")

            with page.expect_download() as dl:
                page.click("#export-json")
            path = dl.value.path()
            doc = json.loads(Path(path).read_text())
            assert "estop" in json.dumps(doc)
            page.screenshot(path=str(ARTIFACTS / "after-estop.png"))
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert not errors, errors


def test_the_3d_view_works_in_its_iframe_under_the_csp(tmp_path: Path) -> None:
    """Issue 14: the security headers (CSP, frame-ancestors) and the viewer's token must not
    break the viser iframe: its page loads, its WebSocket connects, no CSP violation."""
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    from playwright.sync_api import expect, sync_playwright

    from server.background import free_port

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
            page.goto(url)
            page.fill("input[name=username]", CLINICIAN[0])
            page.fill("input[name=password]", CLINICIAN[1])
            page.click("form.login button[type=submit]")
            expect(page.locator("#whoami")).to_contain_text(CLINICIAN[0])
            page.fill("#new-patient input[name=name]", "Viewer Test")
            page.click("#new-patient button[type=submit]")
            page.click("#view a:has-text('Viewer Test')")
            page.locator("#new-session button[type=submit]").click()
            page.wait_for_selector("#viewer iframe", timeout=30_000)
            src = page.locator("#viewer iframe").get_attribute("src") or ""
            assert "/t/" in src  # the per-session token handed to the iframe
            viewer = app.state.ctx.viewer
            page.frame_locator("#viewer iframe").locator("canvas").first.wait_for(timeout=60_000)
            deadline = time.monotonic() + 60
            while not viewer.server.get_clients() and time.monotonic() < deadline:
                time.sleep(0.1)  # viser's client connects its WebSocket from inside the frame
            assert viewer.server.get_clients(), "viser's WebSocket never connected"
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
        app.state.ctx.store.close()
    violations = [m for m in console if "Content Security Policy" in m or "Refused" in m]
    assert not violations, violations
