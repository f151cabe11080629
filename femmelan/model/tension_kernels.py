"""Compiled kernels of the hanger and cable tensions of MODEL.md §7 at the quadrature points
(the formulas: :mod:`femmelan.monitors.tensions`): the per-point first pass, the tensions,
the full table and the validity monitor's min-reduction :func:`_extrema` (and
:func:`elastic_extrema`, that of the elastic-hanger model's own tensions), which the
compiled time loop (:func:`femmelan.integrators.loop.advance`) also calls on its sampled
steps."""

from __future__ import annotations

import math

import numba as nb

from .cable_kernels import free_cable_lengths
from .hanger_kernels import hanger_extrema


@nb.njit(cache=True, inline="always")
def _sincos(th):
    """``(sin θ, cos θ)``; for |θ| < 0.05 rad by their Taylor series to θ⁹ and θ⁸, whose
    remainders (below θ¹¹/11! and θ¹⁰/10!, 3e-20 relative) are far below round-off.  Not
    :func:`~femmelan.model.trig.sincos`: this kernel's point loop is scalar, where the branch
    is cheaper (the check at N = 512 took 62.5 µs with it, 79.6 µs with ``sincos``: single runs,
    not interleaved, of ``python scripts/bench.py --step-parts``)."""
    if abs(th) < 0.05:
        t2 = th * th
        c = 1.0 - t2 * (0.5 - t2 * (1.0 / 24 - t2 * (1.0 / 720 - t2 * (1.0 / 40320))))
        s = th * (1.0 - t2 * (1.0 / 6 - t2 * (1.0 / 120 - t2 * (1.0 / 5040 - t2 * (1.0 / 362880)))))
        return s, c
    return math.sin(th), math.cos(th)


@nb.njit(cache=True, inline="always")
def _first_pass(U, B, wq, yp, xi, pos, ell, ws):
    """Per point into ``ws`` (n_el, n_q, 7): ``1/r₊³, 1/r₋³, y' χ(p₊)/ξ, y' χ(p₋)/ξ, u₊_xx,
    u₋_xx, θ``; returns ``(Γ₊, Γ₋)`` [m], accumulated as ``(p − y')(p + y')/(r + ξ)`` like
    the model's own kernels."""
    n_el, n_q = yp.shape
    shared = B.shape[0] == 1  # a uniform mesh: one table for every element
    gp = 0.0
    gm = 0.0
    for e in range(n_el):
        base = pos[0] * e
        te = 0 if shared else e
        for q in range(n_q):
            Bq = B[te, q]
            w_x = 0.0
            w_xx = 0.0
            th = 0.0
            th_x = 0.0
            th_xx = 0.0
            for a in range(4):
                uw = U[base + pos[1 + a]]
                ut = U[base + pos[5 + a]]
                w_x += Bq[0, a] * uw
                w_xx += Bq[1, a] * uw
                th += Bq[2, a] * ut
                th_x += Bq[3, a] * ut
                th_xx += Bq[4, a] * ut
            s, c = _sincos(th)
            twist = ell * c * th_x
            bend = ell * (c * th_xx - s * th_x * th_x)
            y = yp[e, q]
            x_ = xi[e, q]
            pp = y + w_x + twist
            pm = y + w_x - twist
            rp = math.sqrt(1.0 + pp * pp)
            rm = math.sqrt(1.0 + pm * pm)
            W = wq[te, q]
            gp += W * (pp - y) * (pp + y) / (rp + x_)
            gm += W * (pm - y) * (pm + y) / (rm + x_)
            ip = 1.0 / rp
            im = 1.0 / rm
            slope = y / x_
            v = ws[e, q]
            v[0] = ip * ip * ip
            v[1] = im * im * im
            v[2] = slope * pp * ip
            v[3] = slope * pm * im
            v[4] = w_xx + bend
            v[5] = w_xx - bend
            v[6] = th
    return gp, gm


@nb.njit(cache=True, inline="always")
def _tensions(v, xi, H, kc, c2, gp, gm):
    """``(h₊, h₋, T₊, T₋)`` at one point from its :func:`_first_pass` slots ``v``."""
    rest = H * xi
    Tp = rest + kc * gp
    Tm = rest + kc * gm
    return Tp * (c2 - v[4]) * v[0] + c2 * H * v[2], Tm * (c2 - v[5]) * v[1] + c2 * H * v[3], Tp, Tm


@nb.njit(cache=True)
def _table(U, B, wq, yp, xi, pos, H, ell, kc, c2, ws, out):
    """Fill ``out`` (n_el, n_q, 5) with ``h₊, h₋`` [N/m], ``T₊, T₋`` [N] and ``θ`` [rad]."""
    gp, gm = _first_pass(U, B, wq, yp, xi, pos, ell, ws)
    n_el, n_q = xi.shape
    for e in range(n_el):
        for q in range(n_q):
            v = ws[e, q]
            hp, hm, Tp, Tm = _tensions(v, xi[e, q], H, kc, c2, gp, gm)
            out[e, q, 0] = hp
            out[e, q, 1] = hm
            out[e, q, 2] = Tp
            out[e, q, 3] = Tm
            out[e, q, 4] = v[6]


@nb.njit(cache=True)
def _extrema(U, B, wq, yp, xi, pos, H, ell, kc, c2, inv_q, ws, element_min, out):
    """The reduction of one state: ``out = [min h±/q, its point e·n_q + q, its side (0: +,
    1: −), min T±, max |θ|]`` with ``q = M g/2``; ``element_min[e]`` is lowered to the
    smallest ``h±/q`` of element e.  Allocates nothing."""
    gp, gm = _first_pass(U, B, wq, yp, xi, pos, ell, ws)
    n_el, n_q = xi.shape
    low, where, side = math.inf, -1, 0
    t_low, th_high = math.inf, 0.0
    for e in range(n_el):
        for q in range(n_q):
            v = ws[e, q]
            hp, hm, Tp, Tm = _tensions(v, xi[e, q], H, kc, c2, gp, gm)
            hp *= inv_q
            hm *= inv_q
            if hp < low:
                low, where, side = hp, e * n_q + q, 0
            if hm < low:
                low, where, side = hm, e * n_q + q, 1
            m = min(hp, hm)
            if m < element_min[e]:
                element_min[e] = m
            t_low = min(t_low, Tp, Tm)
            th_high = max(th_high, abs(v[6]))
    out[0] = low
    out[1] = where
    out[2] = side
    out[3] = t_low
    out[4] = th_high


@nb.njit(cache=True)
def elastic_extrema(U, hangers, ell, inv_q, element_min, cables, h_min_xi, kc, hx, out):
    """The reduction of one state of the elastic-hanger model (MODEL.md §8), in the layout of
    :func:`_extrema`: its own tensions ``h± = k_h [e±]⁺``
    (:func:`~femmelan.model.hanger_kernels.hanger_extrema`, ``hx`` a 4-buffer) and
    ``min T± = H min ξ + kc min Γ±`` [N] (``h_min_xi = H min ξ``; the cables' lengths
    from :func:`~femmelan.model.cable_kernels.free_cable_lengths`).  Allocates nothing."""
    hanger_extrema(U, hangers, ell, inv_q, element_min, hx)
    gp, gm = free_cable_lengths(U, cables)
    out[0] = hx[0]
    out[1] = hx[1]
    out[2] = hx[2]
    out[3] = h_min_xi + kc * min(gp, gm)
    out[4] = hx[3]
