"""Per-phase peak features of a gait cycle, with sub-sample (parabolic) peak timing.

A small, self-contained peak finder for the sim's own CLI, tests and sensitivity study (the
tuner has its own feature extraction, tuner.features; sim/ does not import tuner/, and
tests/sim/test_peaks.py holds the two to the same extrema on walked cycles). STF and SWF peaks are
maxima, STE and SWE minima, each searched among the samples labelled with that phase;
the peak time is refined by a parabola through the extreme sample and its neighbours
(neighbours may belong to the adjacent phase), so it is not quantised to 5 ms samples.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from plant.types import GaitCycle

_SIGN = np.array([1.0, -1.0, 1.0, -1.0])


def phase_peaks(
    angle_deg: NDArray[np.float64], phase: NDArray[np.int8], t_s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Peak angle (deg) and peak time (fraction of the cycle) per phase; NaN if absent.

    The cycle runs from t_s[0] to one sample after t_s[-1].
    """
    a = np.asarray(angle_deg, dtype=np.float64)
    t = np.asarray(t_s, dtype=np.float64)
    n = a.shape[0]
    dt = (t[-1] - t[0]) / (n - 1) if n > 1 else 0.005
    dur = t[-1] - t[0] + dt
    ang = np.full(4, np.nan)
    tim = np.full(4, np.nan)
    for p in range(4):
        idx = np.flatnonzero(phase == p)
        if idx.size == 0:
            continue
        i = int(idx[np.argmax(_SIGN[p] * a[idx])])
        val, ti = a[i], t[i]
        if 0 < i < n - 1:
            y0, y1, y2 = a[i - 1], a[i], a[i + 1]
            den = y0 - 2.0 * y1 + y2
            if den != 0.0:
                off = float(np.clip(0.5 * (y0 - y2) / den, -1.0, 1.0))
                val = y1 - 0.25 * (y0 - y2) * off
                ti = t[i] + off * (t[i + 1] - t[i] if off > 0 else t[i] - t[i - 1])
        ang[p] = val
        tim[p] = (ti - t[0]) / dur
    return ang, tim


def cycle_peaks(c: GaitCycle) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """phase_peaks of a GaitCycle."""
    return phase_peaks(c.knee_angle_deg, c.phase, c.t_s)


def mean_peaks(
    cycles: list[GaitCycle],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Mean peak angles and times over the unflagged cycles (NaN when none)."""
    rows = [cycle_peaks(c) for c in cycles if c.ok]
    if not rows:
        return np.full(4, np.nan), np.full(4, np.nan)
    return np.mean([r[0] for r in rows], axis=0), np.mean([r[1] for r in rows], axis=0)
