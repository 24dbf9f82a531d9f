"""The EMERGENCY STOP nothing can cover, in Debian's Chromium: with each dialog of the live
view open ("Stop this session?", approve mode off with a proposal waiting, and log out while
a session runs) a real mouse click on the button latches the knee, on the desktop and on the
phone; on the phone a fixed bar shows the state, the update and the latch next to it, and the
button itself reads LATCHED."""

from __future__ import annotations

import re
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
    login_page,
    server,
    wait_api,
)

FIXTURES = (browser, server)  # used by the tests below as fixtures
STATIC_JS = Path(__file__).resolve().parents[2] / "static" / "js"


def _press_estop_through(page: Any, base: str, sid: str, size: str) -> None:
    """The dialog is open: the e-stop's centre is the topmost element there, a real click on
    it latches the knee, the dialog closes and the button reads LATCHED."""
    from playwright.sync_api import expect

    expect(page.locator("dialog#ask")).to_be_visible()
    expect(page.locator("#ask-backdrop")).to_be_visible()
    box = page.locator("#btn-estop").bounding_box()
    assert box is not None
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    w, hgt = SIZES[size]
    assert 0 <= x <= w and 0 <= y <= hgt, (size, box)
    on_top = page.evaluate(
        "([x, y]) => !!document.elementFromPoint(x, y).closest('#btn-estop')", [x, y]
    )
    assert on_top, "something covers the EMERGENCY STOP while the dialog is open"
    page.mouse.click(x, y)  # a click at the button's place, whatever element is there
    s = wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "estopped")
    assert s["safety"]["latched"] is True
    expect(page.locator("dialog#ask")).to_have_count(0)  # the question is moot now
    estop = page.locator("#btn-estop")
    expect(estop).to_contain_text("LATCHED")
    expect(estop).to_have_class(re.compile(r"\blatched\b"))
    expect(page.locator("#safety-indicator")).to_have_text("LATCHED")


@pytest.mark.browser
@pytest.mark.parametrize("size", ["desktop", "phone"])
def test_the_estop_is_clickable_with_each_dialog_open(server: Any, browser: Any, size: str) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(size), base)
    # "Stop this session?"
    sid = approve_session(page, base, f"Stella Stop {size}", plant=PACED)
    expect(page.locator("#state")).to_have_text("running", timeout=30_000)
    page.evaluate("window.scrollTo(0, 100000)")  # scrolled: the bar stays in view
    page.click("#btn-stop")
    expect(page.locator("dialog#ask")).to_contain_text("Stop this session?")
    # nothing else on the page takes a click while the question is open
    assert page.locator("#btn-pause").evaluate("b => b.closest('[inert]') !== null")
    page.screenshot(path=str(ARTIFACTS / f"estop-over-stop-dialog-{size}.png"))
    _press_estop_through(page, base, sid, size)
    assert call(page, "GET", f"{base}/api/sessions/{sid}")["state"] == "estopped"
    if size == "phone":  # the fixed bar: state, update and latch next to the button
        bar = page.locator("#estop-bar")
        expect(bar.locator("#bar-state")).to_have_text("estopped")
        expect(bar.locator("#bar-update")).to_contain_text("update")
        for el in ("#bar-state", "#safety-indicator", "#btn-estop"):
            b = bar.locator(el).bounding_box()
            assert b is not None and b["y"] + b["height"] <= SIZES["phone"][1], (el, b)
        page.screenshot(path=str(ARTIFACTS / "estop-latched-phone.png"))

    # approve mode off with a proposal waiting
    sid = approve_session(page, base, f"Otto Off {size}", plant=PACED)
    expect(page.locator("#proposed")).to_be_visible(timeout=30_000)
    page.uncheck("#approve-mode")
    expect(page.locator("dialog#ask")).to_contain_text("A proposal is waiting")
    _press_estop_through(page, base, sid, size)
    expect(page.locator("#approve-mode")).to_be_checked()  # the choice was not made

    # log out while a session runs
    sid = approve_session(page, base, f"Lou Logout {size}", plant=PACED)
    expect(page.locator("#state")).to_have_text("running", timeout=30_000)
    page.click("#logout")
    expect(page.locator("dialog#ask")).to_contain_text("still running")
    _press_estop_through(page, base, sid, size)
    expect(page.locator("#whoami")).not_to_be_empty()  # still logged in


def test_no_dialog_is_modal() -> None:
    """showModal() puts a dialog in the top layer above the e-stop and makes the e-stop inert:
    every question goes through dom.js ask(), which never covers it."""
    offenders = [p.name for p in STATIC_JS.glob("*.js") if "showModal(" in p.read_text()]
    assert offenders == []
