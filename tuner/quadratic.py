"""Quadratic Q-functions Q(x, u) = z'Hz (+ c) with z = [x; u], and their basis vector r.

Convention ("svec"): r holds the upper triangle of the symmetric H row by row, diagonal
entries as they are and off-diagonal entries times sqrt(2). Then <r, svec(zz')> = z'Hz,
||r|| = ||H||_F, and the Euclidean geometry of r is the Frobenius geometry of H, so clipping
the eigenvalues of H is the exact Euclidean projection of r onto the PSD cone (a plain
upper-triangle basis with factor 2 on the features would make the clipped iteration solve a
different inequality). With the optional constant feature r has one more entry, c, the
constant term of Q (noise makes Q affine: alpha sigma^2 tr(P) / (1 - alpha)).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
SQRT2 = float(np.sqrt(2.0))


def n_basis(k: int, constant: bool = False) -> int:
    """Number of basis functions for z of dimension k: k(k+1)/2 (+1 with the constant)."""
    return k * (k + 1) // 2 + int(constant)


@lru_cache(maxsize=64)
def _triu(k: int) -> tuple[IntArray, IntArray, FloatArray]:
    i, j = np.triu_indices(k)
    w = np.where(i == j, 1.0, SQRT2)
    for a in (i, j, w):
        a.setflags(write=False)
    return i, j, w


def triu_layout(k: int) -> tuple[IntArray, IntArray, FloatArray]:
    """Row/column indices of the svec entries and their weights (1 or sqrt(2))."""
    return _triu(k)


def svec(h: ArrayLike) -> FloatArray:
    """Basis vector r of a symmetric matrix H (k, k) -> (k(k+1)/2,)."""
    m = np.asarray(h, dtype=np.float64)
    if m.ndim != 2 or m.shape[0] != m.shape[1]:
        raise ValueError(f"svec needs a square matrix, got shape {m.shape}")
    i, j, w = _triu(m.shape[0])
    return 0.5 * (m[i, j] + m[j, i]) * w


def dim_from_svec(length: int) -> int:
    """k such that k(k+1)/2 == length."""
    k = round((float(np.sqrt(8 * length + 1)) - 1) / 2)
    if k * (k + 1) // 2 != length:
        raise ValueError(f"{length} is not a triangular number k(k+1)/2")
    return k


def smat(r: ArrayLike, k: int | None = None) -> FloatArray:
    """Symmetric matrix H of a basis vector r (inverse of svec)."""
    v = np.asarray(r, dtype=np.float64)
    kk = dim_from_svec(v.shape[0]) if k is None else k
    i, j, w = _triu(kk)
    h = np.zeros((kk, kk))
    h[i, j] = v / w
    h[j, i] = v / w
    return h


def quad_features(z: ArrayLike, constant: bool = False) -> FloatArray:
    """phi(z) = svec(zz') (+ 1), batched: z (N, k) -> (N, n_basis); z (k,) -> (n_basis,)."""
    zz = np.asarray(z, dtype=np.float64)
    single = zz.ndim == 1
    z2 = np.atleast_2d(zz)
    i, j, w = _triu(z2.shape[1])
    phi = z2[:, i] * z2[:, j] * w
    if constant:
        phi = np.concatenate([phi, np.ones((z2.shape[0], 1))], axis=1)
    return phi[0] if single else phi


def split_r(r: ArrayLike, k: int, constant: bool) -> tuple[FloatArray, float]:
    """(H, c) from a basis vector r that may carry the constant feature last."""
    v = np.asarray(r, dtype=np.float64)
    if v.shape != (n_basis(k, constant),):
        raise ValueError(f"r has shape {v.shape}, expected ({n_basis(k, constant)},)")
    return smat(v[: n_basis(k)], k), (float(v[-1]) if constant else 0.0)


def q_value(h: ArrayLike, x: ArrayLike, u: ArrayLike, c: float = 0.0) -> FloatArray | float:
    """Q(x, u) = z'Hz + c with z = [x; u]; batched over leading rows."""
    hm = np.asarray(h, dtype=np.float64)
    z = np.concatenate([np.atleast_2d(x), np.atleast_2d(u)], axis=1)
    q = np.einsum("bi,ij,bj->b", z, hm, z) + c
    return float(q[0]) if np.ndim(x) == 1 else q
