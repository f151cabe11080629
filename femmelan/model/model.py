"""The discrete bridge model: a sum of terms, with internal force, tangent (band + low rank) and energy.

For the DOF vector ``U`` of a :class:`~femmelan.fem.space.HermiteSpace` the discrete
potential energy is the sum of the terms' energies (MODEL.md §2 for the default terms)

    Π(U) = ½ Uᵀ K_s U − f_loadᵀ U + Σ_slots Π_slot(U),

with ``K_s`` the sum of the linear stiffness parts (bending EI, warping EJ, torsion GK),
``f_load`` the constant loads (dead load) and the nonlinear terms in kernel slots (the
cables: ``Σ± H ∫ ξ (r± − ξ) + Σ± (kc/2) Γ±²``, ``kc = A Ec / Lc``).  The internal force is
``F(U) = ∇Π`` (dead load included, so the rest state has ``F(0) = 0``) and the tangent
``∇²Π = band(U) + Σᵢ kcᵢ bᵢ bᵢᵀ``.

The hanger model: inextensible by default (MODEL.md §3, the term :class:`Cables`);
``hangers=HangerSettings(model="elastic", …)`` gives the extensible one-sided hangers of
MODEL.md §8 (terms :class:`~femmelan.model.hangers.FreeCables` and
:class:`~femmelan.model.hangers.ElasticHangers`) on a space with the fields
``v₊, w, θ, v₋`` (:func:`~femmelan.model.hangers.elastic_space`).

Time-dependent terms (the live loads of :mod:`femmelan.model.loads`, MODEL.md §9) follow
:meth:`Model.set_time`: :meth:`Model.external_force` returns the dead load plus their
``w`` part at ``t``, and their ``U``-dependent part (the torque ``p e cos θ``) sits in a
kernel slot, so that it enters :meth:`internal_force` (with a minus sign) and
:meth:`tangent` at the time last set.  ``damping`` (Rayleigh, ``C = α 𝕄 + β 𝕂₀``) is
applied by the integrators through :attr:`Model.damping_operator`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ..actions import RayleighDamping
from ..bridge import Bridge, HangerSettings
from ..fem.space import HermiteSpace
from ..linalg import BandedLowRank, band_matvec_add, band_quadratic_forms
from . import assembly
from .terms import Cables, DeadLoad, DeckBeam, Term

logger = logging.getLogger(__name__)

__all__ = ["Model", "ENERGY_TERMS"]

#: names of the energy terms of MODEL.md §2 (the default model), in J
ENERGY_TERMS = ("kinetic", "bending", "warping", "torsion", "cable_tension", "cable_stretch", "dead_load")


def _sum(parts: dict[str, np.ndarray], like: np.ndarray) -> np.ndarray:
    total = np.zeros_like(like)
    for part in parts.values():
        total += part
    return total


def _stack(parts: dict[str, np.ndarray], space: HermiteSpace) -> tuple[tuple[str, ...], np.ndarray]:
    """``(names, bands)``: the bands of ``parts`` stacked (P, n_dofs, kd + 1)."""
    shape = (space.n_dofs, space.kd + 1)
    bands = np.array([np.broadcast_to(band, shape) for band in parts.values()], dtype=float).reshape(-1, *shape)
    return tuple(parts), bands


def _quadratic_forms(stack: tuple[tuple[str, ...], np.ndarray], x: np.ndarray) -> dict[str, float]:
    """``{name: ½ xᵀ A x}`` [J] of the stacked bands (:func:`_stack`), in one compiled call."""
    names, bands = stack
    out = np.empty(len(names))
    band_quadratic_forms(bands, x, out)
    return dict(zip(names, out.tolist()))


@dataclass(frozen=True, eq=False)
class Model:
    """A bridge on a Hermite space, as the sum of its terms.

    The default terms are the deck beam, the dead load and the cables with inextensible
    hangers; ``cables=False`` drops the cables (H and A Ec/Lc), ``gravity=False`` the dead
    load (the beam-only limit of MODEL.md §6).  ``extra_terms`` are added to these.
    ``damping``: Rayleigh damping ``C = α 𝕄 + β 𝕂₀`` (None: undamped; with elastic hangers the
    inextensible model's on the deck only, see :mod:`femmelan.model.damping`).
    ``hangers``: None or inextensible settings keep the hangers of MODEL.md §3; elastic
    settings replace the cable term by the cables on their own fields and the one-sided
    hangers of MODEL.md §8 (the space must have the fields ``v_plus``, ``v_minus``).
    """

    bridge: Bridge
    space: HermiteSpace
    cables: bool = True
    gravity: bool = True
    extra_terms: tuple[Term, ...] = ()
    damping: RayleighDamping | None = None
    hangers: HangerSettings | None = None

    def __post_init__(self):
        if abs(self.space.L - self.bridge.L) > 1e-12 * self.bridge.L:
            raise ValueError(f"space span {self.space.L} m differs from bridge span L = {self.bridge.L} m")
        if self.elastic:
            from .hangers import CABLE_FIELDS

            missing = [f for f in ("w", "theta", *CABLE_FIELDS) if f not in self.space.fields]
            if missing:
                raise ValueError(f"elastic hangers need the space fields w, theta, v_plus, v_minus: {missing} missing "
                                 "(use femmelan.model.hangers.elastic_space)")
            if not self.cables:
                raise ValueError("elastic hangers need the cables (cables=False is not allowed with them)")
        slots = [t.slot for t in self.terms if t.slot is not None]
        unknown = [s for s in slots if s not in assembly.SLOTS]
        if unknown or len(set(slots)) != len(slots):
            raise ValueError(f"terms fill the kernel slots {slots}: each of {assembly.SLOTS} at most once")
        if len(set(slots) & set(assembly.SHARED_ROWS)) > 1:
            raise ValueError(f"terms fill the kernel slots {slots}: at most one of {assembly.SHARED_ROWS} "
                             "(they share the low-rank rows)")

    @property
    def elastic(self) -> bool:
        """True for the extensible one-sided hangers of MODEL.md §8."""
        return self.hangers is not None and self.hangers.elastic

    # ----- the terms -----
    @cached_property
    def terms(self) -> tuple[Term, ...]:
        """The terms the model is the sum of."""
        base: list[Term] = [DeckBeam(self.bridge)]
        if self.elastic:
            from .hangers import ElasticHangers, FreeCables

            base += [FreeCables(self.bridge, self.hangers.cable_mass), ElasticHangers(self.bridge, self.hangers)]
        elif self.cables:
            base.append(Cables(self.bridge))
        if self.gravity:
            base.append(DeadLoad(self.bridge))
        return (*base, *self.extra_terms)

    @cached_property
    def mass_parts(self) -> dict[str, np.ndarray]:
        return {k: v for t in self.terms for k, v in t.mass_parts(self.space).items()}

    @cached_property
    def stiffness_parts(self) -> dict[str, np.ndarray]:
        return {k: v for t in self.terms for k, v in t.stiffness_parts(self.space).items()}

    @cached_property
    def load_parts(self) -> dict[str, np.ndarray]:
        return {k: v for t in self.terms for k, v in t.load_parts(self.space).items()}

    @cached_property
    def energy_names(self) -> tuple[str, ...]:
        """Names of the energy terms [J], kinetic first (the default model: :data:`ENERGY_TERMS`)."""
        names = [*self.mass_parts, *self.stiffness_parts]
        for t in self.terms:
            names += [*t.energy_names(), *t.load_parts(self.space)]
        return tuple(dict.fromkeys(names))

    @cached_property
    def slots(self) -> tuple:
        """The data of every kernel slot (:mod:`femmelan.model.assembly`), inactive where no term fills it."""
        data = assembly.inactive_slots(self.space)
        for t in self.terms:
            if t.slot is not None:
                data[t.slot] = t.slot_data(self)
        slots = tuple(data[name] for name in assembly.SLOTS)
        self.__dict__["slots"] = slots  # the time terms read their slot when set_time(0) runs
        self.set_time(0.0)
        return slots

    def slot(self, name: str):
        """The data of one kernel slot."""
        return self.slots[assembly.SLOTS.index(name)]

    # ----- time-dependent terms -----
    @cached_property
    def _term_states(self) -> dict[str, dict]:
        return {}

    def term_state(self, name: str) -> dict:
        """The mutable running state of the term ``name`` on this model (e.g. the loads' time)."""
        return self._term_states.setdefault(name, {})

    @cached_property
    def time_terms(self) -> tuple[Term, ...]:
        """The terms that depend on time (``set_time``): the live loads."""
        return tuple(t for t in self.terms if getattr(t, "time_dependent", False))

    @cached_property
    def _external(self) -> np.ndarray:
        return self.dead_load.copy()

    def set_time(self, t: float) -> None:
        """Set the time [s] of the time-dependent terms: their load vectors and slot data
        follow in place (no allocation; nothing is done when nothing changes)."""
        for term in self.time_terms:
            term.set_time(self, t)

    def live_load_potential(self, U: np.ndarray, t: float) -> float:
        """``Π_L(U, t) = −∫ p (w + e sin θ)`` [J] of the live loads at ``t`` (sets the time)."""
        self.set_time(t)
        return float(sum(term.potential(self, U) for term in self.time_terms))

    def live_load_force(self, U: np.ndarray, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """``f_L(U, t) = −∇Π_L = ∫ p N_w + ∫ p e cos θ N_θ`` [N, N m] at ``t`` (sets the time),
        into ``out`` if given (no allocation then)."""
        out = np.zeros(self.space.n_dofs) if out is None else out
        out[:] = 0.0
        if self.time_terms:
            self.set_time(t)
            for term in self.time_terms:
                term.add_force(self, U, out)
        return out

    @cached_property
    def damping_operator(self):
        """``C = α 𝕄 + β 𝕂₀`` (:class:`~femmelan.model.damping.DampingOperator`), None if undamped."""
        if self.damping is None or not self.damping.active:
            return None
        from .damping import damping_operator, on_deck_fields

        if self.elastic:  # the deck damped as in the inextensible model, the cables not (damping.py)
            s = self.space
            deck = Model(self.bridge, HermiteSpace(s.L, s.n_elements, s.n_quad, mesh_nodes=s.mesh_nodes),
                         gravity=self.gravity)
            return on_deck_fields(damping_operator(deck, self.damping), deck.space, s)
        return damping_operator(self, self.damping)

    def damping_force(self, V: np.ndarray) -> np.ndarray:
        """``C V`` [N, N m] (zeros if undamped)."""
        op = self.damping_operator
        return np.zeros(self.space.n_dofs) if op is None else op.force(V)

    # ----- coefficients -----
    @property
    def H(self) -> float:
        """Rest cable tension in the equations [N] (0 without cables)."""
        return self.bridge.H if self.cables else 0.0

    @property
    def kc(self) -> float:
        """Cable stretching stiffness ``A Ec / Lc`` in the equations [N/m] (0 without cables)."""
        return self.bridge.cable_stiffness if self.cables else 0.0

    @property
    def Mg(self) -> float:
        """Dead load per unit length [N/m] (0 without gravity)."""
        return self.bridge.M * self.bridge.g if self.gravity else 0.0

    # ----- precomputed per mesh -----
    @cached_property
    def mass_band(self) -> np.ndarray:
        """Consistent mass, the sum of the mass parts [kg, kg m²], symmetric band."""
        return _sum(self.mass_parts, np.zeros((self.space.n_dofs, self.space.kd + 1)))

    @cached_property
    def stiffness_band(self) -> np.ndarray:
        """Linear stiffness, the sum of the stiffness parts (deck: EI, EJ, GK)."""
        return _sum(self.stiffness_parts, np.zeros((self.space.n_dofs, self.space.kd + 1)))

    @cached_property
    def dead_load(self) -> np.ndarray:
        """The constant external force [N]: the sum of the load parts (the dead load ``∫ M g δw``)."""
        return _sum(self.load_parts, np.zeros(self.space.n_dofs))

    @cached_property
    def force_scale(self) -> float:
        """Reference force for residual tolerances: ``|| ∫ M g δw ||₂`` [N], gravity on or off."""
        f = self.space.load_vector("w", self.bridge.M * self.bridge.g)
        f[self.space.constrained] = 0.0
        return float(np.linalg.norm(f))

    @property
    def constant_loads(self) -> bool:
        """Whether :meth:`external_force` is the same at every time and nothing else depends
        on it (the compiled time loop takes it as one vector): no live loads."""
        return not self.time_terms

    def external_force(self, t: float) -> np.ndarray:
        """The load vector [N] that a time step's right-hand side carries at time ``t`` [s]:
        the constant loads (:attr:`dead_load`) plus the ``w`` part of the time-dependent
        ones.  ``F(U) = ∇Π`` subtracts the constant loads, so a state with ``F(U) = 0`` is
        an equilibrium under them.  It sets the model's time (:meth:`set_time`): the
        ``U``-dependent part of the loads (``p e cos θ``, in their kernel slot, inside
        :meth:`internal_force`) follows.

        Integrators evaluate it at their own time (Newmark t₁, the midpoint t + dt/2,
        generalized-α t₁ − α_f dt), before their Newton iteration; the returned array
        (preallocated, filled in place) must not be modified.
        """
        if not self.time_terms:
            return self.dead_load
        self.set_time(t)
        f = self._external
        f[:] = self.dead_load
        for term in self.time_terms:
            term.add_load_vector(self, f)
        return f

    # ----- forces and tangents -----
    def _assemble(self, U: np.ndarray, with_band: bool):
        U = np.ascontiguousarray(U, dtype=float)
        F = -self.dead_load
        band_matvec_add(self.stiffness_band, U, F)
        band = self.stiffness_band.copy() if with_band else self.stiffness_band[:0]
        b = np.zeros((assembly.RANK, U.size))
        kc = np.zeros(assembly.RANK)
        assembly.add_nonlinear(U, self.slots, F, band, b, kc, with_band)
        return F, band, b, kc

    def internal_force(self, U: np.ndarray) -> np.ndarray:
        """``F(U) = ∇Π(U)`` [N, N m], all DOFs (no constraint applied); with live loads, minus
        their ``U``-dependent part ``∫ p e cos θ N_θ`` at the time last set."""
        return self._assemble(U, False)[0]

    def tangent(self, U: np.ndarray) -> BandedLowRank:
        """``∇²Π(U) = band + Σᵢ kcᵢ bᵢ bᵢᵀ`` as a :class:`BandedLowRank` operator."""
        _, band, b, kc = self._assemble(U, True)
        return BandedLowRank(band, b, kc)

    def cable_lengths(self, U: np.ndarray) -> tuple[float, float]:
        """``(Γ₊, Γ₋)``, the length changes of the two cables [m]."""
        from . import kernels

        if self.elastic:
            from .hangers import FreeCables

            return FreeCables.lengths(self, U)
        geo = self.slot("cables")[0]
        return kernels.cable_lengths(np.ascontiguousarray(U, dtype=float), geo, self.bridge.ell)

    # ----- the cables' own fields (elastic hangers) -----
    @cached_property
    def cable_dofs(self) -> np.ndarray:
        """The DOFs of the cables' own fields ``v±`` (values and slopes; empty for inextensible hangers)."""
        if not self.elastic:
            return np.zeros(0, dtype=np.int64)
        s = self.space
        return np.sort(np.concatenate([s.dofs(n) for f in ("v_plus", "v_minus") for n in (f, f + "_x")]))

    @cached_property
    def massless_dofs(self) -> np.ndarray:
        """DOFs without inertia by the model's definition (massless cables, ``cable_mass = 0``):
        their equations are algebraic, ``A = 0`` there.  Not detected from the mass band: a
        zero mass elsewhere (e.g. ℓ → 0) stays a singular-mass input error."""
        if self.elastic and self.hangers.cable_mass == 0.0:
            return self.cable_dofs
        return np.zeros(0, dtype=np.int64)

    def equilibrate_cables(self, U: np.ndarray, V: np.ndarray | None = None):
        """``(U, V)`` with the cable fields in equilibrium with the deck fields (elastic hangers,
        :func:`~femmelan.model.hangers.equilibrate_cables`); unchanged copies otherwise."""
        if not self.elastic:
            return np.array(U, dtype=float), (None if V is None else np.array(V, dtype=float))
        from .hangers import equilibrate_cables

        return equilibrate_cables(self, U, V)

    # ----- energy -----
    def potential_energy_terms(self, U: np.ndarray) -> dict[str, float]:
        """The potential terms [J], each zero at rest (MODEL.md §2 for the default terms)."""
        U = np.ascontiguousarray(U, dtype=float)
        values = _quadratic_forms(self._stacks["stiffness"], U)
        for t in self.terms:
            values.update(t.energy(self, U))
        for name, f in self.load_parts.items():
            values[name] = -float(f @ U)
        return {name: values[name] for name in self.energy_names if name in values}

    def potential_energy(self, U: np.ndarray) -> float:
        return float(sum(self.potential_energy_terms(U).values()))

    def kinetic_energy(self, V: np.ndarray) -> float:
        """``½ Vᵀ M V = ∫ M/2 w_t² + M ℓ²/6 θ_t²`` [J] (plus the cables' with a cable mass)."""
        return float(sum(self.kinetic_energy_terms(V).values()))

    def kinetic_energy_terms(self, V: np.ndarray) -> dict[str, float]:
        """``½ Vᵀ M_part V`` [J] per mass part (``kinetic``: the deck's)."""
        return _quadratic_forms(self._stacks["mass"], np.ascontiguousarray(V, dtype=float))

    @cached_property
    def _stacks(self) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
        """The mass and the stiffness parts' names and bands stacked (P, n, kd + 1) (:func:`_stack`)."""
        return {"mass": _stack(self.mass_parts, self.space), "stiffness": _stack(self.stiffness_parts, self.space)}

    def energy_terms(self, U: np.ndarray, V: np.ndarray) -> dict[str, float]:
        """All energy terms [J]; their sum is conserved by the exact flow."""
        return {**self.kinetic_energy_terms(V), **self.potential_energy_terms(U)}

    def energy(self, U: np.ndarray, V: np.ndarray) -> float:
        """Total energy [J], zero at rest."""
        return float(sum(self.energy_terms(U, V).values()))

    # ----- constraints -----
    def constrain(self, U: np.ndarray) -> np.ndarray:
        """A copy of ``U`` with the hinged-end value DOFs set to zero."""
        U = np.array(U, dtype=float)
        U[self.space.constrained] = 0.0
        return U
