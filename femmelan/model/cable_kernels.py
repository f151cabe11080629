"""Compiled kernels of the cables on their own fields ``v±`` (MODEL.md §8, slot ``free_cables``).

The cables of the extensible-hanger model (downward displacements ``v±``):
``p± = y' + v±_x``, ``r± = sqrt(1 + p±²)``, ``Γ± = ∫ (r± − ξ)``, ``T± = H ξ + kc Γ±`` and the
energy of MODEL.md §2 written with ``v±``,

    Π_c = Σ± H ∫ ξ (r± − ξ) + (kc/2) Γ±²,
    F_c · δU = Σ± ∫ T± χ(p±) δv±_x,   band Σ± ∫ T± χ'(p±) δv±_x Δv±_x,   b± = ∫ χ(p±) ∂v±_x/∂U.

They read a :class:`~femmelan.model.kernels.CableGeometry` whose positions name ``v₊`` in
the places of ``w`` and ``v₋`` in those of ``θ`` (``kernels.cable_geometry(space, bridge,
("v_plus", "v_minus"))``), and share its helpers (element tables, ``r − ξ`` without
cancellation).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .cable_points import _T, _W, _stretch
from .kernels import _deck_fields, _element_tables

__all__ = ["free_cable_lengths", "add_free_cable_terms", "free_cable_energy", "add_free_cable_discrete_gradient"]


@nb.njit(cache=True)
def free_cable_lengths(U, geo):
    """``(Γ₊, Γ₋)`` [m] of the cables on their own fields."""
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    gp = 0.0
    gm = 0.0
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        for q in range(n_q):
            vp_x, _, vm_x = _deck_fields(U, base, pos, q, Ne, Nxe)
            y = yp[e, q]
            W = wr[q] * h
            gp += W * _stretch(y + vp_x, y, xi[e, q])[1]
            gm += W * _stretch(y + vm_x, y, xi[e, q])[1]
    return gp, gm


@nb.njit(cache=True)
def add_free_cable_terms(U, geo, H, kc, res, band, b, with_band):
    """Add the free-cable force to ``res`` and (if ``with_band``) the local tangent to
    ``band``; write ``b[0] = b₊``, ``b[1] = b₋`` (weights ``kc``).  Returns ``(Γ₊, Γ₋)``."""
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    kd = band.shape[1] - 1
    gam_p, gam_m = free_cable_lengths(U, geo)
    b[:, :] = 0.0
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    re = np.empty(8)
    be = np.empty((2, 8))
    Ke = np.empty((2, 4, 4))
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        re[:] = 0.0
        be[:, :] = 0.0
        Ke[:, :, :] = 0.0
        for q in range(n_q):
            vp_x, _, vm_x = _deck_fields(U, base, pos, q, Ne, Nxe)
            y = yp[e, q]
            pp = y + vp_x
            pm = y + vm_x
            rp = math.sqrt(1.0 + pp * pp)
            rm = math.sqrt(1.0 + pm * pm)
            W = wr[q] * h
            Tp = H * xi[e, q] + kc * gam_p
            Tm = H * xi[e, q] + kc * gam_m
            fp = W * Tp * pp / rp
            fm = W * Tm * pm / rm
            for a in range(4):
                nx = Nxe[q, a]
                re[_W[a]] += fp * nx
                re[_T[a]] += fm * nx
                be[0, _W[a]] += W * pp / rp * nx
                be[1, _T[a]] += W * pm / rm * nx
            if with_band:
                kp = W * Tp / (rp * rp * rp)  # W T₊ χ'(p₊)
                km = W * Tm / (rm * rm * rm)
                for bb in range(4):
                    for a in range(bb + 1):
                        nn = Nxe[q, a] * Nxe[q, bb]
                        Ke[0, a, bb] += kp * nn
                        Ke[1, a, bb] += km * nn
        for a in range(8):
            i = base + pos[1 + a]
            res[i] += re[a]
            b[0, i] += be[0, a]
            b[1, i] += be[1, a]
        if with_band:
            for bb in range(4):
                jp = base + pos[1 + _W[bb]]
                jm = base + pos[1 + _T[bb]]
                for a in range(bb + 1):  # positions of one field increase with a: i <= j
                    band[jp, kd + base + pos[1 + _W[a]] - jp] += Ke[0, a, bb]
                    band[jm, kd + base + pos[1 + _T[a]] - jm] += Ke[1, a, bb]
    return gam_p, gam_m


@nb.njit(cache=True)
def free_cable_energy(U, geo, H, kc):
    """``(Σ± H ∫ ξ (r± − ξ), Σ± (kc/2) Γ±²)`` [J] of the free cables."""
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    rest = 0.0
    gp = 0.0
    gm = 0.0
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        for q in range(n_q):
            vp_x, _, vm_x = _deck_fields(U, base, pos, q, Ne, Nxe)
            y = yp[e, q]
            W = wr[q] * h
            sp_ = _stretch(y + vp_x, y, xi[e, q])[1]
            sm_ = _stretch(y + vm_x, y, xi[e, q])[1]
            rest += W * H * xi[e, q] * (sp_ + sm_)
            gp += W * sp_
            gm += W * sm_
    return rest, 0.5 * kc * (gp * gp + gm * gm)


@nb.njit(cache=True)
def add_free_cable_discrete_gradient(U0, U1, geo, H, kc, res):
    """Add the discrete gradient of the free-cable energy to ``res``:
    ``r₁ − r₀ = (p₀ + p₁)/(r₀ + r₁) (p₁ − p₀)`` per quadrature point and
    ``(kc/2)(Γ₁² − Γ₀²) = kc Γ̄ (Γ₁ − Γ₀)``, so ``F̄ · (U₁ − U₀) = Π_c(U₁) − Π_c(U₀)``."""
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    g0p, g0m = free_cable_lengths(U0, geo)
    g1p, g1m = free_cable_lengths(U1, geo)
    gbar_p = 0.5 * (g0p + g1p)
    gbar_m = 0.5 * (g0m + g1m)
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        for q in range(n_q):
            a0, _, c0 = _deck_fields(U0, base, pos, q, Ne, Nxe)
            a1, _, c1 = _deck_fields(U1, base, pos, q, Ne, Nxe)
            y = yp[e, q]
            p0p, p1p, p0m, p1m = y + a0, y + a1, y + c0, y + c1
            dr_p = (p0p + p1p) / (math.sqrt(1.0 + p0p * p0p) + math.sqrt(1.0 + p1p * p1p))
            dr_m = (p0m + p1m) / (math.sqrt(1.0 + p0m * p0m) + math.sqrt(1.0 + p1m * p1m))
            W = wr[q] * h
            fp = W * (H * xi[e, q] + kc * gbar_p) * dr_p
            fm = W * (H * xi[e, q] + kc * gbar_m) * dr_m
            for a in range(4):
                res[base + pos[1 + _W[a]]] += fp * Nxe[q, a]
                res[base + pos[1 + _T[a]]] += fm * Nxe[q, a]
