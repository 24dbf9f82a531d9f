"""Shared pieces of the browser tests of the clinic visit: the dashboard served by
uvicorn in a thread on a temporary SQLite file with the MuJoCo sim as plant (unpaced, so an
update takes a fraction of a second), fresh persistent Chromium contexts, and small API
helpers that wait on conditions with a deadline."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI

from tests.server.conftest import CLINICIAN, make_app
from tests.server.test_browser import ARGS, ARTIFACTS, CHROMIUM
from tests.serving import serve_in_thread

__all__ = ["ARTIFACTS"]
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


def login_page(ctx: Any, base: str, who: tuple[str, str] = CLINICIAN) -> Any:
    from playwright.sync_api import expect

    page = ctx.pages[0] if ctx.pages else ctx.new_page()
    page.goto(base)
    page.fill("input[name=username]", who[0])
    page.fill("input[name=password]", who[1])
    page.click("form.login button[type=submit]")
    expect(page.locator("#whoami")).to_contain_text(who[0])
    return page


def new_patient(page: Any, base: str, name: str, **fields: Any) -> str:
    r = page.request.post(f"{base}/api/patients", data={"name": name, **fields})
    assert r.ok, r.text()
    return str(r.json()["id"])


PACED = {"kind": "sim", "preset": "default", "pace": 4.0}
"""A sim plant at 4x real time (about 1 s an update): for a test that must act on a session
that is still running (an unpaced session may reach success within seconds)."""


def new_session(page: Any, base: str, pid: str, **spec: Any) -> str:
    body = {"patient_id": pid, "plant": {"kind": "sim", "preset": "default", "pace": None},
            "max_updates": 30, **spec}  # fmt: skip
    r = page.request.post(f"{base}/api/sessions", data=body)
    assert r.ok, r.text()
    return str(r.json()["id"])


def call(page: Any, method: str, url: str, data: Any = None) -> Any:
    r = page.request.fetch(url, method=method, data=data)
    assert r.ok, r.text()
    return r.json()


def wait_api(page: Any, url: str, pred: Callable[[Any], bool], timeout_ms: int = 60_000) -> Any:
    """Poll a JSON route until pred holds (a condition with a deadline, not a sleep)."""
    deadline = page.evaluate("Date.now()") + timeout_ms
    while True:
        got = call(page, "GET", url)
        if pred(got):
            return got
        assert page.evaluate("Date.now()") < deadline, f"condition never held: {got}"
        page.wait_for_timeout(100)


def wait_true(page: Any, pred: Callable[[], bool], what: str, timeout_ms: int = 30_000) -> None:
    """Poll a condition on the server's side until it holds (a deadline, not a sleep)."""
    deadline = page.evaluate("Date.now()") + timeout_ms
    while not pred():
        assert page.evaluate("Date.now()") < deadline, f"never held: {what}"
        page.wait_for_timeout(50)


def run_session(page: Any, base: str, sid: str, updates: int) -> None:
    """Start the session, let it walk `updates` updates, then stop it; a session that
    succeeded first has ended by itself (its stop answers 409 "already ended")."""
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    ended = ("succeeded", "stopped", "failed", "estopped")
    wait_api(
        page,
        f"{base}/api/sessions/{sid}",
        lambda s: s["update_index"] >= updates or s["state"] in ended,
    )
    r = page.request.fetch(f"{base}/api/sessions/{sid}/stop", method="POST")
    if not r.ok:
        assert r.status == 409 and "already ended" in r.text(), r.text()


def approve_session(page: Any, base: str, name: str, **spec: Any) -> str:
    sid = new_session(
        page, base, new_patient(page, base, name), approve_mode=True, max_updates=1000, **spec
    )
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    page.goto(f"{base}/#/sessions/{sid}")
    return sid


def live_session(page: Any, base: str) -> str:
    pid = new_patient(page, base, "Lina Layout", side="left", body_mass_kg=64, height_m=1.66)
    sid = new_session(page, base, pid, approve_mode=True, max_updates=200)
    call(page, "POST", f"{base}/api/sessions/{sid}/start")
    wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["proposal"] is not None)
    return sid


def log_out(page: Any) -> None:
    """Press Log out; when it asks because a session still runs, log out anyway."""
    page.click("#logout")
    page.locator("dialog#ask, form.login").first.wait_for()
    ask = page.locator("dialog#ask")
    if ask.count():
        ask.locator("button:has-text('Log out anyway')").click()
    page.locator("form.login").wait_for()
