"""The harmonic state kind (Cetindag et al. 2024, per FSM phase window; docs/research/harmonic.md).

x is the window's harmonic state in normative-SD units (tuner.harmonic: 2 numbers per
harmonic and the norm of the higher ones), and an update is in target when the whole cycle's
band cost is at most the band edge: RMS z-score of the knee curve against the normative mean
<= 1 over the cycle.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from tuner.costs import CostWeights, PhaseScaling, stage_floor
from tuner.harmonic import BAND_EDGE_COST, WINDOW_HARMONICS, state_dim
from tuner.pice import PICEConfig
from tuner.quadratic import n_basis
from tuner.rules import TargetSet
from tuner.statekind import PhaseReading

FloatArray = NDArray[np.float64]

HARMONIC_EXPLORATION_STD = 0.5
"""Exploration std of a harmonic phase (0.3 for time). Measured on the default patient: at
fixed parameters a window state's update-to-update std is 0.03-0.06 against a sensitivity of
0.1-0.2 per unit action (time state: 0.004-0.015 against 0.06-0.15), and the neighbouring
phases' actions move a window too; with 0.3 the swing learners often learned the wrong sign
(docs/research/harmonic.md)."""

MODEL_CYCLE_SHARE = 0.5
"""Share of the cycle's band cost in the session model's cost (model_errors); the rest is
the mean of the four windows' own costs. Measured on seed 3 (docs/research/harmonic.md,
"The session model's outputs, gate and prior on the harmonic state"): with the band cost
alone (share 1) a random-start session failed with 11 safety resets (3 before); with the
windows' own costs alone (share 0, each window's state in SD units) the gate and the prior
made a pre-trained session fail where the random start succeeds."""


class HarmonicKind:
    """The window's harmonic state, WINDOW_HARMONICS harmonics with the tail norm
    (tuner.statekind.StateKind)."""

    name = "harmonic"
    n_state = state_dim(WINDOW_HARMONICS, tail=True)
    peak_timing = False
    model_judges_pretrained = True
    retry_pretrained = True
    plain = "shape of the phase's curve (2 harmonics): follows the whole curve"

    def config(self, solver: str = "newton", duration_frac: float = 0.24) -> PICEConfig:
        """A batch of 28 = the unknowns of a quadratic Q in 4 + 3 variables, early stop
        below the band-edge cost 1.0 (the quantity of its success rule), exploration
        HARMONIC_EXPLORATION_STD, evaluated over H >= blkdiag(Rs, Ra) of its stage cost;
        duration_frac does not enter the harmonic state."""
        n = self.n_state
        return PICEConfig(
            n_state=n,
            n_action=3,
            solver=solver,
            batch_size=n_basis(n + 3, False),
            early_stop_cost=BAND_EDGE_COST,
            exploration_std=HARMONIC_EXPLORATION_STD,
            q_floor=stage_floor(self.stage_weights()),
        )

    def stage_weights(self) -> CostWeights:
        """g = 1/2 ||s||^2 + u'Ra u: the mean squared z-score of the window (Rs = I / 2)."""
        return CostWeights(rs=0.5 * np.eye(self.n_state))

    def state(self, r: PhaseReading, scaling: PhaseScaling) -> FloatArray:
        return np.asarray(r.harmonic_sd, dtype=np.float64)

    def in_target(self, r: PhaseReading, tolerance: TargetSet) -> bool:
        """The band rule, in the cost's own space: the whole cycle's band cost (the
        window-length-weighted mean of the four windows' costs, each the phase's own stage
        cost at u = 0) at most the band edge 1. A window rule alone cannot be met on the
        sim: the SWF window's start is set by the STE parameters (docs/research/harmonic.md)."""
        assert r.cycle_cost is not None, "the cycle's band cost is part of a harmonic update"
        return r.cycle_cost <= BAND_EDGE_COST

    def model_errors(self, r: PhaseReading, tolerance: TargetSet) -> list[float]:
        """The window's state in normative-SD units times sqrt(w / (2 band edge)) with the
        window's weight w = MODEL_CYCLE_SHARE * window fraction + (1 - MODEL_CYCLE_SHARE) / 4
        (model_scale): summed over the four phases, ||y||^2 is, over the band edge, that
        share of the cycle's band cost (the success rule's quantity) plus the rest of the
        mean of the four windows' own costs (what the phase policies minimise)."""
        frac = 0.25 if r.window_frac is None else r.window_frac  # none measured: a quarter
        y = self.model_scale(PhaseScaling(), tolerance, frac) * r.harmonic_sd
        return [float(v) for v in y]

    def model_scale(
        self, scaling: PhaseScaling, tolerance: TargetSet, window_frac: float
    ) -> FloatArray:
        """sqrt(w / (2 band edge)) on every state number, w the window's weight
        (model_errors)."""
        share = MODEL_CYCLE_SHARE
        w = share * max(window_frac, 0.0) + (1.0 - share) / 4.0
        return np.full(self.n_state, np.sqrt(w / (2.0 * BAND_EDGE_COST)))

    def model_text(
        self, fitted: FloatArray, predicted: FloatArray, tolerance: TargetSet
    ) -> dict[str, float]:
        """The window's share of the model's cost, fitted and predicted (||y||^2 of its
        outputs, model_errors; the four windows' shares sum to the model's cost)."""
        return {
            "fitted_weighted_cost": float(fitted @ fitted),
            "predicted_weighted_cost": float(predicted @ predicted),
        }

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "draws": ["band"],
            "in_target_label": "in band",
            "in_target_title": "updates with the cycle's RMS z-score within the ±1 SD band",
        }
