"""Shipped normative data (tuner/data/*.csv): parsed exactly, cited, well-formed; the sim's
compact copy of the natural-speed curve equals it."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from benchmarks.research.whole_cycle import target_harmonics
from tuner.normative import (
    CITATION,
    CURVE_NAMES,
    UnknownCurveError,
    load_curve,
    target_time_features,
)

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "research" / "normative"
DATA = ROOT / "tuner" / "data"


@pytest.mark.parametrize("name", CURVE_NAMES)
def test_loaded_equals_csv(name: str) -> None:
    with (DATA / f"bovi2011_{name}.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    c = load_curve(name)
    np.testing.assert_array_equal(c.pct, [float(r["pct"]) for r in rows])
    np.testing.assert_array_equal(c.mean_deg, [float(r["mean_deg"]) for r in rows])
    np.testing.assert_array_equal(c.sd_deg, [float(r["sd_deg"]) for r in rows])


def test_sim_copy_equals_the_shipped_curve() -> None:
    from sim import normative as simnorm

    c = load_curve("adult_natural")
    np.testing.assert_array_equal(simnorm.PCT, c.pct)
    np.testing.assert_array_equal(simnorm.MEAN_DEG, c.mean_deg)
    np.testing.assert_array_equal(simnorm.SD_DEG, c.sd_deg)


def test_sim_target_peaks_are_the_shipped_curves_extremum_samples() -> None:
    """sim.normative's per-phase targets are the mean curve's extremum at whole percent of
    the cycle (the sample nearest target_time_features' sub-sample extremum), in deg to 0.01."""
    from sim import normative as simnorm

    c = load_curve("adult_natural")
    at = np.rint(target_time_features(c).peak_time_frac * 100).astype(int)
    np.testing.assert_array_equal(simnorm.TARGET_PEAK_FRAC, at / 100)
    np.testing.assert_array_equal(simnorm.TARGET_PEAK_DEG, np.round(c.mean_deg[at], 2))


def test_names_citation_and_errors() -> None:
    assert len(CURVE_NAMES) == 8 and "adult_natural" in CURVE_NAMES
    assert "doi:10.1016/j.gaitpost.2010.08.009" in CITATION
    assert "Bovi" in (DOCS / "PROVENANCE.md").read_text()
    with pytest.raises(UnknownCurveError, match="adult_natural"):
        load_curve("ramp_up")


def test_target_harmonics_fit_error_matches_provenance() -> None:
    # PROVENANCE.md: RMS error of the N = 6 fit of the natural-speed mean is 0.32 deg.
    from benchmarks.research.whole_cycle import harmonic_series

    c = load_curve()
    coef = target_harmonics(c, 6)
    rms = float(np.sqrt(np.mean((harmonic_series(coef, c.pct[:-1] / 100) - c.mean_deg[:-1]) ** 2)))
    assert rms == pytest.approx(0.32, abs=0.06)
