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

Default solver "newton": semismooth Newton on F_g(r) = r - proj_E(r - g (A r - b)),
g = 1/||A||_F (same zeros for every g > 0). proj_E is piecewise smooth (eigenvalue clipping
then ball scaling), hence strongly semismooth, and an element of its generalised Jacobian is
known in closed form (Daleckii-Krein divided differences in the eigenbasis). Near a solution
where the Jacobian I - D(I - gA) is nonsingular the iteration converges quadratically; a
backtracking line search on ||F_g|| and a projected-step fallback globalise it.
Solver "projected": the paper's iteration r <- proj_E[r - g_j (A r - b)] with g_j ~ 1/j
(eq. 23) and Dykstra's algorithm for proj_E; it needs >= 1e5 iterations on such problems.

Tiny or off-policy data sets can make the inequality have several solutions (singular
Jacobian, `locally_unique` False) or make the solver fail (`converged` False): callers see
both flags and decide (the trainers keep the previous policy on a failed evaluation).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from tuner.projection import dykstra, proj_ball, proj_cone, proj_e
from tuner.quadratic import quad_features, split_r, triu_layout

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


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
    phi = quad_features(np.concatenate([x, u], axis=1), constant)
    phi_next = quad_features(np.concatenate([x_next, u_next], axis=1), constant)
    n = phi.shape[0]
    a = phi.T @ (phi - discount * phi_next) / n
    b = phi.T @ g / n
    return a, b


def natural_residual(
    a: FloatArray, b: FloatArray, r: FloatArray, k: int, radius: float, constant: bool
) -> float:
    """||r - proj_E(r - (A r - b))||, zero exactly at a solution of the inequality."""
    return float(np.linalg.norm(r - proj_e(r - (a @ r - b), k, radius, constant)))


@lru_cache(maxsize=32)
def _layout(k: int) -> tuple[IntArray, IntArray, FloatArray, IntArray, FloatArray]:
    """Flat index tables for svec <-> matrix and for the eigenbasis map T (constants per k)."""
    i, j, w = triu_layout(k)
    upper = i * k + j
    lower = j * k + i
    # T[lp, l] = w_lp w_l / 2 (Q[i_l, a] Q[j_l, b] + Q[j_l, a] Q[i_l, b]), lp = (a, b).
    ii = (i[:, None] * k + i[None, :]).ravel()
    jj = (j[:, None] * k + j[None, :]).ravel()
    ji = (j[:, None] * k + i[None, :]).ravel()
    ij = (i[:, None] * k + j[None, :]).ravel()
    quad = np.stack([ii, jj, ji, ij])
    wwh = (w[:, None] * w[None, :] / 2.0).T.copy()
    return upper, lower, w, quad, wwh


def _project(
    y: FloatArray, k: int, radius: float, constant: bool
) -> tuple[FloatArray, tuple[FloatArray, FloatArray, float]]:
    """proj_E(y) and what its Jacobian needs (eigenvalues, eigenvectors, cone-point norm)."""
    upper, lower, w, _, _ = _layout(k)
    nb = upper.shape[0]
    ymat = np.zeros(k * k)
    ymat[upper] = y[:nb] / w  # LAPACK dsyev reads the upper triangle only
    lam, q, info_ = lapack.dsyev(ymat.reshape(k, k))
    if info_ != 0:
        ymat[lower] = ymat[upper]
        lam, q = np.linalg.eigh(ymat.reshape(k, k))
    p = np.empty_like(y)
    p[:nb] = (((q * np.maximum(lam, 0.0)) @ q.T).ravel()[upper]) * w
    if constant:
        p[nb] = max(float(y[nb]), 0.0)
    nrm = float(np.sqrt(p @ p))
    if nrm > radius:
        p = p * (radius / nrm)
    return p, (lam, q, nrm)


