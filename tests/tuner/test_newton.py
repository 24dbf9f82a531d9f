"""Semismooth Newton on 15-sample on-policy batches: certified, deterministic, ball-aware."""

from __future__ import annotations

import numpy as np

from tests.tuner.lq import LQ
from tuner.evaluation import lstd_system, natural_residual, solve_newton
from tuner.projection import proj_e
from tuner.quadratic import svec

SYS = LQ()
K0 = np.array([[0.5, 0.1], [-0.3, 0.4], [0.2, -0.2]])


def _batch(seed: int) -> tuple[np.ndarray, np.ndarray]:
    data = SYS.on_policy(K0, 15, np.random.default_rng(seed), explore=0.3, noise=0.05)
    u_next = np.clip(-data.x_next @ K0.T, -1, 1)
    return lstd_system(data.x, data.u, data.g, data.x_next, u_next, 0.9)


def test_small_on_policy_batches_are_certified_and_reproducible() -> None:
    """15 samples for 15 unknowns: A_hat is ill-conditioned and often not monotone."""
    nonmonotone = 0
    for seed in range(30):
        a, b = _batch(seed)
        nonmonotone += int(np.linalg.eigvalsh(0.5 * (a + a.T)).min() < 0.0)
        ev = solve_newton(a, b, 5, r0=svec(SYS.q_of_gain(K0)))
        assert ev.converged, seed
        res = natural_residual(a, b, ev.r, 5, 100.0, False)
        assert res <= 1e-10 * max(np.linalg.norm(ev.r), np.linalg.norm(b))
        assert np.linalg.eigvalsh(ev.H).min() >= -1e-9
        again = solve_newton(a, b, 5, r0=svec(SYS.q_of_gain(K0)))
        assert np.array_equal(again.r, ev.r) and again.iterations == ev.iterations
    assert nonmonotone >= 10


def test_solution_on_the_ball_boundary() -> None:
    """F(r) = eps r - b: the solution is proj_E(b / eps), here with ||.|| = radius."""
    g = np.random.default_rng(4).normal(size=(5, 5))
    b = svec(g @ g.T - 2.0 * np.eye(5))
    for constant in (False, True):
        bb = np.append(b, 1.0) if constant else b
        a = 1e-3 * np.eye(bb.shape[0])
        ev = solve_newton(a, bb, 5, radius=10.0, constant=constant)
        exact = proj_e(bb / 1e-3, 5, 10.0, constant)
        assert ev.converged and abs(np.linalg.norm(ev.r) - 10.0) <= 1e-9
        assert np.allclose(ev.r, exact, rtol=0, atol=1e-9)


def test_batches_the_single_start_solver_missed_are_certified() -> None:
    """Seeds where Newton from 0 / LSTD / r0 with a projected fallback stayed uncertified
    (relative natural residual 1e-6..1e-3 after 1200 steps) before the start portfolio."""
    for seed in (47, 267, 295):
        a, b = _batch(seed)
        ev = solve_newton(a, b, 5, r0=np.zeros(15))
        assert ev.converged, seed
        assert natural_residual(a, b, ev.r, 5, 100.0, False) <= 1e-10 * max(
            np.linalg.norm(ev.r), np.linalg.norm(b)
        )
