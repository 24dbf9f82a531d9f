"""The whole-cycle harmonic state (Cetindag et al. 2024) and the measured band RMS.

The paper's formulation: one state for the whole gait cycle, the first N = 6 harmonics of
the z-score against the normative curve (tuner.harmonic's normative-SD units), 13 numbers,
learnt offline (benchmarks/bench_harmonic.py, docs/harmonic.md). The product tunes on one
state per FSM phase window instead (tuner.harmonic.window_states). band_rms measures a
cycle's RMS z-score without truncation, for the research reports and the tests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from tuner.features import _as_signal, _cycle_fraction
from tuner.harmonic import (
    _SQRT2,
    BAND_EDGE_COST,
    FloatArray,
    _phase_windows,
    band_cost,
    sd_state,
    z_score,
)
from tuner.normative import NormativeCurve

CYCLE_HARMONICS = 6
"""Harmonics of the whole-cycle state (Cetindag et al. 2024, Table I)."""


def in_band(s: ArrayLike, edge: float = BAND_EDGE_COST) -> bool:
    """True when the state's RMS z-score is within the +/- 1 SD band (edge included)."""
    return band_cost(s) <= edge


def reconstruct(s: ArrayLike, z: ArrayLike) -> FloatArray:
    """The z-score curve e_N(z) of a state (inverse of sd_state on its span, z in 0..1)."""
    v = np.array(s, dtype=np.float64)
    v[0] *= _SQRT2
    zz = np.asarray(z, dtype=np.float64)
    out = np.full(zz.shape, v[0] / 2.0)
    for k in range(1, (v.shape[0] - 1) // 2 + 1):
        w = 2.0 * np.pi * k * zz
        out = out + v[2 * k - 1] * np.cos(w) + v[2 * k] * np.sin(w)
    return out


def cycle_state(
    knee_angle_deg: ArrayLike,
    curve: NormativeCurve,
    t_s: ArrayLike | None = None,
    duration_s: float | None = None,
    n_harmonics: int = CYCLE_HARMONICS,
) -> FloatArray:
    """Whole-cycle state (2N+1,): harmonics of the z-score over one period (N = 6)."""
    y = _as_signal(knee_angle_deg)
    z = _cycle_fraction(y.shape[0], t_s, duration_s)
    e = z_score(y, z, curve)
    if z[-1] < 1.0:  # close the period through the first sample (next heel strike)
        z, e = np.append(z, 1.0), np.append(e, e[0])
    return sd_state(e, n_harmonics, z)


def band_rms(
    knee_angle_deg: ArrayLike,
    curve: NormativeCurve,
    t_s: ArrayLike | None = None,
    duration_s: float | None = None,
    phase: ArrayLike | None = None,
) -> FloatArray:
    """Measured RMS z-score (not truncated): of the whole cycle, shape (1,), or per FSM
    phase window, shape (4,), when phase labels are given."""
    y = _as_signal(knee_angle_deg)
    z = _cycle_fraction(y.shape[0], t_s, duration_s)
    e = z_score(y, z, curve)
    if phase is None:
        return np.array([float(np.sqrt(np.mean(e**2)))])
    wins = _phase_windows(np.asarray(phase).astype(np.int64))
    return np.array([float(np.sqrt(np.mean(e[lo:hi] ** 2))) for lo, hi in wins])
