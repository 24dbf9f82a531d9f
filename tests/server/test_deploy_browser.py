"""Deploying the result in Debian's Chromium against the real dashboard and the MuJoCo sim:
after a stop the phase cards show the set the knee keeps walking on (not the safe set), the
"What should the knee keep?" panel lists the tuned set, the best set seen and the starting set,
the review marks values that differ from the knee, and "Put on the knee" leaves the chosen set
on the knee (the API, the event log and the cards agree). The panel is part of the page, so
the EMERGENCY STOP stays clickable while it is open. The REST contract: a review that does not
match the choice is refused (422) and an e-stopped session cannot deploy (409)."""

from __future__ import annotations

from typing import Any

import pytest

from sim.params import START_PARAMS
from tests.server.clinic_browser import (
    ARTIFACTS,
    browser,
    call,
    login_page,
    new_patient,
    new_session,
    run_session,
    server,
    wait_api,
)

pytestmark = pytest.mark.browser
FIXTURES = (browser, server)  # used by the tests below as fixtures


def test_the_clinician_puts_the_starting_set_on_the_knee(server: Any, browser: Any) -> None:
    from playwright.sync_api import expect

    base, _ = server
    page = login_page(browser(), base)
    pid = new_patient(page, base, "Dora Deploy", side="right", body_mass_kg=70)
    sid = new_session(page, base, pid, max_updates=200, initial_params=START_PARAMS.to_mapping())
    run_session(page, base, sid, updates=3)
    s = wait_api(page, f"{base}/api/sessions/{sid}", lambda s: s["state"] == "stopped")
    tuned = s["knee_params"]
    assert tuned != START_PARAMS.to_mapping()  # the knee keeps the tuned set, not the safe one

    page.goto(f"{base}/#/sessions/{sid}")
    panel = page.locator("#deploy")
    expect(panel).to_be_visible(timeout=15_000)
    expect(page.locator("#card-STF .badge")).to_have_text("at knee")
    k_tuned = f"{tuned['STF']['k_nm_per_deg']:.3f}"
    expect(page.locator("#card-STF dd").first).to_have_text(f"{k_tuned} Nm/deg")
    expect(page.locator("#deploy-lasts")).to_contain_text("the simulated knee holds it")
    for choice in ("tuned", "best", "start"):
        expect(page.locator(f"#deploy-{choice}")).to_have_count(1)
    # the tuned set is what the knee holds: nothing marked; the start set differs somewhere
    expect(page.locator("#deploy-review td.changed")).to_have_count(0)
    page.check("#deploy-start")
    assert page.locator("#deploy-review td.changed").count() > 0
    k_start = f"{START_PARAMS['STF'].k_nm_per_deg:.3f}"
    expect(page.locator("#deploy-review tbody tr").first).to_contain_text(k_start)
    page.screenshot(path=str(ARTIFACTS / "deploy-review-desktop.png"), full_page=True)
    # nothing covers the emergency stop while the panel is open: a real click reaches it
    box = page.locator("#btn-estop").bounding_box()
    assert box is not None
    hit = page.evaluate(
        "([x, y]) => document.elementFromPoint(x, y).closest('#btn-estop') !== null",
        [box["x"] + box["width"] / 2, box["y"] + box["height"] / 2],
    )
    assert hit

    page.click("#btn-deploy")
    expect(page.locator("#deploy-status")).to_contain_text(
        "the knee keeps the starting set", timeout=20_000
    )
    expect(page.locator("#deploy-status")).to_contain_text("the simulated knee holds it")
    expect(page.locator("#event-log li.ev-deployed")).to_have_count(1, timeout=15_000)
    expect(page.locator("#card-STF dd").first).to_have_text(f"{k_start} Nm/deg")
    got = call(page, "GET", f"{base}/api/sessions/{sid}")
    assert got["knee_params"] == START_PARAMS.to_mapping()
    opts = call(page, "GET", f"{base}/api/sessions/{sid}/deploy")
    assert opts["deployed"]["choice"] == "start" and opts["deployed"]["lasts"] == "simulation"

    # on a phone the panel fits the screen: no value is cut off or scrolled sideways
    phone = login_page(browser("phone"), base)
    phone.goto(f"{base}/#/sessions/{sid}")
    expect(phone.locator("#deploy")).to_be_visible(timeout=15_000)
    expect(phone.locator("#deploy-status")).to_contain_text("the knee keeps the starting set")
    fits = phone.evaluate(
        "() => { const e = document.getElementById('deploy');"
        " return e.scrollWidth <= e.clientWidth && e.getBoundingClientRect().right"
        " <= window.innerWidth; }"
    )
    assert fits
    phone.screenshot(path=str(ARTIFACTS / "deploy-phone.png"), full_page=False)

    # a review that is not the chosen set deploys nothing (422); an e-stopped session: 409
    start = START_PARAMS.to_mapping()
    r = page.request.post(
        f"{base}/api/sessions/{sid}/deploy", data={"choice": "tuned", "params": start}
    )
    assert r.status == 422 and r.json()["field"] == "params"
    other = new_session(page, base, pid, max_updates=200)
    call(page, "POST", f"{base}/api/sessions/{other}/start")
    wait_api(page, f"{base}/api/sessions/{other}", lambda s: s["update_index"] >= 1)
    call(page, "POST", f"{base}/api/sessions/{other}/estop")
    r = page.request.post(
        f"{base}/api/sessions/{other}/deploy", data={"choice": "start", "params": start}
    )
    assert r.status == 409 and r.json()["field"] == "state"
    page.goto(f"{base}/#/sessions/{other}")
    expect(page.locator("#state")).to_have_text("estopped", timeout=15_000)
    expect(page.locator("#deploy")).to_be_hidden()
