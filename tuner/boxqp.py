"""Policy improvement: u*(x) = argmin over u in [-1, 1]^m of u'Huu u + 2 x'Hxu u.

Exact by face enumeration. Every point of the box lies in the relative interior of exactly
one face (each coordinate at -1, at +1 or free). A global minimiser u* (it exists, the box
is compact) has zero gradient in its free coordinates F and Huu[F, F] >= 0 there; if
Huu[F, F] is singular, moving u* along a null direction keeps the objective constant until
another bound becomes active. So some global minimiser is the unique stationary point of a
face whose Huu[F, F] is positive definite, and the minimum over the 3^m face candidates
(least-squares stationary point of each face, kept when inside the box) is the exact global
minimum. This holds for PSD and singular Huu and also, as a documented choice, for an
indefinite Huu (such as an LSPI solution): the policy is then the global minimiser of the
nonconvex quadratic over the box. Ties break towards the first face in enumeration order,
so results are deterministic (the all-free face comes first: H = 0 gives u = 0). The
unconstrained minimiser clipped to the box is not this.

Each face's stationary point is affine in x, u_f(x) = M_f x + c_f, so the table (M_f, c_f)
is built once per H and a batch of states costs a few array operations. Enumeration is
used up to m = MAX_ENUM_ACTIONS; beyond it a bounded-variable active-set method solves the
convex case exactly (an indefinite Huu is then first projected to the PSD cone).
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
MAX_ENUM_ACTIONS = 7
_FEAS_TOL = 1e-9


class BoxQPPolicy:
    """Greedy policy of a quadratic Q: maps states (n,) or (N, n) to actions in [-1, 1]^m."""

    def __init__(self, h: ArrayLike, n_state: int) -> None:
        hm = np.asarray(h, dtype=np.float64)
        if hm.ndim != 2 or hm.shape[0] != hm.shape[1] or hm.shape[0] <= n_state:
            raise ValueError(f"H has shape {hm.shape}; expected (n+m, n+m) with n={n_state}")
        hm = 0.5 * (hm + hm.T)
        self.n = n_state
        self.m = hm.shape[0] - n_state
        self.huu = hm[n_state:, n_state:].copy()
        self.hux = hm[n_state:, :n_state].copy()
        self._table: tuple[FloatArray, FloatArray] | None = None
        # Strictly convex case: the unconstrained minimiser, where it lies in the box, is the
        # unique solution; other states go to the exact enumeration (table built lazily).
        self._gain: FloatArray | None = None
        try:
            chol = np.linalg.cholesky(self.huu)
            if float(np.diag(chol).min()) > 1e-9 * max(float(np.abs(self.huu).max()), 1e-300):
                self._gain = np.asarray(-np.linalg.solve(self.huu, self.hux), dtype=np.float64)
        except np.linalg.LinAlgError:
            pass

    def __call__(self, x: ArrayLike) -> FloatArray:
        xv = np.asarray(x, dtype=np.float64)
        xb = np.atleast_2d(xv)
        if xb.shape[1] != self.n or xb.ndim != 2:
            raise ValueError(f"state has shape {xv.shape}; expected ({self.n},) or (N, {self.n})")
        if self._gain is not None:
            u = xb @ self._gain.T
            outside = np.abs(u).max(axis=1) > 1.0
            if outside.any():
                u[outside] = self._solve(xb[outside])
        else:
            u = self._solve(xb)
        return u[0] if xv.ndim == 1 else u

    def _solve(self, xb: FloatArray) -> FloatArray:
        if self.m > MAX_ENUM_ACTIONS:
            return np.stack([_active_set(self.huu, self.hux @ xi) for xi in xb])
        if self._table is None:
            self._table = _face_table(self.huu, self.hux)
        return _enumerate(self._table, self.huu, self.hux, xb)


@lru_cache(maxsize=16)
def _faces(m: int) -> tuple[FloatArray, IntArray, tuple[tuple[int, IntArray, IntArray], ...]]:
    """Face sign patterns (3^m, m), each face's free-subset id, and subsets grouped by size.

    A pure table of constants per m (cached; nothing else is global).
    """
    signs = np.array(list(itertools.product((0.0, -1.0, 1.0), repeat=m)))
    bits = (signs == 0.0) @ (1 << np.arange(m))
    groups = []
    for size in range(1, m + 1):
        combos = list(itertools.combinations(range(m), size))
        idx = np.array(combos, dtype=np.intp)
        ids = (1 << idx).sum(axis=1)
        groups.append((size, idx, ids))
    for a in (signs, bits):
        a.setflags(write=False)
    return signs, bits.astype(np.intp), tuple(groups)


def _face_table(huu: FloatArray, hux: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Affine maps u_f(x) = M_f x + c_f of every face's stationary point (least squares)."""
    m = huu.shape[0]
    signs, bits, groups = _faces(m)
    g = np.zeros((1 << m, m, m))  # embedded pseudo-inverse of Huu[F, F] per free subset F
    thr = 1e-12 * max(float(np.abs(huu).max()), 1e-150)
    for _size, idx, ids in groups:
        sub = huu[idx[:, :, None], idx[:, None, :]]
        lam, vec = np.linalg.eigh(sub)
        keep = np.abs(lam) > thr
        inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
        pinv = (vec * inv[:, None, :]) @ np.swapaxes(vec, 1, 2)
        rows = idx[:, :, None]
        cols = idx[:, None, :]
        g[ids[:, None, None], rows, cols] = pinv
    gf = g[bits]
    big_m = -(gf @ hux)
    big_c = signs - np.einsum("fij,fj->fi", gf, signs @ huu)
    return np.ascontiguousarray(big_m.transpose(1, 2, 0)), np.ascontiguousarray(big_c.T[:, None, :])


