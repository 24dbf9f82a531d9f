"""The harmonic (Fourier) state in normative-SD units: state, cost, band rule, target.

Design (docs/research/harmonic.md): the knee curve's deviation from the normative mean is divided by
the normative SD sample by sample, e(z) = (theta(z) - mean(z)) / sd(z) (z = fraction of the
cycle), and the Fourier coefficients of e are the state. Every coefficient is then a multiple
of the normative SD, and by Parseval the harmonic stage cost

    g(s, 0) = 1/2 ||s||^2 = mean over the window of e_N(z)^2

(with the mean coefficient stored as s0 = a0 / sqrt(2), so the identity is exact rather
than the paper's eq. 9 approximation) is the mean squared z-score of the N-harmonic
reconstruction of the deviation. RMS |e| <= 1 is "inside the normative +/- 1 SD band in
the RMS sense", so the success rule (band_cost <= BAND_EDGE_COST = 1) and the early-stop
threshold (the same 1.0, the cost at the band's edge, as 0.043 is the cost at the edge of
the time-domain target set) live in the cost's own space.

Two windows:
- window_states: one state per FSM phase, on the samples the FSM labelled with that phase
  (the windows the FSM actually produces, about 0/13/59/73 % of the cycle on the sim),
  WINDOW_HARMONICS = 1 harmonic each plus the norm of the higher ones (tail=True): 4 numbers
  per phase, 28 unknowns in the quadratic Q with 3 actions, so an online batch of 28
  determines an evaluation;
- the whole cycle, N = 6 (Cetindag et al. 2024, Table I), 13 numbers: the paper's offline
  experiment, where 8000 samples cover the 136 unknowns; research, not product
  (benchmarks/research/whole_cycle.py, benchmarks/bench_harmonic.py).

The target a clinician sees for both is the normative mean with its +/- 1 SD band
(band_target); a cycle equal to the mean has state exactly zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.features import (
    FeatureError,
    _as_signal,
    _cycle_fraction,
    harmonic_coefficients,
)
from tuner.normative import NormativeCurve

FloatArray = NDArray[np.float64]
WINDOW_HARMONICS = 1
"""Harmonics per FSM phase window (state dimension 2 * 1 + 1 = 3, 4 with the tail norm)."""
BAND_EDGE_COST = 1.0
"""band_cost at the edge of the +/- 1 SD band (RMS z-score 1): the success and
early-stop threshold of the harmonic state."""
NOMINAL_WINDOW_FRAC: tuple[float, float, float, float] = (0.13, 0.46, 0.14, 0.27)
"""Fraction of the cycle in each FSM phase window (STF, STE, SWF, SWE) on the sim (module
doc: windows from about 0/13/59/73 %); where no cycle was measured yet (the session model's
prior from a stored response, app.session.learners.model_prior)."""
_SQRT2 = float(np.sqrt(2.0))


def state_dim(n_harmonics: int, tail: bool = False) -> int:
    """Length of a state with n_harmonics harmonics: 2N + 1 (+ 1 with the tail norm)."""
    return 2 * n_harmonics + 1 + int(tail)


def z_score(knee_angle_deg: ArrayLike, z_frac: ArrayLike, curve: NormativeCurve) -> FloatArray:
    """e = (theta - mean) / sd at cycle fractions z_frac (0..1), dimensionless (SD units)."""
    y = _as_signal(knee_angle_deg)
    z = np.asarray(z_frac, dtype=np.float64)
    if z.shape != y.shape:
        raise FeatureError(f"z_frac has shape {z.shape}; it must match the angles {y.shape}")
    pct = curve.pct / 100.0
    sd = np.interp(z, pct, curve.sd_deg)
    if np.any(sd <= 0.0):
        raise FeatureError(f"normative curve {curve.name!r} has a non-positive SD")
    return (y - np.interp(z, pct, curve.mean_deg)) / sd


def sd_state(
    e: ArrayLike, n_harmonics: int, z_frac: ArrayLike | None = None, tail: bool = False
) -> FloatArray:
    """State of a z-score signal: [a0 / sqrt 2, a1, b1, ..., aN, bN] over its span, and with
    tail=True one more number, the norm of all harmonics above N.

    z_frac gives the sample positions (any increasing values; the span is mapped onto
    [0, 1]); uniform when None. The span is treated as one period, so 1/2 ||s||^2 is the
    mean square of the N-harmonic reconstruction on the span; with the tail
    t = sqrt(2 (mean e^2 - 1/2 ||s_N||^2)) (Parseval: the energy of the harmonics above N)
    it is the mean square of e itself, truncating nothing.
    """
    c = harmonic_coefficients(e, n_harmonics, t_s=z_frac)
    c[0] /= _SQRT2
    if not tail:
        return c
    y = np.asarray(e, dtype=np.float64)
    z = _cycle_fraction(y.shape[0], z_frac, None)
    m = max(200, 4 * n_harmonics + 4)  # the grid of harmonic_coefficients
    energy = float(np.mean(np.interp(np.arange(m) / m, z, y) ** 2))
    return np.append(c, np.sqrt(max(0.0, 2.0 * energy - float(c @ c))))


def band_cost(s: ArrayLike) -> float:
    """1/2 ||s||^2: mean squared z-score of the reconstruction (BAND_EDGE_COST = band edge)."""
    v = np.asarray(s, dtype=np.float64)
    return 0.5 * float(v @ v)


def _phase_windows(phase: NDArray[np.integer]) -> list[tuple[int, int]]:
    """Index range [lo, hi) of the longest contiguous run of each label 0..3."""
    out = []
    for k in range(4):
        idx = np.flatnonzero(phase == k)
        if idx.size < 2:
            raise FeatureError(f"phase {k} has fewer than 2 samples in the cycle")
        breaks = np.flatnonzero(np.diff(idx) > 1)
        starts = np.concatenate(([0], breaks + 1))
        ends = np.concatenate((breaks + 1, [idx.size]))
        j = int(np.argmax(ends - starts))
        out.append((int(idx[starts[j]]), int(idx[ends[j] - 1]) + 1))
    return out


def window_states(
    knee_angle_deg: ArrayLike,
    phase: ArrayLike,
    curve: NormativeCurve,
    t_s: ArrayLike | None = None,
    duration_s: float | None = None,
    n_harmonics: int = WINDOW_HARMONICS,
    tail: bool = True,
) -> FloatArray:
    """Per-phase states (4, 2N+2) on the FSM's own phase windows ((4, 2N+1) without tail).

    Each window is the longest run of samples labelled with the phase; its z-scores against
    the normative curve at the same cycle fractions give the phase's state (sd_state, with
    the tail norm by default, so that its band cost is the window's whole mean squared
    z-score).
    """
    y = _as_signal(knee_angle_deg)
    ph = np.asarray(phase)
    if ph.shape != y.shape:
        raise FeatureError(f"phase has shape {ph.shape}; it must match knee_angle_deg {y.shape}")
    z = _cycle_fraction(y.shape[0], t_s, duration_s)
    e = z_score(y, z, curve)
    out = np.empty((4, state_dim(n_harmonics, tail)))
    for k, (lo, hi) in enumerate(_phase_windows(ph.astype(np.int64))):
        out[k] = sd_state(e[lo:hi], n_harmonics, z[lo:hi], tail)
    return out


def window_fractions(
    phase: ArrayLike, t_s: ArrayLike | None = None, duration_s: float | None = None
) -> FloatArray:
    """Fraction of the cycle (4,) spanned by each FSM phase window of window_states."""
    ph = np.asarray(phase)
    z = _cycle_fraction(ph.shape[0], t_s, duration_s)
    z = np.append(z, 1.0)  # the window of the last sample ends at the next heel strike
    return np.array([z[hi] - z[lo] for lo, hi in _phase_windows(ph.astype(np.int64))])


def band_target(curve: NormativeCurve) -> dict[str, list[float]]:
    """What the clinician is shown as the harmonic target: the normative mean (state 0) and
    the +/- 1 SD band (RMS edge of the success rule), per % of the cycle, in deg."""
    return {
        "pct": curve.pct.tolist(),
        "target_deg": curve.mean_deg.tolist(),
        "band_lo_deg": (curve.mean_deg - curve.sd_deg).tolist(),
        "band_hi_deg": (curve.mean_deg + curve.sd_deg).tolist(),
    }


def mean_profile(cycles: list[tuple[ArrayLike, ArrayLike, float]], n: int = 101) -> FloatArray:
    """Mean knee profile of cycles [(knee_angle_deg, t_s, duration_s), ...], in deg, at n
    points on 0..100 % of the cycle (ends included: the normative curves' grid when n = 101).

    Each cycle is placed on its own fraction z = (t - t0) / duration_s and interpolated
    periodically, so 100 % (the next heel strike) is the cycle's start again."""
    if not cycles:
        raise FeatureError("no cycles to average")
    grid = np.linspace(0.0, 1.0, n)
    out = []
    for y, t, dur in cycles:
        a = _as_signal(y)
        out.append(np.interp(grid, _cycle_fraction(a.shape[0], t, dur), a, period=1.0))
    return np.mean(out, axis=0)
