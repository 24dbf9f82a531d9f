"""The sim's own peak finder: sub-sample peak times, phase-restricted extrema."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.params import NEAR_TARGET_PARAMS, START_PARAMS
from sim.peaks import cycle_peaks, phase_peaks
from sim.plant import SimPlant
from tuner.features import extract_time_features


@settings(max_examples=40, deadline=None)
@given(st.floats(0.2, 0.8), st.floats(5.0, 60.0))
def test_peak_time_is_interpolated_between_samples(t_peak: float, height: float) -> None:
    t = np.arange(0.0, 1.0, 0.005)
    ang = height - 200.0 * (t - t_peak) ** 2
    phase = np.full(t.shape, 2, dtype=np.int8)
    a, frac = phase_peaks(ang, phase, t)
    assert abs(a[2] - height) < 1e-6
    assert abs(frac[2] - t_peak / 1.0) < 1e-6  # exact for a parabola, not quantised to 5 ms
    assert np.isnan(a[0]) and np.isnan(frac[3])


def test_minima_and_maxima_per_phase() -> None:
    t = np.arange(0.0, 1.0, 0.005)
    ang = 30 + 25 * np.sin(2 * np.pi * t)
    phase = np.where(t < 0.5, 0, 1).astype(np.int8)
    a, frac = phase_peaks(ang, phase, t)
    assert abs(a[0] - 55) < 1e-3 and abs(frac[0] - 0.25) < 1e-3  # maximum in STF
    assert abs(a[1] - 5) < 1e-3 and abs(frac[1] - 0.75) < 1e-3  # minimum in STE


@pytest.mark.parametrize("patient", ["default", "light_short", "heavy_tall"])
def test_the_sims_peak_finder_agrees_with_the_tuners_on_walked_cycles(patient: str) -> None:
    """sim.peaks is a second peak finder (sim/ does not import tuner/): on the sim's own
    cycles it finds the extremum tuner.features finds, to within the sub-sample refinement
    (the sim's parabola may reach a neighbour in the next phase, the tuner's stays inside)."""
    plant = SimPlant(patient, seed=2)
    compared = 0
    for params in (START_PARAMS, NEAR_TARGET_PARAMS):
        plant.apply(params)
        for c in plant.walk(4):
            if not c.ok:
                continue
            angle_deg, time_frac = cycle_peaks(c)
            f = extract_time_features(c.knee_angle_deg, c.phase, c.t_s, c.duration_s)
            sample_frac = 1.0 / c.n_samples
            np.testing.assert_allclose(angle_deg, f.peak_angle_deg, rtol=0, atol=0.1)
            np.testing.assert_allclose(time_frac, f.peak_time_frac, rtol=0, atol=sample_frac)
            compared += 1
    assert compared >= 6, f"only {compared} unflagged cycles to compare"
