"""Normative-curve helpers of the research reports and the feature tests."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tuner.normative import NormativeCurve, target_time_features


def reference_phase_labels(curve: NormativeCurve) -> NDArray[np.int8]:
    """Phase labels (0..3) for the curve's samples, boundaries halfway between extrema.

    Useful to run extract_time_features on a normative curve (or a shifted copy) as if it
    were a recorded cycle.
    """
    t = target_time_features(curve).peak_time_frac
    bounds = (t[:-1] + t[1:]) / 2.0
    return np.searchsorted(bounds, curve.pct / 100.0).astype(np.int8)
