"""The cables' values at every quadrature point, vectorised over the elements (numba).

The first pass of every cable kernel of the inextensible model (:mod:`femmelan.model.kernels`,
whose notation this follows): the deck fields ``w_x, θ, θ_x``, then ``cos θ, sin θ``,
``p± = y' + w_x ± ℓ cos θ θ_x``, ``r± = sqrt(1 + p±²)`` and ``W (r± − ξ)`` into the rows of a
point table (:data:`QP_FIELDS` × n_q × n_el, elements innermost), and the cables' length
changes ``Γ± = ∫ (r± − ξ) dx`` from it.  Each row is one loop over the elements, which the
compiler vectorises; the operations and their order are those of a point-by-point loop,
so the values are the same to the bit.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .trig import sincos

_W = (0, 1, 4, 5)  # element-local slots of w, w' at both nodes
_T = (2, 3, 6, 7)  # and of θ, θ'

QP_FIELDS = 9  # rows of the point table (n_q × n_el each): cos θ, sin θ, θ_x, p₊, p₋, r₊, r₋, W (r± − ξ)


@nb.njit(cache=True, inline="always")
def _stretch(p, yp, xi):
    """``r − ξ`` evaluated without cancellation as ``(p − y')(p + y') / (r + ξ)``."""
    r = math.sqrt(1.0 + p * p)
    return r, (p - yp) * (p + yp) / (r + xi)


@nb.njit(cache=True)
def _node_major(U, d, Un):
    """``Un[f, k] = U[d k + f]``: the DOFs of field slot ``f`` at node ``k`` side by side, so
    that the element-vectorised loops read an element's coefficients as contiguous rows."""
    n_nodes = Un.shape[1]
    for k in range(n_nodes):
        for f in range(d):
            Un[f, k] = U[d * k + f]


@nb.njit(cache=True, inline="always")
def _coefficient_row(Un, pos, d, a, n_el):
    """The row of ``Un`` that holds the coefficient at element-local position ``pos[1 + a]``
    of every element, from element 0 on (a view: node ``e + pos // d``, slot ``pos % d``)."""
    p = pos[1 + a]
    return Un[p % d, p // d:p // d + n_el]


@nb.njit(cache=True, inline="always")
def _interpolate(Un, pos, d, slots, shapes, q, n_el, out):
    """``out[e] = Σ_a U_e[slots[a]] shapes[q, a, e]`` (a = 0 … 3, summed from 0.0 in this order,
    as a point-by-point loop does), vectorised over the elements."""
    u0 = _coefficient_row(Un, pos, d, slots[0], n_el)
    u1 = _coefficient_row(Un, pos, d, slots[1], n_el)
    u2 = _coefficient_row(Un, pos, d, slots[2], n_el)
    u3 = _coefficient_row(Un, pos, d, slots[3], n_el)
    s0, s1, s2, s3 = shapes[q, 0], shapes[q, 1], shapes[q, 2], shapes[q, 3]
    for e in range(n_el):
        out[e] = (((0.0 + u0[e] * s0[e]) + u1[e] * s1[e]) + u2[e] * s2[e]) + u3[e] * s3[e]


@nb.njit(cache=True, error_model="numpy")
def _point_table(U, geo, ell, v):
    """Every quadrature point's ``cos θ, sin θ, θ_x, p±, r±`` and ``W (r± − ξ)`` into the rows of
    ``v`` (:data:`QP_FIELDS`, n_q, n_el), vectorised over the elements: one loop per row,
    the same operations in the same order as a point-by-point loop, so the same bits;
    ``cos``, ``sin`` by :func:`~femmelan.model.trig.sincos` (vectorised too)."""
    pos, W_t, yp_t, xi_t, N_t, Nx_t = geo[6], geo[7], geo[8], geo[9], geo[10], geo[11]
    n_q, n_el = yp_t.shape
    d = pos[0]
    Un = np.empty((d, n_el + 1))
    _node_major(U, d, Un)
    fields = np.empty((2, n_el))  # w_x, θ
    w_x, th = fields[0], fields[1]
    for q in range(n_q):
        c_r, s_r, tx_r, pp_r, pm_r, rp_r, rm_r, gp_r, gm_r = (v[0, q], v[1, q], v[2, q], v[3, q], v[4, q], v[5, q],
                                                              v[6, q], v[7, q], v[8, q])
        y_r, x_r, w_r = yp_t[q], xi_t[q], W_t[q]
        _interpolate(Un, pos, d, _W, Nx_t, q, n_el, w_x)
        _interpolate(Un, pos, d, _T, N_t, q, n_el, th)
        _interpolate(Un, pos, d, _T, Nx_t, q, n_el, tx_r)
        for e in range(n_el):
            c_r[e], s_r[e] = sincos(th[e])
        for e in range(n_el):
            pp_r[e] = y_r[e] + w_x[e] + ell * c_r[e] * tx_r[e]
        for e in range(n_el):
            pm_r[e] = y_r[e] + w_x[e] - ell * c_r[e] * tx_r[e]
        for e in range(n_el):
            rp_r[e] = math.sqrt(1.0 + pp_r[e] * pp_r[e])
        for e in range(n_el):
            rm_r[e] = math.sqrt(1.0 + pm_r[e] * pm_r[e])
        # W (p − y')(p + y')/(r + ξ) = W (r − ξ), in this order (results unchanged since 0.1)
        for e in range(n_el):
            gp_r[e] = w_r[e] * (pp_r[e] - y_r[e]) * (pp_r[e] + y_r[e]) / (rp_r[e] + x_r[e])
        for e in range(n_el):
            gm_r[e] = w_r[e] * (pm_r[e] - y_r[e]) * (pm_r[e] + y_r[e]) / (rm_r[e] + x_r[e])


@nb.njit(cache=True, error_model="numpy")
def _cable_pass(U, geo, ell, H, qp):
    """One pass over the quadrature points: ``(Σ± H ∫ ξ (r± − ξ), Γ₊, Γ₋)``, with ``r − ξ``
    accumulated as ``(p − y')(p + y')/(r + ξ)`` element by element, point by point; the
    point table (:func:`_point_table`) goes into ``qp`` (:data:`QP_FIELDS` × n_q × n_el)
    if it is not empty, for the assembly."""
    yp_t, xi_t = geo[8], geo[9]
    n_q, n_el = yp_t.shape
    v = qp if qp.shape[1] > 0 else np.empty((QP_FIELDS, n_q, n_el))
    _point_table(U, geo, ell, v)
    rest = 0.0
    gp = 0.0
    gm = 0.0
    for e in range(n_el):
        for q in range(n_q):
            gp += v[7, q, e]
            gm += v[8, q, e]
    if H != 0.0:
        W_t = geo[7]
        for e in range(n_el):
            for q in range(n_q):
                y, x = yp_t[q, e], xi_t[q, e]
                rest += W_t[q, e] * H * x * (_stretch(v[3, q, e], y, x)[1] + _stretch(v[4, q, e], y, x)[1])
    return rest, gp, gm
