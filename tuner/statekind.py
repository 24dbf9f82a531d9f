"""The state kind of a phase: what the tuner measures of a gait cycle, as one object.

A phase is tuned on one state kind, chosen once when its session is made. The kind answers
everything that depends on that choice: the state's size, the PICE settings for it, the
state of an update's observation, the stage cost's weights, the in-target rule, the session
model's outputs and what the dashboard draws. No other module compares kind names.

Kinds: "time" (tuner.time_kind: the peak error and its timing, the PICE paper's 2-number
state) and "harmonic" (tuner.harmonic_kind: the window's harmonic state, 4 numbers), by name
in tuner.state_registry.STATE_KINDS. A third kind is one new module with a class satisfying
StateKind and one line of STATE_KINDS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from tuner.costs import CostWeights, PhaseScaling
from tuner.pice import PICEConfig
from tuner.rules import TargetSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PhaseReading:
    """What one update measured of a phase, averaged over its cycles."""

    peak_error_deg: float
    time_error_frac: float  # fraction of the gait cycle
    harmonic_sd: FloatArray  # the window's harmonic state, normative-SD units
    cycle_cost: float | None = None  # the whole cycle's band cost (dimensionless)
    window_frac: float | None = None  # fraction of the cycle in the phase's FSM window


class StateKind(Protocol):
    """What the session loop, the pre-training and the dashboard need of a state kind."""

    name: str
    n_state: int
    """Numbers in the state x of one phase (dimensionless)."""
    peak_timing: bool
    """The state is the phase's (peak error, timing error): a peak or timing target set by
    the clinician applies, and the reach diagnosis (tuner.reach) examines the phase."""
    model_judges_pretrained: bool
    """In a session started from a pre-trained policy, the session model judges the phase
    policies' steps (app.session.decide.gated_step) and starts from the policy's stored
    response (app.session.learners.model_prior)."""
    retry_pretrained: bool
    """A pre-trained Q keeps the online retried evaluations (OnlineSolve.prox_growth)."""
    plain: str
    """One line for the clinician's New Session form (app.clinic.wording.OPTION_TEXT)."""

    def config(self, solver: str = "newton", duration_frac: float = 0.24) -> PICEConfig:
        """PICE settings of a phase of this kind (duration_frac: the timing error's scale,
        fraction of the cycle)."""
        ...

    def stage_weights(self) -> CostWeights:
        """The stage cost's weights Rs, Ra."""
        ...

    def state(self, r: PhaseReading, scaling: PhaseScaling) -> FloatArray:
        """The normalised state x of one update of the phase."""
        ...

    def in_target(self, r: PhaseReading, tolerance: TargetSet) -> bool:
        """Whether this update of the phase is in its target."""
        ...

    def model_errors(self, r: PhaseReading, tolerance: TargetSet) -> list[float]:
        """The session model's n_state outputs of the phase (dimensionless); the model
        minimises the sum of their squares over the phases, so the scale says what it
        steers (time: |y| <= 1 is the target box; harmonic: the cycle's band cost mixed with
        the windows' own costs)."""
        ...

    def model_scale(
        self, scaling: PhaseScaling, tolerance: TargetSet, window_frac: float
    ) -> FloatArray:
        """(n_state,) factors from the state x to the session model's outputs (model_errors
        = model_scale * state for a phase whose window spans window_frac of the cycle): how
        a stored response of x converts to the model's prior (app.session.learners)."""
        ...

    def model_text(
        self, fitted: FloatArray, predicted: FloatArray, tolerance: TargetSet
    ) -> dict[str, float]:
        """What the proposal panel shows of the model's fitted and predicted outputs."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON for the dashboard: name, draws (what the knee plot draws for the phase:
        "peak_box" the peak/timing target box, "band" the harmonic target band) and the
        in-target counter's label and title."""
        ...
