"""Banded + low-rank linear algebra: ``(B + Σᵢ kᵢ bᵢ bᵢᵀ) x = r`` without a dense matrix.

``B`` is a symmetric band (upper storage ``band[j, kd + i - j] = B[i, j]``, the layout
LAPACK's ``dpbtrf`` reads), the ``bᵢ`` are the rows of ``b`` (m × n) and ``kᵢ ≥ 0`` their
weights (``kc``, an array of m).  ``B`` is factored by a compiled banded Cholesky (:func:`band_cholesky`); if
``B`` is not positive definite, by LAPACK's banded LU with partial pivoting
(``dgbtrf``), called from compiled code through scipy's ``cython_lapack``; the
rank-m correction uses the
Sherman–Morrison–Woodbury identity

    x = y₀ − Y z,   B [y₀, Y] = [r, bᵀ],   (I + diag(k) b Y) z = diag(k) b y₀ .
"""

from __future__ import annotations

import llvmlite.binding as llvm
import numba as nb
import numpy as np
from numba import types
from numba.extending import get_cython_function_address

from .banded import band_cholesky, band_cholesky_solve, band_matvec_add, band_quadratic_forms

__all__ = ["BandedLowRank", "LinAlgFailure", "factor_solve_lowrank", "solve_lowrank_factored", "LinearWorkspace",
           "band_matvec_add", "band_quadratic_forms", "band_cholesky", "band_cholesky_solve"]

def _lapack(name: str, n_args: int):
    """LAPACK routine ``name`` from scipy's cython_lapack as a numba external function
    (all arguments by pointer); resolved by symbol name, so compiled callers cache."""
    symbol = f"femmelan_{name}"
    llvm.add_symbol(symbol, get_cython_function_address("scipy.linalg.cython_lapack", name))
    return types.ExternalFunction(symbol, types.void(*([types.voidptr] * n_args)))


_dgbtrf = _lapack("dgbtrf", 8)  # m, n, kl, ku, ab, ldab, ipiv, info
_dgbtrs = _lapack("dgbtrs", 11)  # trans, n, kl, ku, nrhs, ab, ldab, ipiv, b, ldb, info

# status codes shared with the Newton kernels
OK, NOT_POSITIVE_DEFINITE, SINGULAR = 0, 1, 2


class LinAlgFailure(RuntimeError):
    """The banded matrix is singular (LAPACK info > 0)."""


class LinearWorkspace:
    """Preallocated arrays for :func:`factor_solve_lowrank` on systems of size n, half-bandwidth kd."""

    def __init__(self, n: int, kd: int, rank: int = 2):
        self.chol = np.zeros((n, kd + 1))
        self.lu = np.zeros((n, 3 * kd + 1))
        self.ipiv = np.zeros(n, dtype=np.int32)
        self.rhs = np.zeros((n, rank + 1))  # columns r, b₁, …, interleaved per DOF
        self.rhs_t = np.zeros((rank + 1, n))  # the same, column-major for LAPACK's LU path
        self.ints = np.zeros(8, dtype=np.int32)
        self.chars = np.array([ord("U"), ord("N")], dtype=np.uint8)
        self.small = np.zeros((rank, rank + 1))
        self.pivot_row = np.zeros(kd + 1)

    def as_tuple(self):
        return self.chol, self.lu, self.ipiv, self.rhs, self.rhs_t, self.ints, self.chars, self.small, self.pivot_row


