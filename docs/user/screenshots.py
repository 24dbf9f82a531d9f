"""Regenerate the clinician's guide's screenshots (docs/user/clinician-guide.md) from the real UI.

Run as ``python docs/user/screenshots.py`` (or ``make screenshots``). It starts the real dashboard
(``python -m server serve`` on 127.0.0.1 and a free port) on a temporary data directory with an
admin and a clinician account, runs simulated-patient sessions through the HTTP API, drives
Debian's /usr/bin/chromium with playwright (with the browser tests' launch arguments,
tests/server/test_browser.py) and writes PNGs to docs/user/img/. Desktop shots use a
1366x768 viewport, phone shots 390x844. Every wait is on a condition with a deadline.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
IMG = ROOT / "docs" / "user" / "img"
DESKTOP = {"width": 1366, "height": 768}
PHONE = {"width": 390, "height": 844}
ADMIN = ("admin", "guide-admin-password-7")
CLINICIAN = ("clinician", "guide-clinician-password-7")
FAST_SIM = {"kind": "sim", "preset": "default", "pace": None}
"""The simulated patient as fast as the CPU allows (an approve-mode session waits anyway)."""
PACED_SIM = {"kind": "sim", "preset": "default", "pace": 4.0}
"""Four times real time: a session that must still be running when it is photographed."""
DEADLINE_S = 120.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def until(pred: Callable[[], Any], what: str, timeout_s: float = DEADLINE_S) -> Any:
    """Poll pred until it returns something truthy, within a deadline."""
    end = time.monotonic() + timeout_s
    while True:
        got = pred()
        if got:
            return got
        if time.monotonic() > end:
            raise TimeoutError(f"never held: {what}")
        time.sleep(0.1)


def start_server(data: Path) -> tuple[subprocess.Popen[bytes], str]:
    env = {
        **os.environ,
        "KNEETUNE_DATA_DIR": str(data),
        "PYTHONPATH": str(ROOT),
        "GUIDE_ADMIN_PASSWORD": ADMIN[1],
    }
    py = sys.executable
    subprocess.run(
        [
            py,
            "-m",
            "server",
            "create-admin",
            "--username",
            ADMIN[0],
            "--password-env",
            "GUIDE_ADMIN_PASSWORD",
        ],
        env=env,
        check=True,
        cwd=ROOT,
    )
    port = free_port()
    log = open(data / "server.log", "wb")
    proc = subprocess.Popen(
        [py, "-m", "server", "serve", "--host", "127.0.0.1", "--port", str(port), "--no-viewer"],
        env=env,
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    log.close()  # the server process holds its own copy of the file
    base = f"http://127.0.0.1:{port}"

    def up() -> bool:
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited; see {data / 'server.log'}")
        try:
            with urllib.request.urlopen(f"{base}/api/health", timeout=2):
                return True
        except OSError:
            return False  # not listening yet, or health 503 while storage settles

    until(up, "the dashboard answers /api/health")
    return proc, base


class Api:
    """JSON calls through a logged-in page's request context (its cookie)."""

    def __init__(self, page: Any, base: str) -> None:
        self.page, self.base = page, base

    def __call__(self, method: str, path: str, data: Any = None) -> Any:
        r = self.page.request.fetch(f"{self.base}{path}", method=method, data=data)
        if not r.ok:
            raise RuntimeError(f"{method} {path}: {r.status} {r.text()}")
        return r.json()

    def session(self, sid: str) -> Any:
        return self("GET", f"/api/sessions/{sid}")

    def new_session(self, pid: str, **spec: Any) -> str:
        body = {"patient_id": pid, "plant": FAST_SIM, "max_updates": 60, **spec}
        return str(self("POST", "/api/sessions", body)["id"])


def login(page: Any, base: str, who: tuple[str, str]) -> None:
    page.goto(base)
    page.fill("input[name=username]", who[0])
    page.fill("input[name=password]", who[1])
    page.click("form.login button[type=submit]")
    page.locator("#whoami").filter(has_text=who[0]).wait_for()


def shot(target: Any, name: str) -> None:
    path = IMG / f"{name}.png"
    target.screenshot(path=str(path))
    print(f"{path.relative_to(ROOT)}  {path.stat().st_size // 1024} KB")


