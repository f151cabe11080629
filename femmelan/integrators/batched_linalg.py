"""The Newton systems of L lanes solved at once (the lane index innermost, so that the
compiler vectorizes over it), for :mod:`femmelan.integrators.lanes`: per lane exactly the
operations of :func:`femmelan.linalg.factor_solve_lowrank` in its order (no fastmath, no
fused multiply-adds), so that every lane's increment is bit-identical to the scalar one:

* :func:`batch_cholesky`: :func:`femmelan.banded.band_cholesky` of every lane's band;
* :func:`batch_solve`: :func:`femmelan.banded.band_cholesky_solve` with the residual and the
  low-rank rows as right-hand sides;
* :func:`batch_woodbury`: the Sherman–Morrison–Woodbury step (the capacitance system).

Layouts: a band ``(n, kd+1, L)`` (upper storage per lane), right-hand sides ``(n, rank+1, L)``,
low-rank rows ``(n, rank, L)``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..linalg import SINGULAR, solve_capacitance

__all__ = ["batch_cholesky", "batch_solve", "batch_woodbury"]


@nb.njit(cache=True, error_model="numpy")
def batch_cholesky(c, ok):
    """:func:`femmelan.linalg.band_cholesky` of every lane of ``c`` (n, kd+1, L) at once, in
    place; ``ok[m]`` is False where lane m has a pivot that is not positive (its values are
    then garbage, as in the scalar kernel).  The scratch is allocated here: the compiler
    then knows that it does not alias ``c`` and vectorizes the lane loops."""
    n, kd1, L = c.shape
    kd = kd1 - 1
    u = np.empty((kd1, L))
    inv = np.empty(L)
    for m in range(L):
        ok[m] = True
    for j in range(n):
        for m in range(L):
            d = c[j, kd, m]
            ok[m] = ok[m] & (d > 0.0)
            v = 1.0 / math.sqrt(d)
            c[j, kd, m] = v
            inv[m] = v
        width = min(kd, n - 1 - j)
        for l in range(1, width + 1):
            for m in range(L):
                v = c[j + l, kd - l, m] * inv[m]
                c[j + l, kd - l, m] = v
                u[l, m] = v
        for l2 in range(1, width + 1):
            for l1 in range(1, l2 + 1):
                for m in range(L):
                    c[j + l2, kd - l2 + l1, m] -= u[l1, m] * u[l2, m]


@nb.njit(cache=True, error_model="numpy")
def batch_solve(c, R):
    """:func:`femmelan.linalg.band_cholesky_solve` with the right-hand sides ``R[:, k, :]`` per
    lane (the residual, then the low-rank rows): ``R`` (n, k, L) in place, ``c`` from
    :func:`batch_cholesky`.  Each entry sees the scalar kernel's operations in its order
    (the backward sums accumulate in ``R``)."""
    n, kd1, L = c.shape
    kd = kd1 - 1
    cols = R.shape[1]
    for j in range(n):
        for k in range(cols):
            for m in range(L):
                R[j, k, m] = R[j, k, m] * c[j, kd, m]
        for l in range(1, min(kd, n - 1 - j) + 1):
            for k in range(cols):
                for m in range(L):
                    R[j + l, k, m] -= c[j + l, kd - l, m] * R[j, k, m]
    for i in range(n - 1, -1, -1):
        for l in range(1, min(kd, n - 1 - i) + 1):
            for k in range(cols):
                for m in range(L):
                    R[i, k, m] -= c[i + l, kd - l, m] * R[i + l, k, m]
        for k in range(cols):
            for m in range(L):
                R[i, k, m] = R[i, k, m] * c[i, kd, m]


@nb.njit(cache=True, error_model="numpy")
def _capacitance_sums(Bt, R, acc):
    """``acc[i, j, m] = Σ_k b_i[k] Y_j[k]`` per lane (``Y_j``: column j + 1 of ``R``, the last
    one column 0), summed in the order of :func:`femmelan.linalg.factor_solve_lowrank`."""
    n, rank, L = Bt.shape
    acc[:, :, :] = 0.0
    for k in range(n):
        for i in range(rank):
            for j in range(rank + 1):
                col = j + 1 if j < rank else 0
                for m in range(L):
                    acc[i, j, m] += Bt[k, i, m] * R[k, col, m]


@nb.njit(cache=True)
def batch_woodbury(R, Bt, kc, need, acc, small, z, status):
    """The Sherman–Morrison–Woodbury step of :func:`femmelan.linalg.factor_solve_lowrank` for
    each lane with ``need[m]``: from ``R = B⁻¹ [r, b₁ … b_m]`` the capacitance system
    ``(I + diag(kc) b Y) z = diag(kc) b y₀`` into ``z[:, m]``; ``status[m]`` = SINGULAR where
    it is singular.  ``kc`` (rank, L)."""
    n, rank, L = Bt.shape
    _capacitance_sums(Bt, R, acc)
    for m in range(L):
        if not need[m] or status[m] == SINGULAR:
            continue
        for i in range(rank):
            for j in range(rank + 1):
                small[i, j] = (1.0 if i == j else 0.0) + kc[i, m] * acc[i, j, m] if j < rank else \
                    kc[i, m] * acc[i, j, m]
        if solve_capacitance(small) == SINGULAR:
            status[m] = SINGULAR
            continue
        for i in range(rank):
            z[i, m] = small[i, rank]
