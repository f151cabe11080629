"""Compiled kernels of a symmetric band matrix in upper storage (``band[j, kd + i - j] = B[i, j]``,
the layout LAPACK's ``dpbtrf`` reads): Cholesky factorization, the two substitutions and
the matrix-vector product.

Each is compiled once for any half-bandwidth and once for each of the models'
half-bandwidths, 7 (the deck's Hermite fields w, θ: 4 DOFs per node) and 13 (the
elastic-hanger model's v₊, w, θ, v₋), where the rows away from the matrix's end run
loops of a constant trip count: the same operations in the same order (the same bits,
tests check it), 25–50 % faster (measured alone at N = 128, medians of 7: factor 18 → 13 µs
and 83 → 62 µs, three-column substitution 14 → 8.4 µs and 47 → 26 µs, matvec 5.5 → 2.9 µs
and 17.7 → 9.1 µs for kd = 7 and 13; whole runs: README, "Speed").
"""

from __future__ import annotations

import math

import numba as nb

__all__ = ["band_cholesky", "band_cholesky_solve", "band_matvec_add"]


def _band_kernels(fixed_kd: int):
    """The banded Cholesky factorization and substitutions, compiled for the half-bandwidth
    ``fixed_kd`` (a compile-time constant: the rows away from the matrix's end run loops of a
    known trip count, the same operations in the same order, so the same bits), or for any
    half-bandwidth (``fixed_kd = 0``, read from the array)."""

    @nb.njit(cache=True, inline="never" if fixed_kd else "always")  # (measured: the faster choice of each)
    def pivot(c, flat, u, j, inv, kd, width, masked):
        """Row ``j`` of ``U`` and the update of the trailing triangle it spans (``width`` rows)."""
        for l in range(1, width + 1):  # row j of U: U[j, j+l] = B[j, j+l] / U[j, j]
            v = c[j + l, kd - l] * inv
            c[j + l, kd - l] = v
            u[l] = v
        for l2 in range(1, width + 1):  # B[j+l1, j+l2] -= U[j, j+l1] U[j, j+l2], l1 <= l2
            u2 = u[l2]
            row = (j + l2) * (kd + 1) + kd - l2  # flat index of c[j + l2, kd - l2], then + l1
            for l1 in range(1, (width if masked else l2) + 1):  # masked: a constant trip count
                if l1 <= l2:
                    flat[row + l1] -= u[l1] * u2

    @nb.njit(cache=True)
    def factor(c, u):
        n, kd1 = c.shape
        kd = fixed_kd if fixed_kd else kd1 - 1
        flat = c.ravel()
        for j in range(n):
            d = c[j, kd]
            if not d > 0.0:
                return False
            inv = 1.0 / math.sqrt(d)
            c[j, kd] = inv
            if fixed_kd and j + kd < n:
                pivot(c, flat, u, j, inv, fixed_kd, fixed_kd, True)
            else:
                pivot(c, flat, u, j, inv, kd, min(kd, n - 1 - j), False)
        return True

    @nb.njit(cache=True, inline="always")
    def reach(j, n, kd):
        """How far below row ``j`` the band reaches (the constant ``fixed_kd`` away from the end)."""
        return fixed_kd if fixed_kd and j + kd < n else min(kd, n - 1 - j)

    # the substitutions' row operations over the ``width`` rows below (forward) or after
    # (back) row ``j``, called with the constant ``fixed_kd`` away from the matrix's end
    @nb.njit(cache=True, inline="always")
    def forward3(c, R, j, kd, width, y0, y1, y2):
        for l in range(1, width + 1):
            u = c[j + l, kd - l]
            R[j + l, 0] -= u * y0
            R[j + l, 1] -= u * y1
            R[j + l, 2] -= u * y2

    @nb.njit(cache=True, inline="always")
    def back3(c, R, i, kd, width):
        a0 = R[i, 0]
        a1 = R[i, 1]
        a2 = R[i, 2]
        for l in range(1, width + 1):
            u = c[i + l, kd - l]
            a0 -= u * R[i + l, 0]
            a1 -= u * R[i + l, 1]
            a2 -= u * R[i + l, 2]
        return a0, a1, a2

    @nb.njit(cache=True, inline="always")
    def forward5(c, R, j, kd, width, y0, y1, y2, y3, y4):
        for l in range(1, width + 1):
            u = c[j + l, kd - l]
            R[j + l, 0] -= u * y0
            R[j + l, 1] -= u * y1
            R[j + l, 2] -= u * y2
            R[j + l, 3] -= u * y3
            R[j + l, 4] -= u * y4

    @nb.njit(cache=True, inline="always")
    def back5(c, R, i, kd, width):
        a0 = R[i, 0]
        a1 = R[i, 1]
        a2 = R[i, 2]
        a3 = R[i, 3]
        a4 = R[i, 4]
        for l in range(1, width + 1):
            u = c[i + l, kd - l]
            a0 -= u * R[i + l, 0]
            a1 -= u * R[i + l, 1]
            a2 -= u * R[i + l, 2]
            a3 -= u * R[i + l, 3]
            a4 -= u * R[i + l, 4]
        return a0, a1, a2, a3, a4

    @nb.njit(cache=True)
    def solve(c, R):
        n, kd1 = c.shape
        kd = fixed_kd if fixed_kd else kd1 - 1
        if R.shape[1] == 3:
            for j in range(n):  # Uᵀ Y = R
                inv = c[j, kd]
                y0 = R[j, 0] * inv
                y1 = R[j, 1] * inv
                y2 = R[j, 2] * inv
                R[j, 0] = y0
                R[j, 1] = y1
                R[j, 2] = y2
                if fixed_kd and j + kd < n:
                    forward3(c, R, j, fixed_kd, fixed_kd, y0, y1, y2)
                else:
                    forward3(c, R, j, kd, min(kd, n - 1 - j), y0, y1, y2)
            for i in range(n - 1, -1, -1):  # U X = Y
                if fixed_kd and i + kd < n:
                    a0, a1, a2 = back3(c, R, i, fixed_kd, fixed_kd)
                else:
                    a0, a1, a2 = back3(c, R, i, kd, min(kd, n - 1 - i))
                inv = c[i, kd]
                R[i, 0] = a0 * inv
                R[i, 1] = a1 * inv
                R[i, 2] = a2 * inv
            return
        if R.shape[1] == 5:  # two more low-rank rows (Rayleigh damping's rest-tangent part)
            for j in range(n):
                inv = c[j, kd]
                y0 = R[j, 0] * inv
                y1 = R[j, 1] * inv
                y2 = R[j, 2] * inv
                y3 = R[j, 3] * inv
                y4 = R[j, 4] * inv
                R[j, 0] = y0
                R[j, 1] = y1
                R[j, 2] = y2
                R[j, 3] = y3
                R[j, 4] = y4
                if fixed_kd and j + kd < n:
                    forward5(c, R, j, fixed_kd, fixed_kd, y0, y1, y2, y3, y4)
                else:
                    forward5(c, R, j, kd, min(kd, n - 1 - j), y0, y1, y2, y3, y4)
            for i in range(n - 1, -1, -1):
                if fixed_kd and i + kd < n:
                    a0, a1, a2, a3, a4 = back5(c, R, i, fixed_kd, fixed_kd)
                else:
                    a0, a1, a2, a3, a4 = back5(c, R, i, kd, min(kd, n - 1 - i))
                inv = c[i, kd]
                R[i, 0] = a0 * inv
                R[i, 1] = a1 * inv
                R[i, 2] = a2 * inv
                R[i, 3] = a3 * inv
                R[i, 4] = a4 * inv
            return
        m = R.shape[1]
        for j in range(n):
            inv = c[j, kd]
            for k in range(m):
                R[j, k] *= inv
            for l in range(1, reach(j, n, kd) + 1):
                u = c[j + l, kd - l]
                for k in range(m):
                    R[j + l, k] -= u * R[j, k]
        for i in range(n - 1, -1, -1):
            for l in range(1, reach(i, n, kd) + 1):
                u = c[i + l, kd - l]
                for k in range(m):
                    R[i, k] -= u * R[i + l, k]
            inv = c[i, kd]
            for k in range(m):
                R[i, k] *= inv

    return factor, solve


