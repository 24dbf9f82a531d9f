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
            open_new_patient(page, base_url, "Ann Example", preset="default")
            form = page.locator("#new-session")
            expect(form.locator(".bounds").first).to_contain_text("[")  # bounds shown
            form.locator("select[name=pace]").select_option("4")
            form.locator("button[type=submit]").click()

            page.wait_for_selector("#btn-start:not([disabled])")
            page.click("#btn-start")
            expect(page.locator("#state")).to_have_text("running", timeout=30_000)
            count = "Number(document.getElementById('live-root').dataset.{} || 0) >= {}"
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