def _jacobian(
    y: FloatArray,
    p: FloatArray,
    info: tuple[FloatArray, FloatArray, float],
    k: int,
    radius: float,
    constant: bool,
) -> FloatArray:
    """One element of the generalised Jacobian of proj_E at y (d x d).

    PSD part: T' diag(omega) T with T the orthogonal map svec(X) -> svec(Q'XQ) and omega the
    divided differences of max(., 0) on the eigenvalues (Daleckii-Krein); ball part: the
    derivative of y -> radius y / ||y|| when the cone point lies outside the ball.
    """
    lam, q, nrm = info
    upper, _, _, quad, wwh = _layout(k)
    nb = upper.shape[0]
    d = np.zeros((y.shape[0], y.shape[0]))
    if lam[0] > 0.0:
        d[:nb, :nb] = np.eye(nb)
    elif lam[-1] > 0.0:
        lp = np.maximum(lam, 0.0)
        dl = lam[:, None] - lam[None, :]
        close = np.abs(dl) <= 1e-12 * max(1.0, float(np.abs(lam).max()))
        both = (lam[:, None] + lam[None, :] > 0).astype(np.float64)
        omega = np.where(close, both, (lp[:, None] - lp[None, :]) / np.where(close, 1.0, dl))
        qf = q.ravel()
        m1, m2, m3, m4 = qf[quad].reshape(4, nb, nb)
        t = wwh * (m1 * m2 + m3 * m4).T
        d[:nb, :nb] = t.T @ (omega.ravel()[upper][:, None] * t)
    if constant:
        d[nb, nb] = 1.0 if y[nb] > 0.0 else 0.0
    if nrm > radius:
        ph = p / radius
        d = (radius / nrm) * (d - np.outer(ph, ph @ d))
    return d


def _proj_jacobian(
    y: FloatArray, k: int, radius: float, constant: bool
) -> tuple[FloatArray, FloatArray]:
    """proj_E(y) and one element of its generalised Jacobian (d x d)."""
    p, info = _project(y, k, radius, constant)
    return p, _jacobian(y, p, info, k, radius, constant)


def _finish(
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
) -> Evaluation:
    r = proj_e(r, k, radius, constant)  # iterates may leave E; the answer never does
    res = natural_residual(a, b, r, k, radius, constant)
    scale = max(float(np.linalg.norm(r)), float(np.linalg.norm(b)), 1e-300)
    h, c = split_r(r, k, constant)
    return Evaluation(r, h, c, res, res / scale, iterations, solver, res / scale <= tol, unique)


def solve_newton(
    a: FloatArray,
    b: FloatArray,
    k: int,
    radius: float = 100.0,
    constant: bool = False,
    r0: FloatArray | None = None,
    tol: float = 1e-10,
    max_iter: int = 60,
    fallback_iter: int = 1000,
) -> Evaluation:
    """Semismooth Newton on the natural map (see the module docstring).

    Runs from r0 (when given), then from the projected LSTD solution, then from 0, until one
    run certifies; reports the best certified (or, failing all, the lowest-residual) point.
    """
    # Attempts: a short run with step 1/||A|| (fast on well-posed data), then longer runs
    # with a 100x step, which separates the eigenvalues of the PSD active set better (the
    # multipliers enter r - g(Ar - b) scaled by g): continuing, then from the LSTD
    # solution (when r0 was the first start), then from 0.
    plan: list[tuple[str, float, int]] = [("first", 1.0, min(4, max_iter))]
    plan.append(("continue", 100.0, max_iter))
    if r0 is not None:
        plan.append(("lstsq", 100.0, max_iter))
    plan.append(("zero", 100.0, max_iter))
    best: Evaluation | None = None
    total = 0
    r = np.zeros(a.shape[0])
    for start, scale, iters in plan:
        if start == "first" and r0 is not None:
            s0 = np.asarray(r0, dtype=np.float64)
        elif start in ("first", "lstsq"):
            s0 = np.asarray(np.linalg.lstsq(a, b, rcond=None)[0], dtype=np.float64)
        elif start == "continue":
            s0 = r
        else:
            s0 = np.zeros(a.shape[0])
        r, its, unique = _newton_run(a, b, k, radius, constant, s0, tol, iters, gamma_scale=scale)
        total += its
        ev = _finish(a, b, r, k, radius, constant, total, "newton", tol, unique)
        if best is None or ev.rel_residual < best.rel_residual:
            best = ev
        if ev.converged:
            break
    if best is not None and not best.converged:
        # Last resort: fixed-step projected iteration (exact projection), which can reach
        # solutions Newton's merit function cannot (nonmonotone A), then a Newton polish.
        r, its = _projected_fixed(a, b, k, radius, constant, best.r, tol, fallback_iter)
        r, its2, unique = _newton_run(a, b, k, radius, constant, r, tol, 20, gamma_scale=1.0)
        total += its + its2
        ev = _finish(a, b, r, k, radius, constant, total, "newton", tol, unique)
        if ev.rel_residual < best.rel_residual:
            best = ev
    assert best is not None
    return Evaluation(
        best.r,
        best.H,
        best.constant,
        best.residual,
        best.rel_residual,
        total,
        "newton",
        best.converged,
        best.locally_unique,
    )


