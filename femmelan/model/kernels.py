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
space), so that the kernels run on non-uniform meshes and in spaces with more fields;
then the same tables point-major (``W = ŵ h``, ``y'``, ``ξ``, ``S N̂``, ``S N̂_s / h`` with the
elements innermost), which the inextensible model's kernels vectorise over.
Residuals and bands are *added to*, so that the caller can start from a linear part.
The first pass of every kernel (the values at the quadrature points and ``Γ±``) is
:mod:`femmelan.model.cable_points`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba as nb
import numpy as np

from .cable_points import QP_FIELDS, _T, _W, _cable_pass
from .trig import sincos


class CableGeometry(NamedTuple):
    """What the cable kernels read of the mesh and the cables at rest (see the module docstring)."""

    N: np.ndarray  # (n_q, 4) reference values, unit length
    N_s: np.ndarray  # (n_q, 4) reference s-derivatives
    weights: np.ndarray  # (n_q,) reference Gauss weights on [0, 1]
    h: np.ndarray  # (n_el,) element lengths [m]
    yp: np.ndarray  # (n_el, n_q) rest slope y'
    xi: np.ndarray  # (n_el, n_q) ξ = sqrt(1 + y'²)
    pos: np.ndarray  # (9,) int64: DOFs per node, then the 8 local positions
    # the same, point-major (elements innermost) for the element-vectorised kernels:
    W_t: np.ndarray  # (n_q, n_el) quadrature weights on the elements, ŵ_q h_e [m]
    yp_t: np.ndarray  # (n_q, n_el) y'
    xi_t: np.ndarray  # (n_q, n_el) ξ
    N_t: np.ndarray  # (n_q, 4, n_el) physical shape values S_a N̂ (S = (1, h, 1, h))
    Nx_t: np.ndarray  # (n_q, 4, n_el) physical x-derivatives S_a N̂_s / h [1/m]


def cable_geometry(space, bridge, fields: tuple[str, str] = ("w", "theta")) -> CableGeometry:
    """The :class:`CableGeometry` of a bridge on a space that has the fields ``w`` and ``theta``.

    ``fields`` names the two fields whose positions fill ``pos`` in the places of ``w`` and
    ``θ`` (the free cables of :mod:`femmelan.model.hanger_kernels` pass ``v₊``, ``v₋``)."""
    _, w, N, Ns, _ = space.reference_quadrature()
    x = space.quadrature()[0]
    yp = bridge.cable_slope(x)
    lw, lt = space.local_dofs(fields[0]), space.local_dofs(fields[1])
    pos = np.array([space.dofs_per_node, lw[0], lw[1], lt[0], lt[1], lw[2], lw[3], lt[2], lt[3]], dtype=np.int64)
    h = np.asarray(space.element_lengths, dtype=float)
    slope = np.array([1.0, 0.0, 1.0, 0.0])  # S_a = 1 for values, h for slopes (as _element_tables)
    S = np.where(slope[:, None] == 1.0, 1.0, h[None, :])  # (4, n_el)
    N_t = S[None, :, :] * N[:, :, None]
    Nx_t = S[None, :, :] * Ns[:, :, None] / h[None, None, :]
    xi = np.sqrt(1.0 + yp * yp)
    arrays = (N, Ns, w, h, yp, xi)
    point_major = (w[:, None] * h[None, :], yp.T, xi.T, N_t, Nx_t)
    return CableGeometry(*(np.ascontiguousarray(a, dtype=float) for a in arrays), pos,
                         *(np.ascontiguousarray(a, dtype=float) for a in point_major))


def shape_products(N, Nx):
    """Tables ``P[q] = (N_x N_xᵀ, N_x Nᵀ + N N_xᵀ, N Nᵀ, N_x Nᵀ)`` at each quadrature point, (n_q, 4, 4, 4)."""
    outer = lambda u, v: np.einsum("qa,qb->qab", u, v)  # noqa: E731
    return np.ascontiguousarray(np.stack([outer(Nx, Nx), outer(Nx, N) + outer(N, Nx), outer(N, N), outer(Nx, N)],
                                         axis=1))


#: elements per block of :func:`add_cable_terms`' element sums.  A block's values live in one
#: flat buffer, row ``r`` at ``r · BLOCK`` (a compile-time constant): the compiler then sees
#: that the rows do not overlap and vectorises the loops over the block's elements.
BLOCK = 32
# rows of the block buffer: coefficients (12), local force (8), gradients (2 × 8), matrix (8 × 8)
_CO, _RE, _BE, _KE = 0, 12 * BLOCK, 20 * BLOCK, 36 * BLOCK
_ELEMENT_ROWS = 36 + 64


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