# the deck's Hermite fields (w, θ: 4 DOFs per node) have half-bandwidth 7, the elastic-hanger
# model's (v₊, w, θ, v₋ per node) 13
_factor_any, _solve_any = _band_kernels(0)
_factor_7, _solve_7 = _band_kernels(7)
_factor_13, _solve_13 = _band_kernels(13)


@nb.njit(cache=True)
def band_cholesky(c, u):
    """In-place banded Cholesky ``B = Uᵀ U`` in the upper band storage of ``c``.

    Right-looking: each pivot scales its row of ``U`` (kept in the scratch ``u``, length
    kd + 1) and updates the kd × kd trailing triangle, whose entries are independent (no
    dependency chain, unlike the dot-product form).  The diagonal of ``c`` ends up
    holding ``1 / U[j, j]``.  Returns True on success, False if a pivot is not positive
    (``c`` is then garbage).

    Written out instead of LAPACK's ``dpbtrf``: for half-bandwidth 7 LAPACK runs its
    unblocked BLAS-2 path, one BLAS call per column, and the whole factor-and-solve took
    0.44 µs per element against 0.2 µs here (scripts/bench.py); tests check the result
    against a dense solve and scipy's ``cholesky_banded``.  The models' half-bandwidths
    (7, 13) have kernels compiled for them (:func:`_band_kernels`).
    """
    kd = c.shape[1] - 1
    if kd == 7:
        return _factor_7(c, u)
    if kd == 13:
        return _factor_13(c, u)
    return _factor_any(c, u)


