"""The terms a model is the sum of.

A term is data plus what it contributes to the semi-discrete equations
``𝕄 Ü + F(U) = f(t)`` and to the energy, through one protocol:

* ``mass_parts(space)``: constant mass bands (name → band), kinetic energy ``½ VᵀMV``;
* ``stiffness_parts(space)``: constant linear stiffness bands (name → band), each with the
  energy ``½ UᵀKU`` under its own name;
* ``load_parts(space)``: constant external forces (name → vector), energy ``−fᵀU``;
* ``slot``: for a nonlinear term, the name of its compiled kernel slot in
  :mod:`femmelan.model.assembly` and ``slot_data(model)`` the data that fills it (the
  slot adds force, band and low-rank vectors in the one compiled call of Newton, and
  has an energy kernel of its own); ``energy(model, U)`` gives its energy terms.

:class:`~femmelan.model.model.Model` composes the terms once per mesh: linear parts are
summed into bands and vectors, nonlinear ones into the slots tuple.  Integrators see only
"constant bands, force vector, slots", so a term is added without touching them; a
linear term (like :class:`ElasticFoundation`) does not even touch the compiled code.

Why slots and not a compiled call per term object: numba cannot cache functions that
take other compiled functions as arguments, and a Python call per term per Newton
iteration costs more than the iteration itself at small N.  A slot is a fixed entry of
the compiled assembly with typed data; an absent term fills it with inactive data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..bridge import Bridge

__all__ = ["Term", "DeckBeam", "DeadLoad", "Cables", "ElasticFoundation"]


class Term:
    """Base class with empty contributions; subclasses override what they add."""

    name = "term"
    #: the kernel slot of a nonlinear term (None: the term is linear)
    slot: str | None = None

    def mass_parts(self, space) -> dict[str, np.ndarray]:
        return {}

    def stiffness_parts(self, space) -> dict[str, np.ndarray]:
        return {}

    def load_parts(self, space) -> dict[str, np.ndarray]:
        return {}

    def energy_names(self) -> tuple[str, ...]:
        """Names of the energy terms of the nonlinear part (linear parts are named by their dicts)."""
        return ()

    def slot_data(self, model):
        raise NotImplementedError(f"term {self.name!r} has no kernel slot")

    def energy(self, model, U: np.ndarray) -> dict[str, float]:
        """Energy terms [J] of the nonlinear part at ``U``."""
        return {}


@dataclass(frozen=True)
class DeckBeam(Term):
    """The deck: inertia of ``w`` and ``θ`` and the stiffness of bending (EI), warping (EJ)
    and Saint-Venant torsion (GK), MODEL.md §2:
    ``∫ M w δw + (Mℓ²/3) θ δθ`` and ``∫ EI w_xx δw_xx + EJ θ_xx δθ_xx + GK θ_x δθ_x``."""

    bridge: Bridge
    name = "deck"

    def mass_parts(self, space):
        b = self.bridge
        return {"kinetic": space.field_band(w=(b.M, 0.0, 0.0), theta=(b.torsional_inertia, 0.0, 0.0))}

    def stiffness_parts(self, space):
        b = self.bridge
        return {"bending": space.field_band(w=(0.0, 0.0, b.E * b.I)),
                "warping": space.field_band(theta=(0.0, 0.0, b.E * b.J)),
                "torsion": space.field_band(theta=(0.0, b.G * b.K, 0.0))}


@dataclass(frozen=True)
class DeadLoad(Term):
    """The deck's weight, ``−∫ M g w`` in the potential, ``∫ M g δw`` in the force [N]."""

    bridge: Bridge
    name = "dead_load"

    def load_parts(self, space):
        return {"dead_load": space.load_vector("w", self.bridge.M * self.bridge.g)}


@dataclass(frozen=True)
class Cables(Term):
    """Two cables holding the deck's edges through inextensible hangers (MODEL.md §2–3):
    ``Σ± H ∫ ξ (r± − ξ) + (A Ec / 2Lc) Γ±²``, with ``p± = y' + w_x ± ℓ cos θ θ_x``."""

    bridge: Bridge
    name = "cables"
    slot = "cables"

    def energy_names(self):
        return ("cable_tension", "cable_stretch")

    def slot_data(self, model):
        from . import kernels

        b = self.bridge
        geo = kernels.cable_geometry(model.space, b)
        P = kernels.shape_products(geo.N, geo.N_s)
        qp = np.empty((kernels.QP_FIELDS,) + geo.yp_t.shape)
        return (geo, b.H, b.ell, b.cable_stiffness, P, qp)

    def energy(self, model, U):
        from . import kernels

        geo, H, ell, kc = model.slot("cables")[:4]
        rest, stretch = kernels.cable_energy(U, geo, H, ell, kc)
        return {"cable_tension": rest, "cable_stretch": stretch}


@dataclass(frozen=True)
class ElasticFoundation(Term):
    """A Winkler bed under the deck, ``∫ (k/2) w²`` with ``k`` [N/m²] per unit length.

    Not part of the bridge model: the smallest linear term, used to show (and test) that
    a term is added through the protocol alone; a deck beam on it has
    ``ω_k² = ((kπ/L)⁴ EI + k) / M``.
    """

    stiffness: float
    name = "foundation"

    def stiffness_parts(self, space):
        return {"foundation": space.field_band(w=(self.stiffness, 0.0, 0.0))}
