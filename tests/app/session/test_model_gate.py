"""The session model's gate on the phase policies' step (app.session.decide.gated_step):
the session's own evidence overrules a policy step it predicts worse, and only that."""

from __future__ import annotations

import numpy as np

from app.clinic.explain import proposer_text
from app.session.decide import gated_step, model_edge
from app.session.phase_tuner import PhaseTuner
from plant.types import PHASES
from tuner.session_model import SessionModel


def _setup(seed: int) -> tuple[SessionModel, list[PhaseTuner], np.ndarray, np.ndarray]:
    """A model fitted on 20 noise-free samples of a coupled linear plant y = A z + b (8
    errors over 12 parameters in range fractions), the four phase tuners, and the plant."""
    rng = np.random.default_rng(seed)
    a = rng.normal(0.0, 4.0, (8, 12))
    b = -a @ rng.uniform(0.3, 0.7, 12) + 3.0  # out of target near the middle
    m = SessionModel()
    for _ in range(20):
        z = rng.uniform(0.2, 0.8, 12)
        m.add(z, a @ z + b)
    tuners = [PhaseTuner.build(p, True, "time", None) for p in PHASES]
    return m, tuners, a, b


def _bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = np.tile([0.5, 0.0, 0.01], (4, 1))
    return lo, lo + np.tile([4.0, 60.0, 0.2], (4, 1))


def test_a_policy_step_the_model_predicts_worse_is_replaced_by_the_models_own() -> None:
    m, tuners, a, b = _setup(1)
    lo, hi = _bounds()
    z0 = np.asarray(m.z[-1])
    cur = lo + z0.reshape(4, 3) * (hi - lo)
    y0 = a @ z0 + b
    worse = 0.05 * np.sign(a.T @ y0)  # up the gradient of ||y||^2: predicted worse
    proposed = cur + worse.reshape(4, 3) * (hi - lo)
    step, gate = gated_step(m, tuners, cur, proposed, lo, hi)
    assert step is not None and gate is not None
    fitted = float(step.fitted @ step.fitted)
    assert gate["policy_predicted_cost"] > fitted > float(step.predicted @ step.predicted)
    z1 = z0 + step.dz
    assert np.all(z1 >= 0.0) and np.all(z1 <= 1.0)  # inside the bounds
    y1 = a @ z1 + b
    assert float(y1 @ y1) < float(y0 @ y0)  # and truly better on the plant
    text = proposer_text(
        {
            "proposer": "session_model",
            "model": {
                "samples": step.n_samples,
                "trust_radius_pct": 100 * step.radius,
                "fitted_cost": fitted,
                "predicted_cost": float(step.predicted @ step.predicted),
                "policy_predicted_cost": gate["policy_predicted_cost"],
                "fitted_weighted_cost": 0.3,
                "predicted_weighted_cost": 0.1,
            },
        }
    )
    assert "in place of the phase policies' step, which it predicts worse" in text


def test_a_policy_step_the_model_predicts_better_is_kept() -> None:
    m, tuners, a, b = _setup(2)
    lo, hi = _bounds()
    z0 = np.asarray(m.z[-1])
    cur = lo + z0.reshape(4, 3) * (hi - lo)
    better = -0.01 * np.sign(a.T @ (a @ z0 + b))  # down the gradient
    proposed = cur + better.reshape(4, 3) * (hi - lo)
    assert gated_step(m, tuners, cur, proposed, lo, hi) == (None, None)


def test_no_gate_without_a_model_or_when_every_tuned_phase_succeeded() -> None:
    m, tuners, a, b = _setup(3)
    lo, hi = _bounds()
    z0 = np.asarray(m.z[-1])
    cur = lo + z0.reshape(4, 3) * (hi - lo)
    proposed = cur + (0.05 * np.sign(a.T @ (a @ z0 + b))).reshape(4, 3) * (hi - lo)
    young = SessionModel()
    young.add(z0, a @ z0 + b)  # one sample: no fit yet
    assert young.judge(np.zeros(12)) is None
    assert gated_step(young, tuners, cur, proposed, lo, hi) == (None, None)
    for t in tuners:
        t.success = True
    assert gated_step(m, tuners, cur, proposed, lo, hi) == (None, None)


def test_the_hinge_is_on_the_time_states_tolerance_outputs_only() -> None:
    """The model's cost hinges on errors in tolerance units (the time state's peak and
    timing); on the harmonic state (normative-SD units) it stays ||y||^2."""
    time = [PhaseTuner.build(p, True, "time", None) for p in PHASES]
    assert model_edge(time) == [True] * 8
    harmonic = [PhaseTuner.build(p, True, "harmonic", None) for p in PHASES]
    assert model_edge(harmonic) is None
