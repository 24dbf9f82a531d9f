"""Normal-gait joint references for the intact leg and both hips, as precomputed tables.

The intact knee follows the Bovi et al. (2011) adult natural-speed mean curve (the same
curve the tuner targets); hip and ankle follow typical level-walking sagittal curves
(Winter, 2009, shape only). Each curve is a least-squares Fourier series through key points,
so position and its derivative are smooth and periodic. Tables are sampled once at
TABLE_SIZE points per cycle: a lookup per control tick is ~10x cheaper than evaluating the
series. Angles in deg, phase s in [0, 1) of the leg's own cycle (0 = its heel strike).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

TABLE_SIZE: Final[int] = 1000

# Bovi 2011 adult natural knee flexion mean (deg) every 5 % of the cycle (0..100).
_KNEE_PCT = np.arange(0.0, 101.0, 5.0)
_KNEE_DEG = np.array(
    [7.94, 13.14, 18.96, 18.54, 16.19, 13.39, 10.22, 7.81, 7.25, 9.27, 14.12,
     22.83, 37.16, 53.21, 62.35, 62.33, 54.23, 38.81, 18.74, 4.85, 7.01]
)  # fmt: skip
# Hip flexion (deg, thigh relative to an upright trunk; Winter's curve minus 3 deg, which
# stands in for pelvic tilt) and ankle dorsiflexion (deg).
_HIP_PCT = np.array([0, 10, 20, 30, 40, 50, 55, 60, 70, 80, 87, 93, 100], dtype=float)
_HIP_DEG = np.array([25, 22, 15, 7, 0, -7, -8, -3, 12, 22, 27, 27, 25], dtype=float) - 3.0
_ANK_PCT = np.array([0, 5, 10, 20, 30, 40, 48, 55, 62, 68, 75, 85, 100], dtype=float)
_ANK_DEG = np.array([0, -5, -3, 3, 7, 10, 10, 0, -12, -2, 5, 4, 0], dtype=float)


def fourier_fit(
    pct: NDArray[np.float64], deg: NDArray[np.float64], n_harm: int
) -> NDArray[np.float64]:
    """Least-squares Fourier coefficients [a0, a1, b1, ...] of a periodic curve (pct 0..100)."""
    z = np.asarray(pct, dtype=np.float64) / 100.0
    cols = [np.ones_like(z)]
    for k in range(1, n_harm + 1):
        cols += [np.cos(2 * np.pi * k * z), np.sin(2 * np.pi * k * z)]
    coef, *_ = np.linalg.lstsq(np.stack(cols, axis=1), deg, rcond=None)
    return np.asarray(coef, dtype=np.float64)


def fourier_eval(
    coef: NDArray[np.float64], s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Value (deg) and derivative d/ds (deg per cycle) of a Fourier series at phases s."""
    val = np.full_like(s, coef[0])
    der = np.zeros_like(s)
    for k in range(1, (len(coef) - 1) // 2 + 1):
        a, b = coef[2 * k - 1], coef[2 * k]
        w = 2 * np.pi * k
        val += a * np.cos(w * s) + b * np.sin(w * s)
        der += w * (-a * np.sin(w * s) + b * np.cos(w * s))
    return val, der


@dataclass(frozen=True)
class GaitReference:
    """Reference tables, shape (TABLE_SIZE,), in rad and rad per cycle (divide by period s).

    hip/knee/ankle are for a leg at its own phase s; the prosthetic hip uses hip at s + 0.5.
    hip_offset_deg shifts the hip curve (ramp ascent flexes the hip more); knee_scale and
    ankle_offset_deg adapt the intact leg to slopes.
    """

    hip: NDArray[np.float64]
    hip_d: NDArray[np.float64]
    knee: NDArray[np.float64]
    knee_d: NDArray[np.float64]
    ankle: NDArray[np.float64]
    ankle_d: NDArray[np.float64]


def build_reference(
    hip_offset_deg: float = 0.0,
    hip_scale: float = 1.0,
    knee_scale: float = 1.0,
    ankle_offset_deg: float = 0.0,
    n_harm: int = 6,
) -> GaitReference:
    """Sample the reference curves into tables (see GaitReference)."""
    s = np.arange(TABLE_SIZE, dtype=np.float64) / TABLE_SIZE
    out = {}
    for name, pct, deg, scale, off in (
        ("hip", _HIP_PCT, _HIP_DEG, hip_scale, hip_offset_deg),
        ("knee", _KNEE_PCT, _KNEE_DEG, knee_scale, 0.0),
        ("ankle", _ANK_PCT, _ANK_DEG, 1.0, ankle_offset_deg),
    ):
        v, d = fourier_eval(fourier_fit(pct, deg, n_harm), s)
        out[name] = np.deg2rad(v * scale + off)
        out[name + "_d"] = np.deg2rad(d * scale)
    return GaitReference(**out)


REFERENCE_STANCE_FRAC: Final[float] = 0.60
"""Toe-off of the reference curves as a fraction of the cycle: normal level walking has its
stance over about 60 % of the stride (Perry, Gait Analysis, 1992; the Bovi knee curve starts
its swing flexion there)."""


def stance_warp(stance_frac: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Phase map u(s) of a leg whose stance lasts stance_frac of its cycle, and du/ds.

    Piecewise linear and monotone: u(0) = 0, u(stance_frac) = REFERENCE_STANCE_FRAC, u(1) = 1,
    so the reference's stance (0..60 %) is stretched over 0..stance_frac and its swing
    compressed over the rest. Sampled at the TABLE_SIZE table phases s = i / TABLE_SIZE.
    """
    if not 0.5 <= stance_frac <= 0.75:
        raise ValueError(f"stance_frac={stance_frac}: a stance fraction lies in [0.5, 0.75]")
    s = np.arange(TABLE_SIZE, dtype=np.float64) / TABLE_SIZE
    r = REFERENCE_STANCE_FRAC
    slope_st, slope_sw = r / stance_frac, (1.0 - r) / (1.0 - stance_frac)
    st = s < stance_frac
    u = np.where(st, s * slope_st, r + (s - stance_frac) * slope_sw)
    return u, np.where(st, slope_st, slope_sw)


def warp_reference(ref: GaitReference, stance_frac: float) -> GaitReference:
    """ref time-warped (stance_warp) so that its stance lasts stance_frac of the cycle.

    Each table is read at u(s) by periodic linear interpolation; each derivative (per cycle)
    is the table's derivative at u(s) times du/ds, so position and velocity stay consistent.
    """
    u, du = stance_warp(stance_frac)
    grid = np.arange(TABLE_SIZE + 1, dtype=np.float64) / TABLE_SIZE

    def at(table: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.interp(u, grid, np.append(table, table[0]))

    return GaitReference(
        hip=at(ref.hip),
        hip_d=at(ref.hip_d) * du,
        knee=at(ref.knee),
        knee_d=at(ref.knee_d) * du,
        ankle=at(ref.ankle),
        ankle_d=at(ref.ankle_d) * du,
    )
