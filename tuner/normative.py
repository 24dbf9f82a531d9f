"""Normative knee flexion curves (Bovi et al. 2011) and the target features derived from them.

Citation: Bovi G., Rabuffetti M., Mazzoleni P., Ferrarin M. "A multiple-task gait analysis
approach: kinematic, kinetic and EMG reference data for healthy young and adult subjects."
Gait & Posture 33 (2011) 6-13. doi:10.1016/j.gaitpost.2010.08.009.

The curves ship as package data, tuner/data/bovi2011_<name>.csv (pct, mean_deg, sd_deg; 101
rows each), read once per curve and cached: a read-only resource of this package, the same
bytes every run. Their provenance is docs/research/normative/PROVENANCE.md.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numpy.typing import NDArray

from tuner.features import EXTREMUM_KIND, TimeFeatures, extremum

CITATION = (
    "Bovi G., Rabuffetti M., Mazzoleni P., Ferrarin M. A multiple-task gait analysis approach: "
    "kinematic, kinetic and EMG reference data for healthy young and adult subjects. "
    "Gait & Posture 33 (2011) 6-13. doi:10.1016/j.gaitpost.2010.08.009"
)
_DATA = resources.files(__package__ or "tuner").joinpath("data")
_PREFIX = "bovi2011_"
CURVE_NAMES: tuple[str, ...] = tuple(
    sorted(
        f.name.removeprefix(_PREFIX).removesuffix(".csv")
        for f in _DATA.iterdir()
        if f.name.startswith(_PREFIX) and f.name.endswith(".csv")
    )
)

# Search windows in % of the cycle (PROVENANCE.md): STF 0-30, STE STF-peak..60,
# SWF 50-90, SWE SWF-peak..100. "peak" = the previous phase's extremum.
_WINDOWS_PCT: tuple[tuple[float | None, float], ...] = (
    (0.0, 30.0),
    (None, 60.0),
    (50.0, 90.0),
    (None, 100.0),
)


class UnknownCurveError(KeyError):
    """A curve name that is not in CURVE_NAMES."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class NormativeCurve:
    """A mean knee flexion curve over one gait cycle.

    Attributes:
        name: one of CURVE_NAMES.
        pct: (101,) percent of the cycle, 0..100.
        mean_deg: (101,) mean knee flexion in deg.
        sd_deg: (101,) one standard deviation in deg.
    """

    name: str
    pct: NDArray[np.float64]
    mean_deg: NDArray[np.float64]
    sd_deg: NDArray[np.float64]


@functools.cache
def _table(name: str) -> NDArray[np.float64]:
    """The 101 x 3 table (pct, mean_deg, sd_deg) of a shipped curve, read once."""
    text = _DATA.joinpath(f"{_PREFIX}{name}.csv").read_text(encoding="utf-8")
    lines = text.strip().splitlines()
    if lines[0].strip() != "pct,mean_deg,sd_deg":
        raise ValueError(f"{_PREFIX}{name}.csv: unexpected header {lines[0]!r}")
    table = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=np.float64)
    table.setflags(write=False)
    return table


def load_curve(name: str = "adult_natural") -> NormativeCurve:
    """The shipped curve called name (e.g. "adult_natural", "adult_speed_S")."""
    if name not in CURVE_NAMES:
        raise UnknownCurveError(f"unknown curve {name!r}: use one of {', '.join(CURVE_NAMES)}")
    t = _table(name)
    return NormativeCurve(
        name=name, pct=t[:, 0].copy(), mean_deg=t[:, 1].copy(), sd_deg=t[:, 2].copy()
    )


def target_time_features(curve: NormativeCurve) -> TimeFeatures:
    """Per-phase extrema of the curve (sub-sample, same refinement as extract_time_features)."""
    return window_features(curve.mean_deg, curve.pct / 100.0)


def window_features(y: NDArray[np.float64], z: NDArray[np.float64]) -> TimeFeatures:
    """Per-phase extrema of a knee curve y (deg) sampled at cycle fractions z (increasing,
    0..1), in the normative search windows (_WINDOWS_PCT), sub-sample refined."""
    angles = np.empty(4)
    times = np.empty(4)
    prev = 0.0
    for k, (lo_pct, hi_pct) in enumerate(_WINDOWS_PCT):
        lo_z = prev if lo_pct is None else lo_pct / 100.0
        lo = int(np.searchsorted(z, lo_z - 1e-12))
        hi = int(np.searchsorted(z, hi_pct / 100.0 + 1e-12))
        angles[k], times[k] = extremum(y, z, lo, hi, EXTREMUM_KIND[k])
        prev = times[k]
    return TimeFeatures(angles, times)
