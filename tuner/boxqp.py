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

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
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
        if self.m <= MAX_ENUM_ACTIONS:
            self._table = _face_table(self.huu, self.hux)

    def objective(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """u'Huu u + 2 x'Hxu u for batches x (N, n), u (N, m)."""
        xb = np.atleast_2d(np.asarray(x, dtype=np.float64))
        ub = np.atleast_2d(np.asarray(u, dtype=np.float64))
        return np.einsum("bi,ij,bj->b", ub, self.huu, ub) + 2.0 * np.einsum(
            "bj,ij,bi->b", xb, self.hux, ub
        )

    def __call__(self, x: ArrayLike) -> FloatArray:
        xv = np.asarray(x, dtype=np.float64)
        xb = np.atleast_2d(xv)
        if xb.shape[1] != self.n or xb.ndim != 2:
            raise ValueError(f"state has shape {xv.shape}; expected ({self.n},) or (N, {self.n})")
        if self._table is not None:
            u = _enumerate(self._table, self.huu, self.hux, xb)
        else:
            u = np.stack([_active_set(self.huu, self.hux @ xi) for xi in xb])
        return u[0] if xv.ndim == 1 else u


def _face_table(huu: FloatArray, hux: FloatArray) -> tuple[FloatArray, FloatArray]:
    m, n = hux.shape
    faces = list(itertools.product((0.0, -1.0, 1.0), repeat=m))
    big_m = np.zeros((len(faces), m, n))
    big_c = np.zeros((len(faces), m))
    for f, face in enumerate(faces):
        s = np.array(face)
        free = s == 0.0
        fixed = ~free
        big_c[f, fixed] = s[fixed]
        if free.any():
            pinv = np.linalg.pinv(huu[np.ix_(free, free)], rcond=1e-12, hermitian=True)
            big_m[f][free] = -pinv @ hux[free]
            big_c[f, free] = -pinv @ (huu[np.ix_(free, fixed)] @ s[fixed])
    return big_m, big_c


def _enumerate(
    table: tuple[FloatArray, FloatArray], huu: FloatArray, hux: FloatArray, xb: FloatArray
) -> FloatArray:
    big_m, big_c = table
    cand = np.einsum("fmn,bn->fbm", big_m, xb) + big_c[:, None, :]
    feasible = np.all(np.abs(cand) <= 1.0 + _FEAS_TOL, axis=2)
    lin = xb @ hux.T
    obj = np.einsum("fbi,ij,fbj->fb", cand, huu, cand) + 2.0 * np.einsum("bi,fbi->fb", lin, cand)
    obj = np.where(feasible, obj, np.inf)
    best = np.argmin(obj, axis=0)
    u = cand[best, np.arange(xb.shape[0])]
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
