"""Online PICE (Algorithm 2): batches, exploration, early stopping, state round trip."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.tuner.lq import LQ, gain_of
from tuner.online import OnlinePICE
from tuner.pice import PICEConfig, TunerInputError

SYS = LQ()


def _run(learner: OnlinePICE, steps: int, rng: np.random.Generator, x: np.ndarray) -> list[bool]:
    flags = []
    for _ in range(steps):
        u = learner.act(x)
        xn = SYS.a @ x + SYS.b @ u + rng.normal(0, 0.02, 2)
        flags.append(learner.observe(x, u, float(SYS.cost(x[None], u[None])[0]), xn))
        x = xn if np.linalg.norm(xn) > 0.1 else rng.uniform(-1, 1, 2)
    return flags


def test_noise_free_online_iteration_reaches_the_optimum() -> None:
    """On-policy batches of 15, evaluated and discarded: Algorithm 2 converges like PI."""
    cfg = PICEConfig(early_stop_cost=0.0, early_stop_confidence=0.999999)
    learner = OnlinePICE(cfg, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    x = np.array([0.3, -0.2])
    flags = []
    for _ in range(120):
        u = learner.act(x)
        xn = SYS.a @ x + SYS.b @ u
        flags.append(learner.observe(x, u, float(SYS.cost(x[None], u[None])[0]), xn))
        x = xn if np.linalg.norm(xn) > 0.05 else rng.uniform(-0.3, 0.3, 2)
    assert [i for i, f in enumerate(flags) if f] == list(range(14, 120, 15))
    _, h_opt = SYS.optimal()
    assert np.abs(learner.H - h_opt).max() <= 1e-6 * np.abs(h_opt).max()


def test_noisy_online_learning_finds_a_good_policy() -> None:
    k_opt, _ = SYS.optimal()
    learner = OnlinePICE(PICEConfig(early_stop_cost=0.0), rng=np.random.default_rng(0))
    best = np.inf
    rng = np.random.default_rng(1)
    x = np.array([0.8, -0.6])
    for _ in range(150):
        u = learner.act(x)
        xn = SYS.a @ x + SYS.b @ u + rng.normal(0, 0.02, 2)
        if learner.observe(x, u, float(SYS.cost(x[None], u[None])[0]), xn):
            assert np.linalg.eigvalsh(learner.H).min() >= -1e-9
            best = min(best, SYS.closed_loop_cost(gain_of(learner.H + 1e-9 * np.eye(5), 2)))
        x = xn if np.linalg.norm(xn) > 0.1 else rng.uniform(-1, 1, 2)
    assert learner.policy_updates >= 3
    assert best < 1.3 * SYS.closed_loop_cost(k_opt)


def test_actions_stay_in_the_box_and_exploration_only_while_learning() -> None:
    learner = OnlinePICE(
        PICEConfig(exploration_std=2.0), rng=np.random.default_rng(0), H=10 * np.eye(5)
    )
    x = np.array([3.0, -3.0])
    acts = np.array([learner.act(x) for _ in range(50)])
    assert np.all(np.abs(acts) <= 1.0) and acts.std(axis=0).min() > 0.1
    learner.learning_active = False
    np.testing.assert_array_equal(learner.act(x), learner.greedy(x))


def test_early_stop_deactivates_and_high_cost_reactivates() -> None:
    cfg = PICEConfig()
    learner = OnlinePICE(cfg, rng=np.random.default_rng(0))
    x = np.array([0.05, 0.02])
    u = np.zeros(3)
    for _ in range(15):  # mean cost far below 0.043
        assert not learner.observe(x, u, 0.01, x)
    assert not learner.learning_active and learner.policy_updates == 0
    assert learner.last_decision is not None and "deactivated" in learner.last_decision
    for _ in range(15):  # flat, high cost window
        learner.observe(x, u, 0.5, x)
    assert learner.learning_active and "reactivated" in (learner.last_decision or "")
    learner.learning_active = False
    learner.observe(x, u, 0.5, x, safety_reset=True)
    assert learner.learning_active and "safety" in (learner.last_decision or "")
    learner.reactivate("clinician asked")
    assert learner.last_decision == "reactivated: clinician asked"


def test_falling_cost_stops_by_slope_unless_a_reset_happened() -> None:
    x = np.array([0.5, 0.2])
    for reset, active in ((False, False), (True, True)):
        learner = OnlinePICE(PICEConfig(), rng=np.random.default_rng(0))
        for i in range(15):
            learner.observe(
                x + 0.01 * i, 0.1 * np.ones(3), 1.0 - 0.05 * i, x, safety_reset=reset and i == 3
            )
        assert learner.learning_active is active


def test_state_dict_round_trip_resumes_bit_for_bit() -> None:
    cfg = PICEConfig(early_stop_cost=0.0)
    a = OnlinePICE(cfg, rng=np.random.default_rng(5))
    _run(a, 37, np.random.default_rng(6), np.array([0.7, 0.4]))
    blob = json.dumps(a.state_dict())
    b = OnlinePICE.from_state_dict(json.loads(blob))
    assert b.policy_updates == a.policy_updates and b.H.tobytes() == a.H.tobytes()
    ra, rb = np.random.default_rng(9), np.random.default_rng(9)
    fa = _run(a, 40, ra, np.array([0.3, -0.2]))
    fb = _run(b, 40, rb, np.array([0.3, -0.2]))
    assert fa == fb and a.H.tobytes() == b.H.tobytes()
    assert a.state_dict() == b.state_dict()


def test_pretrained_start_and_bad_input() -> None:
    h = np.diag([1.0, 1.0, 0.1, 0.1, 0.1])
    learner = OnlinePICE(PICEConfig(), H=h)
    np.testing.assert_allclose(learner.H, h)
    with pytest.raises(TunerInputError, match="H"):
        OnlinePICE(PICEConfig(), H=np.eye(4))
    with pytest.raises(TunerInputError, match="x must be finite"):
        learner.observe(np.array([np.nan, 0.0]), np.zeros(3), 0.1, np.zeros(2))
    with pytest.raises(TunerInputError, match="u must"):
        learner.observe(np.zeros(2), np.zeros(2), 0.1, np.zeros(2))
    with pytest.raises(TunerInputError, match="version"):
        OnlinePICE.from_state_dict({"version": 99})


def test_online_lspi_baseline_uses_the_same_interface() -> None:
    """LSPI (unconstrained LSTD-Q) in the online loop: on noise-free data every batch's update
    is the exact Q of the greedy policy it evaluated (discrete Lyapunov equation), so the
    updates are policy iteration and reach the Riccati optimum."""
    cfg = PICEConfig(solver="lstsq", early_stop_cost=0.0, early_stop_confidence=0.999999)
    learner = OnlinePICE(cfg, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    x = np.array([0.3, -0.2])
    gain, updates = np.zeros((3, 2)), []  # the zero policy first
    _, h_opt = SYS.optimal()
    for step in range(60):
        u = learner.act(x)
        xn = SYS.a @ x + SYS.b @ u
        if learner.observe(x, u, float(SYS.cost(x[None], u[None])[0]), xn):
            updates.append(step)
            h_exact = SYS.q_of_gain(gain)
            assert np.abs(learner.H - h_exact).max() <= 1e-9 * np.abs(h_exact).max()
            gain = gain_of(learner.H, 2)
        x = xn if np.linalg.norm(xn) > 0.05 else rng.uniform(-0.3, 0.3, 2)
    assert updates == [14, 29, 44, 59] and learner.policy_updates == 4
    assert np.abs(learner.H - h_opt).max() <= 1e-9 * np.abs(h_opt).max()


def test_harmonic_sized_online_learner_updates() -> None:
    """n = 13 (6 harmonics): one batch of 140 > 136 unknowns gives a PSD update."""
    rng = np.random.default_rng(0)
    n = 13
    a = 0.6 * np.linalg.qr(rng.normal(size=(n, n)))[0]
    b = rng.normal(0, 0.3, (n, 3))
    learner = OnlinePICE(PICEConfig(n_state=n, batch_size=140), rng=np.random.default_rng(1))
    x = rng.normal(0, 0.5, n)
    flags = []
    for _ in range(140):
        u = learner.act(x)
        xn = a @ x + b @ u + rng.normal(0, 0.05, n)
        flags.append(learner.observe(x, u, 0.5 * float(x @ x) + 0.01 * float(u @ u), xn))
        x = xn
    assert flags[-1] and learner.policy_updates == 1
    assert learner.H.shape == (16, 16) and np.linalg.eigvalsh(learner.H).min() >= -1e-9
