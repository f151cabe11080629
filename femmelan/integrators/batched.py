"""The compiled cable assembly of L lanes at once (the lane index innermost, so that the
compiler vectorizes over it), for :mod:`femmelan.integrators.ensemble` (the lanes' solves:
:mod:`femmelan.integrators.batched_linalg`).

Each function does, per lane, exactly the operations of a scalar kernel in the same
order (no fastmath, no fused multiply-adds; libm's ``cos``/``sin`` called per lane), so
that every lane's result is bit-identical to the scalar one:

* :func:`batch_cable_terms`: the residual ``A U + F_c(U) − rhs``, the tangent band
  ``A + K_c(U)`` and the cable gradients of :func:`femmelan.integrators.newton._assemble`
  for the plain (not discrete-gradient) form with the cable slot of
  :func:`femmelan.model.kernels.add_cable_terms`, and the constant low-rank rows of ``A``
  (Rayleigh damping's rest-tangent part) after the cables' two.

The ensemble's self-check (:meth:`Ensemble._self_check <femmelan.integrators.ensemble.Ensemble>`)
compares the batched assembly with the scalar one on its members' states; it uses the
batched assembly only where they agree bit for bit (a change of the
scalar kernels then costs speed, never results).  Layouts: a state ``(n, L)``, a band
``(n, kd+1, L)`` (upper storage per lane), low-rank rows ``(n, rank, L)``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..model.trig import sincos

__all__ = ["batch_cable_terms", "cable_work", "LANE_FIELDS"]

_W = (0, 1, 4, 5)
_T = (2, 3, 6, 7)
#: per-lane values at each quadrature point: cos θ, sin θ, θ_x, p₊, p₋, r₊, r₋
LANE_FIELDS = 7


# ------------------------------------------------------------------ the cable assembly

@nb.njit(cache=True, error_model="numpy")
def _cable_pass(U, geo, ell, qp, gp, gm, tmp):
    """:func:`femmelan.model.cable_points._cable_pass` with ``H = 0`` and storage, per lane:
    ``gp, gm`` (L,) get ``Γ±``, ``qp`` (n_el, n_q, 7, L) the quadrature-point values."""
    N, Ns, wr, he, yp, xi, pos = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    L = U.shape[1]
    wx, th, thx = tmp[0], tmp[1], tmp[2]
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    for m in range(L):
        gp[m] = 0.0
        gm[m] = 0.0
    for e in range(n_el):
        h = he[e]
        for q in range(n_q):
            for a in range(4):
                sa = h if a % 2 == 1 else 1.0
                Ne[q, a] = sa * N[q, a]
                Nxe[q, a] = sa * Ns[q, a] / h
        base = pos[0] * e
        for q in range(n_q):
            for m in range(L):
                wx[m] = 0.0
                th[m] = 0.0
                thx[m] = 0.0
            for a in range(4):
                iw = base + pos[1 + _W[a]]
                it = base + pos[1 + _T[a]]
                nx = Nxe[q, a]
                nn = Ne[q, a]
                for m in range(L):
                    wx[m] += U[iw, m] * nx
                    th[m] += U[it, m] * nn
                    thx[m] += U[it, m] * nx
            v = qp[e, q]
            for m in range(L):  # the scalar pass's sincos, vectorised over the lanes
                v[0, m], v[1, m] = sincos(th[m])
            y = yp[e, q]
            x = xi[e, q]
            W = wr[q] * h
            for m in range(L):
                twist = ell * v[0, m] * thx[m]
                pp = y + wx[m] + twist
                pm = y + wx[m] - twist
                rp = math.sqrt(1.0 + pp * pp)
                rm = math.sqrt(1.0 + pm * pm)
                gp[m] += W * (pp - y) * (pp + y) / (rp + x)
                gm[m] += W * (pm - y) * (pm + y) / (rm + x)
                v[2, m] = thx[m]
                v[3, m] = pp
                v[4, m] = pm
                v[5, m] = rp
                v[6, m] = rm


@nb.njit(cache=True, error_model="numpy")
def _cable_elements(geo, H, ell, kc, qp, P, gp, gm, res, band, b, kd, with_band):
    """The element loop of :func:`femmelan.model.kernels.add_cable_terms` per lane, adding to
    ``res`` (n, L) and (``with_band``) ``band`` (n, kd+1, L), writing ``b`` (n, 2, L)."""
    N, Ns, wr, he, yp, xi, pos = geo[0], geo[1], geo[2], geo[3], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    L = res.shape[1]
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    Ke = np.empty((8, 8, L))
    re = np.empty((8, L))
    be = np.empty((2, 8, L))
    dp = np.empty((8, L))
    dm = np.empty((8, L))
    co = np.empty((12, L))
    scale = np.empty(8)
    b[:, :, :] = 0.0
    for e in range(n_el):
        h = he[e]
        for q in range(n_q):
            for a in range(4):
                sa = h if a % 2 == 1 else 1.0
                Ne[q, a] = sa * N[q, a]
                Nxe[q, a] = sa * Ns[q, a] / h
        base = pos[0] * e
        inv_h = 1.0 / h
        inv_h2 = inv_h * inv_h
        Ke[:, :, :] = 0.0
        re[:, :] = 0.0
        be[:, :, :] = 0.0
        for q in range(n_q):
            v = qp[e, q]
            W = wr[q] * h
            Hx = H * xi[e, q]
            for m in range(L):
                c, s, th_x, pp, pm, rp, rm = v[0, m], v[1, m], v[2, m], v[3, m], v[4, m], v[5, m], v[6, m]
                Tp = Hx + kc * gp[m]
                Tm = Hx + kc * gm[m]
                chi_p = pp / rp
                chi_m = pm / rm
                fp = W * Tp * chi_p
                fm = W * Tm * chi_m
                kp = W * Tp / (rp * rp * rp)
                km = W * Tm / (rm * rm * rm)
                k_same = kp + km
                k_mixed = ell * (kp - km)
                tau = ell * (fp - fm)
                l2 = ell * ell * k_same
                sx = s * th_x
                co[0, m] = fp
                co[1, m] = fm
                co[2, m] = W * chi_p
                co[3, m] = W * chi_m
                co[4, m] = k_same * inv_h2
                co[5, m] = l2 * c * c * inv_h2
                co[6, m] = (-l2 * c * sx - tau * s) * inv_h
                co[7, m] = l2 * sx * sx - tau * c * th_x
                co[8, m] = k_mixed * c * inv_h2
                co[9, m] = -k_mixed * sx * inv_h
                co[10, m] = c
                co[11, m] = sx
            for a in range(4):
                nx = Nxe[q, a]
                nn = Ne[q, a]
                for m in range(L):
                    g = ell * (co[10, m] * nx - co[11, m] * nn)
                    dp[_W[a], m] = nx
                    dm[_W[a], m] = nx
                    dp[_T[a], m] = g
                    dm[_T[a], m] = -g
            for a in range(8):
                for m in range(L):
                    re[a, m] += co[0, m] * dp[a, m] + co[1, m] * dm[a, m]
                    be[0, a, m] += co[2, m] * dp[a, m]
                    be[1, a, m] += co[3, m] * dm[a, m]
            for bb in range(4 if with_band else 0):
                wb = _W[bb]
                tb = _T[bb]
                for a in range(bb + 1):
                    p0 = P[q, 0, a, bb]
                    p1 = P[q, 1, a, bb]
                    p2 = P[q, 2, a, bb]
                    wa = _W[a]
                    ta = _T[a]
                    for m in range(L):
                        Ke[wa, wb, m] += co[4, m] * p0
                        Ke[ta, tb, m] += co[5, m] * p0 + co[6, m] * p1 + co[7, m] * p2
                for a in range(4):
                    wa = _W[a]
                    p0 = P[q, 0, a, bb]
                    p3 = P[q, 3, a, bb]
                    r, s_ = (wa, tb) if wa < tb else (tb, wa)
                    for m in range(L):
                        Ke[r, s_, m] += co[8, m] * p0 + co[9, m] * p3
        for a in range(8):
            i = base + pos[1 + a]
            for m in range(L):
                res[i, m] += re[a, m]
                b[i, 0, m] += be[0, a, m]
                b[i, 1, m] += be[1, a, m]
        if not with_band:
            continue
        for a in range(8):
            scale[a] = h if pos[1 + a] % 2 == 1 else 1.0
        for j in range(8):
            pj = pos[1 + j]
            row = base + pj
            for i in range(j + 1):
                col = kd + pos[1 + i] - pj
                si = scale[i]
                sj = scale[j]
                for m in range(L):
                    band[row, col, m] += Ke[i, j, m] * si * sj


@nb.njit(cache=True, error_model="numpy")
def batch_cable_terms(U, A, A_tan, rhs, slots, constrained, res, band, b, kcw, rnorm, work, rows, lr_w, kc_rows,
                      with_band):
    """Per lane: ``res = A U + Σᵣ lr_wᵣ rowsᵣ (rowsᵣ · U) + F_c(U) − rhs``, ``band = A_tan + K_c(U)``
    (if ``with_band``; else ``band`` is left as it is),
    the cable gradients ``b[:, :2]`` and weights ``kcw[:2]``, the constant rows ``rows`` (extra, n)
    after them in ``b`` with their weights ``kc_rows`` in ``kcw``, the hinged-end constraints, and
    ``rnorm[m] = ||res||₂``: :func:`femmelan.integrators.newton._assemble` (plain form, with the
    band; ``rows`` its ``b[RANK:]``, ``lr_w`` its ``lr_w``) of each lane.
    ``work`` = (qp (n_el, n_q, 7, L), gp, gm (L,), tmp (3, L)).  Returns nothing."""
    geo, H, ell, k_cable, P, _ = slots[0]
    qp, gp, gm, tmp = work
    n, kd1, L = band.shape
    kd = kd1 - 1
    # res = -rhs + A U, in band_matvec_add's order
    for i in range(n):
        for m in range(L):
            res[i, m] = -rhs[i, m]
    for j in range(n):
        a = A[j, kd]
        for m in range(L):
            res[j, m] += a * U[j, m]
        for d in range(1, min(kd, j) + 1):
            a = A[j, kd - d]
            for m in range(L):
                res[j - d, m] += a * U[j, m]
                res[j, m] += a * U[j - d, m]
    c = np.empty(L)
    for r in range(lr_w.size):  # the constant low-rank part of A U, each lane's sum in dot's order
        for m in range(L):
            c[m] = 0.0
        for i in range(n):
            a = rows[r, i]
            for m in range(L):
                c[m] += a * U[i, m]
        for m in range(L):
            c[m] = lr_w[r] * c[m]
        for i in range(n):
            a = rows[r, i]
            for m in range(L):
                res[i, m] += c[m] * a
    for j in range(n if with_band else 0):
        for d in range(kd1):
            a = A_tan[j, d]
            for m in range(L):
                band[j, d, m] = a
    for i in range(2):
        for m in range(L):
            kcw[i, m] = k_cable
    if H != 0.0 or k_cable != 0.0:
        _cable_pass(U, geo, ell, qp, gp, gm, tmp)
        _cable_elements(geo, H, ell, k_cable, qp, P, gp, gm, res, band, b, kd, with_band)
    else:
        b[:, :, :] = 0.0
    for r in range(rows.shape[0]):
        for m in range(L):
            kcw[2 + r, m] = kc_rows[r]
        for i in range(n):
            a = rows[r, i]
            for m in range(L):
                b[i, 2 + r, m] = a
    for i in constrained:  # apply_constraints
        for m in range(L):
            res[i, m] = 0.0
        for r in range(b.shape[1]):
            for m in range(L):
                b[i, r, m] = 0.0
        if not with_band:
            continue
        for d in range(kd):
            for m in range(L):
                band[i, d, m] = 0.0
        for d in range(1, kd + 1):
            if i + d < n:
                for m in range(L):
                    band[i + d, kd - d, m] = 0.0
        for m in range(L):
            band[i, kd, m] = 1.0
    for m in range(L):
        rnorm[m] = 0.0
    for i in range(n):
        for m in range(L):
            rnorm[m] += res[i, m] * res[i, m]
    for m in range(L):
        rnorm[m] = math.sqrt(rnorm[m])


def cable_work(slots, L: int) -> tuple:
    """The workspace of :func:`batch_cable_terms` for ``L`` lanes."""
    yp = slots[0][0].yp
    return (np.zeros(yp.shape + (LANE_FIELDS, L)), np.zeros(L), np.zeros(L), np.zeros((3, L)))

