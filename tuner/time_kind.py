"""The time state kind (PICE paper, Li et al. 2022): the phase's peak error and its timing.

x = [peak error / peak_deg, timing error / duration_frac] (tuner.costs.normalised_state);
an update is in target inside the session target's box (tuner.rules.in_target).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tuner.costs import (
    CostWeights,
    PhaseScaling,
    normalised_state,
    stage_floor,
    tolerance_edge_cost,
)
from tuner.pice import PICEConfig
from tuner.rules import TargetSet, in_target
from tuner.statekind import PhaseReading

FloatArray = NDArray[np.float64]

PAPER_DURATION_FRAC = 0.24
"""The paper's timing-error scale (fraction of the cycle), whose target-set corner costs the
paper's early-stop 0.043."""


class TimeKind:
    """The 2-number state of the PICE paper (tuner.statekind.StateKind)."""

    name = "time"
    n_state = 2
    peak_timing = True
    model_judges_pretrained = True
    retry_pretrained = False
    plain = "peak angle and its timing: the paper's 2-number state of each phase"

    def config(
        self, solver: str = "newton", duration_frac: float = PAPER_DURATION_FRAC
    ) -> PICEConfig:
        """The paper's settings (batch 15 = the 15 unknowns of a quadratic Q in 2 + 3
        variables, early stop below 0.043), evaluated over H >= blkdiag(Rs, Ra) of the stage
        cost (PICEConfig.q_floor) instead of the paper's H PSD, which let a pre-trained Q's
        action curvature fall below Ra and its greedy gains grow without bound
        (docs/research/tuning.md); with another timing scale, the early-stop cost of the target-set
        corner under it."""
        floor = stage_floor(self.stage_weights())
        cfg = PICEConfig(n_state=self.n_state, n_action=3, solver=solver, q_floor=floor)
        if duration_frac != PAPER_DURATION_FRAC:
            edge = tolerance_edge_cost(scaling=PhaseScaling(duration_frac=duration_frac))
            cfg = dataclasses.replace(cfg, early_stop_cost=round(edge, 4))
        return cfg

    def stage_weights(self) -> CostWeights:
        """The paper's Rs = diag(1, 0.5), Ra = 0.01 I."""
        return CostWeights()

    def state(self, r: PhaseReading, scaling: PhaseScaling) -> FloatArray:
        x = normalised_state(r.peak_error_deg, r.time_error_frac, scaling)
        return np.asarray(x, dtype=np.float64)

    def in_target(self, r: PhaseReading, tolerance: TargetSet) -> bool:
        """Inside the session target's box (edges included)."""
        return in_target(r.peak_error_deg, r.time_error_frac, tolerance)

    def model_errors(self, r: PhaseReading, tolerance: TargetSet) -> list[float]:
        """Peak error / its tolerance and timing error / its tolerance."""
        return [r.peak_error_deg / tolerance.peak_deg, r.time_error_frac / tolerance.duration_frac]

    def model_scale(
        self, scaling: PhaseScaling, tolerance: TargetSet, window_frac: float
    ) -> FloatArray:
        """x = (peak / peak_deg, timing / duration_frac) to y = (peak, timing) over their
        tolerances; the window does not enter."""
        return np.array(
            [scaling.peak_deg / tolerance.peak_deg, scaling.duration_frac / tolerance.duration_frac]
        )

    def model_text(
        self, fitted: FloatArray, predicted: FloatArray, tolerance: TargetSet
    ) -> dict[str, float]:
        """The fitted and predicted errors in deg and % of the cycle."""
        return {
            "fitted_peak_error_deg": float(fitted[0]) * tolerance.peak_deg,
            "fitted_time_error_pct": 100.0 * float(fitted[1]) * tolerance.duration_frac,
            "predicted_peak_error_deg": float(predicted[0]) * tolerance.peak_deg,
            "predicted_time_error_pct": 100.0 * float(predicted[1]) * tolerance.duration_frac,
        }

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "draws": ["peak_box"],
            "in_target_label": "in target",
            "in_target_title": "updates in the target set",
        }
