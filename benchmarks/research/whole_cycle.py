"""The whole-cycle harmonic state (Cetindag et al. 2024) and the measured band RMS.

The paper's formulation: one state for the whole gait cycle, the first N = 6 harmonics of
the z-score against the normative curve (tuner.harmonic's normative-SD units), 13 numbers,
learnt offline (benchmarks/bench_harmonic.py, docs/research/harmonic.md). The product tunes on one
state per FSM phase window instead (tuner.harmonic.window_states). band_rms measures a
cycle's RMS z-score without truncation, for the research reports and the tests. The
paper's own state in deg (harmonic_state: the cycle's Fourier coefficients less the normative
mean's, with harmonic_weights its eq. 9 cost) is the baseline of benchmarks/bench_tuner.py.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from tuner.costs import CostWeights
from tuner.features import FeatureError, _as_signal, _cycle_fraction, harmonic_coefficients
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


def target_harmonics(curve: NormativeCurve, n_harmonics: int = 6) -> FloatArray:
    """Fourier coefficients [a0, a1, b1, ..., aN, bN] of the curve's mean, in deg."""
    return harmonic_coefficients(curve.mean_deg, n_harmonics)


def harmonic_state(
    knee_angle_deg: ArrayLike,
    target_coefficients: ArrayLike,
    t_s: ArrayLike | None = None,
) -> FloatArray:
    """Harmonic state s = coefficients of the cycle - target coefficients, (2N+1,) in deg.

    N follows the target's length (target_harmonics(curve, N)). By Parseval,
    mean over the cycle of (theta_N - target_N)^2 = s0^2 / 4 + 1/2 sum_{i>0} s_i^2, which is
    the 1/2 ||s||^2 of Cetindag et al. eq. 9 up to the mean term.
    """
    target = np.asarray(target_coefficients, dtype=np.float64)
    if target.ndim != 1 or target.shape[0] % 2 != 1 or not np.all(np.isfinite(target)):
        raise FeatureError("target_coefficients must be finite [a0, a1, b1, ..., aN, bN]")
    return harmonic_coefficients(knee_angle_deg, (target.shape[0] - 1) // 2, t_s) - target


def harmonic_series(coefficients: ArrayLike, z: ArrayLike) -> FloatArray:
    """Evaluate theta(z) = a0/2 + sum a_n cos(2 pi n z) + b_n sin(2 pi n z) in deg."""
    c = np.asarray(coefficients, dtype=np.float64)
    zz = np.asarray(z, dtype=np.float64)
    out = np.full(zz.shape, c[0] / 2.0)
    for k in range(1, (c.shape[0] - 1) // 2 + 1):
        w = 2.0 * np.pi * k * zz
        out = out + c[2 * k - 1] * np.cos(w) + c[2 * k] * np.sin(w)
    return out


def harmonic_weights(n_harmonics: int = 6, n_action: int = 3, ra: float = 0.01) -> CostWeights:
    """Weights of the harmonic stage cost g = 1/2 ||s||^2 + u'Ra u (Cetindag et al. eq. 9).

    s is the harmonic state in deg (harmonic_state); scale it before use
    if another normalisation is wanted.
    """
    return CostWeights(rs=0.5 * np.eye(2 * n_harmonics + 1), ra=ra * np.eye(n_action))


def profile_band_error(profile_deg: ArrayLike, curve: NormativeCurve) -> dict[str, float]:
    """Normative-band error of a knee profile sampled on the curve's grid (curve.pct), over
    the whole cycle: rms_deg (RMS error in deg against the normative mean), rms_z (RMS z-score,
    1 = the edge of the +/- 1 SD band in the RMS sense) and out_of_band_frac (fraction of the
    grid's points, 0..1, where the profile is outside mean +/- 1 SD)."""
    y = np.asarray(profile_deg, dtype=np.float64)
    if y.shape != curve.mean_deg.shape:
        raise FeatureError(f"profile has shape {y.shape}; the curve's grid is {curve.pct.shape}")
    d = y - curve.mean_deg
    return {
        "rms_deg": float(np.sqrt(np.mean(d**2))),
        "rms_z": float(np.sqrt(np.mean((d / curve.sd_deg) ** 2))),
        "out_of_band_frac": float(np.mean(np.abs(d) > curve.sd_deg)),
    }