def _newton_run(
    a: FloatArray,
    b: FloatArray,
    k: int,
    radius: float,
    constant: bool,
    r0: FloatArray,
    tol: float,
    max_iter: int,
    memory: int = 20,
    gamma_scale: float = 1.0,
) -> tuple[FloatArray, int, bool]:
    """One globalised semismooth Newton run; returns (r, iterations, Jacobian regular).

    Line search: nonmonotone (Grippo-Lampariello-Lucidi) on ||F_g|| against the largest of
    the last `memory` residuals, because full semismooth steps can raise the residual
    briefly while the active eigenvalue pattern settles. Stop test: ||F_1|| <= ||F_g|| *
    max(1, 1/g) (the natural residual is monotone in its step), so ||F_g|| * max(1, 1/g)
    <= tol * scale certifies the unit-step residual; the caller recomputes it exactly.
    """
    d = a.shape[0]
    gam = gamma_scale / max(float(np.linalg.norm(a)), 1e-300)
    bound = max(1.0, 1.0 / gam)
    eye = np.eye(d)
    ga = gam * a
    gb = gam * b
    m_gam = eye - ga
    bscale = float(np.linalg.norm(b))
    r = proj_e(r0, k, radius, constant)
    y = r - (ga @ r - gb)
    p, info = _project(y, k, radius, constant)
    f = r - p
    fn = float(np.sqrt(f @ f))
    hist = [fn]
    regular = True
    for it in range(max_iter):
        if fn * bound <= tol * max(float(np.sqrt(r @ r)), bscale, 1e-300):
            if it == 0:
                jac = eye - _jacobian(y, p, info, k, radius, constant) @ m_gam
                regular = _lu_regular(lapack.dgetrf(jac)[0])
            return r, it, regular
        jac = eye - _jacobian(y, p, info, k, radius, constant) @ m_gam
        lu, _piv, step, flag = lapack.dgesv(jac, -f)
        regular = flag == 0 and _lu_regular(lu)
        if flag != 0 or not np.all(np.isfinite(step)):
            step = np.linalg.lstsq(jac, -f, rcond=None)[0]
        ref = max(hist[-memory:])
        t = 1.0
        accepted = False
        for _ in range(20):
            rn = r + t * step
            yn = rn - (ga @ rn - gb)
            pn, infon = _project(yn, k, radius, constant)
            fnew = rn - pn
            fnn = float(np.sqrt(fnew @ fnew))
            if fnn <= (1.0 - 1e-4 * t) * ref:
                accepted = True
                break
            t *= 0.5
        if not accepted:  # projected (fixed-point) step: always defined
            rn = p
            yn = rn - (ga @ rn - gb)
            pn, infon = _project(yn, k, radius, constant)
            fnew = rn - pn
            fnn = float(np.sqrt(fnew @ fnew))
        r, y, p, info, f, fn = rn, yn, pn, infon, fnew, fnn
        hist.append(fn)
    return r, max_iter, regular


def _projected_fixed(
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


def _lu_regular(lu: FloatArray) -> bool:
    """Whether an LU factor's pivots show a well-conditioned matrix (locally unique solution).

    The ratio of the smallest to the largest |U_ii| is a cheap lower-bound proxy of the
    reciprocal condition number; below 1e-10 the Newton matrix is treated as singular.
    """
    d = np.abs(np.diag(lu))
    return bool(d.min() > 1e-10 * max(float(d.max()), 1e-300))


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
    return _finish(a, b, r, k, radius, constant, j, "projected", tol, True)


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
