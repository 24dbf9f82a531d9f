"""Offline PICE (Algorithm 1) on LQ problems: optimal gain, harmonic-sized states, inputs."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tuner.lq import LQ, gain_of
from tuner.boxqp import BoxQPPolicy
from tuner.pice import (
    OnlineSolve,
    PICEConfig,
    Policy,
    Transitions,
    TunerInputError,
    evaluate,
    on_ball_edge,
    train_offline,
    zero_policy,
)

SYS = LQ()


@pytest.mark.parametrize("constant", [False, True])
def test_offline_policy_iteration_reaches_the_riccati_optimum(constant: bool) -> None:
    k_opt, h_opt = SYS.optimal()
    data = SYS.off_policy(135, np.random.default_rng(0))
    res = train_offline(data, PICEConfig(constant_feature=constant))
    assert res.converged and res.iterations <= 8
    assert all(e.converged and e.rel_residual <= 1e-8 for e in res.evaluations)
    assert np.abs(res.H - h_opt).max() <= 1e-9 * np.abs(h_opt).max()
    # the greedy box policy equals -K* x where -K* x lies inside the box
    x = np.random.default_rng(1).uniform(-0.3, 0.3, (20, 2))
    np.testing.assert_allclose(res.policy(x), -x @ k_opt.T, atol=1e-8)
    assert np.abs(SYS.b @ (gain_of(res.H, 2) - k_opt)).max() <= 1e-9


def test_noisy_data_pice_policy_cost_is_near_optimal() -> None:
    k_opt, _ = SYS.optimal()
    best = SYS.closed_loop_cost(k_opt)
    ratios = []
    for seed in range(5):
        data = SYS.off_policy(135, np.random.default_rng(seed), noise=0.02)
        res = train_offline(data, PICEConfig())
        assert np.linalg.eigvalsh(res.H).min() >= -1e-9
        ratios.append(SYS.closed_loop_cost(gain_of(res.H, 2)) / best)
    assert np.median(ratios) < 1.5


def test_harmonic_sized_state_works_with_pice() -> None:
    """n = 13 (N = 6 harmonics), m = 3: exact evaluation and policy iteration."""
    rng = np.random.default_rng(7)
    n, m = 13, 3
    a = 0.6 * np.linalg.qr(rng.normal(size=(n, n)))[0]
    b = rng.normal(0, 0.3, (n, m))
    sys_h = LQ(a=a, b=b, rs=0.5 * np.eye(n), ra=0.01 * np.eye(m), alpha=0.7)
    data = sys_h.off_policy(400, rng, x_range=0.3, u_range=0.5)
    cfg = PICEConfig(n_state=n, n_action=m, discount=0.7)
    _, h_opt = sys_h.optimal()
    res = train_offline(data, cfg)
    assert res.converged
    assert res.H.shape == (16, 16)
    assert np.abs(res.H - h_opt).max() <= 1e-8 * np.abs(h_opt).max()


def test_initial_policy_forms_and_determinism() -> None:
    data = SYS.off_policy(60, np.random.default_rng(2), noise=0.01)
    cfg = PICEConfig()
    a = train_offline(data, cfg)
    b = train_offline(data, cfg)
    assert a.H.tobytes() == b.H.tobytes() and a.iterations == b.iterations
    c = train_offline(data, cfg, initial_policy=a.H)
    d = train_offline(data, cfg, initial_policy=lambda x: np.zeros((np.atleast_2d(x).shape[0], 3)))
    assert c.converged and d.converged
    assert c.iterations <= a.iterations
    with pytest.raises(TunerInputError, match="initial_policy"):
        train_offline(data, cfg, initial_policy=np.eye(3))


def test_iteration_cap_and_projected_solver_option() -> None:
    data = SYS.off_policy(45, np.random.default_rng(3))
    res = train_offline(data, PICEConfig(max_policy_iterations=1))
    assert res.iterations == 1 and not res.converged
    cfg = PICEConfig(
        solver="projected", constant_feature=False, eval_tol=1e-7, max_policy_iterations=3
    )
    proj = train_offline(data, cfg)
    assert [e.solver for e in proj.evaluations] == ["projected"] * 3
    # each evaluation is the point the Newton solver certifies for the same policy and data
    pol: Policy = zero_policy(3)
    for e in proj.evaluations:
        ref = evaluate(data, pol, cfg, solver="newton")
        assert e.converged and ref.converged and ref.locally_unique
        assert np.abs(e.r - ref.r).max() <= 1e-3 * np.abs(ref.r).max()
        pol = BoxQPPolicy(e.H, cfg.n_state)
    # and the iteration reaches the Riccati optimum of the LQ problem
    _, h_opt = SYS.optimal()
    assert np.abs(proj.H - h_opt).max() <= 1e-3 * np.abs(h_opt).max()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"discount": 1.0}, "discount"),
        ({"solver": "magic"}, "solver"),
        ({"batch_size": 1}, "batch_size"),
        ({"ball_radius": 0.0}, "ball_radius"),
        ({"q_floor": (1.0, 0.5)}, "q_floor"),
        ({"q_floor": (1.0, 0.5, -0.01, 0.01, 0.01)}, "q_floor"),
    ],
)
def test_config_errors_name_the_field(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(TunerInputError, match=match):
        PICEConfig(**kwargs)  # type: ignore[arg-type]


def test_online_solve_errors_name_the_field() -> None:
    for kwargs, match in (
        ({"prox_growth": 0.5}, "online.prox_growth"),
        ({"prox_retries": -1}, "online.prox_retries"),
        ({"prox": -0.1}, "online.prox"),
    ):
        with pytest.raises(TunerInputError, match=match):
            OnlineSolve(**kwargs)


def test_a_config_stored_before_online_solve_reads_the_same() -> None:
    """A learner snapshot stores its config (tuner.online.OnlinePICE.state_dict); one stored
    with the flat online_* keys and the two fixed knobs reads as the same settings."""
    cfg = PICEConfig(q_floor=(1.0, 0.5, 0.01, 0.01, 0.01), online=OnlineSolve(prox_growth=1.0))
    assert PICEConfig.from_dict(cfg.to_dict()) == cfg
    flat = {k: v for k, v in cfg.to_dict().items() if k != "online"}
    flat |= {"online_step_budget": 32, "online_prox": 0.01, "online_prox_growth": 1.0,
             "online_prox_retries": 2, "offline_prox": 0.0,
             "projected_max_iter": 200_000}  # fmt: skip
    assert PICEConfig.from_dict(flat) == cfg


def test_transitions_errors_name_the_problem() -> None:
    x = np.zeros((4, 2))
    with pytest.raises(TunerInputError, match="NaN"):
        Transitions(x, np.zeros((4, 3)), np.array([0, 0, np.nan, 0]), x)
    with pytest.raises(TunerInputError, match="same number"):
        Transitions(x, np.zeros((3, 3)), np.zeros(4), x)
    with pytest.raises(TunerInputError, match="n_state"):
        train_offline(Transitions(x, np.zeros((4, 2)), np.zeros(4), x), PICEConfig())


FLOOR = (1.0, 0.5, 0.01, 0.01, 0.01)  # blkdiag(Rs, Ra) of SYS


def test_the_stage_cost_floor_keeps_an_exact_answer() -> None:
    """The true Q of a linear system is blkdiag(Rs, Ra) + alpha [A B]'P[A B]: above the
    floor, so on exact data the floored iteration reaches the same Riccati optimum."""
    _, h_opt = SYS.optimal()
    assert np.linalg.eigvalsh(h_opt - np.diag(FLOOR)).min() >= -1e-12  # rank n: on its edge
    data = SYS.off_policy(135, np.random.default_rng(0))
    res = train_offline(data, PICEConfig(q_floor=FLOOR))
    assert res.converged and all(e.converged for e in res.evaluations)
    assert np.abs(res.H - h_opt).max() <= 1e-9 * np.abs(h_opt).max()
    assert all(e.floor is not None for e in res.evaluations)


def test_the_stage_cost_floor_holds_where_the_psd_answer_falls_below_it() -> None:
    """Small noisy batches: the paper's H >= 0 answer has action curvature below Ra (a
    nearly flat Q, huge greedy gains); over the floor, H - blkdiag(Rs, Ra) stays PSD."""
    below = 0
    for seed in range(12):
        data = SYS.off_policy(15, np.random.default_rng(seed), noise=0.05)
        pol = zero_policy(3)
        psd = evaluate(data, pol, PICEConfig())
        fl = evaluate(data, pol, PICEConfig(q_floor=FLOOR))
        assert psd.converged and fl.converged
        assert np.linalg.eigvalsh(fl.H - np.diag(FLOOR)).min() >= -1e-9
        assert np.linalg.eigvalsh(fl.H[2:, 2:]).min() >= 0.01 - 1e-9
        below += int(np.linalg.eigvalsh(psd.H[2:, 2:]).min() < 0.01 - 1e-6)
    assert below >= 3  # the floor was active, not a no-op


def test_the_ball_bounds_the_distance_from_the_floor() -> None:
    data = SYS.off_policy(135, np.random.default_rng(3))
    ev = evaluate(data, zero_policy(3), PICEConfig(q_floor=FLOOR, ball_radius=0.5))
    assert ev.converged and ev.floor is not None
    assert on_ball_edge(ev.ball_r, 0.5)
    assert abs(float(np.linalg.norm(ev.ball_r)) - 0.5) <= 1e-9
    assert float(np.linalg.norm(ev.r)) > 1.0  # r itself carries the floor (||L|| = 1.12)
