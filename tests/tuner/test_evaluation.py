"""PICE policy evaluation against exact LQ answers (scipy Lyapunov), certificates, solvers."""

from __future__ import annotations

import numpy as np
import pytest

from tests.tuner.lq import LQ
from tuner.evaluation import (
    lstd_system,
    natural_residual,
    solve_lstsq,
    solve_newton,
    solve_projected,
)
from tuner.pice import PICEConfig, evaluate
from tuner.projection import proj_e
from tuner.quadratic import quad_features, svec

SYS = LQ()
K0 = np.array([[0.5, 0.1], [-0.3, 0.4], [0.2, -0.2]])


def _linear(k: np.ndarray):  # type: ignore[no-untyped-def]
    return lambda x: np.clip(-np.atleast_2d(x) @ k.T, -1, 1)


@pytest.mark.parametrize("constant", [False, True])
def test_evaluation_recovers_exact_q_from_noise_free_off_policy_samples(constant: bool) -> None:
    data = SYS.off_policy(135, np.random.default_rng(0))
    cfg = PICEConfig(constant_feature=constant)
    ev = evaluate(data, _linear(K0), cfg)
    exact = SYS.q_of_gain(K0)
    assert ev.converged and ev.rel_residual <= 1e-10
    assert np.abs(ev.H - exact).max() <= 1e-9 * np.abs(exact).max()
    assert abs(ev.constant) <= 1e-9


def test_off_policy_reading_of_the_importance_weights() -> None:
    """u' = pi(x') (weight 1) evaluates the target; recorded next actions would not."""
    rng = np.random.default_rng(1)
    data = SYS.off_policy(135, rng)
    pol = _linear(K0)
    exact = SYS.q_of_gain(K0)
    right = evaluate(data, pol, PICEConfig(constant_feature=False))
    assert np.abs(right.H - exact).max() <= 1e-9 * np.abs(exact).max()
    # Using the behaviour's (random) next actions instead evaluates something else.
    u_rec = rng.uniform(-0.5, 0.5, data.u.shape)
    a, b = lstd_system(data.x, data.u, data.g, data.x_next, u_rec, 0.9)
    wrong = solve_newton(a, b, 5)
    assert np.abs(wrong.H - exact).max() > 0.05 * np.abs(exact).max()
    # A literal indicator delta(u'_recorded == pi(x')) is zero for every sample: no data.
    assert not np.any(np.all(u_rec == pol(data.x_next), axis=1))


def test_certificate_is_the_natural_residual_and_the_vi_holds() -> None:
    data = SYS.on_policy(K0, 15, np.random.default_rng(3), noise=0.05)
    cfg = PICEConfig(constant_feature=False)
    ev = evaluate(data, _linear(K0), cfg)
    a, b = lstd_system(data.x, data.u, data.g, data.x_next, _linear(K0)(data.x_next), 0.9)
    assert ev.residual == pytest.approx(natural_residual(a, b, ev.r, 5, 100.0, False))
    assert ev.converged
    # (A r - b)'(r' - r) >= 0 for points r' of E
    rng = np.random.default_rng(0)
    w = a @ ev.r - b
    for _ in range(200):
        g = rng.normal(size=(5, rng.integers(1, 6)))
        rp = proj_e(svec(g @ g.T) * rng.uniform(0, 30), 5, 100.0)
        assert w @ (rp - ev.r) >= -1e-9 * (1 + np.linalg.norm(w) * np.linalg.norm(rp - ev.r))


def test_pice_stays_psd_where_lstd_q_does_not() -> None:
    lstd_indefinite = 0
    for seed in range(12):
        data = SYS.on_policy(K0, 15, np.random.default_rng(100 + seed), explore=0.3, noise=0.1)
        cfg = PICEConfig()
        pice = evaluate(data, _linear(K0), cfg)
        lstd = evaluate(data, _linear(K0), cfg, solver="lstsq")
        assert np.linalg.eigvalsh(pice.H).min() >= -1e-9
        assert pice.constant >= 0.0 and np.linalg.norm(pice.r) <= cfg.ball_radius * (1 + 1e-12)
        lstd_indefinite += int(np.linalg.eigvalsh(lstd.H).min() < -1e-6)
    assert lstd_indefinite >= 3


def test_paper_projected_iteration_agrees_with_newton() -> None:
    data = SYS.off_policy(45, np.random.default_rng(5))
    pol = _linear(K0)
    a, b = lstd_system(data.x, data.u, data.g, data.x_next, pol(data.x_next), 0.9)
    newton = solve_newton(a, b, 5)
    proj = solve_projected(a, b, 5, tol=1e-7, max_iter=20_000)
    assert proj.converged and proj.solver == "projected"
    assert np.linalg.norm(proj.r - newton.r) <= 1e-3 * np.linalg.norm(newton.r)
    assert newton.iterations < 30 < proj.iterations


def test_degenerate_data_is_reported_not_hidden() -> None:
    """Without exploration (u = -Kx exactly) the 15 features have rank 3: H is not identified."""
    x = np.random.default_rng(0).uniform(-1, 1, (30, 2))
    u = -x @ K0.T
    assert np.linalg.matrix_rank(quad_features(np.hstack([x, u]))) == 3
    x_next = x @ SYS.a.T + u @ SYS.b.T
    a, b = lstd_system(x, u, SYS.cost(x, u), x_next, -x_next @ K0.T, 0.9)
    assert not solve_lstsq(a, b, 5).locally_unique
    ev = solve_newton(a, b, 5)
    assert not ev.locally_unique
