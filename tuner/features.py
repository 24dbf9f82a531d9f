"""Gait-cycle features: per-phase extrema (PICE seed, section II-B) and Fourier coefficients.

Time-domain features (Li et al. 2022, Fig. 2): in each FSM phase the knee angle extremum
(STF max, STE min, SWF max, SWE min), its angle in deg and its time as a fraction of the
cycle (0 = heel strike, 1 = next heel strike of the same foot). The extremum is refined below
the sample spacing by fitting a parabola through the extreme sample and its two neighbours.

Harmonic features (Cetindag et al. 2024, section II-B): the Fourier coefficients
[a0, a1, b1, ..., aN, bN] of the cycle resampled on [0, 1), with
theta(z) = a0/2 + sum_n a_n cos(2 pi n z) + b_n sin(2 pi n z).

Bad input never yields a silent number: it raises FeatureError naming the problem.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

PHASES: tuple[str, str, str, str] = ("STF", "STE", "SWF", "SWE")
EXTREMUM_KIND: tuple[str, str, str, str] = ("max", "min", "max", "min")
MIN_SAMPLES = 8

FloatArray = NDArray[np.float64]


class FeatureError(ValueError):
    """Input a feature cannot be computed from; the message names the problem and the fix."""


@dataclass(frozen=True)
class TimeFeatures:
    """Per-phase extrema in STF, STE, SWF, SWE order.

    Attributes:
        peak_angle_deg: (4,) knee angle at the extremum in deg.
        peak_time_frac: (4,) time of the extremum as a fraction of the cycle (0..1).
    """

    peak_angle_deg: FloatArray
    peak_time_frac: FloatArray

    def errors(self, target: TimeFeatures) -> tuple[FloatArray, FloatArray]:
        """Peak errors in deg and timing errors as cycle fractions (self - target), (4,) each."""
        return (
            self.peak_angle_deg - target.peak_angle_deg,
            self.peak_time_frac - target.peak_time_frac,
        )


def _as_signal(knee_angle_deg: ArrayLike, name: str = "knee_angle_deg") -> FloatArray:
    y = np.asarray(knee_angle_deg, dtype=np.float64)
    if y.ndim != 1:
        raise FeatureError(f"{name} must be 1-D (one gait cycle), got shape {y.shape}")
    if y.shape[0] < MIN_SAMPLES:
        raise FeatureError(
            f"{name} has {y.shape[0]} samples; a gait cycle needs at least {MIN_SAMPLES}"
        )
    bad = ~np.isfinite(y)
    if bad.any():
        raise FeatureError(
            f"{name} holds {int(bad.sum())} NaN or inf samples (first at index "
            f"{int(np.argmax(bad))}); drop the cycle or repair the recording"
        )
    return y


def _cycle_fraction(n: int, t_s: ArrayLike | None, duration_s: float | None) -> FloatArray:
    """Sample times as fractions of the cycle; uniform sampling over [0, 1] when t_s is None."""
    if t_s is None:
        return np.linspace(0.0, 1.0, n)
    t = np.asarray(t_s, dtype=np.float64)
    if t.shape != (n,):
        raise FeatureError(f"t_s has shape {t.shape}; it must match the {n} angle samples")
    if not np.all(np.isfinite(t)):
        raise FeatureError("t_s holds NaN or inf timestamps; give finite times in s")
    if np.any(np.diff(t) <= 0.0):
        i = int(np.argmax(np.diff(t) <= 0.0))
        raise FeatureError(
            f"t_s is not strictly increasing (at index {i + 1}); sort the samples by time"
        )
    span = t[-1] - t[0] if duration_s is None else float(duration_s)
    if not np.isfinite(span) or span <= 0.0 or span < t[-1] - t[0] - 1e-12:
        raise FeatureError(f"duration_s={duration_s} must be positive and cover t_s")
    return (t - t[0]) / span


def _refine(y: FloatArray, z: FloatArray, i: int, lo: int, hi: int) -> tuple[float, float]:
    """Parabola through samples i-1, i, i+1 (inside [lo, hi)); returns (angle, time)."""
    if i - 1 < lo or i + 1 >= hi:
        return float(y[i]), float(z[i])
    z0, z1, z2 = z[i - 1], z[i], z[i + 1]
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    d01 = (y1 - y0) / (z1 - z0)
    d12 = (y2 - y1) / (z2 - z1)
    a = (d12 - d01) / (z2 - z0)
    if a == 0.0:
        return float(y1), float(z1)
    b = d01 - a * (z0 + z1)
    zs = -b / (2.0 * a)
    zs = min(max(zs, z0), z2)
    c = y1 - a * z1 * z1 - b * z1
    return float(a * zs * zs + b * zs + c), float(zs)


def extremum(y: FloatArray, z: FloatArray, lo: int, hi: int, kind: str) -> tuple[float, float]:
    """Sub-sample extremum of y on the index range [lo, hi); kind "max" or "min"."""
    seg = y[lo:hi]
    i = lo + int(np.argmax(seg) if kind == "max" else np.argmin(seg))
    return _refine(y, z, i, lo, hi)


def extract_time_features(
    knee_angle_deg: ArrayLike,
    phase: ArrayLike,
    t_s: ArrayLike | None = None,
    duration_s: float | None = None,
) -> TimeFeatures:
    """Per-phase extrema of one gait cycle.

    Args:
        knee_angle_deg: knee flexion samples in deg over one cycle.
        phase: FSM phase label per sample, 0..3 (STF, STE, SWF, SWE).
        t_s: optional timestamps in s; uniform sampling over the cycle when absent.
        duration_s: optional cycle duration in s (default: t_s[-1] - t_s[0]).

    Returns:
        The extremum of each phase: its angle (deg) and its time as a cycle fraction.

    Raises:
        FeatureError: NaN/inf samples, too few samples, bad or missing phase labels, unsorted
            timestamps, mismatched lengths.
    """
    y = _as_signal(knee_angle_deg)
    ph = np.asarray(phase)
    if ph.shape != y.shape:
        raise FeatureError(f"phase has shape {ph.shape}; it must match knee_angle_deg {y.shape}")
    if not np.issubdtype(ph.dtype, np.integer):
        if not np.all(np.isfinite(ph.astype(np.float64))) or np.any(ph != np.round(ph)):
            raise FeatureError("phase labels must be integers 0..3 (STF, STE, SWF, SWE)")
        ph = ph.astype(np.int64)
    if ph.min() < 0 or ph.max() > 3:
        raise FeatureError(f"phase labels must lie in 0..3, got {int(ph.min())}..{int(ph.max())}")
    z = _cycle_fraction(y.shape[0], t_s, duration_s)
    angles = np.empty(4)
    times = np.empty(4)
    for k, name in enumerate(PHASES):
        idx = np.flatnonzero(ph == k)
        if idx.size == 0:
            raise FeatureError(f"phase {name} is missing from the cycle; drop incomplete cycles")
        # The longest contiguous run of this label: a stray label elsewhere is not the phase.
        breaks = np.flatnonzero(np.diff(idx) > 1)
        starts = np.concatenate(([0], breaks + 1))
        ends = np.concatenate((breaks + 1, [idx.size]))
        j = int(np.argmax(ends - starts))
        lo, hi = int(idx[starts[j]]), int(idx[ends[j] - 1]) + 1
        angles[k], times[k] = extremum(y, z, lo, hi, EXTREMUM_KIND[k])
    return TimeFeatures(angles, times)


def average_time_features(items: Sequence[TimeFeatures]) -> TimeFeatures:
    """Mean of the features of k cycles (the PICE seed averages k = 4 per update)."""
    if len(items) == 0:
        raise FeatureError("average_time_features needs at least one TimeFeatures")
    return TimeFeatures(
        np.mean([f.peak_angle_deg for f in items], axis=0),
        np.mean([f.peak_time_frac for f in items], axis=0),
    )


def resample_cycle(
    knee_angle_deg: ArrayLike, n: int = 101, t_s: ArrayLike | None = None
) -> FloatArray:
    """The cycle linearly interpolated at n points on 0..100 % of the cycle (ends included)."""
    if n < 2:
        raise FeatureError(f"n={n}: resample to at least 2 points")
    y = _as_signal(knee_angle_deg)
    z = _cycle_fraction(y.shape[0], t_s, None)
    return np.interp(np.linspace(0.0, 1.0, n), z, y)


def harmonic_coefficients(
    knee_angle_deg: ArrayLike,
    n_harmonics: int = 6,
    t_s: ArrayLike | None = None,
    duration_s: float | None = None,
) -> FloatArray:
    """Fourier coefficients [a0, a1, b1, ..., aN, bN] of the cycle, (2N+1,) in deg.

    The cycle is resampled at M = max(200, 4N+4) uniform points on [0, 1) (the final sample,
    the next heel strike, is the period's start again); the coefficients are the discrete
    projections a_n = 2/M sum theta cos(2 pi n z), b_n = 2/M sum theta sin(2 pi n z), i.e.
    the least-squares trigonometric fit of degree N on that grid. With duration_s (the
    cycle's duration in s, longer than t_s[-1] - t_s[0] when the last sample precedes the
    next heel strike) the gap to the next cycle is bridged periodically, through the first
    sample.
    """
    if n_harmonics < 0:
        raise FeatureError(f"n_harmonics={n_harmonics} must be >= 0")
    y = _as_signal(knee_angle_deg)
    z = _cycle_fraction(y.shape[0], t_s, duration_s)
    if z[-1] < 1.0:
        z = np.append(z, 1.0)
        y = np.append(y, y[0])
    m = max(200, 4 * n_harmonics + 4)
    grid = np.arange(m) / m
    theta = np.interp(grid, z, y)
    out = np.empty(2 * n_harmonics + 1)
    out[0] = 2.0 * theta.mean()
    for k in range(1, n_harmonics + 1):
        w = 2.0 * np.pi * k * grid
        out[2 * k - 1] = 2.0 * np.mean(theta * np.cos(w))
        out[2 * k] = 2.0 * np.mean(theta * np.sin(w))
    return out
