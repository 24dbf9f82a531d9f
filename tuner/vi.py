"""Result type and certificate of the PICE variational inequality over E.

E = (PSD cone [x R_+ for the constant]) cap ball(delta). The inequality
(A r - b)'(r' - r) >= 0 for all r' in E holds exactly when the natural residual
||r - proj_E(r - (A r - b))|| is zero; every solver reports it (tuner.evaluation).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tuner.projection import proj_e
from tuner.quadratic import split_r

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Evaluation:
    """Result of one policy evaluation.

    Attributes:
        r: basis vector of the solution (svec of H, then the constant if used).
        H: (k, k) symmetric PSD matrix of Q(x, u) = z'Hz + constant.
        constant: constant term of Q (0 without the constant feature).
        residual: natural residual ||r - proj_E(r - (A r - b))||.
        rel_residual: residual / max(||r||, ||b||).
        iterations: solver iterations (Newton steps or projected steps).
        solver: "newton", "projected" or "lstsq".
        converged: rel_residual <= the requested tolerance.
        locally_unique: the solver's Jacobian was well conditioned at the solution (False
            hints at several solutions of the inequality).
        floor: the basis vector of the floor L of E when the evaluation was solved over
            L + E (PICEConfig.q_floor): r - floor is the solver's variable, the one the ball
            bounds; None when E itself.
    """

    r: FloatArray
    H: FloatArray
    constant: float
    residual: float
    rel_residual: float
    iterations: int
    solver: str
    converged: bool
    locally_unique: bool
    floor: FloatArray | None = None

    @property
    def ball_r(self) -> FloatArray:
        """The vector the trust ball bounds: r, less the floor when there is one."""
        return self.r if self.floor is None else self.r - self.floor


def natural_residual(
    a: FloatArray, b: FloatArray, r: FloatArray, k: int, radius: float, constant: bool
) -> float:
    """||r - proj_E(r - (A r - b))||, zero exactly at a solution of the inequality."""
    return float(np.linalg.norm(r - proj_e(r - (a @ r - b), k, radius, constant)))


def finish(
    a: FloatArray,
    b: FloatArray,
    r: FloatArray,
    k: int,
    radius: float,
    constant: bool,
    iterations: int,
    solver: str,
    tol: float,
    unique: bool,
    proj: Callable[[FloatArray], FloatArray] | None = None,
) -> Evaluation:
    """Certify r: project it onto E (iterates may leave E; the answer never does), then the
    natural residual. proj is an exact projection onto E (default proj_e); a solver may pass
    a faster implementation of the same projection."""
    if proj is None:

        def proj(x: FloatArray) -> FloatArray:
            return proj_e(x, k, radius, constant)

    r = proj(r)
    res = float(np.linalg.norm(r - proj(r - (a @ r - b))))
    scale = max(float(np.linalg.norm(r)), float(np.linalg.norm(b)), 1e-300)
    h, c = split_r(r, k, constant)
    return Evaluation(r, h, c, res, res / scale, iterations, solver, res / scale <= tol, unique)


def solve_lstsq(a: FloatArray, b: FloatArray, k: int, constant: bool = False) -> Evaluation:
    """Unconstrained LSTD-Q (LSPI's evaluation): A r = b, least squares when singular.

    The residual reported is ||A r - b|| / max(||r||, ||b||) (no constraint set).
    """
    r = np.asarray(np.linalg.lstsq(a, b, rcond=None)[0], dtype=np.float64)
    res = float(np.linalg.norm(a @ r - b))
    scale = max(float(np.linalg.norm(r)), float(np.linalg.norm(b)), 1e-300)
    h, c = split_r(r, k, constant)
    unique = bool(np.linalg.matrix_rank(a) == a.shape[0])
    return Evaluation(r, h, c, res, res / scale, 1, "lstsq", res / scale <= 1e-8, unique)