@nb.njit(cache=True)
def band_cholesky_solve(c, R):
    """Solve ``Uᵀ U X = R`` in place for the columns of ``R`` (n × m), ``c`` from :func:`band_cholesky`.

    Three right-hand sides (the Newton residual and the two cable gradients) and five (with
    the damping's two rows) take unrolled paths with independent accumulators, 2.5× faster
    than the generic loop.
    """
    kd = c.shape[1] - 1
    if kd == 7:
        _solve_7(c, R)
    elif kd == 13:
        _solve_13(c, R)
    else:
        _solve_any(c, R)


def _band_matvec(fixed_kd: int):
    """``y += A x`` compiled for the half-bandwidth ``fixed_kd`` (0: any), see :func:`_band_kernels`."""

    @nb.njit(cache=True, inline="always")
    def row(band, x, y, j, kd, width):
        y[j] += band[j, kd] * x[j]
        for d in range(1, width + 1):
            a = band[j, kd - d]
            y[j - d] += a * x[j]
            y[j] += a * x[j - d]

    @nb.njit(cache=True)
    def matvec(band, x, y):
        n, kd1 = band.shape
        kd = fixed_kd if fixed_kd else kd1 - 1
        for j in range(n):
            if fixed_kd and j >= kd:
                row(band, x, y, j, fixed_kd, fixed_kd)
            else:
                row(band, x, y, j, kd, min(kd, j))

    return matvec


_matvec_any, _matvec_7, _matvec_13 = (_band_matvec(kd) for kd in (0, 7, 13))


@nb.njit(cache=True)
def band_matvec_add(band, x, y):
    """``y += A x`` for the symmetric band ``A`` (upper storage, see fem.space)."""
    kd = band.shape[1] - 1
    if kd == 7:
        _matvec_7(band, x, y)
    elif kd == 13:
        _matvec_13(band, x, y)
    else:
        _matvec_any(band, x, y)
