"""Compiled kernels of the cable term with inextensible hangers (numba): force, tangent, energy.

The cables hang the deck's edges ``u± = w ± ℓ sin θ`` (MODEL.md §1–3).  With
``p± = y' + w_x ± ℓ cos θ θ_x``, ``r± = sqrt(1 + p±²)``, ``χ(p) = p / r``,
``Γ± = ∫ (r± − ξ) dx`` and ``T± = H ξ + kc Γ±`` (``kc = A Ec / Lc``):

* cable force (MODEL.md §3):   ``F_c · δU = Σ± ∫ T± χ(p±) δp±``
* local tangent (banded):      ``Σ± ∫ T± χ'(p±) δp± Δp± − ∫ T± χ(p±) (±ℓ)(sin θ δθ Δθ)_x``
* cable gradients:             ``b± = ∫ χ(p±) ∂p±/∂U``; full tangent = band + kc Σ± b± b±ᵀ.

Every kernel takes the :class:`CableGeometry` tuple ``geo = (N̂, N̂_s, ŵ, h, y', ξ, pos)``:
reference shape tables and weights on the unit element (n_q × 4, n_q), the element
lengths ``h`` (n_el,), the rest slope and ``ξ`` at the quadrature points (n_el × n_q)
and ``pos`` = ``[d, p₀ … p₇]``: the DOFs per node ``d`` and the element-local positions
of the coefficients ``(w₀, w₀', θ₀, θ₀', w₁, w₁', θ₁, θ₁')`` (``0 … 7`` in the deck
space), so that the kernels run on non-uniform meshes and in spaces with more fields.
Residuals and bands are *added to*, so that the caller can start from a linear part.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

_W = (0, 1, 4, 5)
_T = (2, 3, 6, 7)


class CableGeometry(NamedTuple):
    """What the cable kernels read of the mesh and the cables at rest (see the module docstring)."""

    N: np.ndarray  # (n_q, 4) reference values, unit length
    N_s: np.ndarray  # (n_q, 4) reference s-derivatives
    weights: np.ndarray  # (n_q,) reference Gauss weights on [0, 1]
    h: np.ndarray  # (n_el,) element lengths [m]
    yp: np.ndarray  # (n_el, n_q) rest slope y'
    xi: np.ndarray  # (n_el, n_q) ξ = sqrt(1 + y'²)
    pos: np.ndarray  # (9,) int64: DOFs per node, then the 8 local positions


def cable_geometry(space, bridge, fields: tuple[str, str] = ("w", "theta")) -> CableGeometry:
    """The :class:`CableGeometry` of a bridge on a space that has the fields ``w`` and ``theta``.

    ``fields`` names the two fields whose positions fill ``pos`` in the places of ``w`` and
    ``θ`` (the free cables of :mod:`femmelan.model.hanger_kernels` pass ``v₊``, ``v₋``)."""
    _, w, N, Ns, _ = space.reference_quadrature()
    x = space.quadrature()[0]
    yp = bridge.cable_slope(x)
    lw, lt = space.local_dofs(fields[0]), space.local_dofs(fields[1])
    pos = np.array([space.dofs_per_node, lw[0], lw[1], lt[0], lt[1], lw[2], lw[3], lt[2], lt[3]], dtype=np.int64)
    arrays = (N, Ns, w, space.element_lengths, yp, np.sqrt(1.0 + yp * yp))
    return CableGeometry(*(np.ascontiguousarray(a, dtype=float) for a in arrays), pos)


def shape_products(N, Nx):
    """Tables ``P[q] = (N_x N_xᵀ, N_x Nᵀ + N N_xᵀ, N Nᵀ, N_x Nᵀ)`` at each quadrature point, (n_q, 4, 4, 4)."""
    outer = lambda u, v: np.einsum("qa,qb->qab", u, v)  # noqa: E731
    return np.ascontiguousarray(np.stack([outer(Nx, Nx), outer(Nx, N) + outer(N, Nx), outer(N, N), outer(Nx, N)],
                                         axis=1))


QP_FIELDS = 7  # per quadrature point: cos θ, sin θ, θ_x, p₊, p₋, r₊, r₋


@nb.njit(cache=True, inline="always")
def _element_tables(geo, e, Ne, Nxe):
    """Physical values and x-derivatives of the four shape functions on element ``e``
    (``S_a N̂``, ``S_a N̂_s / h``, ``S = (1, h, 1, h)``) into ``Ne``, ``Nxe``; returns ``h``."""
    N, Ns, h = geo[0], geo[1], geo[3][e]
    for q in range(N.shape[0]):
        for a in range(4):
            sa = h if a % 2 == 1 else 1.0
            Ne[q, a] = sa * N[q, a]
            Nxe[q, a] = sa * Ns[q, a] / h
    return h


@nb.njit(cache=True, inline="always")
def _deck_fields(U, base, pos, q, Ne, Nxe):
    """``w_x, θ, θ_x`` of the element whose DOFs start at ``base``, at quadrature point q."""
    w_x = 0.0
    th = 0.0
    th_x = 0.0
    for a in range(4):
        uw = U[base + pos[1 + _W[a]]]
        ut = U[base + pos[1 + _T[a]]]
        w_x += uw * Nxe[q, a]
        th += ut * Ne[q, a]
        th_x += ut * Nxe[q, a]
    return w_x, th, th_x


@nb.njit(cache=True, inline="always")
def _stretch(p, yp, xi):
    """``r − ξ`` evaluated without cancellation as ``(p − y')(p + y') / (r + ξ)``."""
    r = math.sqrt(1.0 + p * p)
    return r, (p - yp) * (p + yp) / (r + xi)


@nb.njit(cache=True)
def _cable_pass(U, geo, ell, H, qp):
    """One pass over the quadrature points: ``(Σ± H ∫ ξ (r± − ξ), Γ₊, Γ₋)``, with ``r − ξ``
    accumulated as ``(p − y')(p + y')/(r + ξ)``; if ``qp`` is not empty (n_el × n_q × 7),
    also store ``cos θ, sin θ, θ_x, p±, r±`` per quadrature point for the assembly."""
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    store = qp.shape[0] > 0
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    rest = 0.0
    gp = 0.0
    gm = 0.0
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        for q in range(n_q):
            w_x, th, th_x = _deck_fields(U, base, pos, q, Ne, Nxe)
            c = math.cos(th)
            twist = ell * c * th_x
            y = yp[e, q]
            pp = y + w_x + twist
            pm = y + w_x - twist
            rp = math.sqrt(1.0 + pp * pp)
            rm = math.sqrt(1.0 + pm * pm)
            W = wr[q] * h
            # W (p − y')(p + y')/(r + ξ) = W (r − ξ), in this order (results unchanged since 0.1)
            gp += W * (pp - y) * (pp + y) / (rp + xi[e, q])
            gm += W * (pm - y) * (pm + y) / (rm + xi[e, q])
            if H != 0.0:
                rest += W * H * xi[e, q] * (_stretch(pp, y, xi[e, q])[1] + _stretch(pm, y, xi[e, q])[1])
            if store:
                v = qp[e, q]
                v[0] = c
                v[1] = math.sin(th)
                v[2] = th_x
                v[3] = pp
                v[4] = pm
                v[5] = rp
                v[6] = rm
    return rest, gp, gm


@nb.njit(cache=True)
def add_cable_terms(U, geo, H, ell, kc, res, band, b, with_band, qp, P, torque):
    """Add the cable force to ``res`` and (if ``with_band``) the local tangent to ``band``;
    write the cable gradients ``b[0] = b₊``, ``b[1] = b₋``.  Returns ``(Γ₊, Γ₋)``.

    ``torque`` (n_el × n_q, or empty) adds the live loads' torque at the quadrature points,
    ``Σ W e`` of :mod:`~femmelan.model.loads`: force ``−τ_q cos θ N_θ``, tangent
    ``+τ_q sin θ N_θ N_θᵀ``, into the same element sums (no pass of its own).

    ``qp`` is a workspace of shape (n_el, n_q, :data:`QP_FIELDS`), ``P`` the shape-product
    tables of :func:`shape_products` on the unit reference element (n_q, 4, 4, 4).  Per
    element the contributions are summed in local 8-vectors ``d± = ∂p±/∂U_e`` and an
    8 × 8 matrix, then added to the global arrays once.  The reference products are
    scaled to the element by ``h^{-k}`` (k derivatives) in the coefficients and by
    ``S_a S_b`` (slope shapes carry ``h``) when the matrix is scattered.
    """
    wr, yp, xi, pos = geo[2], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    kd = band.shape[1] - 1
    _, gam_p, gam_m = _cable_pass(U, geo, ell, 0.0, qp)
    b[:, :] = 0.0
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    dp = np.empty(8)
    dm = np.empty(8)
    Ke = np.empty((8, 8))
    re = np.empty(8)
    be = np.empty((2, 8))
    scale = np.empty(8)
    loaded = torque.shape[0] > 0
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        inv_h = 1.0 / h
        inv_h2 = inv_h * inv_h
        Ke[:, :] = 0.0
        re[:] = 0.0
        be[:, :] = 0.0
        for q in range(n_q):
            v = qp[e, q]
            c, s, th_x, pp, pm, rp, rm = v[0], v[1], v[2], v[3], v[4], v[5], v[6]
            W = wr[q] * h
            Tp = H * xi[e, q] + kc * gam_p
            Tm = H * xi[e, q] + kc * gam_m
            chi_p = pp / rp
            chi_m = pm / rm
            # d± = ∂p±/∂U_e: N_x on the w DOFs, ±ℓ g on the θ DOFs, g = cos θ N_x − sin θ θ_x N
            for a in range(4):
                g = ell * (c * Nxe[q, a] - s * th_x * Ne[q, a])
                dp[_W[a]] = Nxe[q, a]
                dm[_W[a]] = Nxe[q, a]
                dp[_T[a]] = g
                dm[_T[a]] = -g
            fp = W * Tp * chi_p
            fm = W * Tm * chi_m
            for a in range(8):
                re[a] += fp * dp[a] + fm * dm[a]
                be[0, a] += W * chi_p * dp[a]
                be[1, a] += W * chi_m * dm[a]
            tq = torque[e, q] if loaded else 0.0
            if loaded:
                for a in range(4):
                    re[_T[a]] -= tq * c * Ne[q, a]
            if not with_band:
                continue
            kp = W * Tp / (rp * rp * rp)  # W T₊ χ'(p₊)
            km = W * Tm / (rm * rm * rm)
            # Σ± k± d± d±ᵀ with d₋ = d₊ on w and −d₊ on θ gives (k₊ + k₋) on the w–w and θ–θ
            # blocks and (k₊ − k₋) on w–θ; with g = cos θ N_x − sin θ θ_x N every block is a
            # combination of the shape-product tables P[0] = N_x N_xᵀ, P[1] = N_x Nᵀ + N N_xᵀ,
            # P[2] = N Nᵀ, P[3] = N_x Nᵀ; the θ–θ block also gets
            # −Σ± T± χ(p±)(±ℓ)(sin θ δθ Δθ)_x = −τ (sin θ P[1] + cos θ θ_x P[2]).
            # Reference tables: P[k] of the element = S S̃ᵀ P̂[k] / h^(derivatives).
            k_same = kp + km
            k_mixed = ell * (kp - km)
            tau = ell * (fp - fm)
            l2 = ell * ell * k_same
            sx = s * th_x
            c_ww = k_same * inv_h2
            c_tt0 = l2 * c * c * inv_h2
            c_tt1 = (-l2 * c * sx - tau * s) * inv_h
            c_tt2 = l2 * sx * sx - tau * c * th_x + tq * s
            c_wt0 = k_mixed * c * inv_h2
            c_wt3 = -k_mixed * sx * inv_h
            for bb in range(4):
                wb = _W[bb]
                tb = _T[bb]
                for a in range(bb + 1):
                    p0 = P[q, 0, a, bb]
                    Ke[_W[a], wb] += c_ww * p0
                    Ke[_T[a], tb] += c_tt0 * p0 + c_tt1 * P[q, 1, a, bb] + c_tt2 * P[q, 2, a, bb]
                for a in range(4):  # w_a–θ_bb, upper triangle
                    wa = _W[a]
                    v = c_wt0 * P[q, 0, a, bb] + c_wt3 * P[q, 3, a, bb]
                    if wa < tb:
                        Ke[wa, tb] += v
                    else:
                        Ke[tb, wa] += v
        for a in range(8):
            i = base + pos[1 + a]
            res[i] += re[a]
            b[0, i] += be[0, a]
            b[1, i] += be[1, a]
        if with_band:
            for a in range(8):
                scale[a] = h if pos[1 + a] % 2 == 1 else 1.0
            for j in range(8):
                pj = pos[1 + j]
                for i in range(j + 1):
                    band[base + pj, kd + pos[1 + i] - pj] += Ke[i, j] * scale[i] * scale[j]
    return gam_p, gam_m


@nb.njit(cache=True)
def cable_lengths(U, geo, ell):
    """Length changes of the two cables ``(Γ₊, Γ₋)`` [m]."""
    _, gp, gm = _cable_pass(U, geo, ell, 0.0, np.empty((0, 0, QP_FIELDS)))
    return gp, gm


@nb.njit(cache=True)
def cable_energy(U, geo, H, ell, kc):
    """The cable terms of the potential energy of MODEL.md §2 [J]:
    ``(Σ± H ∫ ξ (r± − ξ), Σ± (kc/2) Γ±²)``."""
    rest, gp, gm = _cable_pass(U, geo, ell, H, np.empty((0, 0, QP_FIELDS)))
    return rest, 0.5 * kc * (gp * gp + gm * gm)


@nb.njit(cache=True, inline="always")
def _sinc(z):
    """``sin z / z``, with its Taylor series near 0."""
    if abs(z) < 1e-4:
        return 1.0 - z * z / 6.0
    return math.sin(z) / z


@nb.njit(cache=True)
def add_cable_discrete_gradient(U0, U1, geo, H, ell, kc, res, torque):
    """Add the discrete gradient ``F̄_c(U₀, U₁)`` of the cable energy to ``res``, and that of the
    live loads' torque potential ``−Σ_q τ_q sin θ`` at the points of the ``torque`` table
    (:func:`add_cable_terms`; empty: none), ``−τ_q cos θ̄ sinc(Δθ/2) N_θ``.

    ``F̄_c · (U₁ − U₀) = Π_c(U₁) − Π_c(U₀)`` holds exactly (to round-off) for the cable
    energy ``Π_c = Σ± [H ∫ ξ (r± − ξ) + (kc/2) Γ±²]``, and ``F̄_c(U, U) = F_c(U)``.  Built
    from exact difference quotients at each quadrature point:

    * ``r₁ − r₀ = D_r (p₁ − p₀)`` with ``D_r = (p₀ + p₁)/(r₀ + r₁)``;
    * ``Δ(cos θ θ_x) = c̄ Δθ_x + θ̄_x D_c Δθ`` with averages ``c̄, θ̄_x`` and
      ``D_c = (cos θ₁ − cos θ₀)/Δθ = −sin θ̄ sinc(Δθ/2)``;
    * ``(kc/2)(Γ₁² − Γ₀²) = kc Γ̄ (Γ₁ − Γ₀)``, ``Γ̄ = (Γ₀ + Γ₁)/2``.

    It is symmetric in ``U₀, U₁``, so the midpoint scheme built on it is time-reversible.
    Returns ``(Γ̄₊, Γ̄₋)``.
    """
    wr, he, yp, xi, pos = geo[2], geo[3], geo[4], geo[5], geo[6]
    n_el, n_q = yp.shape
    Ne = np.empty((n_q, 4))
    Nxe = np.empty((n_q, 4))
    g0p, g0m = cable_lengths(U0, geo, ell)
    g1p, g1m = cable_lengths(U1, geo, ell)
    gbar_p = 0.5 * (g0p + g1p)
    gbar_m = 0.5 * (g0m + g1m)
    loaded = torque.shape[0] > 0
    for e in range(n_el):
        h = _element_tables(geo, e, Ne, Nxe)
        base = pos[0] * e
        for q in range(n_q):
            w_x0, th0, th_x0 = _deck_fields(U0, base, pos, q, Ne, Nxe)
            w_x1, th1, th_x1 = _deck_fields(U1, base, pos, q, Ne, Nxe)
            c0 = math.cos(th0)
            c1 = math.cos(th1)
            y = yp[e, q]
            p0p = y + w_x0 + ell * c0 * th_x0
            p0m = y + w_x0 - ell * c0 * th_x0
            p1p = y + w_x1 + ell * c1 * th_x1
            p1m = y + w_x1 - ell * c1 * th_x1
            dr_p = (p0p + p1p) / (math.sqrt(1.0 + p0p * p0p) + math.sqrt(1.0 + p1p * p1p))
            dr_m = (p0m + p1m) / (math.sqrt(1.0 + p0m * p0m) + math.sqrt(1.0 + p1m * p1m))
            half = 0.5 * (th1 - th0)
            sinc = _sinc(half)
            d_cos = -math.sin(0.5 * (th0 + th1)) * sinc
            c_bar = 0.5 * (c0 + c1)
            thx_bar = 0.5 * (th_x0 + th_x1)
            W = wr[q] * h
            fp = W * (H * xi[e, q] + kc * gbar_p) * dr_p
            fm = W * (H * xi[e, q] + kc * gbar_m) * dr_m
            ft = torque[e, q] * math.cos(0.5 * (th0 + th1)) * sinc if loaded else 0.0
            for a in range(4):
                res[base + pos[1 + _W[a]]] += (fp + fm) * Nxe[q, a]
                res[base + pos[1 + _T[a]]] += (ell * (fp - fm) * (c_bar * Nxe[q, a] + thx_bar * d_cos * Ne[q, a])
                                               - ft * Ne[q, a])
    return gbar_p, gbar_m
