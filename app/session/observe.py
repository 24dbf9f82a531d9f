"""From the gait cycles of one impedance update to per-phase errors (PICE section IV-A).

Time-domain features are extracted per cycle and averaged over the usable cycles (the paper
uses 4 per update). Harmonic features (Cetindag et al. 2024) are the Fourier coefficients of
each phase's segment of the knee curve, resampled onto [0, 1), minus those of the target
curve's segment; averaged likewise. Cycles with flags, or whose features cannot be computed,
are left out.

Timing (SessionSpec.timing): "cycle" measures each peak time as a fraction of the cycle,
as the paper does. "stance_swing" (default) first maps the cycle piecewise linearly so that
the cycle's own toe-off (its first SWF sample) falls at REFERENCE_TOE_OFF_FRAC: a peak in
stance keeps its fraction of stance, a peak in swing its fraction of swing. The
stance/swing split is set by the person (hip strategy, step length, body), not by the knee
impedance: it varied from 53 % to 64 % of the cycle over 16 generated patients at the same
parameters, and shifted the STE and SWF peak times by as much as the +-3 % target, so those
timing targets could not be met by tuning (docs/tuning.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.session.phase_tuner import N_HARMONICS
from plant.types import GaitCycle
from tuner.features import (
    FeatureError,
    TimeFeatures,
    average_time_features,
    extract_time_features,
    harmonic_coefficients,
)
from tuner.normative import NormativeCurve, reference_phase_labels, target_time_features

FloatArray = NDArray[np.float64]
SEGMENT_POINTS = 64
REFERENCE_TOE_OFF_FRAC = 0.583
"""Toe-off (FSM STE -> SWF) as a fraction of the cycle on the default patient at the
near-target set, where every peak time lies within 2 % of its target (30 cycles)."""


@dataclass(frozen=True)
class Targets:
    """Target features of a normative curve: time features and per-phase harmonics (4, 5)."""

    time: TimeFeatures
    harmonics_deg: FloatArray

    @classmethod
    def of(cls, curve: NormativeCurve) -> Targets:
        labels = reference_phase_labels(curve)
        return cls(target_time_features(curve), _segment_harmonics(curve.mean_deg, labels))


@dataclass(frozen=True)
class Observation:
    """Averaged features of one update: (4,) peaks, errors and (4, 5) harmonic errors."""

    features: TimeFeatures
    peak_error_deg: FloatArray
    time_error_frac: FloatArray
    harmonic_error_deg: FloatArray
    n_cycles: int


def _segment_harmonics(angle_deg: FloatArray, phase: NDArray[np.integer]) -> FloatArray:
    out = np.zeros((4, 2 * N_HARMONICS + 1))
    for k in range(4):
        idx = np.flatnonzero(phase == k)
        if idx.size < 2:
            raise FeatureError(f"phase {k} has fewer than 2 samples in the cycle")
        seg = angle_deg[idx[0] : idx[-1] + 1]
        seg = np.interp(np.linspace(0, 1, SEGMENT_POINTS), np.linspace(0, 1, seg.size), seg)
        out[k] = harmonic_coefficients(seg, N_HARMONICS)
    return out


def stance_swing_times(
    peak_time_frac: FloatArray, toe_off_frac: float, reference: float = REFERENCE_TOE_OFF_FRAC
) -> FloatArray:
    """Peak times mapped so that toe_off_frac falls at the reference toe-off (see module)."""
    f = np.asarray(peak_time_frac, dtype=np.float64)
    to = min(max(float(toe_off_frac), 1e-3), 1.0 - 1e-3)
    return np.where(f < to, f * reference / to, reference + (f - to) * (1 - reference) / (1 - to))


def _toe_off_frac(c: GaitCycle) -> float:
    ph = np.asarray(c.phase)
    i = int(np.argmax(ph == 2))
    t = np.asarray(c.t_s, dtype=np.float64)
    return float((t[i] - t[0]) / c.duration_s)


def observe(
    cycles: Sequence[GaitCycle], targets: Targets, timing: str = "cycle"
) -> Observation | None:
    """Averaged features of the usable cycles, or None when no cycle is usable.

    timing: "cycle" or "stance_swing" (see the module docstring).
    """
    feats: list[TimeFeatures] = []
    harm: list[FloatArray] = []
    for c in cycles:
        if not c.ok:
            continue
        try:
            f = extract_time_features(c.knee_angle_deg, c.phase, c.t_s, c.duration_s)
            h = _segment_harmonics(np.asarray(c.knee_angle_deg, dtype=np.float64), c.phase)
        except FeatureError:
            continue
        if not (np.all(np.isfinite(f.peak_angle_deg)) and np.all(np.isfinite(h))):
            continue
        if timing == "stance_swing":
            f = TimeFeatures(
                f.peak_angle_deg, stance_swing_times(f.peak_time_frac, _toe_off_frac(c))
            )
        feats.append(f)
        harm.append(h)
    if not feats:
        return None
    avg = average_time_features(feats)
    peak_err, time_err = avg.errors(targets.time)
    harmonic_err = np.mean(harm, axis=0) - targets.harmonics_deg
    return Observation(avg, peak_err, time_err, harmonic_err, len(feats))