@nb.njit(cache=True)
def _band_solve(band, chol, lu, ipiv, rhs, rhs_t, ints, chars, pivot_row):
    """Solve ``B X = rhs`` (n × m) in place; returns OK, NOT_POSITIVE_DEFINITE (solved by LU) or SINGULAR."""
    n, kd1 = band.shape
    kd = kd1 - 1
    chol[:, :] = band
    if band_cholesky(chol, pivot_row):
        band_cholesky_solve(chol, rhs)
        return OK
    n_rhs = rhs.shape[1]
    ints[0] = n
    ints[1] = kd
    ints[4] = n_rhs
    ints[5] = n
    # not positive definite: general banded LU, storage lu[j, 2kd + i - j] = B[i, j]
    lu[:, :] = 0.0
    for j in range(n):
        for d in range(kd + 1):
            a = band[j, kd - d]
            lu[j, 2 * kd - d] = a  # (i = j - d, j): upper part
            if j - d >= 0:
                lu[j - d, 2 * kd + d] = a  # (j, j - d) mirrored: lower part
    ints[2] = 3 * kd + 1
    ints[3] = 0
    _dgbtrf(ints[0:1].ctypes, ints[0:1].ctypes, ints[1:2].ctypes, ints[1:2].ctypes, lu.ctypes,
            ints[2:3].ctypes, ipiv.ctypes, ints[3:4].ctypes)
    if ints[3] != 0:
        return SINGULAR
    for j in range(n):
        for k in range(n_rhs):
            rhs_t[k, j] = rhs[j, k]
    _dgbtrs(chars[1:2].ctypes, ints[0:1].ctypes, ints[1:2].ctypes, ints[1:2].ctypes, ints[4:5].ctypes, lu.ctypes,
            ints[2:3].ctypes, ipiv.ctypes, rhs_t.ctypes, ints[5:6].ctypes, ints[3:4].ctypes)
    for j in range(n):
        for k in range(n_rhs):
            rhs[j, k] = rhs_t[k, j]
    return NOT_POSITIVE_DEFINITE


@nb.njit(cache=True, inline="always")
def dot(x, y):
    """Plain loop dot product: multithreaded BLAS ddot thrashes on long vectors in hot loops."""
    acc = 0.0
    for i in range(x.size):
        acc += x[i] * y[i]
    return acc


@nb.njit(cache=True, inline="always")
def _capacitance_2(b, rhs, kc, small):
    """The capacitance system of :func:`factor_solve_lowrank` for two rows: its six sums in one
    pass with six accumulators (each sum in the order of the generic loop: the same bits,
    without waiting on one sum's additions before the next)."""
    a00 = a01 = a02 = a10 = a11 = a12 = 0.0
    for k in range(b.shape[1]):
        b0, b1 = b[0, k], b[1, k]
        y0, y1, y2 = rhs[k, 0], rhs[k, 1], rhs[k, 2]
        a00 += b0 * y1
        a01 += b0 * y2
        a02 += b0 * y0
        a10 += b1 * y1
        a11 += b1 * y2
        a12 += b1 * y0
    small[0, 0] = 1.0 + kc[0] * a00
    small[0, 1] = 0.0 + kc[0] * a01
    small[0, 2] = kc[0] * a02
    small[1, 0] = 0.0 + kc[1] * a10
    small[1, 1] = 1.0 + kc[1] * a11
    small[1, 2] = kc[1] * a12


@nb.njit(cache=True, inline="always")
def _lowrank_rhs(b, r, rhs):
    """The right-hand sides ``[r, b₁ … b_m]`` side by side (one row per DOF)."""
    m, n = b.shape
    for j in range(n):
        rhs[j, 0] = r[j]
        for i in range(m):
            rhs[j, i + 1] = b[i, j]


@nb.njit(cache=True, inline="always")
def solve_capacitance(small):
    """The capacitance system ``small`` (m × (m + 1): matrix, then right-hand side) solved in
    place by Gaussian elimination with partial pivoting: the solution in its last column;
    returns OK or SINGULAR (a zero pivot)."""
    m = small.shape[0]
    for k in range(m):
        p = k
        for i in range(k + 1, m):
            if abs(small[i, k]) > abs(small[p, k]):
                p = i
        if small[p, k] == 0.0:
            return SINGULAR
        for j in range(m + 1):
            small[k, j], small[p, j] = small[p, j], small[k, j]
        for i in range(k + 1, m):
            f = small[i, k] / small[k, k]
            for j in range(k, m + 1):
                small[i, j] -= f * small[k, j]
    for k in range(m - 1, -1, -1):
        acc = small[k, m]
        for j in range(k + 1, m):
            acc -= small[k, j] * small[j, m]
        small[k, m] = acc / small[k, k]
    return OK


