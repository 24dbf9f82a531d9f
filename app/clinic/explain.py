"""Why the tuner proposes what it proposes (approve mode).

For each phase, from the committed update row (app.session.records.phase_payload) and the
phase's learned Q matrix H:
- current -> proposed K / theta_e / C, their change, with units;
- the state driving the change: peak error (deg) and timing error (% of the cycle), and which
  of the two is the larger in the tuner's normalised units (tuner.costs.normalised_state);
- the policy's expected effect: the predicted decrease of the cost-to-go,
  Q(x, 0) - Q(x, u) with Q(x, u) = [x; u]' H [x; u] (the constant term cancels), i.e. how much
  better the learned Q rates the proposed change than keeping the current parameters;
- whether the phase is learning (exploring, policy still updated) or deployed (learning
  stopped, the greedy policy acts);
- which model proposed the step and why (proposer, proposer_text): the phase's PICE policy,
  or the session model (tuner.session_model), a linear model of every phase's peak and
  timing errors over all 12 parameters fitted on the session's own updates, which proposes
  the whole set when it predicts the errors lower (on its turn, or in place of the phase
  policies' step when it predicts that step worse); then the errors it fits now and predicts
  after the step. A session-model step has no learned-Q effect (predicted_cost_decrease
  null): the Q rates only the phase's own action.
Pure: numpy only, no engine access, so it is tested directly.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from plant.types import PARAM_NAMES, PARAM_UNITS, PHASES
from tuner.state_registry import DEFAULT_STATE_KIND, state_kind

DRIVER_TEXT = {
    "peak": "peak angle error",
    "timing": "timing error",
    "none": "in target: no error to correct",
}


def proposer_text(row: Mapping[str, Any]) -> str:
    """Which model proposed the phase's next parameters, and why, in plain words."""
    who = str(row.get("proposer") or "policy")
    if who == "safety_reset":
        return "safety reset: a peak passed the safety bound, back to the safe set"
    if who == "hold":
        return "held: the phase is in target (or not tuned)"
    m = row.get("model")
    if who == "best_set" and isinstance(m, Mapping):
        recent = m.get("recent_cost")
        since = (
            "most of the last 10 updates broke the safety bound"
            if recent is None
            else f"the median cost of the last 10 updates, {float(recent):.2f}, is more than "
            "twice it"
        )
        return (
            f"back to the best set this session walked (update {int(m['best_update'])}, "
            f"cost {float(m['best_cost']):.2f}): {since}, so the phases had drifted away "
            "from it"
        )
    if who != "session_model" or not isinstance(m, Mapping):
        return "this phase's learned policy (PICE)"
    head = (
        f"session model: a linear model of all phases' errors over the 12 parameters, fitted "
        f"on the latest {int(m['samples'])} updates"
        + (
            " and the virtual twin's map of every phase's errors over the 12 parameters"
            if m.get("prior_source") == "twin"
            else " and the pre-trained phases' population response"
            if m.get("prior")
            else ""
        )
        + f", moves the whole set (at most "
        f"{float(m['trust_radius_pct']):.0f} % of each range) because the phases are coupled"
    )
    if m.get("hinge"):
        head += (
            ", weighing every error beyond three quarters of its tolerance more so that the "
            "last ones out of target come in"
        )
    if m.get("policy_predicted_cost") is not None:
        head += (
            f", in place of the phase policies' step, which it predicts worse (cost "
            f"{float(m['fitted_cost']):.2f} -> {float(m['policy_predicted_cost']):.2f}; its "
            f"own step {float(m['predicted_cost']):.2f})"
        )
    if "predicted_peak_error_deg" in m:
        return (
            f"{head}; it predicts peak {float(m['fitted_peak_error_deg']):+.1f} -> "
            f"{float(m['predicted_peak_error_deg']):+.1f} deg, timing "
            f"{float(m['fitted_time_error_pct']):+.1f} -> "
            f"{float(m['predicted_time_error_pct']):+.1f} %"
        )
    return (
        f"{head}; it predicts this window's share of its cost (the cycle's band cost "
        f"and the windows' own) {float(m['fitted_weighted_cost']):.2f} -> "
        f"{float(m['predicted_weighted_cost']):.2f}"
    )


def q_value(h: np.ndarray, x: np.ndarray, u: np.ndarray) -> float:
    """[x; u]' H [x; u] (dimensionless cost-to-go without the constant term)."""
    z = np.concatenate([x, u])
    return float(z @ h @ z)


def _driver(x: list[float], features: str, in_target: bool) -> str:
    if in_target:
        return "none"
    if not state_kind(features).peak_timing or len(x) < 2:
        return "peak"
    return "peak" if abs(x[0]) >= abs(x[1]) else "timing"


def explain_phase(
    phase: str,
    row: Mapping[str, Any],
    current: Mapping[str, float],
    proposed: Mapping[str, float],
    h: np.ndarray | None,
) -> dict[str, Any]:
    """The explanation of one phase (see the module docstring); row is the phase's entry of
    the update that made the proposal."""
    x = [float(v) for v in (row.get("x") or [])]
    u = [float(v) for v in (row.get("u") or [])]
    params: list[dict[str, Any]] = []
    for n in PARAM_NAMES:
        a, b = float(current[n]), float(proposed[n])
        params.append(
            {"name": n, "unit": PARAM_UNITS[n], "current": a, "proposed": b, "change": b - a}
        )
    changed = any(abs(float(p["change"])) > 1e-12 for p in params)
    decrease: float | None = None
    by_model = row.get("proposer") in ("session_model", "best_set")  # no learned-Q effect
    if (
        h is not None
        and not by_model
        and x
        and len(u) == 3
        and np.shape(h) == (len(x) + 3, len(x) + 3)
    ):
        hx, xa, ua = np.asarray(h, dtype=np.float64), np.asarray(x), np.asarray(u)
        decrease = q_value(hx, xa, np.zeros(3)) - q_value(hx, xa, ua)
    status = str(row.get("status") or "")
    driver = _driver(x, str(row.get("features") or DEFAULT_STATE_KIND), bool(row.get("in_target")))
    return {
        "phase": phase,
        "status": status,
        "changed": changed,
        "params": params,
        "peak_error_deg": row.get("peak_error_deg"),
        "time_error_pct": row.get("time_error_pct"),
        "driver": driver,
        "driver_text": DRIVER_TEXT[driver],
        "predicted_cost_decrease": decrease,
        "learned": h is not None and bool(np.any(np.asarray(h) != 0.0)),
        "proposer": str(row.get("proposer") or "policy"),
        "proposer_text": proposer_text(row),
        "model": row.get("model"),
    }


def explain(
    phases_row: Mapping[str, Mapping[str, Any]],
    current: Mapping[str, Mapping[str, float]],
    proposed: Mapping[str, Mapping[str, float]],
    h_by_phase: Mapping[str, np.ndarray | None],
) -> dict[str, dict[str, Any]]:
    """explain_phase for every phase of a proposal."""
    return {
        p: explain_phase(p, phases_row.get(p) or {}, current[p], proposed[p], h_by_phase.get(p))
        for p in PHASES
    }
