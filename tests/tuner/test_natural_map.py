"""Newton's kernels: proj_E equals tuner.projection's, the Jacobian matches finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from tuner.natural_map import jacobian, nullity, project
from tuner.projection import proj_e
from tuner.quadratic import svec


@pytest.mark.parametrize("constant", [False, True])
@pytest.mark.parametrize("radius", [100.0, 2.0])
def test_project_and_jacobian(constant: bool, radius: float) -> None:
    rng = np.random.default_rng(7)
    d = 15 + int(constant)
    for _ in range(20):
        y = rng.standard_normal(d)
        p, info = project(y, 5, radius, constant)
        np.testing.assert_allclose(p, proj_e(y, 5, radius, constant), rtol=0, atol=1e-12)
        # At a generic point (distinct nonzero eigenvalues) proj_E is differentiable.
        jac = jacobian(y, p, info, 5, radius, constant)
        h = 1e-6
        fd = np.empty((d, d))
        for c in range(d):
            e = np.zeros(d)
            e[c] = h
            fd[:, c] = proj_e(y + e, 5, radius, constant) - proj_e(y - e, 5, radius, constant)
        np.testing.assert_allclose(jac, fd / (2 * h), rtol=0, atol=1e-6)


def test_psd_shortcuts_and_nullity() -> None:
    r = svec(np.diag([3.0, 2.0, 1.0, 0.0, 0.0]))  # rank 3: nullity 2, already in the cone
    p, info = project(r, 5, 1e6, False)
    assert nullity(r, 5) == 2 and info.n_neg == 2
    np.testing.assert_allclose(p, r, rtol=0, atol=1e-12)
    assert nullity(svec(np.eye(5)), 5) == 0
    z, zinfo = project(-svec(np.eye(5)), 5, 100.0, False)
    assert not z.any() and zinfo.n_neg == 5
    assert not jacobian(-svec(np.eye(5)), z, zinfo, 5, 100.0, False).any()
