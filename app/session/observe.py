"""From the gait cycles of one impedance update to per-phase errors (PICE section IV-A).

Time-domain features are extracted per cycle and averaged over the usable cycles (the paper
uses 4 per update). Harmonic states (Cetindag et al. 2024, in normative-SD units:
tuner.harmonic) are the Fourier coefficients of each FSM phase window's z-score against the
target curve, on the windows the FSM produced in that cycle; averaged likewise. Cycles with
flags, or whose features cannot be computed, are left out.

Timing (app.session.variant.TuningVariant.timing): "cycle" measures each peak time as a
fraction of the cycle, as the paper does. "stance_swing" (the product's, the default) first
maps the cycle piecewise linearly so that the cycle's own toe-off (its first SWF sample)
falls at REFERENCE_TOE_OFF_FRAC: a peak in stance keeps its fraction of stance, a peak in
swing its fraction of swing. The stance/swing split is set by the person (hip strategy, step
length, body), not by the knee impedance: it varied from 53 % to 64 % of the cycle over 16
generated patients at the same parameters, and shifted the STE and SWF peak times by as much
as the +-3 % target, so those timing targets could not be met by tuning (docs/research/tuning.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plant.types import GaitCycle
from tuner.features import (
    FeatureError,
    TimeFeatures,
    average_time_features,
    extract_time_features,
)
from tuner.harmonic import band_cost, window_fractions, window_states
from tuner.normative import NormativeCurve, target_time_features
from tuner.statekind import PhaseReading

FloatArray = NDArray[np.float64]
REFERENCE_TOE_OFF_FRAC = 0.583
"""Toe-off (FSM STE -> SWF) as a fraction of the cycle on the default patient at the
near-target set, where every peak time lies within 2 % of its target (30 cycles)."""


@dataclass(frozen=True)
class Targets:
    """Targets of a normative curve: its time features, and the curve itself (mean and SD)
    against which the harmonic states are z-scores (state 0 = the mean curve)."""

    time: TimeFeatures
    curve: NormativeCurve

    @classmethod
    def of(cls, curve: NormativeCurve) -> Targets:
        return cls(target_time_features(curve), curve)


@dataclass(frozen=True)
class Observation:
    """Averaged features of one update: (4,) peaks and errors, the (4, 3) harmonic states in
    normative-SD units (tuner.harmonic.window_states), the (4,) fraction of the cycle in each
    FSM phase window, and the whole cycle's band cost: the window-length-weighted mean of the
    windows' band costs (the mean squared z-score of the reconstruction over the cycle)."""

    features: TimeFeatures
    peak_error_deg: FloatArray
    time_error_frac: FloatArray
    harmonic_state_sd: FloatArray
    n_cycles: int
    window_frac: FloatArray
    harmonic_cycle_cost: float

    def reading(self, i: int) -> PhaseReading:
        """What this update measured of phase i (tuner.statekind.PhaseReading)."""
        return PhaseReading(
            float(self.peak_error_deg[i]),
            float(self.time_error_frac[i]),
            self.harmonic_state_sd[i],
            self.harmonic_cycle_cost,
            float(self.window_frac[i]),
        )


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
    cycles: Sequence[GaitCycle], targets: Targets, timing: str = "stance_swing"
) -> Observation | None:
    """Averaged features of the usable cycles, or None when no cycle is usable.

    timing: "cycle" or "stance_swing" (see the module docstring).
    """
    feats: list[TimeFeatures] = []
    harm: list[FloatArray] = []
    frac: list[FloatArray] = []
    for c in cycles:
        if not c.ok:
            continue
        try:
            f = extract_time_features(c.knee_angle_deg, c.phase, c.t_s, c.duration_s)
            h = window_states(c.knee_angle_deg, c.phase, targets.curve, c.t_s, c.duration_s)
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
        frac.append(window_fractions(c.phase, c.t_s, c.duration_s))
    if not feats:
        return None
    avg = average_time_features(feats)
    peak_err, time_err = avg.errors(targets.time)
    states, fr = np.mean(harm, axis=0), np.mean(frac, axis=0)
    cycle_cost = float(sum(f * band_cost(s) for f, s in zip(fr, states, strict=True)))
    return Observation(avg, peak_err, time_err, states, len(feats), fr, cycle_cost)
