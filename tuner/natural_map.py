"""proj_E and one element of its generalised Jacobian in svec coordinates (Newton's kernels).

E = (PSD cone [x R_+ for the constant]) cap ball(radius). proj_E clips the eigenvalues of
H = smat(y) and then scales into the ball (exact, tuner.projection). The Jacobian element
is T' diag(omega) T for the PSD part, T the orthogonal map svec(X) -> svec(Q'XQ) in the
eigenbasis Q and omega the divided differences of max(., 0) on the eigenvalues
(Daleckii-Krein), then the derivative of y -> radius y / ||y|| when the ball is active.

Both run once or more per Newton step, where k = 5 (d = 15) and numpy's per-call overhead
(about 1 us) dominates the arithmetic, so the code is written for few array operations:
smat and svec are single matrix products with constant tables, the positive eigenvalues
are a slice (LAPACK returns them sorted), and T is built from two row gathers of Q', one
broadcast product and one matrix product.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from tuner.quadratic import triu_layout

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


class Layout(NamedTuple):
    """Constant tables per k (cached, read-only)."""

    nb: int  # k(k+1)/2
    smat: FloatArray  # (k*k, nb): vec(smat(r)) = smat @ r
    svec: FloatArray  # (nb, k*k): svec(X) = svec @ vec(X)
    ij: IntArray  # (2 nb,): row indices i of the svec entries, then their column indices j
    pairs: tuple[tuple[int, int, float], ...]  # (i, j, w^2) per svec entry


@lru_cache(maxsize=32)
def layout(k: int) -> Layout:
    """Tables for smat / svec as products and for the eigenbasis map T."""
    i, j, w = triu_layout(k)
    nb = i.shape[0]
    sm = np.zeros((k * k, nb))
    cols = np.arange(nb)
    sm[i * k + j, cols] = 1.0 / w
    sm[j * k + i, cols] = 1.0 / w
    sv = np.zeros((nb, k * k))
    sv[cols, i * k + j] = w
    ij = np.concatenate([i, j]).astype(np.intp)
    for arr in (sm, sv, ij):
        arr.setflags(write=False)
    pairs = tuple((int(a), int(b), float(c * c)) for a, b, c in zip(i, j, w, strict=True))
    return Layout(nb, sm, sv, ij, pairs)


class ProjInfo(NamedTuple):
    """What the Jacobian needs from a projection: eigen-decomposition and cone-point norm."""

    lam: FloatArray
    q: FloatArray
    n_neg: int  # number of eigenvalues <= 0 (they come first: LAPACK sorts ascending)
    nrm: float  # ||proj_cone(y)||


def project(y: FloatArray, k: int, radius: float, constant: bool) -> tuple[FloatArray, ProjInfo]:
    """proj_E(y) and the data of its Jacobian at y."""
    lay = layout(k)
    nb = lay.nb
    yb = y[:nb] if constant else y
    lam, q, info_ = lapack.dsyevd((lay.smat @ yb).reshape(k, k), lower=0)
    if info_ != 0:
        lam, q = np.linalg.eigh((lay.smat @ yb).reshape(k, k))
    lam_l = lam.tolist()
    n_neg = 0
    while n_neg < k and lam_l[n_neg] <= 0.0:
        n_neg += 1
    if n_neg == 0:  # already PSD: the cone part is y itself
        p = y.copy()
    elif n_neg == k:
        p = np.zeros_like(y)
    else:
        qp = q[:, n_neg:]
        pm = lay.svec @ ((qp * lam[n_neg:]) @ qp.T).ravel()
        if constant:
            p = np.empty_like(y)
            p[:nb] = pm
        else:
            p = pm
    if constant:
        p[nb] = max(float(y[nb]), 0.0)
    nrm = math.sqrt(float(p @ p))
    if nrm > radius:
        p *= radius / nrm
    return p, ProjInfo(lam, q, n_neg, nrm)


def jacobian(
    y: FloatArray, p: FloatArray, info: ProjInfo, k: int, radius: float, constant: bool
) -> FloatArray:
    """One element of the generalised Jacobian of proj_E at y (d x d)."""
    lam, q, n_neg, nrm = info
    lay = layout(k)
    nb = lay.nb
    d = y.shape[0]
    if n_neg == 0:
        dpsd = np.eye(nb)
    elif n_neg < k:
        # T = W T0 with W = diag(w): T' diag(omega) T = T0' diag(w^2 omega) T0.
        lam_l = lam.tolist()
        thr = 1e-12 * max(1.0, -lam_l[0], lam_l[-1])
        om = []
        for a, b, w2 in lay.pairs:
            la, lb = lam_l[a], lam_l[b]
            dl = la - lb
            if -thr <= dl <= thr:
                om.append(w2 if la + lb > 0.0 else 0.0)
            else:
                om.append(w2 * (max(la, 0.0) - max(lb, 0.0)) / dl)
        # T0[lp, l] = vec_(a, b)(Q' smat(e_l) Q) / w_lp with (a, b) the entry lp: the
        # upper-triangle rows of kron(Q', Q') times the smat table.
        qq = q.T[lay.ij]
        qa, qb = qq[:nb], qq[nb:]
        t0 = (qa[:, :, None] * qb[:, None, :]).reshape(nb, k * k) @ lay.smat
        dpsd = t0.T @ (np.array(om)[:, None] * t0)
    else:
        dpsd = np.zeros((nb, nb))
    if d == nb and nrm <= radius:
        return dpsd
    jac = np.zeros((d, d))
    jac[:nb, :nb] = dpsd
    if constant:
        jac[nb, nb] = 1.0 if y[nb] > 0.0 else 0.0
    if nrm > radius:
        ph = p / radius
        jac = (radius / nrm) * (jac - np.outer(ph, ph @ jac))
    return jac


def nullity(r: FloatArray, k: int) -> int:
    """Number of eigenvalues of the H block of r at most 1e-12 ||H||_2 (numerical nullity)."""
    lay = layout(k)
    hmat = (lay.smat @ np.asarray(r, dtype=np.float64)[: lay.nb]).reshape(k, k)
    if lapack.dpotrf(hmat, lower=0)[1] == 0:  # positive definite (cheap test)
        return 0
    lam, _q, _info = lapack.dsyevd(hmat, compute_v=0, lower=0)
    return int(np.sum(lam <= 1e-12 * max(float(np.abs(lam).max()), 1e-300)))