def take(pw: Any, base: str, profile: str) -> None:
    from tests.server.test_browser import ARGS, CHROMIUM  # launched as the browser tests do

    ctx = pw.chromium.launch_persistent_context(
        profile, executable_path=CHROMIUM, args=ARGS, headless=True, viewport=DESKTOP
    )
    page = ctx.pages[0] if ctx.pages else ctx.new_page()
    login(page, base, ADMIN)
    Api(page, base)(
        "POST",
        "/api/users",
        {
            "username": CLINICIAN[0],
            "password": CLINICIAN[1],
            "role": "clinician",
            "display_name": "Dr. Example",
        },
    )
    page.click("#logout")
    page.locator("form.login").wait_for()
    login(page, base, CLINICIAN)
    api = Api(page, base)

    patient = {
        "name": "Alex Example",
        "side": "right",
        "body_mass_kg": 78,
        "height_m": 1.78,
        "cadence_steps_per_min": 100,
        "clinical": {
            "age_years": 54,
            "sex": "not_stated",
            "amputation_level": "transfemoral",
            "etiology": "trauma",
            "k_level": "K3",
            "time_since_amputation_years": 6,
            "suspension": "suction",
        },
    }
    pid = str(api("POST", "/api/patients", patient)["id"])

    # An earlier visit: a short session, moved to an appointment three weeks ago.
    first = api.new_session(pid, max_updates=12)
    api("POST", f"/api/sessions/{first}/start")
    until(lambda: api.session(first)["state"] in ("succeeded", "failed"), "the first visit ends")
    earlier = time.strftime("%Y-%m-%d", time.localtime(time.time() - 21 * 86400))
    visit = api("POST", f"/api/patients/{pid}/visits", {"visit_date": earlier, "reason": "fitting"})
    api("PUT", f"/api/sessions/{first}/visit", {"visit_id": visit["id"]})

    # Today's visit, approve mode: a proposal waits for the clinician.
    sid = api.new_session(pid, approve_mode=True, max_updates=200)
    api("POST", f"/api/sessions/{sid}/start")
    for _ in range(4):
        until(lambda: api.session(sid)["proposal"], "a proposal waits")
        api("POST", f"/api/sessions/{sid}/approve", {})
    until(lambda: api.session(sid)["proposal"], "a proposal waits")

    page.goto(f"{base}/#/patients")
    page.locator("#running-sessions li").first.wait_for()
    shot(page, "patients")

    page.goto(f"{base}/#/sessions/{sid}")
    page.locator("#proposal-table").wait_for()
    page.locator("#knee-plot canvas").first.wait_for()
    shot(page, "live-approve")
    shot(page.locator("#proposed"), "proposal")
    shot(page.locator(".area-knee"), "knee-plot")
    page.locator("#target > summary").click()
    page.locator("#target-rows tr").first.wait_for()
    shot(page.locator("#target"), "target")

    # The end: stop, and the choice of what the knee keeps.
    api("PUT", f"/api/sessions/{sid}/approve-mode", {"on": False, "pending": "reject"})
    api("POST", f"/api/sessions/{sid}/stop")
    page.locator("#deploy").filter(has_text="What should the knee keep?").wait_for()
    page.locator("#deploy").scroll_into_view_if_needed()
    shot(page.locator("#deploy"), "deploy")

    # Approve mode off, then the EMERGENCY STOP and its latch.
    free = api.new_session(pid, plant=PACED_SIM, max_updates=200)
    api("POST", f"/api/sessions/{free}/start")
    page.goto(f"{base}/#/sessions/{free}")
    until(lambda: api.session(free)["update_index"] >= 2, "two updates walked")
    page.locator("#watch-box:not([hidden])").wait_for()
    shot(page.locator("#watch-box"), "watch")
    page.locator("#btn-estop").click()
    page.locator("#btn-estop").filter(has_text="LATCHED").wait_for()
    page.locator("#btn-release:not([hidden])").click()
    page.locator("#release-confirm:not([hidden])").wait_for()
    page.evaluate("window.scrollTo(0, 0)")
    shot(page, "estop-latched")

    # Visits over time on the patient page; the report's print view.
    page.goto(f"{base}/#/patients/{pid}")
    page.locator("#visits-gvs canvas, #visits-gvs svg, #visits-gvs img").first.wait_for()
    shot(page.locator("#visits"), "visits")
    shot(page.locator("#new-session"), "new-session")
    page.goto(f"{base}/api/sessions/{sid}/report.html")
    page.wait_for_load_state("load")
    shot(page, "report")
    shot(page.locator("img").first, "report-knee")

    phone = pw.chromium.launch_persistent_context(
        profile + "-phone",
        executable_path=CHROMIUM,
        args=ARGS,
        headless=True,
        viewport=PHONE,
        is_mobile=True,
        has_touch=True,
    )
    small = phone.pages[0] if phone.pages else phone.new_page()
    login(small, base, CLINICIAN)
    small.goto(f"{base}/#/sessions/{free}")
    small.locator("#btn-estop").filter(has_text="LATCHED").wait_for()
    shot(small, "phone-latched")
    phone.close()
    ctx.close()


def main() -> int:
    sys.path.insert(0, str(ROOT))  # this file runs as a script: the project's own modules
    from tests.server.test_browser import CHROMIUM

    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} missing: run `make chromium`", file=sys.stderr)
        return 2
    from playwright.sync_api import sync_playwright

    IMG.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="kneetune-screenshots-"))
    proc, base = start_server(tmp / "data")
    try:
        with sync_playwright() as pw:
            take(pw, base, str(tmp / "chromium"))
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
