"""Compiled kernels of the one-sided hangers of MODEL.md §8 (slot ``hangers``): force, tangent, energy.

One-sided springs between the deck edges ``u± = w ± ℓ sin θ`` and the cables' own fields
``v±`` (downward positive; the cables themselves: :mod:`femmelan.model.cable_kernels`):
``e± = u± − v± + δ₀``, ``h± = k_h [e±]⁺`` [N/m] and

    Π_h = Σ± ∫ (k_h/2) ([e±]⁺² − δ₀²)      (zero at rest, where e± = δ₀ = M g / (2 k_h)),
    F_h · δU = Σ± ∫ h± (δw ± ℓ cos θ δθ − δv±),
    tangent  Σ± ∫ k_h 𝟙(e± ≥ 0) d± d±ᵀ − ∫ ℓ sin θ (h₊ − h₋) δθ Δθ,   d± = ∂e±/∂U.

The active set is taken per quadrature point; at ``e = 0`` the tangent is the derivative
from the taut side (``e → 0⁺``).  Every block of the hanger tangent is a multiple of
``N Nᵀ`` (values only), assembled from the physical value tables on each element; the
kernels follow :mod:`femmelan.model.kernels` (reference tables and element lengths, so
non-uniform meshes work) and share its helpers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .kernels import _sinc
from .trig import sincos

__all__ = ["HangerGeometry", "hanger_geometry", "add_hanger_terms", "hanger_energy", "add_hanger_discrete_gradient",
           "hanger_tensions", "hanger_extrema", "add_hanger_discrete_gradient_tangent",
           "HANGER_FIELDS"]

#: the fields the hanger kernels read, in the order of ``HangerGeometry.pos``
HANGER_FIELDS = ("w", "theta", "v_plus", "v_minus")


class HangerGeometry(NamedTuple):
    """What the hanger kernels read: reference values and weights, element lengths, the
    stiffness ``k_h`` [N/m²] and static stretch ``δ₀`` [m] at the quadrature points, and
    ``pos = [d, w(4), θ(4), v₊(4), v₋(4)]``: DOFs per node and element-local positions."""

    N: np.ndarray  # (n_q, 4) reference values, unit length
    weights: np.ndarray  # (n_q,) reference Gauss weights on [0, 1]
    h: np.ndarray  # (n_el,) element lengths [m]
    k: np.ndarray  # (n_el, n_q) hanger stiffness k_h [N/m²]; (0, n_q): inactive
    delta0: np.ndarray  # (n_el, n_q) static stretch δ₀ = M g / (2 k_h) [m]
    pos: np.ndarray  # (17,) int64
    scatter: np.ndarray  # (3, m) int64: where the tangent's block entries go (:func:`_scatter_pattern`)


def hanger_geometry(space, k, delta0) -> HangerGeometry:
    """The :class:`HangerGeometry` of a space with the fields of :data:`HANGER_FIELDS`;
    ``k``, ``delta0`` (n_el, n_q) at the space's quadrature points."""
    _, w, N, _, _ = space.reference_quadrature()
    pos = np.concatenate([[space.dofs_per_node], *[space.local_dofs(f) for f in HANGER_FIELDS]]).astype(np.int64)
    arrays = (N, w, space.element_lengths, k, delta0)
    return HangerGeometry(*(np.ascontiguousarray(a, dtype=float) for a in arrays), pos,
                          np.stack(_scatter_pattern(pos, space.kd)))


# ------------------------------------------------------------------ hangers

@nb.njit(cache=True, inline="always")
def _element_values(geo, e, Ne):
    """Physical values ``S_a N̂_a`` of the four shape functions on element ``e``; returns ``h``."""
    N, h = geo[0], geo[2][e]
    for q in range(N.shape[0]):
        for a in range(4):
            Ne[q, a] = (h if a % 2 == 1 else 1.0) * N[q, a]
    return h


@nb.njit(cache=True, inline="always")
def _hanger_fields(U, base, pos, q, Ne):
    """``w, θ, v₊, v₋`` at quadrature point q of the element whose DOFs start at ``base``."""
    w = 0.0
    th = 0.0
    vp = 0.0
    vm = 0.0
    for a in range(4):
        n = Ne[q, a]
        w += U[base + pos[1 + a]] * n
        th += U[base + pos[5 + a]] * n
        vp += U[base + pos[9 + a]] * n
        vm += U[base + pos[13 + a]] * n
    return w, th, vp, vm


# the blocks of the hanger tangent: (field A, field B) with A <= B in HANGER_FIELDS order
_BLOCK_A = (0, 0, 1, 0, 0, 1, 1, 2, 3)
_BLOCK_B = (0, 1, 1, 2, 3, 2, 3, 2, 3)


