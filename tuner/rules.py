"""Stopping and safety rules of a tuning session (Li et al. 2022, sections IV-A, IV-B, III-D).

All pure functions of recorded errors or costs, so the engine and the tests share them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

EARLY_STOP_COST = 0.043


@dataclass(frozen=True)
class TargetSet:
    """Tolerated errors: |peak error| <= peak_deg (deg), |timing error| <= duration_frac."""

    peak_deg: float = 1.5
    duration_frac: float = 0.03


def in_target(
    peak_error_deg: float, time_error_frac: float, target: TargetSet | None = None
) -> bool:
    """True when both errors lie inside the target set (edges included)."""
    t = target if target is not None else TargetSet()
    return abs(peak_error_deg) <= t.peak_deg and abs(time_error_frac) <= t.duration_frac


def is_success(history_in_target: Sequence[bool], need: int = 8, window: int = 10) -> bool:
    """Success of a phase: at least `need` of the last `window` updates inside the target set.

    Fewer than `window` updates never count as success (the paper asks for 8 of 10
    consecutive updates).
    """
    if need > window or need < 1:
        raise ValueError(f"is_success: need={need} must lie in 1..window={window}")
    if len(history_in_target) < window:
        return False
    return sum(bool(h) for h in list(history_in_target)[-window:]) >= need


RESETS_FOR_UNSAFE_START = 3
"""Safety resets within RESET_WINDOW_UPDATES updates that show the set resets return to is
itself unsafe for this person (app.session.engine: resets then return to the device's
declared safe set)."""
RESET_WINDOW_UPDATES = 10


def reset_set_unsafe(
    reset_updates: Sequence[int],
    update: int,
    need: int = RESETS_FOR_UNSAFE_START,
    window: int = RESET_WINDOW_UPDATES,
) -> bool:
    """True when at least `need` of the safety resets at update indices reset_updates fall
    within the last `window` updates up to `update` (inclusive).

    A reset returns a phase to the session's start set; when resets keep coming, that set
    does not keep the knee's peaks within the safety bound for this person.
    """
    if need < 1 or window < 1:
        raise ValueError(f"reset_set_unsafe: need={need} and window={window} must be >= 1")
    return sum(update - window < k <= update for k in reset_updates) >= need


BEST_STALE_UPDATES = 20
"""Updates since the best walked set (or since the last return to it) before the session may
go back to it (app.session.engine)."""
BEST_WORSE_RATIO = 2.0
"""How much worse than the best walked set's cost the recent median must be to go back."""


def back_to_best(
    recent_costs: Sequence[float],
    best_cost: float,
    since_updates: int,
    stale: int = BEST_STALE_UPDATES,
    ratio: float = BEST_WORSE_RATIO,
    window: int = RESET_WINDOW_UPDATES,
) -> bool:
    """True when the session has drifted away from its best walked set: that set (cost
    best_cost) was walked, or last returned to, at least `stale` updates ago (since_updates)
    and the median cost of the last `window` updates (recent_costs, the latest last; an
    update that broke the safety bound counts as infinite) exceeds `ratio` x best_cost.

    Costs are the session model's (tuner.session_model SessionModel.cost of every phase's
    normalised errors), so a best set with cost 0 is never left for good.
    """
    if stale < 1 or window < 1 or ratio <= 1.0:
        raise ValueError(
            f"back_to_best: stale={stale} and window={window} must be >= 1, ratio={ratio} > 1"
        )
    if since_updates < stale or len(recent_costs) < window or not np.isfinite(best_cost):
        return False
    return bool(np.median(np.asarray(recent_costs[-window:], dtype=np.float64)) > ratio * best_cost)


def safety_violation(peak_error_deg: float, bound_deg: float = 12.0) -> bool:
    """True when |peak error| exceeds the safety bound in deg (reset to the safe parameters).

    A non-finite error is a violation too: an unmeasurable knee is not a safe knee.
    """
    return not (abs(peak_error_deg) <= bound_deg)


@dataclass(frozen=True)
class EarlyStop:
    """Outcome of the early-stopping test of online learning.

    Attributes:
        stop: True when learning should be deactivated.
        reason: "slope" (cost provably decreasing), "cost" (mean below threshold) or None.
        slope: least-squares slope of stage cost per update (None with < 3 costs).
        ci_high: upper end of the two-sided confidence interval of the slope (None likewise).
        mean_cost: mean stage cost of the series.
    """

    stop: bool
    reason: str | None
    slope: float | None
    ci_high: float | None
    mean_cost: float


def early_stop(
    costs: Sequence[float],
    threshold: float = EARLY_STOP_COST,
    confidence: float = 0.95,
    had_reset: bool = False,
) -> EarlyStop:
    """The paper's two early-stopping rules on the stage costs of the current policy.

    1. (only when no safety reset happened in the series) the `confidence` interval of the
       slope of a linear regression of cost against update index lies entirely below zero;
    2. the mean cost is below `threshold` (0.043 = cost at the target-set edge).
    """
    g = np.asarray(costs, dtype=np.float64)
    if g.ndim != 1 or g.size == 0:
        raise ValueError("early_stop needs a non-empty 1-D series of stage costs")
    if not np.all(np.isfinite(g)):
        raise ValueError("early_stop: costs hold NaN or inf; pass finite stage costs")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"early_stop: confidence={confidence} must lie in (0, 1)")
    mean = float(g.mean())
    slope: float | None = None
    ci_high: float | None = None
    if g.size >= 3:
        k = np.arange(g.size, dtype=np.float64)
        kc = k - k.mean()
        sxx = float(kc @ kc)
        b = float(kc @ (g - mean)) / sxx
        resid = g - mean - b * kc
        dof = g.size - 2
        se = float(np.sqrt(max(float(resid @ resid), 0.0) / dof / sxx))
        tq = float(special.stdtrit(dof, 0.5 + confidence / 2.0))
        slope, ci_high = b, b + tq * se
    if not had_reset and ci_high is not None and ci_high < 0.0:
        return EarlyStop(True, "slope", slope, ci_high, mean)
    if mean < threshold:
        return EarlyStop(True, "cost", slope, ci_high, mean)
    return EarlyStop(False, None, slope, ci_high, mean)