def _enumerate(
    table: tuple[FloatArray, FloatArray], huu: FloatArray, hux: FloatArray, xb: FloatArray
) -> FloatArray:
    """Best feasible face candidate per state; arrays laid out (m, N, faces) for speed."""
    big_m, big_c = table  # (m, n, F), (m, 1, F)
    cand = xb @ big_m + big_c  # (m, N, F)
    lin = (xb @ hux.T).T  # (m, N)
    hc = np.tensordot(huu, cand, axes=1)
    obj = ((hc + 2.0 * lin[:, :, None]) * cand).sum(axis=0)
    obj[(np.abs(cand) > 1.0 + _FEAS_TOL).any(axis=0)] = np.inf
    best = np.argmin(obj, axis=1)
    u = cand[:, np.arange(xb.shape[0]), best].T
    return np.clip(u, -1.0, 1.0)


def _active_set(huu: FloatArray, lin: FloatArray, max_iter: int = 500) -> FloatArray:
    """Exact minimiser of u'Pu + 2 lin'u on [-1, 1]^m for large m (P = PSD part of Huu).

    Primal active-set method on bounds with a tiny Tikhonov term to make each free subsystem
    definite; converges in finitely many steps (each step strictly decreases the objective
    or adds a bound).
    """
    lam, q = np.linalg.eigh(huu)
    p = (q * np.maximum(lam, 0.0)) @ q.T + 1e-12 * np.eye(huu.shape[0])
    m = huu.shape[0]
    u = np.zeros(m)
    at = np.zeros(m)  # -1, +1 at a bound, 0 free
    for _ in range(max_iter):
        free = at == 0.0
        target = u.copy()
        if free.any():
            rhs = -(lin[free] + p[np.ix_(free, ~free)] @ u[~free])
            target[free] = np.linalg.solve(p[np.ix_(free, free)], rhs)
        step = target - u
        if np.all(np.abs(target[free]) <= 1.0):
            u = target
            grad = 2.0 * (p @ u + lin)
            wrong = (~free) & (grad * at > 0.0)  # multiplier of the wrong sign: release
            if not wrong.any():
                return u
            j = int(np.argmax(np.where(wrong, np.abs(grad), -np.inf)))
            at[j] = 0.0
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            lim = np.where(
                step > 0, (1.0 - u) / step, np.where(step < 0, (-1.0 - u) / step, np.inf)
            )
        lim = np.where(free, lim, np.inf)
        j = int(np.argmin(lim))
        t = float(np.clip(lim[j], 0.0, 1.0))
        u = u + t * step
        at[j] = np.sign(step[j])
        u[j] = at[j]
    return np.clip(u, -1.0, 1.0)
