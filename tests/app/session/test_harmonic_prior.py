"""The session model's prior for a harmonic phase started from a pre-trained policy: the
phase's stored response converted to the model's outputs by the kind's own scale
(StateKind.model_scale at the sim's nominal window fraction), on the phase's own block."""

from __future__ import annotations

import numpy as np

from app.pretrain import store_policy, train_phases
from app.session.learners import make_learners, model_prior
from app.session.specs import parse_spec
from app.storage.store import Store
from plant.types import PHASES, ParamBounds
from tuner.harmonic import NOMINAL_WINDOW_FRAC
from tuner.pice import Transitions
from tuner.state_registry import state_kind

BOUNDS = ParamBounds(
    lower=((1.0, 5.0, 0.0), (1.0, 0.0, 0.0), (0.1, 40.0, 0.0), (0.1, 0.0, 0.0)),
    upper=((8.0, 25.0, 0.2), (8.0, 15.0, 0.2), (2.0, 75.0, 0.1), (2.0, 30.0, 0.1)),
)


def _transitions(n: int, b: np.ndarray, seed: int) -> Transitions:
    """A harmonic phase's samples with the known mean response x_next - x = B u + noise."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, (n, 4))
    u = rng.normal(0.0, 0.5, (n, 3))
    xn = 0.8 * x + u @ b.T + rng.normal(0.0, 0.01, (n, 4))
    g = 0.5 * np.sum(xn**2, axis=1)
    return Transitions(x, u, g, xn)


def test_a_pretrained_harmonic_phase_gives_the_model_its_response(store: Store) -> None:
    b = np.array([[0.3, -0.1, 0.0], [0.0, 0.2, 0.1], [-0.2, 0.0, 0.4], [0.1, 0.1, 0.0]])
    phases, refused = train_phases({"SWE": _transitions(400, b, 0)}, features="harmonic")
    assert refused == {}
    pid = store_policy(store, phases, {"features": "harmonic"})
    spec = parse_spec(
        {
            "patient_id": "p",
            "phases": {
                p: {"features": "harmonic"}
                | ({"initial_policy": "pretrained", "policy_id": pid} if p == "SWE" else {})
                for p in PHASES
            },
        }
    )
    tuners = make_learners(store, spec, BOUNDS)
    prior = model_prior(store, spec, tuners, BOUNDS)
    assert prior is not None
    j0 = np.asarray(prior)
    assert j0.shape == (16, 12)
    i = PHASES.index("SWE")
    t = tuners[i]
    lo, hi = BOUNDS.arrays()
    resp = np.asarray(phases["SWE"]["response"])
    assert np.allclose(resp, b, atol=0.05)  # the stored response is the plant's
    scale = state_kind("harmonic").model_scale(t.scaling, t.tolerance, NOMINAL_WINDOW_FRAC[i])
    want = resp * scale[:, None] * ((hi[i] - lo[i]) / np.asarray(t.scaling.action))[None, :]
    block = j0[4 * i : 4 * i + 4, 3 * i : 3 * i + 3]
    assert np.allclose(block, want)
    rest = np.ones(j0.shape, dtype=bool)
    rest[4 * i : 4 * i + 4, 3 * i : 3 * i + 3] = False
    assert np.all(j0[rest] == 0.0)
