"""The harmonic state in normative-SD units (tuner.harmonic) on a synthetic Fourier plant.

The plant's knee curve is a known Fourier series (the target plus delta times a fixed
departure); the normative curve is the target series with a known SD. At delta = 0 every
state is exactly zero and so is the cost; the cost grows with |delta|, like the square of
the departure in SD units; the band rule flips exactly where the cost crosses the edge.
"""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.research.whole_cycle import (
    CYCLE_HARMONICS,
    band_rms,
    cycle_state,
    harmonic_series,
    in_band,
    profile_band_error,
    reconstruct,
)
from plant.types import SAMPLE_RATE_HZ, GaitCycle
from tuner.features import FeatureError
from tuner.harmonic import (
    BAND_EDGE_COST,
    band_cost,
    band_target,
    mean_profile,
    sd_state,
    window_states,
)
from tuner.normative import NormativeCurve, load_curve

TARGET_COEF = np.array([60.0, -8.0, -20.0, -9.0, 4.0, 2.0, 3.0, 0.5, -1.0, 0.2, 0.4, 0.1, -0.2])
DEPART_COEF = np.array([2.0, 1.0, -1.0, 0.5, 0.5, -0.3, 0.2, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0])
SD_DEG = 5.0
BOUNDS = (0.13, 0.59, 0.73)  # FSM phase switches as fractions of the cycle


def _curve() -> NormativeCurve:
    pct = np.arange(101, dtype=np.float64)
    mean = harmonic_series(TARGET_COEF, pct / 100.0)
    return NormativeCurve("synthetic", pct, mean, np.full(101, SD_DEG))


class FourierPlant:
    """Cycles whose knee angle is harmonic_series(TARGET + delta * DEPART) at 200 Hz; a
    0.5 s period puts the 100 samples on the normative curve's 1 % grid."""

    def __init__(self, delta: float, period_s: float = 0.5) -> None:
        self.delta, self.period_s = delta, period_s

    def walk(self, n: int) -> list[GaitCycle]:
        m = round(self.period_s * SAMPLE_RATE_HZ)
        z = np.arange(m) / m
        y = harmonic_series(TARGET_COEF + self.delta * DEPART_COEF, z)
        ph = np.searchsorted(BOUNDS, z, side="right").astype(np.int8)
        t = np.arange(m) / SAMPLE_RATE_HZ
        return [
            GaitCycle(i, t, y, np.gradient(y) * SAMPLE_RATE_HZ, np.zeros(m), ph, m / 200.0)
            for i in range(n)
        ]


def test_states_and_cost_are_exactly_zero_at_the_target() -> None:
    curve = _curve()
    c = FourierPlant(0.0).walk(1)[0]
    w = window_states(c.knee_angle_deg, c.phase, curve, c.t_s, c.duration_s)
    s = cycle_state(c.knee_angle_deg, curve, c.t_s, c.duration_s)
    assert w.shape == (4, 4) and s.shape == (2 * CYCLE_HARMONICS + 1,)
    np.testing.assert_allclose(w, 0.0, atol=1e-12)
    np.testing.assert_allclose(s, 0.0, atol=1e-12)
    assert band_cost(s) == pytest.approx(0.0, abs=1e-20) and in_band(s)


def test_cost_grows_as_the_curve_departs() -> None:
    curve = _curve()
    deltas = [0.0, 0.25, 0.5, 1.0, 2.0, 4.0]
    costs, window_costs = [], []
    for d in deltas:
        c = FourierPlant(d).walk(1)[0]
        costs.append(band_cost(cycle_state(c.knee_angle_deg, curve, c.t_s, c.duration_s)))
        w = window_states(c.knee_angle_deg, c.phase, curve, c.t_s, c.duration_s)
        window_costs.append([band_cost(x) for x in w])
    assert np.all(np.diff(costs) > 0)
    wc = np.array(window_costs)
    assert np.all(np.diff(wc, axis=0) > 0)  # every phase window's cost grows too
    # Parseval: the whole-cycle cost is the mean squared z-score of the departure (N = 6
    # holds the departure exactly), quadratic in delta.
    z = np.arange(4000) / 4000
    dep = harmonic_series(np.append(0.0, DEPART_COEF[1:]), z) + DEPART_COEF[0] / 2
    exact = np.mean((dep / SD_DEG) ** 2)
    for d, g in zip(deltas, costs, strict=True):
        assert g == pytest.approx(d * d * exact, rel=1e-2, abs=1e-12)
    # The band rule flips where the cost crosses the edge.
    d_edge = float(np.sqrt(BAND_EDGE_COST / exact))
    for d, expect in ((0.97 * d_edge, True), (1.03 * d_edge, False)):
        c = FourierPlant(d).walk(1)[0]
        assert in_band(cycle_state(c.knee_angle_deg, curve, c.t_s, c.duration_s)) is expect
        assert bool(band_rms(c.knee_angle_deg, curve, c.t_s, c.duration_s)[0] <= 1.0) is expect