@nb.njit(cache=True)
def add_hanger_terms(U, geo, ell, res, band, with_band):
    """Add the hanger force to ``res`` and (if ``with_band``) its tangent to ``band``."""
    wr, k, d0, pos = geo[1], geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    re = np.empty(16)
    nn = np.empty(10)
    Ke = np.empty(90)
    for e in range(n_el):
        h = _element_values(geo, e, Ne)
        base = pos[0] * e
        re[:] = 0.0
        Ke[:] = 0.0
        for q in range(n_q):
            w, th, vp, vm = _hanger_fields(U, base, pos, q, Ne)
            c, s = sincos(th)
            kk = k[e, q]
            ep = w + ell * s - vp + d0[e, q]
            em = w - ell * s - vm + d0[e, q]
            hp = kk * ep if ep > 0.0 else 0.0
            hm = kk * em if em > 0.0 else 0.0
            W = wr[q] * h
            fw = W * (hp + hm)
            ft = W * ell * c * (hp - hm)
            for a in range(4):
                n = Ne[q, a]
                re[a] += fw * n
                re[4 + a] += ft * n
                re[8 + a] -= W * hp * n
                re[12 + a] -= W * hm * n
            if not with_band:
                continue
            ap = W * kk if ep >= 0.0 else 0.0  # the taut side at e = 0
            am = W * kk if em >= 0.0 else 0.0
            lc = ell * c
            # d₊ = (N, ℓ c N, −N, 0), d₋ = (N, −ℓ c N, 0, −N) on (w, θ, v₊, v₋)
            _shape_products(Ne, q, nn)
            _accumulate_blocks(Ke, nn, ap + am, lc * (ap - am), lc * lc * (ap + am) - W * ell * s * (hp - hm),
                               -ap, -am, -lc * ap, lc * am, ap, am)
        for a in range(16):
            res[base + pos[1 + a]] += re[a]
        if with_band:
            _scatter_blocks(Ke, base, geo[6], band)


@nb.njit(cache=True, inline="always")
def _shape_products(Ne, q, nn):
    """``nn[b(b+1)/2 + a] = N_a N_b`` at quadrature point q, ``a <= b`` (the upper triangle of ``N Nᵀ``)."""
    p = 0
    for bb in range(4):
        for a in range(bb + 1):
            nn[p] = Ne[q, a] * Ne[q, bb]
            p += 1


@nb.njit(cache=True, inline="always")
def _accumulate_blocks(Ke, nn, c0, c1, c2, c3, c4, c5, c6, c7, c8):
    """``Ke[blk] += c_blk N Nᵀ`` for the nine blocks (``Ke[10 blk + pair]``, upper triangles);
    the coefficients are scalars, not an array the stores could alias."""
    for p in range(10):
        x = nn[p]
        Ke[p] += c0 * x
        Ke[10 + p] += c1 * x
        Ke[20 + p] += c2 * x
        Ke[30 + p] += c3 * x
        Ke[40 + p] += c4 * x
        Ke[50 + p] += c5 * x
        Ke[60 + p] += c6 * x
        Ke[70 + p] += c7 * x
        Ke[80 + p] += c8 * x


@nb.njit(cache=True)
def _scatter_pattern(pos, kd):
    """Where the entries of the nine blocks go: for each, the element-local band row ``j``,
    the band column ``kd + i − j`` (``i <= j``, the blocks between two fields mirrored
    into the upper band) and its place in ``Ke`` (:func:`_accumulate_blocks`).  Every
    entry of an element's band lands once, so the order of the scatter changes no bits.
    Computed once per model (:attr:`HangerGeometry.scatter`)."""
    count = 0
    for blk in range(9):
        count += 10 if _BLOCK_A[blk] == _BLOCK_B[blk] else 16
    rows = np.empty(count, dtype=np.int64)
    cols = np.empty(count, dtype=np.int64)
    src = np.empty(count, dtype=np.int64)
    m = 0
    for blk in range(9):
        fa = 1 + 4 * _BLOCK_A[blk]
        fb = 1 + 4 * _BLOCK_B[blk]
        for bb in range(4):
            for a in range(bb + 1 if fa == fb else 4):
                i = pos[fa + a]
                j = pos[fb + bb]
                lo, hi = min(a, bb), max(a, bb)
                rows[m] = max(i, j)
                cols[m] = kd + min(i, j) - max(i, j)
                src[m] = 10 * blk + hi * (hi + 1) // 2 + lo
                m += 1
    return rows, cols, src


