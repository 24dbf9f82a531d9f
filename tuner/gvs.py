"""The knee's Gait Variable Score (GVS), the knee-flexion component of the Gait Profile Score.

Baker R., McGinley J.L., Schwartz M.H., et al. The Gait Profile Score and Movement Analysis
Profile. Gait & Posture 30 (2009) 265-269. doi:10.1016/j.gaitpost.2009.05.020

GVS = the root-mean-square difference (deg) between a patient's mean knee-flexion curve and the
normative mean, taken over the gait cycle at 2 % steps (51 points, 0 % to 100 %). A GVS of 0 is
the normative mean itself.

The normative band is the same score for a curve that lies one standard deviation from the
mean at every point: band_gvs_deg = RMS of the normative SD over the 51 points. A GVS at or
below it is inside the normative variability of the reference group (tuner/data,
Bovi et al. 2011).

Example (a curve 3 deg above the mean everywhere scores exactly 3):

>>> import numpy as np
>>> from tuner.normative import load_curve
>>> c = load_curve("adult_natural")
>>> round(knee_gvs_deg(c.mean_deg + 3.0, c), 9)
3.0
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tuner.normative import NormativeCurve

GVS_STEP_PCT = 2.0
"""Baker et al. 2009 sample the cycle every 2 %."""
GVS_PCT: NDArray[np.float64] = np.arange(0.0, 100.0 + GVS_STEP_PCT / 2, GVS_STEP_PCT)
"""The 51 points of the cycle (%) the score is taken over."""
CITATION = (
    "Baker R., McGinley J.L., Schwartz M.H., et al. The Gait Profile Score and Movement "
    "Analysis Profile. Gait & Posture 30 (2009) 265-269. doi:10.1016/j.gaitpost.2009.05.020"
)


def _on_grid(profile_deg: ArrayLike) -> NDArray[np.float64]:
    """A curve sampled evenly over 0..100 % of the cycle (any number of points >= 2),
    linearly interpolated onto GVS_PCT."""
    y = np.asarray(profile_deg, dtype=np.float64)
    if y.ndim != 1 or y.size < 2 or not np.all(np.isfinite(y)):
        raise ValueError("a knee profile needs at least 2 finite points over 0..100 % (deg)")
    return np.interp(GVS_PCT, np.linspace(0.0, 100.0, y.size), y)


def knee_gvs_deg(profile_deg: ArrayLike, curve: NormativeCurve) -> float:
    """The knee-flexion GVS (deg) of a mean knee profile (deg, evenly over 0..100 % of the
    cycle) against the curve's mean."""
    diff = _on_grid(profile_deg) - _on_grid(curve.mean_deg)
    return float(np.sqrt(np.mean(diff**2)))


def band_gvs_deg(curve: NormativeCurve) -> float:
    """The GVS (deg) of a curve one normative SD from the mean everywhere: the band's edge."""
    return float(np.sqrt(np.mean(_on_grid(curve.sd_deg) ** 2)))
