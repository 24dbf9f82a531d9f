"""Semismooth Newton on the natural map of the PICE variational inequality (default solver).

Solves F_g(r) = r - proj_E(r - g (A r - b)) = 0 (same zeros for every step g > 0).
proj_E is piecewise smooth (eigenvalue clipping, then scaling into the ball), hence strongly
semismooth; one element of its generalised Jacobian is known in closed form (Daleckii-Krein
divided differences in the eigenbasis, see tuner.natural_map). Where the Newton matrix
I - D (I - g A) is nonsingular near a solution, convergence is quadratic. Globalisation: a
nonmonotone line search and a portfolio of capped runs from different starts and steps g
(a larger g separates the active eigenvalues better); for small problems (d <= 40) then a
seeded multistart on the ball's boundary; for large ones a fixed-step projected iteration
as the last resort. A VI over the compact E always has a solution, but with a nonmonotone
A_hat no method is guaranteed to find it: an uncertified result is reported as such.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from tuner.natural_map import jacobian, nullity, project
from tuner.projected import projected_fixed
from tuner.projection import proj_cone
from tuner.quadratic import svec
from tuner.vi import Evaluation, finish

FloatArray = NDArray[np.float64]


# Attempt plan for small problems (d <= 40: the 5 x 5 H of one knee phase), measured on
# the 360 on-policy 15-sample batches of benchmarks/bench_tuner.py (12 learners x 30
# updates): (start, step scale, iteration cap). Starts: "warm" is r0 (or the projected
# LSTD solution without r0), "zero" is r = 0, "sphere" is proj_cone(b) scaled onto the
# ball's boundary (many 15-sample solutions have ||r|| = radius). The first entry is the
# offline fast path (warm starts from the previous policy's Q converge in 1-2 steps on
# 135 samples). On 15-sample batches A_hat is ill-conditioned (cond 1e6-1e9) and often
# not monotone; no single start/step solved more than 327/360, but different ones fail on
# different batches, so a portfolio of capped runs solved 359/360 at a p99 cost of ~125
# steps, where runs capped at 60 with a 1000-step projected fallback took up to 1200.
_SMALL_PLAN: tuple[tuple[str, float, int], ...] = (
    ("warm", 1.0, 2),
    ("zero", 100.0, 40),
    ("sphere", 1000.0, 40),
    ("sphere", 10.0, 40),
    ("warm", 100.0, 40),
    ("sphere", 1.0, 40),
)


_MULTISTARTS = 8
MAX_LINE_SEARCH = 20
"""Step halvings per Newton step before the projected (fixed-point) step is taken."""
MAX_LINE_SEARCH_BUDGETED = 4
"""The same under a step budget: a step then costs at most one Jacobian (~19 us) and 6
projections (~11 us each) on the 5 x 5 H of a knee phase, so 24 steps stay below ~2 ms
of arithmetic. On the 360 benchmark batches no budgeted step used more than 2 halvings
on average (48 projections over 24 steps at worst)."""
_MULTISTART_SEED = 20221


def solve_newton(
    a: FloatArray,
    b: FloatArray,
    k: int,
    radius: float = 100.0,
    constant: bool = False,
    r0: FloatArray | None = None,
    tol: float = 1e-10,
    max_iter: int = 60,
    fallback_iter: int | None = None,
    max_steps: int | None = None,
) -> Evaluation:
    """Semismooth Newton on the natural map (see the module docstring).

    Tries a fixed plan of (start, step g, iteration cap) runs - starts r0 (or the projected
    LSTD solution), 0 and a point on the ball's boundary - until one certifies; reports the
    best certified (or, failing all, the lowest-residual) point after a capped projected
    iteration and a Newton polish. max_iter caps every run; fallback_iter caps the
    projected iteration (None: 1000 steps for d > 40, none for d <= 40, where on 1058
    benchmark evaluations and 370 extra 15-sample batches it certified no evaluation that
    the plan and the multistart had missed, yet cost ~1000 steps, 20-60 ms, per failure).
    max_steps is a budget of Newton steps over all runs (None: no budget). Each step costs
    at most one Jacobian and MAX_LINE_SEARCH + 1 projections, so the budget bounds the worst
    case (online updates: PICEConfig.online.step_budget); when it runs out the best point
    so far is reported, uncertified unless it already was certified.
    """
    d = a.shape[0]
    plan: list[tuple[str, float, int]]
    offline = max_steps is None
    if d <= 40 and offline:
        # Without a budget (offline policy iteration; an online config with
        # online.step_budget None too) one full run from the warm start - the previous
        # policy's Q, or the projected LSTD solution - comes first. Over the floor the
        # warm start (H - L = alpha [A B]'P[A B]) has rank <= n, where the capped 2-step
        # run stopped short and the plan restarted from zero: on the 20 noisy offline sets
        # of benchmarks/bench_tuner.py this took 10 instead of 12 Newton steps and 28
        # instead of 35 projections per training, and gives lean_offline's H to 1e-13.
        plan = [("warm", 1.0, max_iter)] + [(s, g, min(n, max_iter)) for s, g, n in _SMALL_PLAN[1:]]
    elif d <= 40:
        plan = [(s, g, min(n, max_iter)) for s, g, n in _SMALL_PLAN]
    else:
        # For large problems (13 harmonics: d = 136) full runs with g = 1/||A|| from the
        # warm start were the fastest (12-20 steps, where zero-start 100x runs needed > 100).
        plan = [("warm", 1.0, max_iter), ("zero", 100.0, max_iter), ("warm", 100.0, max_iter)]
        if r0 is not None:
            plan.append(("lstsq", 100.0, max_iter))
    warm: FloatArray | None = None
    best: Evaluation | None = None
    total = 0
    budget = math.inf if max_steps is None else float(max_steps)
    ls = MAX_LINE_SEARCH if max_steps is None else MAX_LINE_SEARCH_BUDGETED
    for n_try, (start, scale, iters) in enumerate(plan):
        if total >= budget:
            break
        iters = int(min(iters, budget - total))
        if n_try == 0 and d <= 40 and r0 is not None and not offline and nullity(r0, k) >= 2:
            # The 2-step fast path pays off when the answer is (nearly) definite: offline
            # warm starts have rank >= k - 1 and it certified 153/169 evaluations; online
            # 15-sample warm starts mostly have rank <= k - 2, where it certified 1/237.
            continue
        if start == "zero":
            s0 = np.zeros(d)
        elif start == "sphere":
            s0 = proj_cone(b, k, constant)
            nrm = float(np.linalg.norm(s0))
            if nrm > 0.0:
                s0 = s0 * (radius / nrm)
        elif start == "warm" and r0 is not None:
            s0 = np.asarray(r0, dtype=np.float64)  # _newton_run projects onto E
        else:
            if warm is None:
                warm = np.asarray(np.linalg.lstsq(a, b, rcond=None)[0], dtype=np.float64)
            s0 = warm
        r, its, unique = _newton_run(
            a, b, k, radius, constant, s0, tol, iters, gamma_scale=scale, line_search=ls
        )
        total += its
        ev = _finish(a, b, r, k, radius, constant, total, tol, unique)
        if best is None or ev.rel_residual < best.rel_residual:
            best = ev
        if ev.converged:
            break
    if best is not None and not best.converged and d <= 40 and total < budget:
        # Multistart from fixed pseudo-random points on the ball's boundary (seeded here:
        # deterministic). The failures of the plan above are mostly batches whose only
        # solutions found have ||r|| = radius; on those, starts H = c GG' with ||H|| =
        # radius certified in 6-20 steps where the plan's starts wandered.
        gen = np.random.default_rng(_MULTISTART_SEED)
        for n_try in range(_MULTISTARTS):
            if total >= budget:
                break
            g = gen.standard_normal((k, k))
            s0 = np.zeros(d)
            s0[: k * (k + 1) // 2] = svec(g @ g.T)
            s0 *= radius / max(float(np.linalg.norm(s0)), 1e-300)
            scale = 100.0 if n_try % 2 == 0 else 1000.0
            cap = int(min(20, max_iter, budget - total))
            r, its, unique = _newton_run(
                a, b, k, radius, constant, s0, tol, cap, gamma_scale=scale, line_search=ls
            )
            total += its
            ev = _finish(a, b, r, k, radius, constant, total, tol, unique)
            if ev.rel_residual < best.rel_residual:
                best = ev
            if ev.converged:
                break
    if fallback_iter is None:
        fallback_iter = 0 if d <= 40 else 1000
    if best is not None and not best.converged and fallback_iter > 0 and total < budget:
        # Last resort: fixed-step projected iteration (exact projection), which can reach
        # solutions Newton's merit function cannot (nonmonotone A), then a Newton polish.
        r, its = projected_fixed(a, b, k, radius, constant, best.r, tol, fallback_iter)
        r, its2, unique = _newton_run(a, b, k, radius, constant, r, tol, 20, gamma_scale=1.0)
        total += its + its2
        ev = _finish(a, b, r, k, radius, constant, total, tol, unique)
        if ev.rel_residual < best.rel_residual:
            best = ev
    if best is None:  # a zero budget: report the projected warm start, uncertified
        s0 = np.zeros(d) if r0 is None else np.asarray(r0, dtype=np.float64)
        best = _finish(a, b, s0, k, radius, constant, 0, tol, False)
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
    line_search: int = MAX_LINE_SEARCH,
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
    gb = gam * b
    m_gam = eye - gam * a
    bscale = float(np.linalg.norm(b))
    r = project(np.asarray(r0, dtype=np.float64), k, radius, constant)[0]
    y = m_gam @ r + gb
    p, info = project(y, k, radius, constant)
    f = r - p
    fn = math.sqrt(float(f @ f))
    hist = [fn]
    lu: FloatArray | None = None
    flag = 0
    for it in range(max_iter):
        if fn * bound <= tol * max(math.sqrt(float(r @ r)), bscale, 1e-300):
            if lu is None:
                jac = eye - jacobian(y, p, info, k, radius, constant) @ m_gam
                lu, _piv, flag = lapack.dgetrf(jac)
            return r, it, flag == 0 and _lu_regular(lu)
        jac = eye - jacobian(y, p, info, k, radius, constant) @ m_gam
        lu, _piv, step, flag = lapack.dgesv(jac, -f)
        if flag != 0 or not math.isfinite(float(step.sum())):
            step = np.linalg.lstsq(jac, -f, rcond=None)[0]
        ref = max(hist[-memory:])
        t = 1.0
        accepted = False
        for _ in range(line_search):
            rn = r + t * step
            yn = m_gam @ rn + gb
            pn, infon = project(yn, k, radius, constant)
            fnew = rn - pn
            fnn = math.sqrt(float(fnew @ fnew))
            if fnn <= (1.0 - 1e-4 * t) * ref:
                accepted = True
                break
            t *= 0.5
        if not accepted:  # projected (fixed-point) step: always defined
            rn = p
            yn = m_gam @ rn + gb
            pn, infon = project(yn, k, radius, constant)
            fnew = rn - pn
            fnn = math.sqrt(float(fnew @ fnew))
        r, y, p, info, f, fn = rn, yn, pn, infon, fnew, fnn
        hist.append(fn)
    return r, max_iter, lu is not None and flag == 0 and _lu_regular(lu)


def _finish(
    a: FloatArray,
    b: FloatArray,
    r: FloatArray,
    k: int,
    radius: float,
    constant: bool,
    iterations: int,
    tol: float,
    unique: bool,
) -> Evaluation:
    """Certificate of one run: tuner.vi.finish with Newton's leaner (same, exact) projection."""

    def proj(x: FloatArray) -> FloatArray:
        return project(x, k, radius, constant)[0]

    return finish(a, b, r, k, radius, constant, iterations, "newton", tol, unique, proj=proj)


def _lu_regular(lu: FloatArray) -> bool:
    """Whether an LU factor's pivots show a well-conditioned matrix (locally unique solution).

    The ratio of the smallest to the largest |U_ii| is a cheap lower-bound proxy of the
    reciprocal condition number; below 1e-10 the Newton matrix is treated as singular.
    """
    d = np.abs(np.diag(lu))
    return bool(d.min() > 1e-10 * max(float(d.max()), 1e-300))
