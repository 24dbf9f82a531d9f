"""Projected iterations for the PICE variational inequality.

solve_projected is the paper's method (Li et al. 2022, eqs. 21-23): r <- proj_E[r - g_j
(A r - b)] with steps g_j ~ 1/j and Dykstra's algorithm for the projection onto the
intersection; it is kept to reproduce the paper and needs >= 1e5 iterations on problems of
this size. projected_fixed is the fixed-step variant with the exact projection that the
Newton solver uses as its last resort.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tuner.projection import dykstra, proj_ball, proj_cone, proj_e
from tuner.vi import Evaluation, finish, natural_residual

FloatArray = NDArray[np.float64]


def projected_fixed(
    a: FloatArray,
    b: FloatArray,
    k: int,
    radius: float,
    constant: bool,
    r0: FloatArray,
    tol: float,
    max_iter: int,
) -> tuple[FloatArray, int]:
    """r <- proj_E(r - g (A r - b)) with g = 1/||A||_F, until ||F_g|| small or max_iter."""
    gam = 1.0 / max(float(np.linalg.norm(a)), 1e-300)
    bound = max(1.0, 1.0 / gam)
    bscale = float(np.linalg.norm(b))
    r = proj_e(r0, k, radius, constant)
    for it in range(1, max_iter + 1):
        rn = proj_e(r - gam * (a @ r - b), k, radius, constant)
        step = float(np.linalg.norm(rn - r))
        r = rn
        if step * bound <= 1e-3 * tol * max(float(np.linalg.norm(r)), bscale, 1e-300):
            return r, it
    return r, max_iter


def solve_projected(
    a: FloatArray,
    b: FloatArray,
    k: int,
    radius: float = 100.0,
    constant: bool = False,
    r0: FloatArray | None = None,
    tol: float = 1e-10,
    max_iter: int = 200_000,
    step0: float | None = None,
    decay_iters: float = 1_000.0,
    check_every: int = 100,
) -> Evaluation:
    """The paper's projected iteration (eq. 21) with Dykstra's projection (eq. 22).

    Step g_j = step0 * decay_iters / (decay_iters + j), so (g_j - g_{j+1}) / g_j = O(1/j) as
    eq. 23 asks; step0 defaults to 1/||A||_F. Stops when the certified relative natural
    residual is <= tol (checked every `check_every` steps; a small change of r between steps
    is no certificate) or after max_iter steps.
    """
    g0 = step0 if step0 is not None else 1.0 / max(float(np.linalg.norm(a)), 1e-300)
    r = np.zeros(a.shape[0]) if r0 is None else np.array(r0, dtype=np.float64)
    sets = (lambda v: proj_cone(v, k, constant), lambda v: proj_ball(v, radius))
    bscale = float(np.linalg.norm(b))
    j = 0
    for j in range(1, max_iter + 1):
        gj = g0 * decay_iters / (decay_iters + j)
        r, _ = dykstra(r - gj * (a @ r - b), sets, tol=1e-14, max_cycles=50)
        if j % check_every == 0:
            res = natural_residual(a, b, r, k, radius, constant)
            if res <= tol * max(float(np.linalg.norm(r)), bscale, 1e-300):
                break
    return finish(a, b, r, k, radius, constant, j, "projected", tol, True)