@nb.njit(cache=True, error_model="numpy")
def add_cable_terms(U, geo, H, ell, kc, res, band, b, with_band, qp, P, torque):
    """Add the cable force to ``res`` and (if ``with_band``) the local tangent to ``band``;
    write the cable gradients ``b[0] = b₊``, ``b[1] = b₋``.  Returns ``(Γ₊, Γ₋)``.

    ``torque`` (n_el × n_q, or empty) adds the live loads' torque at the quadrature points,
    ``Σ W e`` of :mod:`~femmelan.model.loads`: force ``−τ_q cos θ N_θ``, tangent
    ``+τ_q sin θ N_θ N_θᵀ``, into the same element sums (no pass of its own).

    ``qp`` is a workspace of shape (:data:`QP_FIELDS`, n_q, n_el), ``P`` the shape-product
    tables of :func:`shape_products` on the unit reference element (n_q, 4, 4, 4).  Per
    element the contributions are summed in local 8-vectors ``d± = ∂p±/∂U_e`` and an
    8 × 8 matrix, then added to the global arrays once.  The reference products are
    scaled to the element by ``h^{-k}`` (k derivatives) in the coefficients and by
    ``S_a S_b`` (slope shapes carry ``h``) when the matrix is scattered.

    The element sums run over blocks of :data:`BLOCK` elements with the elements innermost
    (vectorised); each element's sums take the same terms in the same order as an
    element-by-element loop, and the block's sums are scattered element by element, so
    the results do not depend on the blocking (bit for bit).
    """
    pos, he = geo[6], geo[3]
    n_q, n_el = geo[7].shape
    kd = band.shape[1] - 1
    _, gam_p, gam_m = _cable_pass(U, geo, ell, 0.0, qp)
    b[:, :] = 0.0
    loaded = torque.shape[0] > 0
    # flat views: the block loops index them directly (a view per block and row costs more than the loop)
    n_t = n_q * n_el
    qpf = qp.reshape(QP_FIELDS * n_t)
    Wf, xif, Nf, Nxf = geo[7].reshape(n_t), geo[9].reshape(n_t), geo[10].reshape(4 * n_t), geo[11].reshape(4 * n_t)
    x = np.empty(_ELEMENT_ROWS * BLOCK)
    scale = np.empty(8)
    for e0 in range(0, n_el, BLOCK):
        m = min(BLOCK, n_el - e0)
        for r in range(_RE, _KE + (64 * BLOCK if with_band else 0)):
            x[r] = 0.0
        for q in range(n_q):
            _point_coefficients(qpf, n_t, q * n_el + e0, m, Wf, xif, he, e0, torque, q, loaded, H, kc, gam_p, gam_m,
                                ell, with_band, x)
            for a in range(4):
                o = (4 * q + a) * n_el + e0  # shape tables (n_q, 4, n_el)
                r_w, r_t = _RE + _W[a] * BLOCK, _RE + _T[a] * BLOCK
                bp_w, bp_t = _BE + _W[a] * BLOCK, _BE + _T[a] * BLOCK
                bm_w, bm_t = bp_w + 8 * BLOCK, bp_t + 8 * BLOCK
                for k in range(m):
                    nx = Nxf[o + k]
                    g = ell * (x[_CO + 10 * BLOCK + k] * nx - x[_CO + 11 * BLOCK + k] * Nf[o + k])
                    fp, fm = x[_CO + k], x[_CO + BLOCK + k]
                    x[r_w + k] += fp * nx + fm * nx
                    x[r_t + k] += fp * g + fm * -g
                    x[bp_w + k] += x[_CO + 2 * BLOCK + k] * nx
                    x[bp_t + k] += x[_CO + 2 * BLOCK + k] * g
                    x[bm_w + k] += x[_CO + 3 * BLOCK + k] * nx
                    x[bm_t + k] += x[_CO + 3 * BLOCK + k] * -g
                if loaded:
                    for k in range(m):
                        x[r_t + k] -= torque[e0 + k, q] * x[_CO + 10 * BLOCK + k] * Nf[o + k]
            if with_band:
                _add_point_matrix(x, P, q, m)
        for k in range(m):
            e = e0 + k
            base = pos[0] * e
            h = he[e]
            for a in range(8):
                i = base + pos[1 + a]
                res[i] += x[_RE + a * BLOCK + k]
                b[0, i] += x[_BE + a * BLOCK + k]
                b[1, i] += x[_BE + (8 + a) * BLOCK + k]
            if with_band:
                for a in range(8):
                    scale[a] = h if pos[1 + a] % 2 == 1 else 1.0
                for j in range(8):
                    pj = pos[1 + j]
                    for i in range(j + 1):
                        band[base + pj, kd + pos[1 + i] - pj] += x[_KE + (8 * i + j) * BLOCK + k] * scale[i] * scale[j]
    return gam_p, gam_m