@nb.njit(cache=True, inline="always")
def _scatter_blocks(Ke, base, scatter, band):
    """Add the nine blocks ``Ke`` of the element whose DOFs start at ``base`` to the upper band
    (``scatter``: rows, columns and sources of :func:`_scatter_pattern`)."""
    for m in range(scatter.shape[1]):
        band[base + scatter[0, m], scatter[1, m]] += Ke[scatter[2, m]]


@nb.njit(cache=True)
def hanger_energy(U, geo, ell):
    """``Σ± ∫ (k_h/2)([e±]⁺² − δ₀²)`` [J], as ``(k/2)([e]⁺ − δ₀)([e]⁺ + δ₀)`` (no cancellation near rest)."""
    wr, k, d0, pos = geo[1], geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    total = 0.0
    for e in range(n_el):
        h = _element_values(geo, e, Ne)
        base = pos[0] * e
        for q in range(n_q):
            w, th, vp, vm = _hanger_fields(U, base, pos, q, Ne)
            s = math.sin(th)
            d = d0[e, q]
            ep = max(w + ell * s - vp + d, 0.0)
            em = max(w - ell * s - vm + d, 0.0)
            total += wr[q] * h * 0.5 * k[e, q] * ((ep - d) * (ep + d) + (em - d) * (em + d))
    return total


@nb.njit(cache=True, inline="always")
def _quotient(e0, e1, k):
    """The exact difference quotient of ``φ(e) = (k/2)[e]⁺²``: ``(φ(e₁) − φ(e₀))/(e₁ − e₀)``
    (``k [e]⁺`` when ``e₁ = e₀``); finite in every case (``e₁ ≠ e₀`` when the signs differ)."""
    if e0 > 0.0 and e1 > 0.0:
        return 0.5 * k * (e0 + e1)
    if e0 <= 0.0 and e1 <= 0.0:
        return 0.0
    p0 = max(e0, 0.0)
    p1 = max(e1, 0.0)
    return 0.5 * k * (p1 - p0) * (p1 + p0) / (e1 - e0)


@nb.njit(cache=True)
def add_hanger_discrete_gradient(U0, U1, geo, ell, res):
    """Add the discrete gradient of the hanger energy to ``res``: per quadrature point the
    exact quotient of :func:`_quotient` and ``sin θ₁ − sin θ₀ = cos θ̄ sinc(Δθ/2) Δθ``
    (``θ̄`` the mean, ``Δθ = θ₁ − θ₀``), so that ``F̄ · (U₁ − U₀) = Π_h(U₁) − Π_h(U₀)``."""
    wr, k, d0, pos = geo[1], geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    for e in range(n_el):
        h = _element_values(geo, e, Ne)
        base = pos[0] * e
        for q in range(n_q):
            w0, t0, vp0, vm0 = _hanger_fields(U0, base, pos, q, Ne)
            w1, t1, vp1, vm1 = _hanger_fields(U1, base, pos, q, Ne)
            s0 = math.sin(t0)
            s1 = math.sin(t1)
            d = d0[e, q]
            kk = k[e, q]
            gp = _quotient(w0 + ell * s0 - vp0 + d, w1 + ell * s1 - vp1 + d, kk)
            gm = _quotient(w0 - ell * s0 - vm0 + d, w1 - ell * s1 - vm1 + d, kk)
            ds = math.cos(0.5 * (t0 + t1)) * _sinc(0.5 * (t1 - t0))
            W = wr[q] * h
            for a in range(4):
                n = W * Ne[q, a]
                res[base + pos[1 + a]] += (gp + gm) * n
                res[base + pos[5 + a]] += ell * ds * (gp - gm) * n
                res[base + pos[9 + a]] -= gp * n
                res[base + pos[13 + a]] -= gm * n


@nb.njit(cache=True)
def hanger_tensions(U, geo, ell, h_plus, h_minus):
    """The hanger tensions ``h± = k_h [e±]⁺`` [N/m] at every quadrature point, into
    ``h_plus``, ``h_minus`` (n_el, n_q)."""
    k, d0, pos = geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    for e in range(n_el):
        _element_values(geo, e, Ne)
        base = pos[0] * e
        for q in range(n_q):
            w, th, vp, vm = _hanger_fields(U, base, pos, q, Ne)
            s = math.sin(th)
            h_plus[e, q] = k[e, q] * max(w + ell * s - vp + d0[e, q], 0.0)
            h_minus[e, q] = k[e, q] * max(w - ell * s - vm + d0[e, q], 0.0)


