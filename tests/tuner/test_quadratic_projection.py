"""svec basis round trips; PSD / ball / intersection projections and Dykstra (hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tuner.projection import dykstra, proj_ball, proj_cone, proj_e, proj_psd
from tuner.quadratic import n_basis, q_value, quad_features, smat, split_r, svec

FIN = st.floats(-10, 10, allow_nan=False, allow_infinity=False)


def sym(k: int) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, (k, k), elements=FIN).map(lambda m: (m + m.T) / 2)


@given(st.integers(1, 7).flatmap(sym))
@settings(max_examples=60, deadline=None)
def test_svec_round_trip_and_isometry(h: np.ndarray) -> None:
    r = svec(h)
    assert r.shape == (n_basis(h.shape[0]),)
    np.testing.assert_allclose(smat(r), h, atol=1e-12)
    assert np.linalg.norm(r) == np_approx(np.linalg.norm(h, "fro"))


def np_approx(v: float) -> object:
    import pytest

    return pytest.approx(v, rel=1e-12, abs=1e-12)


@given(
    st.integers(1, 6).flatmap(lambda k: st.tuples(sym(k), arrays(np.float64, (4, k), elements=FIN)))
)
@settings(max_examples=60, deadline=None)
def test_features_give_the_quadratic_form(hz: tuple[np.ndarray, np.ndarray]) -> None:
    h, z = hz
    k = h.shape[0]
    phi = quad_features(z)
    np.testing.assert_allclose(
        phi @ svec(h), np.einsum("bi,ij,bj->b", z, h, z), atol=1e-8, rtol=1e-10
    )
    phic = quad_features(z, constant=True)
    r = np.append(svec(h), 2.5)
    hh, c = split_r(r, k, True)
    np.testing.assert_allclose(
        phic @ r, np.einsum("bi,ij,bj->b", z, hh, z) + c, atol=1e-8, rtol=1e-10
    )
    if k > 1:
        q = q_value(h, z[:, :1], z[:, 1:])
        np.testing.assert_allclose(q, phi @ svec(h), atol=1e-8, rtol=1e-10)


def _random_points_of_e(
    rng: np.random.Generator, k: int, radius: float, count: int
) -> list[np.ndarray]:
    out = []
    for _ in range(count):
        g = rng.normal(size=(k, rng.integers(1, k + 1)))
        r = svec(g @ g.T)
        out.append(r * min(1.0, radius / np.linalg.norm(r)) * rng.uniform(0, 1))
    return out


@given(st.integers(2, 5).flatmap(sym), st.floats(0.5, 50), st.integers(0, 2**31))
@settings(max_examples=60, deadline=None)
def test_projection_onto_e_is_exact(h: np.ndarray, radius: float, seed: int) -> None:
    k = h.shape[0]
    y = svec(h)
    p = proj_e(y, k, radius)
    # in both sets
    assert np.linalg.eigvalsh(smat(p)).min() >= -1e-9
    assert np.linalg.norm(p) <= radius * (1 + 1e-12)
    # idempotent
    np.testing.assert_allclose(proj_e(p, k, radius), p, atol=1e-9)
    # nearest point: the obtuse-angle criterion <y - p, q - p> <= 0 for all q in E
    rng = np.random.default_rng(seed)
    for q in _random_points_of_e(rng, k, radius, 20):
        assert float((y - p) @ (q - p)) <= 1e-7 * (1 + np.linalg.norm(y))
    # PSD part alone
    pp = proj_psd(y, k)
    assert np.linalg.eigvalsh(smat(pp)).min() >= -1e-9
    np.testing.assert_allclose(proj_psd(pp, k), pp, atol=1e-9)


@given(st.integers(2, 4).flatmap(sym), st.floats(0.5, 20))
@settings(max_examples=40, deadline=None)
def test_dykstra_matches_exact_projection(h: np.ndarray, radius: float) -> None:
    k = h.shape[0]
    y = svec(h)
    exact = proj_e(y, k, radius)
    psd_first, cycles = dykstra(y, [lambda v: proj_psd(v, k), lambda v: proj_ball(v, radius)])
    np.testing.assert_allclose(psd_first, exact, atol=1e-9)
    ball_first, _ = dykstra(
        y, [lambda v: proj_ball(v, radius), lambda v: proj_psd(v, k)], tol=1e-13
    )
    np.testing.assert_allclose(ball_first, exact, atol=1e-6)
    assert cycles <= 3  # PSD first: exact after one cycle (plus the confirming one)


def test_constant_feature_cone_and_ball() -> None:
    y = np.append(svec(np.diag([-1.0, 2.0])), -3.0)
    p = proj_cone(y, 2, constant=True)
    np.testing.assert_allclose(p, np.append(svec(np.diag([0.0, 2.0])), 0.0))
    q = proj_e(np.append(svec(np.diag([3.0, 4.0])), 12.0), 2, 6.5, constant=True)
    assert np.linalg.norm(q) == np_approx(6.5)
