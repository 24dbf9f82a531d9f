"""The sim's own peak finder: sub-sample peak times, phase-restricted extrema."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.peaks import phase_peaks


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