@nb.njit(cache=True, inline="always")
def _woodbury(kc, b, x, rhs, small):
    """From ``rhs = B⁻¹ [r, b₁ … b_m]``: ``x = y₀ − Y z`` with the capacitance system
    ``(I + diag(kc) b Y) z = diag(kc) b y₀``; returns OK or SINGULAR (the capacitance)."""
    m, n = b.shape
    if m == 2:
        _capacitance_2(b, rhs, kc, small)
    else:
        for i in range(m):
            for j in range(m + 1):
                col = j + 1 if j < m else 0  # small[:, :m] from Y, small[:, m] from y0
                acc = 0.0
                for k in range(n):
                    acc += b[i, k] * rhs[k, col]
                small[i, j] = (1.0 if i == j else 0.0) + kc[i] * acc if j < m else kc[i] * acc
    if solve_capacitance(small) == SINGULAR:
        return SINGULAR
    for j in range(n):
        acc = rhs[j, 0]
        for i in range(m):
            acc -= small[i, m] * rhs[j, i + 1]
        x[j] = acc
    return OK


@nb.njit(cache=True)
def factor_solve_lowrank(band, kc, b, r, x, chol, lu, ipiv, rhs, rhs_t, ints, chars, small, pivot_row):
    """``x = (B + Σᵢ kcᵢ bᵢ bᵢᵀ)⁻¹ r`` by one banded factorization and Woodbury; returns a status:
    OK (``chol`` then holds B's Cholesky factor, for :func:`solve_lowrank_factored`),
    NOT_POSITIVE_DEFINITE (solved by LU) or SINGULAR.

    ``kc`` holds the m weights of the rows of ``b``."""
    _lowrank_rhs(b, r, rhs)
    status = _band_solve(band, chol, lu, ipiv, rhs, rhs_t, ints, chars, pivot_row)
    if status == SINGULAR:
        return status
    if _woodbury(kc, b, x, rhs, small) == SINGULAR:
        return SINGULAR
    return status


@nb.njit(cache=True)
def solve_lowrank_factored(chol, kc, b, r, x, rhs, small):
    """``x = (B + Σᵢ kcᵢ bᵢ bᵢᵀ)⁻¹ r`` with ``chol`` the Cholesky factor of a band ``B`` that
    :func:`factor_solve_lowrank` left (status OK), for new ``b``, ``kc`` and ``r``: the
    substitutions and Woodbury without a factorization; returns OK or SINGULAR."""
    _lowrank_rhs(b, r, rhs)
    band_cholesky_solve(chol, rhs)
    return _woodbury(kc, b, x, rhs, small)


class BandedLowRank:
    """The operator ``B + Σᵢ kcᵢ bᵢ bᵢᵀ`` with ``B`` a symmetric band; never densified.

    Parameters
    ----------
    band : (n, kd+1) array, symmetric band in upper storage.
    b : (m, n) array of low-rank vectors.
    kc : float or (m,) array, their weights (≥ 0; a float is one weight for all).
    """

    def __init__(self, band: np.ndarray, b: np.ndarray, kc):
        self.band = np.ascontiguousarray(band, dtype=float)
        self.b = np.ascontiguousarray(np.atleast_2d(b), dtype=float)
        # a writable copy either way (a read-only broadcast view made a second compiled overload)
        self.kc = np.array(np.broadcast_to(np.asarray(kc, dtype=float), self.b.shape[:1]))
        n, kd1 = self.band.shape
        self._work = LinearWorkspace(n, kd1 - 1, self.b.shape[0])
        self.shape = (n, n)

    def matvec(self, x: np.ndarray) -> np.ndarray:
        y = np.zeros(self.shape[0])
        band_matvec_add(self.band, np.ascontiguousarray(x, dtype=float), y)
        return y + self.b.T @ (self.kc * (self.b @ x))

    def solve(self, r: np.ndarray) -> np.ndarray:
        """``x`` with ``(B + bᵀ diag(kc) b) x = r``; raises :class:`LinAlgFailure` if ``B`` is singular."""
        r = np.ascontiguousarray(r, dtype=float)
        x = np.empty_like(r)
        status = factor_solve_lowrank(self.band, self.kc, self.b, r, x, *self._work.as_tuple())
        if status == SINGULAR:
            raise LinAlgFailure("banded matrix is singular")
        return x
