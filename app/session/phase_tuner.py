"""One FSM phase of a session: its features, state, learner, success record and pending action.

The engine holds four of these. Each turns the averaged gait features of an update into the
normalised state x, asks its learner (online PICE, or LSPI as a baseline) for an action u, and
remembers (x, u, g) until the next update completes the transition (x, u, g, x').
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from app.errors import InvalidInputError
from tuner.costs import CostWeights, PhaseScaling, default_scaling, range_scaling, stage_cost
from tuner.rules import TargetSet, is_success
from tuner.state_registry import DEFAULT_STATE_KIND, STATE_KINDS, UnknownStateKindError, state_kind
from tuner.statekind import PhaseReading, StateKind

FloatArray = NDArray[np.float64]
_NO_WINDOW: FloatArray = np.zeros(0)  # the in-target rules read the errors and the cycle cost
STALL_UPDATES = 15
"""Updates a deployed (not learning) policy may keep its phase outside the target set before
the engine reactivates online learning. The paper's cost rule alone cannot: a phase with a
1.6 deg peak error and no timing error costs 0.035 < 0.043, so a deployed policy that holds
it there is never reactivated although the phase never succeeds."""


class Learner(Protocol):
    """What the engine needs of a tuner policy (tuner.OnlinePICE satisfies it)."""

    learning_active: bool
    policy_updates: int
    last_decision: Any

    def act(self, x: FloatArray) -> FloatArray: ...

    def greedy(self, x: FloatArray) -> FloatArray: ...

    def observe(
        self,
        x: FloatArray,
        u: FloatArray,
        g: float,
        x_next: FloatArray,
        safety_reset: bool = ...,
        in_target: bool | None = ...,
    ) -> bool: ...

    def reactivate(self, reason: str) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...


@dataclass
class Pending:
    """The half of a transition known after an update: state, applied action, stage cost."""

    x: list[float]
    u: list[float]
    g: float
    usable: bool  # False when the action was not the learner's (reset, override, reject)
    on_policy: bool  # True when the learner chose u (only those are fed back online)


@dataclass
class PhaseTuner:
    """Per-phase tuning state of one session (serialisable through to_state/load_state)."""

    name: str
    tune: bool
    features: str
    learner: Learner | None
    scaling: PhaseScaling = field(default_factory=PhaseScaling)
    weights: CostWeights | None = None
    history: list[bool] = field(default_factory=list)
    costs: list[float] = field(default_factory=list)
    success: bool = False
    pending: Pending | None = None
    last_reset: bool = False
    stall: int = 0  # consecutive updates deployed and outside the target set
    last_cycle_cost: float | None = None  # the latest whole-cycle band cost (harmonic rule)
    # the session target's tolerances of this phase (tuner.target); set by the engine
    tolerance: TargetSet = field(default_factory=TargetSet)
    # the phase's state kind, the one named by features (tuner.statekind)
    kind: StateKind = field(default_factory=lambda: state_kind(DEFAULT_STATE_KIND))

    @classmethod
    def build(
        cls,
        name: str,
        tune: bool,
        features: str,
        learner: Learner | None,
        action_scale: tuple[float, float, float] | None = None,
        bounds: tuple[Any, Any] | None = None,
        duration_frac: float | None = None,
    ) -> PhaseTuner:
        """bounds: (lower, upper) of this phase's (K, theta_e, C); given, the action scale
        is tuner.costs.range_scaling of them (unless action_scale names one)."""
        try:
            kind = state_kind(features)
        except UnknownStateKindError:
            raise InvalidInputError(
                f"{name}: unknown features {features!r}",
                field="features",
                fix=f"use one of {', '.join(STATE_KINDS)}",
            ) from None
        scaling = default_scaling(name) if bounds is None else range_scaling(name, *bounds)
        if action_scale is not None:
            scaling = PhaseScaling(scaling.peak_deg, scaling.duration_frac, tuple(action_scale))
        if duration_frac is not None:
            scaling = PhaseScaling(scaling.peak_deg, duration_frac, scaling.action)
        return cls(name, tune, features, learner, scaling, kind.stage_weights(), kind=kind)

    # -- state and cost -------------------------------------------------------------
    def state(self, r: PhaseReading) -> FloatArray:
        """Normalised state x of the phase's kind (StateKind.state): time features (2,) or
        the window's harmonic state in normative-SD units (4,); cycle_cost is kept for the
        in-target rule (StateKind.in_target)."""
        self.last_cycle_cost = r.cycle_cost
        return self.kind.state(r, self.scaling)

    def cost(self, x: FloatArray, u: FloatArray) -> float:
        return float(stage_cost(x, u, self.weights))

    def record_errors(self, peak_error_deg: float, time_error_frac: float) -> bool:
        """Append this update's in-target flag; True when the phase has just become successful.

        Success is not latched: a phase is successful while 8 of its last 10 updates are in
        the target set, and it keeps being tuned, because the phases are coupled (changing
        one phase's parameters moves the others' peaks). While successful, a phase holds its
        parameters (the engine applies u = 0); if it drops below 8 of 10 it is tuned again.
        The session succeeds when every tuned phase is successful at the same update.

        Whether an update is in target is the state kind's rule (StateKind.in_target: the
        target box for the time state, the whole cycle's band cost for the harmonic state).
        """
        r = PhaseReading(peak_error_deg, time_error_frac, _NO_WINDOW, self.last_cycle_cost)
        hit = self.kind.in_target(r, self.tolerance)
        self.history.append(hit)
        deployed = self.learner is not None and not self.learner.learning_active
        self.stall = self.stall + 1 if (deployed and not hit) else 0
        was = self.success
        self.success = self.tune and is_success(self.history)
        return self.success and not was

    def stalled(self) -> bool:
        """A tuned, unsuccessful phase whose deployed policy has not reached the target set
        for STALL_UPDATES updates in a row."""
        return self.tune and not self.success and self.stall >= STALL_UPDATES

    def in_target_count(self, window: int = 10) -> int:
        return sum(self.history[-window:])

    @property
    def status(self) -> str:
        if not self.tune:
            return "fixed"
        if self.last_reset:
            return "reset"
        if self.success:
            return "success"
        if self.learner is not None and not self.learner.learning_active:
            return "deployed"
        return "learning"

    @property
    def policy_updates(self) -> int:
        return 0 if self.learner is None else int(self.learner.policy_updates)

    # -- persistence ----------------------------------------------------------------
    def to_state(self) -> dict[str, Any]:
        """JSON-safe snapshot (learner state with its generator, history, pending transition)."""
        return {
            "learner": None if self.learner is None else self.learner.state_dict(),
            "history": list(self.history),
            "costs": list(self.costs),
            "success": self.success,
            "last_reset": self.last_reset,
            "stall": self.stall,
            "pending": None if self.pending is None else self.pending.__dict__.copy(),
        }

    def load_state(self, d: dict[str, Any]) -> None:
        """Restore history, success and the pending transition (the learner is rebuilt)."""
        self.history = [bool(h) for h in d["history"]]
        self.costs = [float(c) for c in d["costs"]]
        self.success = bool(d["success"])
        self.last_reset = bool(d.get("last_reset", False))
        self.stall = int(d.get("stall", 0))
        p = d.get("pending")
        self.pending = None if p is None else Pending(**p)
