"""The stability criterion's per-step watch (MODEL.md §5), compiled: ``θ̄ = P_θ U``,
``w̄ = P_w U``, the running maxima of their moduli and the onset times.

:func:`watch` is the plain form over every DOF; :func:`watch_rows` the same sums, bit for
bit, on a :func:`watch_table` (the projections' nonzero columns, transposed): the form
the compiled time loop (:func:`~femmelan.integrators.loop.advance`) and the ensembles'
lanes (:mod:`~femmelan.integrators.lanes`) call at every step.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["watch", "watch_rows", "watch_table"]


@nb.njit(cache=True, inline="always")
def _project(P, k, U):
    """``(P U)_k``, a plain loop (the same sum in the compiled loop and in the monitor)."""
    acc = 0.0
    for j in range(U.size):
        acc += P[k, j] * U[j]
    return acc


@nb.njit(cache=True)
def watch(U, t, P_theta, P_w, max_theta, max_w, onset, level, horizon):
    """The criterion's per-step watch (MODEL.md §5): ``θ̄ = P_θ U``, ``w̄ = P_w U``, running
    maxima of their moduli, and the first time ``t`` [s] ≤ horizon at which ``|θ̄_k| ≥ level``
    (k < len(onset)).  Returns True once any onset is set."""
    unstable = False
    for k in range(P_theta.shape[0]):
        a = abs(_project(P_theta, k, U))
        max_theta[k] = max(max_theta[k], a)
        if k < onset.size:
            if math.isnan(onset[k]) and t <= horizon * (1 + 1e-12) and a >= level:
                onset[k] = t
            unstable = unstable or not math.isnan(onset[k])
    for k in range(P_w.shape[0]):
        max_w[k] = max(max_w[k], abs(_project(P_w, k, U)))
    return unstable


def watch_table(P_theta, P_w) -> tuple:
    """The criterion's projections ``P_θ``, ``P_w`` (K × n) in the layout of :func:`watch_rows`:
    for each, the DOFs ``j`` whose column is not zero (int64) and those columns transposed,
    (m, K) contiguous; then a scratch of max K numbers.  A field's projection reads only that
    field's DOFs, so about half of each matrix is left out; the columns left out are exactly
    zero, so the sums are :func:`watch`'s bit for bit (for finite states)."""
    table = []
    for P in (P_theta, P_w):
        P = np.asarray(P, dtype=float)
        rows = np.flatnonzero(np.any(P != 0.0, axis=0)).astype(np.int64)
        table += [rows, np.ascontiguousarray(P[:, rows].T)]
    return (*table, np.zeros(max(P_theta.shape[0], P_w.shape[0], 1)))


@nb.njit(cache=True)
def watch_rows(U, t, rows_theta, Pt_theta, rows_w, Pt_w, acc, max_theta, max_w, onset, level, horizon):
    """:func:`watch` on a :func:`watch_table`: the K sums ``Σⱼ P[k, j] U[j]`` over the
    nonzero columns ``j`` only, side by side (each in the order of :func:`watch`, so the same
    bits for a finite ``U``: every term left out is ±0) instead of one after the other and
    over every DOF.  ``acc`` is scratch of max K numbers.  Returns True once any onset is set."""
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
