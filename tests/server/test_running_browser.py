"""Sessions that run on, in Debian's Chromium: the patient list shows the sessions running now,
a tab whose stream has closed says it is not live, and `serve --help` names the 3D view's port."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from tests.server.clinic_browser import (
    PACED,
    browser,
    call,
    login_page,
    new_patient,
    new_session,
    server,
    wait_api,
)
from tests.server.conftest import make_app
from tests.serving import serve_in_thread

FIXTURES = (browser, server)  # used by the tests below as fixtures
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.browser
def test_the_patient_list_shows_the_running_sessions(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Rosa Running")
    sid = new_session(page, base, pid, plant=PACED, max_updates=500)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "running")
    page.goto(f"{base}/#/patients")
    row = page.locator(f"#running-sessions li[data-session-id='{sid}']")
    expect(row).to_contain_text("Rosa Running", timeout=15_000)  # re-read every 5 s
    expect(row.locator("a")).to_have_attribute("href", f"#/sessions/{sid}")
    call(page, "POST", f"{base}/api/sessions/{sid}/stop")
    expect(row).to_have_count(0, timeout=15_000)
    expect(page.locator("#running-sessions")).to_be_visible()


@pytest.mark.browser
def test_a_tab_whose_stream_closed_says_it_is_not_live(tmp_path: Path, browser: Any) -> None:
    from playwright.sync_api import expect

    app = make_app(tmp_path)
    try:
        with serve_in_thread(app) as base:
            page = login_page(browser(), base)
            sid = new_session(page, base, new_patient(page, base, "Tom Tab"))
            page.goto(f"{base}/#/sessions/{sid}")
            root = page.locator("#live-root")
            expect(root).to_have_attribute("data-stream", "open", timeout=15_000)
            expect(page.locator("#stale")).to_be_hidden()
        # the server is gone: the tab keeps its page and says it is out of date
        expect(root).to_have_attribute("data-stream", "closed", timeout=15_000)
        expect(page.locator("#stale")).to_be_visible()
        expect(page.locator("#stale")).to_contain_text("Not live")
        expect(page.locator("#btn-estop")).to_be_visible()
    finally:
        app.state.ctx.manager.shutdown()
        app.state.ctx.store.close()


def test_serve_help_names_the_viewer_port() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "server", "serve", "--help"],
        capture_output=True, text=True, check=True, cwd=ROOT,
    ).stdout  # fmt: skip
    assert "--viewer-port" in out and "KNEETUNE_VIEWER_PORT" in out and "8081" in out
