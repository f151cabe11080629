"""The compiled assembly of a model's nonlinear terms: one call for all kernel slots.

``slots`` is a tuple with one entry per slot, in :data:`SLOTS` order; each entry is the
data of the term that fills it (``Term.slot_data``) or, for an absent term, inactive data
of the same types (:func:`inactive_slots`).  The integrators' Newton iteration calls
:func:`add_nonlinear` (or :func:`add_nonlinear_discrete_gradient`) and never names a
term (the discrete-gradient Newton takes its matrix from
:func:`add_nonlinear_discrete_gradient_tangent`).  A slot adds to the residual ``res``,
to the ``band`` (if ``with_band``) and writes its low-rank vectors into its rows of ``b``
with their weights in ``kc``.

Slots:

* ``cables`` (low-rank rows 0, 1): the two cables through inextensible hangers,
  :mod:`femmelan.model.kernels`; data ``(geometry, H, ℓ, A Ec/Lc, P, qp)``.
* ``loads`` (banded only): the θ part ``−∫ p e sin θ`` of the live loads at the time last
  set, :mod:`femmelan.model.loads`; data ``(nodes, ŝ, ŵ, pos, live, L, points, …, torque)``;
  on elements a patch covers whole the cables' pass adds them (its ``torque`` table).
* ``free_cables`` (low-rank rows 0, 1): the cables on their own fields ``v±`` of the
  extensible-hanger model (MODEL.md §8), :mod:`femmelan.model.cable_kernels`; data
  ``(geometry on v±, H, A Ec/Lc)``.  It shares the two low-rank rows with ``cables``: a
  model fills at most one of the two (:class:`~femmelan.model.model.Model` checks it), so
  the rank stays 2 and the inextensible model's solve is unchanged.
* ``hangers`` (band only): the one-sided elastic hangers ``k_h [e±]⁺``,
  :mod:`femmelan.model.hanger_kernels`; data ``(HangerGeometry, ℓ)``, inactive with no
  elements.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from . import cable_kernels, hanger_kernels, kernels, loads

__all__ = ["SLOTS", "RANK", "SHARED_ROWS", "add_nonlinear", "add_nonlinear_discrete_gradient",
           "add_nonlinear_discrete_gradient_tangent", "inactive_slots"]

#: slot names, in the order of the slots tuple
SLOTS = ("cables", "loads", "free_cables", "hangers")
#: rows of the low-rank part (the two cables: b₊, b₋)
RANK = 2
#: slots that write the same low-rank rows (at most one of them may be active)
SHARED_ROWS = ("cables", "free_cables")


def inactive_slots(space) -> dict:
    """Data that switches every slot off (same types as active data, zero coefficients)."""
    from ..bridge import Bridge

    geo = kernels.cable_geometry(space, Bridge())
    P = kernels.shape_products(geo.N, geo.N_s)
    _, w, N, _, _ = space.reference_quadrature()
    none = np.zeros((0, N.shape[0]))
    hangers = hanger_kernels.HangerGeometry(np.ascontiguousarray(N), np.ascontiguousarray(w),
                                            np.ascontiguousarray(space.element_lengths, dtype=float), none,
                                            none.copy(), np.zeros(17, dtype=np.int64),
                                            np.zeros((3, 0), dtype=np.int64))
    return {"cables": (geo, 0.0, 0.0, 0.0, P, np.empty((kernels.QP_FIELDS, 0, 0))),
            "loads": loads.inactive_load_data(space),
            "free_cables": (geo, 0.0, 0.0),
            "hangers": (hangers, 0.0)}


@nb.njit(cache=True)
def add_nonlinear(U, slots, res, band, b, kc, with_band):
    """Add every slot's force to ``res`` and (if ``with_band``) its tangent to ``band``;
    write the low-rank rows ``b`` and their weights ``kc``."""
    geo, H, ell, k_cable, P, qp = slots[0]
    b[:, :] = 0.0
    kc[0] = k_cable
    kc[1] = k_cable
    cables = H != 0.0 or k_cable != 0.0
    if cables:
        kernels.add_cable_terms(U, geo, H, ell, k_cable, res, band, b, with_band, qp, P, slots[1][10])
    if slots[1][4].shape[0]:
        loads.add_load_terms(U, slots[1], res, band, with_band, cables)
    fgeo, fH, fk = slots[2]
    if fH != 0.0 or fk != 0.0:
        kc[0] = fk
        kc[1] = fk
        cable_kernels.add_free_cable_terms(U, fgeo, fH, fk, res, band, b, with_band)
    hgeo, hell = slots[3]
    hanger_kernels.add_hanger_terms(U, hgeo, hell, res, band, with_band)


@nb.njit(cache=True)
def add_nonlinear_discrete_gradient(U0, U1, slots, res):
    """Add every slot's discrete gradient ``F̄(U₀, U₁)`` (``F̄·(U₁ − U₀) = Π(U₁) − Π(U₀)``) to ``res``."""
    geo, H, ell, k_cable, P, qp = slots[0]
    cables = H != 0.0 or k_cable != 0.0
    if cables:
        kernels.add_cable_discrete_gradient(U0, U1, geo, H, ell, k_cable, res, slots[1][10])
    if slots[1][4].shape[0]:
        loads.add_load_discrete_gradient(U0, U1, slots[1], res, cables)
    fgeo, fH, fk = slots[2]
    if fH != 0.0 or fk != 0.0:
        cable_kernels.add_free_cable_discrete_gradient(U0, U1, fgeo, fH, fk, res)
    hgeo, hell = slots[3]
    hanger_kernels.add_hanger_discrete_gradient(U0, U1, hgeo, hell, res)


@nb.njit(cache=True)
def add_nonlinear_discrete_gradient_tangent(U0, U1, U_mid, slots, scratch, band, b, kc):
    """The Newton matrix of the discrete-gradient residual, ``≈ 2 ∂F̄(U₀, U₁)/∂U₁``, added to ``band``
    (low-rank rows into ``b``, ``kc``; ``scratch`` receives forces nobody reads).

    Smooth terms (the cables, the loads) give their tangent at the midpoint
    ``U_mid = (U₀ + U₁)/2``, which differs from the exact matrix by O(U₁ − U₀); the hangers
    give the secant slope of their kink
    (:func:`~femmelan.model.hanger_kernels.add_hanger_discrete_gradient_tangent`), without
    which Newton converges only linearly on the massless cable rows.  Without hangers this
    is ``add_nonlinear(U_mid, …)`` exactly."""
    geo, H, ell, k_cable, P, qp = slots[0]
    b[:, :] = 0.0
    kc[0] = k_cable
    kc[1] = k_cable
    cables = H != 0.0 or k_cable != 0.0
    if cables:
        kernels.add_cable_terms(U_mid, geo, H, ell, k_cable, scratch, band, b, True, qp, P, slots[1][10])
    if slots[1][4].shape[0]:
        loads.add_load_terms(U_mid, slots[1], scratch, band, True, cables)
    fgeo, fH, fk = slots[2]
    if fH != 0.0 or fk != 0.0:
        kc[0] = fk
        kc[1] = fk
        cable_kernels.add_free_cable_terms(U_mid, fgeo, fH, fk, scratch, band, b, True)
    hgeo, hell = slots[3]
    hanger_kernels.add_hanger_discrete_gradient_tangent(U0, U1, hgeo, hell, band)