@nb.njit(cache=True, inline="always")
def _point_coefficients(qpf, n_t, o, m, Wf, xif, he, e0, torque, q, loaded, H, kc, gam_p, gam_m, ell, with_band, x):
    """At point ``q`` of the block's ``m`` elements from ``e0`` (offset ``o = q n_el + e0`` in the
    flat point tables, ``n_t = n_q n_el`` apart), the coefficients of the force and tangent
    sums into the rows ``_CO + r`` of the block buffer ``x``: ``W T± χ±`` (0, 1), ``W χ±``
    (2, 3), ``cos θ`` (10), ``sin θ θ_x`` (11), and with the band the tangent's ``c_ww, c_tt0,
    c_tt1, c_tt2, c_wt0, c_wt3`` (4–9).

    ``d± = ∂p±/∂U_e`` is ``N_x`` on the w DOFs and ``±ℓ g`` on the θ DOFs,
    ``g = cos θ N_x − sin θ θ_x N``; ``Σ± k± d± d±ᵀ`` (``k± = W T± χ'(p±) = W T± / r±³``)
    with ``d₋ = d₊`` on w and ``−d₊`` on θ gives ``k₊ + k₋`` on the w–w and θ–θ blocks and
    ``k₊ − k₋`` on w–θ; every block is a combination of the shape-product tables
    ``P[0] = N_x N_xᵀ, P[1] = N_x Nᵀ + N N_xᵀ, P[2] = N Nᵀ, P[3] = N_x Nᵀ`` (reference
    tables, scaled by ``h^(−derivatives)`` here); the θ–θ block also gets
    ``−Σ± T± χ(p±)(±ℓ)(sin θ δθ Δθ)_x = −τ (sin θ P[1] + cos θ θ_x P[2])``, ``τ = ℓ W (T₊χ₊ − T₋χ₋)``,
    and the loads' torque ``+τ_q sin θ P[2]``."""
    for k in range(m):
        i = o + k
        c, s, th_x = qpf[i], qpf[n_t + i], qpf[2 * n_t + i]
        pp, pm, rp, rm = qpf[3 * n_t + i], qpf[4 * n_t + i], qpf[5 * n_t + i], qpf[6 * n_t + i]
        W = Wf[i]
        Tp = H * xif[i] + kc * gam_p
        Tm = H * xif[i] + kc * gam_m
        chi_p = pp / rp
        chi_m = pm / rm
        fp = W * Tp * chi_p
        fm = W * Tm * chi_m
        x[_CO + k] = fp
        x[_CO + BLOCK + k] = fm
        x[_CO + 2 * BLOCK + k] = W * chi_p
        x[_CO + 3 * BLOCK + k] = W * chi_m
        x[_CO + 10 * BLOCK + k] = c
        x[_CO + 11 * BLOCK + k] = s * th_x
    if not with_band:
        return
    for k in range(m):
        i = o + k
        c, s, th_x = qpf[i], qpf[n_t + i], qpf[2 * n_t + i]
        rp, rm = qpf[5 * n_t + i], qpf[6 * n_t + i]
        W = Wf[i]
        inv_h = 1.0 / he[e0 + k]
        inv_h2 = inv_h * inv_h
        Tp = H * xif[i] + kc * gam_p
        Tm = H * xif[i] + kc * gam_m
        fp, fm = x[_CO + k], x[_CO + BLOCK + k]
        kp = W * Tp / (rp * rp * rp)
        km = W * Tm / (rm * rm * rm)
        k_same = kp + km
        k_mixed = ell * (kp - km)
        tau = ell * (fp - fm)
        l2 = ell * ell * k_same
        sx = x[_CO + 11 * BLOCK + k]
        tq = torque[e0 + k, q] if loaded else 0.0
        x[_CO + 4 * BLOCK + k] = k_same * inv_h2
        x[_CO + 5 * BLOCK + k] = l2 * c * c * inv_h2
        x[_CO + 6 * BLOCK + k] = (-l2 * c * sx - tau * s) * inv_h
        x[_CO + 7 * BLOCK + k] = l2 * sx * sx - tau * c * th_x + tq * s
        x[_CO + 8 * BLOCK + k] = k_mixed * c * inv_h2
        x[_CO + 9 * BLOCK + k] = -k_mixed * sx * inv_h


