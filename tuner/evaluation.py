"""PICE policy evaluation (Li et al. 2022, eqs. 15-23): a variational inequality over E.

Sample estimates (eq. 19), with phi = svec(zz') (+ 1), z = [x; u], z' = [x'; pi(x')]:
    A_hat = 1/N sum phi(z_n) (phi(z_n) - alpha phi(z'_n))',  b_hat = 1/N sum phi(z_n) g_n.
Importance weights (eq. 20), our reading: with continuous actions and a deterministic target
policy pi, the next state-action pair is evaluated at u' = pi(x') rather than at the
recorded next action. This is the Q-function (LSTD-Q) form of off-policy evaluation: Q of a
pair depends on the behaviour policy only through which pairs were sampled, and the
transition s -> (x', pi(x')) is already the target policy's, so the weight is 1 for every
sample. (A literal indicator delta(u'_recorded = pi(x')) would be zero almost surely.)
The 1/(N+1) of the paper is a positive factor that does not change the solution.

The evaluation is the r in E = (PSD cone [x R_+]) cap ball(delta) with
    (A_hat r - b_hat)'(r' - r) >= 0   for all r' in E,
equivalently the zero of the natural map F(r) = r - proj_E(r - (A_hat r - b_hat)).
||F(r)|| is the certificate reported by every solve (relative: / max(||r||, ||b_hat||)).

Default solver "newton" (tuner.newton): semismooth Newton on the natural map, which
converges quadratically near a solution with a nonsingular Newton matrix.
Solver "projected" (tuner.projected): the paper's iteration r <- proj_E[r - g_j (A r - b)]
with g_j ~ 1/j (eq. 23) and Dykstra's algorithm; it needs >= 1e5 iterations here.
Solver "lstsq": unconstrained LSTD-Q, the LSPI baseline.

Tiny or off-policy data sets can make the inequality have several solutions (singular
Jacobian, `locally_unique` False) or make the solver fail (`converged` False; E is compact,
so a solution exists, but A_hat need not be monotone and no method is guaranteed to find
it). The answer always lies in E (projected) and callers see both flags: OnlinePICE keeps
its previous Q on an uncertified evaluation; offline training continues with the
lowest-residual point and reports OfflineResult.certified.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from tuner.newton import solve_newton
from tuner.projected import solve_projected
from tuner.quadratic import quad_features
from tuner.vi import Evaluation, natural_residual, solve_lstsq

FloatArray = NDArray[np.float64]

__all__ = [
    "Evaluation",
    "lstd_system",
    "natural_residual",
    "solve_lstsq",
    "solve_newton",
    "solve_projected",
]


def lstd_system(
    x: FloatArray,
    u: FloatArray,
    g: FloatArray,
    x_next: FloatArray,
    u_next: FloatArray,
    discount: float,
    constant: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """(A_hat, b_hat) of eq. 19 with unit importance weights (see the module docstring)."""
    n = x.shape[0]
    # One feature call for the pairs and the next pairs (stacked): fewer numpy calls.
    z = np.concatenate([np.concatenate([x, x_next]), np.concatenate([u, u_next])], axis=1)
    both = quad_features(z, constant)
    phi, phi_next = both[:n], both[n:]
    a = phi.T @ (phi - discount * phi_next) / n
    b = phi.T @ g / n
    return a, b
