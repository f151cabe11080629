"""The stability criterion's per-step watch (MODEL.md §5), compiled: ``θ̄ = P_θ U``,
``w̄ = P_w U``, the running maxima of their moduli and the onset times.

:func:`watch_rows` on a :func:`watch_table` (the projections' nonzero columns, transposed):
the one watch of the compiled time loop (:func:`~femmelan.integrators.loop.advance`), the
ensembles' lanes (:mod:`~femmelan.integrators.lanes`) and the stability monitor's Python path.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["watch_rows", "watch_table"]


def watch_table(P_theta, P_w) -> tuple:
    """The criterion's projections ``P_θ``, ``P_w`` (K × n) in the layout of :func:`watch_rows`:
    for each, the DOFs ``j`` whose column is not zero (int64) and those columns transposed,
    (m, K) contiguous; then a scratch of max K numbers.  A field's projection reads only that
    field's DOFs, so about half of each matrix is left out; the columns left out are exactly
    zero, so the sums are those over every DOF, bit for bit (for finite states)."""
    table = []
    for P in (P_theta, P_w):
        P = np.asarray(P, dtype=float)
        rows = np.flatnonzero(np.any(P != 0.0, axis=0)).astype(np.int64)
        table += [rows, np.ascontiguousarray(P[:, rows].T)]
    return (*table, np.zeros(max(P_theta.shape[0], P_w.shape[0], 1)))


@nb.njit(cache=True)
def watch_rows(U, t, rows_theta, Pt_theta, rows_w, Pt_w, acc, max_theta, max_w, onset, level, horizon):
    """The criterion's per-step watch (MODEL.md §5) on a :func:`watch_table`: ``θ̄ = P_θ U``,
    ``w̄ = P_w U``, running maxima of their moduli, and the first time ``t`` [s] ≤ horizon at
    which ``|θ̄_k| ≥ level`` (k < len(onset)).  The K sums ``Σⱼ P[k, j] U[j]`` run side by side
    over the nonzero columns ``j`` only, each in increasing ``j`` (for a finite ``U`` the plain
    sum over every DOF, bit for bit: every term left out is ±0).  ``acc`` is scratch of max K
    numbers.  Returns True once any onset is set."""
    unstable = False
    for pass_ in range(2):
        rows = rows_theta if pass_ == 0 else rows_w
        Pt = Pt_theta if pass_ == 0 else Pt_w
        K = Pt.shape[1]
        for k in range(K):
            acc[k] = 0.0
        for r in range(rows.size):
            u = U[rows[r]]
            for k in range(K):
                acc[k] += Pt[r, k] * u
        for k in range(K):
            a = abs(acc[k])
            if pass_ == 1:
                if a > max_w[k]:
                    max_w[k] = a
                continue
            if a > max_theta[k]:
                max_theta[k] = a
            if k < onset.size:
                if math.isnan(onset[k]) and t <= horizon * (1 + 1e-12) and a >= level:
                    onset[k] = t
                if not math.isnan(onset[k]):
                    unstable = True
    return unstable