@nb.njit(cache=True, inline="always")
def _add_point_matrix(x, P, q, m):
    """Add point ``q``'s tangent to the upper triangles of the block's element matrices (rows
    ``_KE + 8 i + j`` of the block buffer ``x``), from the coefficient rows of
    :func:`_point_coefficients`."""
    for bb in range(4):
        wb = _W[bb]
        tb = _T[bb]
        for a in range(bb + 1):
            p0 = P[q, 0, a, bb]
            p1 = P[q, 1, a, bb]
            p2 = P[q, 2, a, bb]
            k_ww = _KE + (8 * _W[a] + wb) * BLOCK
            k_tt = _KE + (8 * _T[a] + tb) * BLOCK
            for k in range(m):
                x[k_ww + k] += x[_CO + 4 * BLOCK + k] * p0
                x[k_tt + k] += (x[_CO + 5 * BLOCK + k] * p0 + x[_CO + 6 * BLOCK + k] * p1
                                + x[_CO + 7 * BLOCK + k] * p2)
        for a in range(4):  # w_a–θ_bb, upper triangle
            wa = _W[a]
            p0 = P[q, 0, a, bb]
            p3 = P[q, 3, a, bb]
            k_wt = _KE + ((8 * wa + tb) if wa < tb else (8 * tb + wa)) * BLOCK
            for k in range(m):
                x[k_wt + k] += x[_CO + 8 * BLOCK + k] * p0 + x[_CO + 9 * BLOCK + k] * p3


@nb.njit(cache=True)
def cable_lengths(U, geo, ell):
    """Length changes of the two cables ``(Γ₊, Γ₋)`` [m]."""
    _, gp, gm = _cable_pass(U, geo, ell, 0.0, np.empty((QP_FIELDS, 0, 0)))
    return gp, gm


@nb.njit(cache=True)
def cable_energy(U, geo, H, ell, kc):
    """The cable terms of the potential energy of MODEL.md §2 [J]:
    ``(Σ± H ∫ ξ (r± − ξ), Σ± (kc/2) Γ±²)``."""
    rest, gp, gm = _cable_pass(U, geo, ell, H, np.empty((QP_FIELDS, 0, 0)))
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
            c0 = sincos(th0)[0]
            c1 = sincos(th1)[0]
            y = yp[e, q]
            p0p = y + w_x0 + ell * c0 * th_x0
            p0m = y + w_x0 - ell * c0 * th_x0
            p1p = y + w_x1 + ell * c1 * th_x1
            p1m = y + w_x1 - ell * c1 * th_x1
            dr_p = (p0p + p1p) / (math.sqrt(1.0 + p0p * p0p) + math.sqrt(1.0 + p1p * p1p))
            dr_m = (p0m + p1m) / (math.sqrt(1.0 + p0m * p0m) + math.sqrt(1.0 + p1m * p1m))
            half = 0.5 * (th1 - th0)
            sinc = _sinc(half)
            c_mid, s_mid = sincos(0.5 * (th0 + th1))
            d_cos = -s_mid * sinc
            c_bar = 0.5 * (c0 + c1)
            thx_bar = 0.5 * (th_x0 + th_x1)
            W = wr[q] * h
            fp = W * (H * xi[e, q] + kc * gbar_p) * dr_p
            fm = W * (H * xi[e, q] + kc * gbar_m) * dr_m
            ft = torque[e, q] * c_mid * sinc if loaded else 0.0
            for a in range(4):
                res[base + pos[1 + _W[a]]] += (fp + fm) * Nxe[q, a]
                res[base + pos[1 + _T[a]]] += (ell * (fp - fm) * (c_bar * Nxe[q, a] + thx_bar * d_cos * Ne[q, a])
                                               - ft * Ne[q, a])
    return gbar_p, gbar_m