@nb.njit(cache=True, inline="always")
def _quotient_slope(e0, e1, k):
    """``2 ∂q/∂e₁`` of the quotient ``q(e₀, e₁)`` of :func:`_quotient`, in ``[0, k]``: ``k`` when
    both are taut, 0 when both are slack, ``k e₁(e₁ − 2e₀)/(e₁ − e₀)²`` or ``k e₀²/(e₀ − e₁)²``
    across the kink (continuous in both arguments)."""
    if e0 > 0.0 and e1 > 0.0:
        return k
    if e0 <= 0.0 and e1 <= 0.0:
        return 0.0
    d = e1 - e0
    if e1 > 0.0:
        return k * e1 * (e1 - 2.0 * e0) / (d * d)
    return k * e0 * e0 / (d * d)


@nb.njit(cache=True)
def add_hanger_discrete_gradient_tangent(U0, U1, geo, ell, band):
    """Add the Newton matrix of the hanger discrete gradient, ``≈ 2 ∂F̄_h/∂U₁``, to ``band``.

    The midpoint tangent ``K_h(Ū)`` misses the kink: where a hanger slackens or tightens
    within the step the secant slope of ``F̄_h`` differs from ``k_h 𝟙(ē ≥ 0)`` by O(k_h),
    and on the massless cable rows nothing else dominates, so Newton would only converge
    linearly.  This matrix uses the exact slope of the quotient, ``2 ∂q/∂e₁``
    (:func:`_quotient_slope`), on ``d̄ d̄ᵀ`` with ``d̄± = (N, ±ℓ D N, −N)``, ``D = cos θ̄ sinc(Δθ/2)``,
    and ``−ℓ sin θ̄ (q₊ − q₋) N Nᵀ`` on θθ: symmetric, exact on the ``w``, ``v±`` rows,
    O(Δθ) off on the θ rows (where the mass dominates)."""
    wr, k, d0, pos = geo[1], geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    nn = np.empty(10)
    Ke = np.empty(90)
    for e in range(n_el):
        h = _element_values(geo, e, Ne)
        base = pos[0] * e
        Ke[:] = 0.0
        for q in range(n_q):
            w0, t0, vp0, vm0 = _hanger_fields(U0, base, pos, q, Ne)
            w1, t1, vp1, vm1 = _hanger_fields(U1, base, pos, q, Ne)
            s0 = math.sin(t0)
            s1 = math.sin(t1)
            d = d0[e, q]
            kk = k[e, q]
            e0p, e1p = w0 + ell * s0 - vp0 + d, w1 + ell * s1 - vp1 + d
            e0m, e1m = w0 - ell * s0 - vm0 + d, w1 - ell * s1 - vm1 + d
            W = wr[q] * h
            ap = W * _quotient_slope(e0p, e1p, kk)
            am = W * _quotient_slope(e0m, e1m, kk)
            qp = _quotient(e0p, e1p, kk)
            qm = _quotient(e0m, e1m, kk)
            tm = 0.5 * (t0 + t1)
            lc = ell * math.cos(tm) * _sinc(0.5 * (t1 - t0))
            _shape_products(Ne, q, nn)
            _accumulate_blocks(Ke, nn, ap + am, lc * (ap - am), lc * lc * (ap + am) - W * ell * math.sin(tm) * (qp - qm),
                               -ap, -am, -lc * ap, lc * am, ap, am)
        _scatter_blocks(Ke, base, geo[6], band)


@nb.njit(cache=True)
def hanger_extrema(U, geo, ell, inv_q, element_min, out):
    """The validity monitor's reduction over the quadrature points: ``out = (min h±·inv_q,
    its flat point index, its side 0 (+) / 1 (−), max |θ|)``; ``element_min[e]`` lowered to
    the element's smallest ``h±·inv_q`` (``inv_q = 1/(Mg/2)``)."""
    k, d0, pos = geo[3], geo[4], geo[5]
    n_el, n_q = k.shape
    Ne = np.empty((n_q, 4))
    low = math.inf
    where = 0
    side = 0.0
    theta = 0.0
    for e in range(n_el):
        _element_values(geo, e, Ne)
        base = pos[0] * e
        for q in range(n_q):
            w, th, vp, vm = _hanger_fields(U, base, pos, q, Ne)
            s = math.sin(th)
            hp = k[e, q] * max(w + ell * s - vp + d0[e, q], 0.0) * inv_q
            hm = k[e, q] * max(w - ell * s - vm + d0[e, q], 0.0) * inv_q
            h = min(hp, hm)
            if h < element_min[e]:
                element_min[e] = h
            if h < low:
                low, where, side = h, e * n_q + q, 0.0 if hp <= hm else 1.0
            theta = max(theta, abs(th))
    out[0], out[1], out[2], out[3] = low, where, side, theta
