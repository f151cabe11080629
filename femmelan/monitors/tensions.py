"""Hanger and cable tensions of the inextensible-hanger model (MODEL.md §7) at the quadrature points.

Each cable is massless, so its vertical equilibrium gives the pull per unit length of
span of the hangers on side ± (the deck edge at ``y = ±ℓ``, displaced by
``u± = w ± ℓ sin θ``):

    h± = −(T± χ(p±))_x = T± (c₂ − u±_xx) / r±³ + c₂ H y' p± / (ξ r±),

with ``p± = y' + u±_x``, ``r± = √(1 + p±²)``, ``c₂ = −y'' = 8f/L²``, the cable tension
``T±(x) = H ξ(x) + (A Ec/Lc) Γ±`` and, for the second derivative of the edge,

    u±_xx = w_xx ± ℓ (cos θ θ_xx − sin θ θ_x²).

At rest ``h± = c₂ H = M g / 2`` and ``T± = H ξ``.  ``h±`` is the variational derivative of
the cable energy ``Σ± [H ∫ ξ (r± − ξ) + (kc/2) Γ±²]`` with respect to the edge
displacement ``u±`` (tests/test_validity.py checks it against finite differences).  The
fields come from a DOF vector with the Hermite second derivatives inside each element;
:func:`hanger_tensions` gives the arrays, ``_extrema`` the compiled min-reduction of the
validity monitor (:mod:`femmelan.monitors.validity`); the compiled kernels live in
:mod:`femmelan.model.tension_kernels`, where the compiled time loop reaches them too.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..model.tension_kernels import _extrema, _sincos, _table  # noqa: F401 (_sincos: the tests read it here)

__all__ = ["hanger_tensions", "HangerTensions", "point_tables", "PointTables"]


class PointTables(NamedTuple):
    """What the kernels read of a model, per quadrature point (element ``e``, point ``q``):
    ``B`` (n_el, n_q, 5, 4) the physical coefficients of ``w_x, w_xx, θ, θ_x, θ_xx`` on the
    element's four w and four θ shape coefficients, ``wq`` (n_el, n_q) weights [m] (both
    with one row only, shared by every element, on a uniform mesh: less memory traffic),
    ``yp``, ``xi`` (n_el, n_q) the cable at rest, ``pos`` = ``[d, w₀ … w₃, θ₀ … θ₃]``: DOFs per
    node and the element-local positions of the w and θ coefficients.  Built from the
    space's public tables, so any mesh and DOF layout works."""

    B: np.ndarray
    wq: np.ndarray
    yp: np.ndarray
    xi: np.ndarray
    pos: np.ndarray


def point_tables(model) -> PointTables:
    """The :class:`PointTables` of a model (of its space and bridge)."""
    space = model.space
    x, wq, N, Nx, Nxx = space.quadrature()
    shape = x.shape + (4,)
    B = np.stack([np.broadcast_to(T, shape) for T in (Nx, Nxx, N, Nx, Nxx)], axis=2)
    wq = np.broadcast_to(wq, x.shape)
    if np.all(B == B[:1]) and np.all(wq == wq[:1]):
        B, wq = B[:1], wq[:1]
    pos = np.array([space.dofs_per_node, *space.local_dofs("w"), *space.local_dofs("theta")], dtype=np.int64)
    yp = model.bridge.cable_slope(x)
    arrays = (B, wq, yp, np.sqrt(1.0 + yp * yp))
    # copies, writable: the compiled time loop's ``vd`` then has the types of ``loop.NO_SAMPLING``
    # (a read-only ``wq``, a broadcast view, made a second overload of the loop: 19 s to compile)
    return PointTables(*(np.array(a, dtype=float) for a in arrays), pos)


def _workspace(geo: PointTables) -> np.ndarray:
    return np.empty(geo.yp.shape + (7,))


def _coefficients(model) -> tuple[float, float, float, float]:
    """``(H [N], ℓ [m], kc [N/m], c₂ [1/m])`` of the model's cable terms, in the kernels' order."""
    b = model.bridge
    return float(model.H), float(b.ell), float(model.kc), 8.0 * b.f / b.L**2


@dataclass(frozen=True, eq=False)
class HangerTensions:
    """MODEL.md §7 at the quadrature points, arrays of shape (n_el, n_q) (side index 0: +ℓ).

    ``x`` [m]; ``h`` (2, n_el, n_q) hanger tension per unit length [N/m]; ``T`` (2, …)
    cable tension [N]; ``theta`` [rad]; ``q = M g/2`` [N/m], the rest value of ``h±``.
    """

    x: np.ndarray
    h: np.ndarray
    T: np.ndarray
    theta: np.ndarray
    q: float

    @property
    def ratio(self) -> np.ndarray:
        """``h± / (M g/2)`` [-]: 1 at rest, negative where a hanger would have to push."""
        return self.h / self.q


def hanger_tensions(model, U: np.ndarray) -> HangerTensions:
    """``h±``, ``T±`` and ``θ`` of the DOF vector ``U`` at ``model``'s quadrature points."""
    geo = point_tables(model)
    x = model.space.quadrature()[0]
    out = np.empty(x.shape + (5,))
    _table(np.ascontiguousarray(U, dtype=float), *geo, *_coefficients(model), _workspace(geo), out)
    return HangerTensions(x=x, h=np.moveaxis(out[..., :2], -1, 0), T=np.moveaxis(out[..., 2:4], -1, 0),
                          theta=out[..., 4], q=0.5 * model.bridge.M * model.bridge.g)
