"""Decisions of one impedance update: transitions, learning, success, actions, clamping.

Split from app.session.engine so that each module holds one concept: engine.py runs the loop
and the controls; decide() turns one Observation and the parameters in force into a
records.Step. It never touches the engine: the engine applies step.params / step.proposed. The
only state it changes is that of the phase tuners it is given (their learners and histories),
which is what learning is.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.paramtext import changes, changes_text
from app.session import records
from app.session.observe import Observation
from app.session.phase_tuner import STALL_UPDATES, Pending, PhaseTuner
from plant.types import PHASES, ImpedanceParams, ParamBounds
from tuner.costs import action_to_delta, delta_to_action
from tuner.rules import in_target, safety_violation
from tuner.session_model import ModelStep, SessionModel

MODEL_HOLD_WEIGHT = 10.0
"""How much more the session model's proximal penalty weighs on a successful phase's
parameters than on a phase still out of target: it may move them (the phases are coupled)
but prefers the others."""


def decide(
    obs: Observation,
    tuners: Sequence[PhaseTuner],
    *,
    params: ImpedanceParams,
    safe: ImpedanceParams,
    bounds: ParamBounds,
    safety_bound_deg: float,
    approve_mode: bool,
    safety_reset: str = "phase",
    peak_offset_deg: Sequence[float] | None = None,
    model: SessionModel | None = None,
    model_every: int = 0,
    model_gate: bool = False,
    back_to: tuple[ImpedanceParams, dict[str, float | None]] | None = None,
) -> records.Step:
    """Transitions, learning, success, next action and clamped parameters.

    params is the set in force (that obs was walked under); step.params is the set to apply
    next, or, when approve_mode holds back a change, params again with step.proposed the change.
    safety_reset "phase" resets only a violating phase to the safe set (all phases when one
    violates again right after its own reset: coupling), "all" resets every phase.
    peak_offset_deg: (4,) the session target's peak offsets from the normative peaks in deg
    (tuner.target): obs's peak errors are from the target, the safety bound is measured from
    the normative peak, so a moved target never widens what the safety reset tolerates.

    model (with model_every > 0): the session's own linear model of every phase's errors over
    all 12 parameters (tuner.session_model); it learns from every update, and on every
    model_every-th update with no reset and a phase out of success it proposes the whole set
    in place of the phase policies, when it promises a gain. Such a step is no learner's
    action (recorded off-policy, never fed back online).

    model_gate: on the other updates the model judges the phase policies' step too (the
    pre-trained policy is a population's: the session's own evidence overrules it): when it
    predicts that step worse than keeping the set in force and its own step better, its own
    step is taken (gated_step).

    back_to: (the session's best walked set, why) when the engine found the session drifted
    away from it (tuner.rules.back_to_best): unless a safety reset acts, every phase still
    out of success goes back to its values there, in place of any other step (no learner's
    action: recorded off-policy). why (best_update, best_cost, recent_cost) is what the
    proposal panel shows.
    """
    off = [0.0] * len(PHASES) if peak_offset_deg is None else [float(v) for v in peak_offset_deg]
    step = records.Step(obs=obs)
    bad = violating(obs, safety_bound_deg, off)
    # A phase reset on the previous update that violates again: its own parameters were not
    # the cause (coupling), so every phase is reset.
    escalate = any(t.last_reset and t.name in bad for t in tuners)
    reset_of = {p: bool(bad) and (safety_reset == "all" or escalate or p in bad) for p in PHASES}
    reset = bool(bad)
    cur = params.to_array()
    xs, us = {}, {}
    for i, t in enumerate(tuners):
        pe, te = float(obs.peak_error_deg[i]), float(obs.time_error_frac[i])
        x = t.state(obs.reading(i))
        xs[t.name] = x
        step.policy_updated[t.name] = learn(
            t, x, step, reset_of[t.name], in_target(pe, te, t.tolerance)
        )
        if t.record_errors(pe, te):
            step.events.append(
                ("phase_success", t.name, f"{t.name} in target in 8 of the last 10 updates")
            )
        if t.stalled():
            assert t.learner is not None
            t.learner.reactivate(
                f"the deployed policy kept {t.name} outside the target set for "
                f"{STALL_UPDATES} updates"
            )
            t.stall = 0
            step.events.append(
                (
                    "learning_reactivated",
                    t.name,
                    f"{t.name} online learning reactivated: {t.learner.last_decision}",
                )
            )
        t.last_reset = reset_of[t.name]
        if reset_of[t.name] or not t.tune or t.learner is None or t.success:
            us[t.name] = np.zeros(3)
        else:
            us[t.name] = np.asarray(t.learner.act(x), dtype=np.float64)
    lo, hi = bounds.arrays()
    mstep = None
    seen = -1 if model is None else model.seen
    if model is not None:
        mstep = model_step(model, model_every, obs, tuners, cur, lo, hi, reset)
    new = policy_set(tuners, us, reset_of, cur, safe, lo, hi)
    gate: dict[str, float] | None = None
    judge = model_gate and model_every > 0 and not reset and mstep is None
    if model is not None and judge and model.seen > seen:  # this update is in the model
        mstep, gate = gated_step(model, tuners, cur, new, lo, hi)
    if back_to is not None and not reset:
        mstep = None
        keep = np.array([not t.tune or t.success for t in tuners])
        new = np.where(keep[:, None], cur, back_to[0].to_array())
        step.returned = dict(back_to[1])
    if mstep is not None:
        new = cur + mstep.dz.reshape(cur.shape) * (hi - lo)
    new = np.clip(new, lo, hi)
    nxt = ImpedanceParams.from_array(new)
    was_reset = [p for p in PHASES if reset_of[p]]
    for p in bad:
        e = float(obs.peak_error_deg[PHASES.index(p)]) + off[PHASES.index(p)]
        step.events.append(
            (
                "safety_reset",
                p,
                f"{p} peak error {e:+.1f} deg beyond the {safety_bound_deg:g} deg safety "
                f"bound: {reset_phrase(was_reset)} the safe set: "
                + (
                    changes_text(params, nxt, was_reset)
                    if changes(params, nxt, was_reset)
                    else "no value changed (already on it)"
                ),
            )
        )
    for i, t in enumerate(tuners):
        r = reset_of[t.name]
        on_policy = not r and t.tune and t.learner is not None and not t.success
        on_policy = on_policy and mstep is None and step.returned is None
        u = np.zeros(3) if r else np.asarray(delta_to_action(new[i] - cur[i], t.scaling))
        g = t.cost(xs[t.name], u)
        t.costs.append(g)
        sample = step.samples.get(t.name)
        if sample is not None:
            sample["u_next"] = u.tolist()
        t.pending = Pending(xs[t.name].tolist(), u.tolist(), g, not r, on_policy)
        step.x[t.name], step.u[t.name], step.g[t.name] = xs[t.name], u, g
    if mstep is not None:
        assert model is not None
        model.taken(mstep)
        step.model = model_record(mstep, tuners, model)
        step.model["prior"] = model.prior is not None
        if gate is not None:
            step.model["policy_predicted_cost"] = gate["policy_predicted_cost"]
    if approve_mode and not reset and nxt != params:
        step.params, step.proposed = params, nxt
    else:
        step.params = nxt
    step.tuners = tuners
    return step


def violating(
    obs: Observation, safety_bound_deg: float, peak_offset_deg: Sequence[float]
) -> list[str]:
    """The phases whose peak breaks the safety bound, measured from the normative peak (obs's
    peak errors are from the session target, which is peak_offset_deg (4,) deg away)."""
    return [
        p
        for i, p in enumerate(PHASES)
        if safety_violation(
            float(obs.peak_error_deg[i]) + float(peak_offset_deg[i]), safety_bound_deg
        )
    ]


def policy_set(
    tuners: Sequence[PhaseTuner],
    us: dict[str, np.ndarray],
    reset_of: dict[str, bool],
    cur: np.ndarray,
    safe: ImpedanceParams,
    lo: np.ndarray,
    hi: np.ndarray,
) -> np.ndarray:
    """The next set the phase policies (or a safety reset) give, before clamping: (4, 3)."""
    new = cur.copy()
    for i, t in enumerate(tuners):
        if reset_of[t.name]:
            new[i] = safe.to_array()[i]
            continue
        new[i] = cur[i] + action_to_delta(us[t.name], t.scaling)
        if t.learner is not None and t.learner.learning_active and not t.success:
            new[i] = reflect(new[i], lo[i], hi[i])
    return new


def gated_step(
    model: SessionModel,
    tuners: Sequence[PhaseTuner],
    cur: np.ndarray,
    proposed: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> tuple[ModelStep | None, dict[str, float] | None]:
    """The model's own step in place of the phase policies' proposed set, when the model
    predicts the policies' step to raise its fitted cost (tuner.session_model
    SessionModel.judge, SessionModel.cost) and its own step to lower it; (None, None) otherwise."""
    if all(t.success for t in tuners if t.tune):
        return None, None
    span = hi - lo
    dz = ((np.clip(proposed, lo, hi) - cur) / span).ravel()
    judged = model.judge(dz)
    if judged is None or judged[1] <= judged[0]:
        return None, None
    weight = np.repeat([MODEL_HOLD_WEIGHT if t.success else 1.0 for t in tuners], 3)
    free = np.repeat([t.tune for t in tuners], 3)
    m = model.propose(np.zeros(cur.size), np.ones(cur.size), weight, free)
    if m is None:
        return None, None
    return m, {"policy_predicted_cost": judged[1]}


def reset_phrase(phases: list[str]) -> str:
    """'STF went back to' or 'all 4 phases went back to' (the phases a safety reset reset)."""
    if len(phases) == len(PHASES):
        return "all 4 phases went back to"
    return f"{' and '.join(phases)} went back to"


def model_errors(obs: Observation, tuners: Sequence[PhaseTuner]) -> np.ndarray:
    """The session model's outputs: per phase, time state: peak error / its tolerance and
    timing error / its tolerance (|y| <= 1 is the session target's set); harmonic state: the
    window's state in normative-SD units."""
    out: list[float] = []
    for i, t in enumerate(tuners):
        out += t.kind.model_errors(obs.reading(i), t.tolerance)
    return np.asarray(out, dtype=np.float64)


def model_edge(tuners: Sequence[PhaseTuner]) -> list[bool] | None:
    """SessionModel.edge for these phases: the outputs that are errors in tolerance units (a
    (peak, timing) state, tuner.time_kind), on which the model's cost hinges at the
    tolerance's inner edge; None when no phase has such a state (the cost is ||y||^2, as it
    always was on the harmonic state)."""
    if not any(t.kind.peak_timing for t in tuners):
        return None
    return [bool(t.kind.peak_timing) for t in tuners for _ in range(t.kind.n_state)]


def model_step(
    model: SessionModel,
    every: int,
    obs: Observation,
    tuners: Sequence[PhaseTuner],
    cur: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    reset: bool,
) -> ModelStep | None:
    """Add this update to the model; the model's step when this update is one of its turns."""
    span = hi - lo
    y = model_errors(obs, tuners)
    if not np.all(np.isfinite(y)):
        return None
    model.add(((cur - lo) / span).ravel(), y)
    tuned = [t for t in tuners if t.tune]
    if every <= 0 or reset or model.seen % every or all(t.success for t in tuned):
        return None
    weight = np.repeat([MODEL_HOLD_WEIGHT if t.success else 1.0 for t in tuners], 3)
    free = np.repeat([t.tune for t in tuners], 3)  # a phase not tuned keeps its parameters
    return model.propose(np.zeros(cur.size), np.ones(cur.size), weight, free)


def model_record(
    m: ModelStep, tuners: Sequence[PhaseTuner], model: SessionModel
) -> dict[str, object]:
    """What the proposal panel shows of a model step (app.clinic.explain): the errors the
    model fits at the current set and those it predicts after the step, per phase, and its
    cost before and after (SessionModel.cost; `hinge`: whether errors near and past their
    tolerance weigh more in it)."""
    per: dict[str, dict[str, float]] = {}
    j = 0
    for t in tuners:
        n = t.kind.n_state
        per[t.name] = t.kind.model_text(m.fitted[j : j + n], m.predicted[j : j + n], t.tolerance)
        j += n
    return {
        "kind": "session_model",
        "samples": m.n_samples,
        "trust_radius_pct": 100.0 * m.radius,
        "fitted_cost": model.cost(m.fitted),
        "predicted_cost": model.cost(m.predicted),
        "hinge": model.edge is not None,
        "phases": per,
    }


def reflect(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Reflect values that leave [lo, hi] back inward by their excess (then clamp).

    Used for phases still learning: a clamped step is recorded as "no change" for that
    parameter, and exploration noise (SD 0.3) almost never reverses a saturated action, so
    a clamped policy stays parked at the bound (docs/research/tuning.md). A reflected step is a real
    move, recorded as the action actually taken.
    """
    out = np.where(v > hi, 2.0 * hi - v, v)
    out = np.where(out < lo, 2.0 * lo - out, out)
    return np.asarray(np.clip(out, lo, hi), dtype=np.float64)


def learn(
    t: PhaseTuner, x: np.ndarray, step: records.Step, reset: bool, hit: bool | None = None
) -> bool:
    """Complete the pending transition with x'; feed it to the learner when on-policy.

    hit: whether this update (x) is in the target set; False vetoes an early stop at the
    end of the learner's batch (tuner.online.OnlinePICE.observe).
    """
    p = t.pending
    if p is None:
        return False
    step.samples[t.name] = {
        "x": p.x,
        "u": p.u,
        "g": p.g,
        "x_next": x.tolist(),
        "u_next": None,
        "usable": p.usable,
    }
    if not (p.on_policy and t.learner is not None and t.tune):
        return False
    was_active = t.learner.learning_active
    updated = bool(
        t.learner.observe(
            np.asarray(p.x), np.asarray(p.u), p.g, x, safety_reset=reset, in_target=hit
        )
    )
    if updated:
        step.events.append(
            ("policy_update", t.name, f"{t.name} policy update {t.learner.policy_updates}")
        )
    if was_active and not t.learner.learning_active:
        step.events.append(
            (
                "early_stop",
                t.name,
                f"{t.name} online learning deactivated: {t.learner.last_decision}",
            )
        )
    elif not was_active and t.learner.learning_active:
        step.events.append(
            (
                "learning_reactivated",
                t.name,
                f"{t.name} online learning reactivated: {t.learner.last_decision}",
            )
        )
    return updated
