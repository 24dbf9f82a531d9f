"""Online PICE (Algorithm 2): batches, exploration, early stopping, state round trip."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from tests.tuner.lq import LQ, gain_of
from tuner.online import OnlinePICE
from tuner.pice import OnlineSolve, PICEConfig, TunerInputError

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
    """On-policy batches of 15, evaluated and discarded: Algorithm 2 converges like PI
    (the paper's exact evaluation: no proximal term, which would bias each evaluation
    towards the previous Q)."""
    cfg = PICEConfig(
        early_stop_cost=0.0, early_stop_confidence=0.999999, online=OnlineSolve(prox=0.0)
    )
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
    # online.prox 0: the paper's evaluation, so each update is the exact Q of its policy
    cfg = PICEConfig(
        solver="lstsq",
        early_stop_cost=0.0,
        early_stop_confidence=0.999999,
        online=OnlineSolve(prox=0.0),
    )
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


def _batch(rng: np.random.Generator, g: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    return [(rng.uniform(-0.05, 0.05, 2), rng.uniform(-1, 1, 3), g) for _ in range(15)]


def test_an_evaluation_on_the_ball_edge_is_never_deployed() -> None:
    """A cost the quadratic Q cannot carry inside ||H|| <= delta drives the solution onto the
    ball edge: the learner keeps its Q (and says why) instead of deploying it."""
    cfg = PICEConfig(
        early_stop_cost=0.0,
        early_stop_confidence=1 - 1e-12,
        online=OnlineSolve(step_budget=None, prox=0.0),
    )
    learner = OnlinePICE(cfg, rng=np.random.default_rng(0))
    h0 = learner.H.copy()
    rng = np.random.default_rng(3)
    updated = [learner.observe(x, u, g, x * 0.9) for x, u, g in _batch(rng, 50.0)]
    assert not any(updated) and learner.policy_updates == 0
    assert np.array_equal(learner.H, h0) and learner.refused_updates == 1
    assert learner.last_decision is not None and "ball edge" in learner.last_decision
    # the same batch with a cost it can carry is deployed
    ok = OnlinePICE(cfg, rng=np.random.default_rng(0))
    assert [ok.observe(x, u, 0.01 * float(x @ x), x * 0.9) for x, u, _ in _batch(rng, 0.0)][-1]
    assert ok.policy_updates == 1 and np.linalg.norm(ok.H) < 0.99 * cfg.ball_radius


def test_an_uncertified_evaluation_is_never_deployed() -> None:
    """With no solver steps left (budget 0) nothing is certified, so nothing is deployed."""
    cfg = PICEConfig(
        early_stop_cost=0.0, early_stop_confidence=1 - 1e-12, online=OnlineSolve(step_budget=0)
    )
    learner = OnlinePICE(cfg, rng=np.random.default_rng(0))
    rng = np.random.default_rng(4)
    assert not any(learner.observe(x, u, 0.01, x * 0.9) for x, u, _ in _batch(rng, 0.0))
    assert learner.policy_updates == 0 and learner.refused_uncertified == 1
    assert learner.last_decision is not None and "not certified" in learner.last_decision


def test_an_early_stop_is_ignored_while_the_latest_update_is_out_of_target() -> None:
    cfg = PICEConfig(early_stop_cost=10.0)  # the cost rule fires on every batch
    vetoed = OnlinePICE(cfg, rng=np.random.default_rng(0))
    plain = OnlinePICE(cfg, rng=np.random.default_rng(0))
    rng = np.random.default_rng(5)
    for x, u, _ in _batch(rng, 0.0):
        vetoed.observe(x, u, 0.01, x * 0.9, in_target=False)
        plain.observe(x, u, 0.01, x * 0.9, in_target=True)
    assert plain.learning_active is False and vetoed.learning_active is True
    assert vetoed.vetoed_stops == 1 and vetoed.policy_updates == 1


def test_offline_only_learner_never_updates_or_reactivates() -> None:
    learner = OnlinePICE(PICEConfig(), rng=np.random.default_rng(0), allow_learning=False)
    rng = np.random.default_rng(6)
    assert not any(learner.observe(x, u, 5.0, x, safety_reset=True) for x, u, _ in _batch(rng, 0))
    learner.reactivate("stall")
    assert learner.learning_active is False and learner.policy_updates == 0
    assert np.array_equal(learner.act(np.ones(2)), learner.greedy(np.ones(2)))  # no exploration


def _sim_batch() -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray, float, np.ndarray]]]:
    from pathlib import Path

    d = json.loads((Path(__file__).parent / "data" / "ball_edge_batch.json").read_text())
    rows = zip(d["x"], d["u"], d["g"], d["xn"], strict=True)
    return np.array(d["H"]), [(np.array(x), np.array(u), g, np.array(xn)) for x, u, g, xn in rows]


def test_a_ball_edge_evaluation_is_solved_again_nearer_the_current_q() -> None:
    """A batch recorded from a cohort session: at the proximal weight 0.01 its evaluation
    ends on the ||H|| = 100 edge and, refused, wastes 15 updates (the most common refusal on
    the cohort, docs/research/tuning.md, fix 8). The default retries with the weight x10: the
    solution is certified, inside the ball, and deployed. Without retries (growth 1) it is
    refused."""
    h0, batch = _sim_batch()
    base = PICEConfig(early_stop_cost=0.0, early_stop_confidence=1 - 1e-12)
    refused = OnlinePICE(dataclasses.replace(base, online=OnlineSolve(prox_growth=1.0)), H=h0)
    assert not any(refused.observe(*s) for s in batch)
    assert refused.refused_updates == 1 and "ball edge" in str(refused.last_decision)
    learner = OnlinePICE(base, H=h0)
    assert [learner.observe(*s) for s in batch][-1] and learner.policy_updates == 1
    assert np.linalg.norm(learner.H) < 0.99 * base.ball_radius
    assert not np.allclose(learner.H, h0)  # the data moved Q
    assert np.linalg.eigvalsh(learner.H).min() >= -1e-9


def test_the_retries_stay_inside_the_step_budget() -> None:
    """The first solve gets half the budget and each retry what is left, so an online
    update never takes more Newton steps than PICEConfig.online.step_budget."""
    import tuner.online as online_mod

    h0, batch = _sim_batch()
    steps: list[int] = []
    original = online_mod.evaluate

    def recording(*args: object, **kwargs: object) -> object:
        ev = original(*args, **kwargs)  # type: ignore[arg-type]
        steps.append(ev.iterations)
        return ev

    for budget in (2, 7, 32):
        steps.clear()
        cfg = PICEConfig(
            early_stop_cost=0.0,
            early_stop_confidence=1 - 1e-12,
            online=OnlineSolve(step_budget=budget),
        )
        online_mod.evaluate = recording  # type: ignore[assignment]
        try:
            learner = OnlinePICE(cfg, H=h0)
            for s in batch:
                learner.observe(*s)
        finally:
            online_mod.evaluate = original
        assert steps and sum(steps) <= budget and steps[0] <= budget // 2