def test_window_cost_is_the_measured_band_error() -> None:
    """With the tail norm, a window's cost is its whole mean squared z-score (nothing is
    truncated): it matches band_rms of the samples up to the resampling, while the
    1-harmonic part alone underestimates it."""
    curve = _curve()
    c = FourierPlant(3.0).walk(1)[0]
    w = window_states(c.knee_angle_deg, c.phase, curve, c.t_s, c.duration_s)
    short = window_states(c.knee_angle_deg, c.phase, curve, c.t_s, c.duration_s, tail=False)
    measured = band_rms(c.knee_angle_deg, curve, c.t_s, c.duration_s, c.phase) ** 2
    np.testing.assert_allclose([band_cost(x) for x in w], measured, rtol=0.03)
    np.testing.assert_allclose(w[:, :3], short, rtol=1e-12)
    assert np.all([band_cost(x) for x in short] <= np.array([band_cost(x) for x in w]))


def test_sd_state_inverts_and_matches_parseval() -> None:
    rng = np.random.default_rng(2)
    s = rng.normal(0.0, 1.0, 7)
    z = np.linspace(0.0, 1.0, 601)  # one period, both ends
    e = reconstruct(s, z)
    np.testing.assert_allclose(sd_state(e, 3), s, atol=1e-9)
    assert band_cost(s) == pytest.approx(float(np.mean(e[:-1] ** 2)), rel=1e-9)


def test_scaling_by_the_normative_sd() -> None:
    """Doubling the SD halves every coefficient: states are in SD units."""
    curve = _curve()
    wide = NormativeCurve("wide", curve.pct, curve.mean_deg, 2.0 * curve.sd_deg)
    c = FourierPlant(1.0).walk(1)[0]
    a = cycle_state(c.knee_angle_deg, curve, c.t_s, c.duration_s)
    b = cycle_state(c.knee_angle_deg, wide, c.t_s, c.duration_s)
    np.testing.assert_allclose(b, a / 2.0, rtol=1e-12)


def test_bad_input_is_named() -> None:
    curve = _curve()
    c = FourierPlant(0.0).walk(1)[0]
    with pytest.raises(FeatureError, match="phase 3"):
        window_states(c.knee_angle_deg, np.minimum(c.phase, 2), curve, c.t_s)
    with pytest.raises(FeatureError, match="NaN"):
        cycle_state(np.full(50, np.nan), curve)


def test_band_target_is_the_curve_the_state_measures_against() -> None:
    """A cycle drawn exactly as band_target's target has state zero; the band edges lie at
    RMS z-score 1 (the success edge)."""
    curve = load_curve("adult_natural")
    t = band_target(curve)
    y = np.asarray(t["target_deg"])
    np.testing.assert_allclose(cycle_state(y, curve), 0.0, atol=1e-12)
    hi = np.asarray(t["band_hi_deg"])
    assert band_rms(hi, curve)[0] == pytest.approx(1.0, rel=1e-12)


def test_final_profile_band_error_of_a_known_curve() -> None:
    """The cohort's final-profile metric: exact on curves whose distance from the mean is known."""
    curve = _curve()
    at = profile_band_error(curve.mean_deg, curve)
    assert at == {"rms_deg": 0.0, "rms_z": 0.0, "out_of_band_frac": 0.0}
    shifted = profile_band_error(curve.mean_deg + 3.0, curve)  # 3 deg = 0.6 SD everywhere
    assert shifted["rms_deg"] == pytest.approx(3.0) and shifted["rms_z"] == pytest.approx(0.6)
    assert shifted["out_of_band_frac"] == 0.0
    # 2 SD above the mean on 0..40 % (41 of the 101 points), on the mean elsewhere
    off = curve.mean_deg + np.where(curve.pct <= 40.0, 2.0 * SD_DEG, 0.0)
    e = profile_band_error(off, curve)
    assert e["out_of_band_frac"] == pytest.approx(41 / 101)
    assert e["rms_deg"] == pytest.approx(np.sqrt(41 / 101) * 2.0 * SD_DEG)
    assert e["rms_z"] == pytest.approx(np.sqrt(41 / 101) * 2.0)
    with pytest.raises(FeatureError, match="grid"):
        profile_band_error(curve.mean_deg[:50], curve)


def test_mean_profile_of_cycles_is_on_the_normative_grid() -> None:
    """Cycles of the target curve (200 Hz, no end sample) average to the curve itself, and
    a cycle +d and a cycle -d average to the mean."""
    curve = _curve()
    cycles = [(c.knee_angle_deg, c.t_s, c.duration_s) for c in FourierPlant(0.0).walk(3)]
    assert np.allclose(mean_profile(cycles), curve.mean_deg, atol=1e-9)
    y, t, dur = cycles[0]
    prof = mean_profile([(y + 4.0, t, dur), (y - 4.0, t, dur)])
    assert profile_band_error(prof, curve)["rms_deg"] == pytest.approx(0.0, abs=1e-9)
    one = mean_profile([(y + 4.0, t, dur)])
    assert profile_band_error(one, curve)["rms_deg"] == pytest.approx(4.0)
    with pytest.raises(FeatureError, match="no cycles"):
        mean_profile([])
