"""Projections onto E = (PSD cone [x R_+]) intersected with a ball of radius delta.

In the svec basis (tuner.quadratic) the PSD projection is eigenvalue clipping. For any
closed convex cone K and a ball centred at the origin, proj_{K cap B}(y) = proj_B(proj_K(y))
(project onto the cone, then scale into the ball): that is exact, and is what proj_e does.
Dykstra's alternating algorithm is kept for the paper's method and as a cross-check.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from tuner.quadratic import n_basis, smat, svec

FloatArray = NDArray[np.float64]


def proj_psd(r: FloatArray, k: int) -> FloatArray:
    """Nearest point of the PSD cone to svec vector r (k x k matrices): clip eigenvalues."""
    m = smat(r, k)
    lam, q, info = lapack.dsyev(m)
    if info != 0:
        lam, q = np.linalg.eigh(m)
    return svec((q * np.maximum(lam, 0.0)) @ q.T)


def proj_ball(r: FloatArray, radius: float) -> FloatArray:
    """Nearest point of the closed ball of `radius` centred at 0."""
    nrm = float(np.linalg.norm(r))
    return r if nrm <= radius else r * (radius / nrm)


def proj_cone(r: FloatArray, k: int, constant: bool) -> FloatArray:
    """Projection onto PSD(k) (x R_+ for the constant entry when present)."""
    out = np.empty_like(r)
    nb = n_basis(k)
    out[:nb] = proj_psd(r[:nb], k)
    if constant:
        out[nb] = max(r[nb], 0.0)
    return out


def proj_e(r: FloatArray, k: int, radius: float, constant: bool = False) -> FloatArray:
    """Exact projection onto E = cone cap ball (cone projection, then scale into the ball)."""
    return proj_ball(proj_cone(r, k, constant), radius)


def dykstra(
    r: FloatArray,
    projections: Sequence[Callable[[FloatArray], FloatArray]],
    tol: float = 1e-12,
    max_cycles: int = 10_000,
) -> tuple[FloatArray, int]:
    """Dykstra's algorithm: nearest point of the intersection of convex sets.

    Args:
        r: the point to project.
        projections: projections onto each set, applied in this order every cycle.
        tol: stop when a full cycle moves the iterate by at most tol (absolute).
        max_cycles: cycle cap.

    Returns:
        (the projection, the number of cycles used).
    """
    x = np.array(r, dtype=np.float64)
    incr = [np.zeros_like(x) for _ in projections]
    for cycle in range(1, max_cycles + 1):
        x_old = x
        for i, proj in enumerate(projections):
            y = proj(x + incr[i])
            incr[i] = x + incr[i] - y
            x = y
        if float(np.linalg.norm(x - x_old)) <= tol:
            return x, cycle
    return x, max_cycles
