"""Browser test: the knee plot of a session on the harmonic state draws exactly the harmonic
state's target (tuner.harmonic.band_target: the curve whose state is 0, its +/- 1 SD band)
and no peak boxes for the harmonic phases; a time-state phase keeps its box. The dashboard
takes both from the session's state_kinds (tuner.statekind.StateKind.describe)."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from benchmarks.research.whole_cycle import cycle_state
from tests.server.test_browser import (  # noqa: F401  (base_url: the fixture)
    ARGS,
    CHROMIUM,
    base_url,
    open_new_patient,
)
from tuner.harmonic import band_target
from tuner.normative import load_curve

pytestmark = pytest.mark.browser


def test_the_knee_plot_draws_the_harmonic_target(base_url: str) -> None:  # noqa: F811
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} missing: run `make chromium` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="kneetune-chromium-")
    errors: list[str] = []
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=ARGS, headless=True
            )
            page = ctx.new_page()
            page.on("pageerror", lambda e: errors.append(str(e)))
            open_new_patient(page, base_url, "Harmonic Example")
            form = page.locator("#new-session")
            form.locator("#session-engineering summary").click()  # the state kind
            for ph in ("STF", "STE", "SWF"):  # SWE stays on the time state
                form.locator(f"select[name='{ph}.features']").select_option("harmonic")
            form.locator("button[type=submit]").click()
            page.wait_for_function(
                "() => document.getElementById('knee-plot') && "
                "document.getElementById('knee-plot').drawnTarget",
                timeout=30_000,
            )
            drawn = page.evaluate("document.getElementById('knee-plot').drawnTarget")
            # each card labels its counter as its phase's state kind says (state_kinds)
            labels = {ph: page.locator(f"#card-{ph} dl").inner_text() for ph in ("STF", "SWE")}
            kinds = page.locator("#engineering-table tbody").text_content() or ""
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert not errors, errors
    curve = load_curve("adult_natural")
    want = band_target(curve)
    assert drawn["pct"] == want["pct"]
    np.testing.assert_array_equal(drawn["mean"], want["target_deg"])
    np.testing.assert_array_equal(drawn["lo"], want["band_lo_deg"])
    np.testing.assert_array_equal(drawn["hi"], want["band_hi_deg"])
    np.testing.assert_allclose(cycle_state(np.asarray(drawn["mean"]), curve), 0.0, atol=1e-12)
    assert drawn["boxes"] == ["SWE"]
    assert "in band" in labels["STF"] and "in target" not in labels["STF"], labels
    assert "in target" in labels["SWE"] and "in band" not in labels["SWE"], labels
    assert kinds.count("harmonic") == 3 and kinds.count("time") == 1, kinds
