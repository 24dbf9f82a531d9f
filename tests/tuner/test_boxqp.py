"""Box-QP policy improvement: exact (KKT, cvxpy), any m, singular and indefinite Huu."""

from __future__ import annotations

import itertools

import cvxpy as cp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tuner.boxqp import MAX_ENUM_ACTIONS, BoxQPPolicy


def _kkt_ok(huu: np.ndarray, lin: np.ndarray, u: np.ndarray, tol: float = 1e-8) -> bool:
    """KKT of min u'Huu u + 2 lin'u on [-1, 1]^m (sufficient for PSD Huu)."""
    grad = 2 * (huu @ u + lin)
    scale = 1 + np.abs(grad).max()
    for g, v in zip(grad, u, strict=True):
        if v >= 1 - 1e-12:
            ok = g <= tol * scale
        elif v <= -1 + 1e-12:
            ok = g >= -tol * scale
        else:
            ok = abs(g) <= tol * scale
        if not ok:
            return False
    return bool(np.all(np.abs(u) <= 1 + 1e-12))


def _cvx(huu: np.ndarray, lin: np.ndarray) -> tuple[np.ndarray, float]:
    u = cp.Variable(huu.shape[0])
    obj = cp.quad_form(u, cp.psd_wrap(huu)) + 2 * lin @ u
    prob = cp.Problem(cp.Minimize(obj), [u <= 1, u >= -1])
    prob.solve(solver=cp.CLARABEL)
    return np.asarray(u.value), float(prob.value)


def _obj(huu: np.ndarray, lin: np.ndarray, u: np.ndarray) -> float:
    return float(u @ huu @ u + 2 * lin @ u)


@pytest.mark.parametrize("m", [1, 2, 3, 4])
@pytest.mark.parametrize("kind", ["pd", "singular"])
def test_box_qp_is_optimal_against_cvxpy(m: int, kind: str) -> None:
    rng = np.random.default_rng(10 * m + (kind == "singular"))
    n = 2
    for _ in range(6):
        g = rng.normal(size=(n + m, n + m if kind == "pd" else max(1, m - 1)))
        h = g @ g.T
        pol = BoxQPPolicy(h, n)
        xs = rng.normal(0, 2.0, (5, n))
        us = pol(xs)
        for x, u in zip(xs, us, strict=True):
            lin = h[n:, :n] @ x
            assert _kkt_ok(h[n:, n:], lin, u)
            _, best = _cvx(h[n:, n:], lin)
            assert _obj(h[n:, n:], lin, u) <= best + 1e-7 * (1 + abs(best))


def test_clipping_the_unconstrained_minimiser_is_not_the_solution() -> None:
    huu = np.array([[1.0, 0.9], [0.9, 1.0]])
    lin = np.array([-2.0, -1.0])  # unconstrained minimiser (10.5, -10.5): far outside
    h = np.block([[np.eye(1), lin[None, :]], [lin[:, None], huu]])
    u = BoxQPPolicy(h, 1)(np.array([1.0]))
    clipped = np.clip(-np.linalg.solve(huu, lin), -1, 1)
    assert _obj(huu, lin, u) < _obj(huu, lin, clipped) - 1e-3
    assert _kkt_ok(huu, lin, u)


def test_indefinite_huu_gives_the_global_minimum() -> None:
    rng = np.random.default_rng(4)
    grid = np.array(list(itertools.product(np.linspace(-1, 1, 21), repeat=3)))
    for _ in range(10):
        g = rng.normal(size=(5, 5))
        h = (g + g.T) / 2  # indefinite
        pol = BoxQPPolicy(h, 2)
        x = rng.normal(size=2)
        u = pol(x)
        lin = h[2:, :2] @ x
        huu = h[2:, 2:]
        vals = np.einsum("bi,ij,bj->b", grid, huu, grid) + 2 * grid @ lin
        assert np.all(np.abs(u) <= 1)
        assert _obj(huu, lin, u) <= vals.min() + 1e-12


def test_zero_q_gives_zero_action_and_batches_match_single_calls() -> None:
    pol = BoxQPPolicy(np.zeros((5, 5)), 2)
    np.testing.assert_array_equal(pol(np.array([1.0, -2.0])), np.zeros(3))
    rng = np.random.default_rng(0)
    g = rng.normal(size=(5, 3))
    pol = BoxQPPolicy(g @ g.T, 2)
    xs = rng.normal(0, 3, (7, 2))
    batch = pol(xs)
    for i, x in enumerate(xs):
        np.testing.assert_allclose(pol(x), batch[i], atol=1e-12)
    with pytest.raises(ValueError, match="state has shape"):
        pol(np.zeros(3))


def test_large_m_uses_exact_active_set() -> None:
    m = MAX_ENUM_ACTIONS + 2
    rng = np.random.default_rng(2)
    for rank in (m + 2, m - 3):
        g = rng.normal(size=(2 + m, rank))
        h = g @ g.T
        pol = BoxQPPolicy(h, 2)
        for x in rng.normal(0, 3, (3, 2)):
            u = pol(x)
            lin = h[2:, :2] @ x
            _, best = _cvx(h[2:, 2:], lin)
            assert np.all(np.abs(u) <= 1)
            assert _obj(h[2:, 2:], lin, u) <= best + 1e-6 * (1 + abs(best))


@given(
    arrays(np.float64, (5, 5), elements=st.floats(-5, 5)),
    arrays(np.float64, (4, 2), elements=st.floats(-50, 50)),
    st.booleans(),
)
@settings(max_examples=80, deadline=None)
def test_actions_always_lie_in_the_box(g: np.ndarray, xs: np.ndarray, psd: bool) -> None:
    h = g @ g.T if psd else (g + g.T) / 2
    u = BoxQPPolicy(h, 2)(xs)
    assert u.shape == (4, 3) and np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)
    if psd:
        for x, ui in zip(xs, u, strict=True):
            assert _kkt_ok(h[2:, 2:], h[2:, :2] @ x, ui, tol=1e-6)
