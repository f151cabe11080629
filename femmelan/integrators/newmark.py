"""Newmark's implicit scheme with Newton's method on each step.

    U₁ = U₀ + dt V₀ + dt² [(½ − β) A₀ + β A₁]
    V₁ = V₀ + dt [(1 − γ) A₀ + γ A₁]
    M A₁ + F(U₁) = 0,      F = ∇Π (internal force including dead load)

solved for ``U₁``: ``(M/(β dt²) + K_s) U₁ + F_c(U₁) = M Ũ/(β dt²) + f_dead`` with the
predictor ``Ũ = U₀ + dt V₀ + dt² (½ − β) A₀``.  The default β = 1/4, γ = 1/2 (average
acceleration) is second order and non-dissipative; it conserves energy only for linear
problems (PITFALLS.md): on this model the energy error is O(dt²).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from ..linalg import BandedLowRank
from ..model import Model
from . import loop, newton
from .base import NewtonSettings, State, register

logger = logging.getLogger(__name__)

__all__ = ["Newmark", "NewmarkStepper", "initial_state"]


def initial_state(model: Model, U0: np.ndarray, V0: np.ndarray, t0: float = 0.0) -> State:
    """State with the consistent initial acceleration ``M A₀ = f(t₀) − F(U₀) − C V₀``
    (live loads at ``t₀``, damping; constraints applied).

    A model with cable fields (elastic hangers, MODEL.md §8) first puts the cables in
    equilibrium with the given deck fields (``Model.equilibrate_cables``: ``v±`` and their
    velocities); massless DOFs get ``A₀ = 0`` (their rows are algebraic: identity rows in
    the mass solve, with ``F = 0`` there after the equilibration).
    """
    U0 = model.constrain(U0)
    V0 = model.constrain(V0)
    if model.cable_dofs.size:
        U0, V0 = model.equilibrate_cables(U0, V0)
    F = model.external_force(t0) - model.dead_load  # the live loads' w part at t₀; sets the time
    F -= model.internal_force(U0) + model.damping_force(V0)
    algebraic = np.union1d(model.space.constrained, model.massless_dofs).astype(np.int64)
    F[algebraic] = 0.0
    mass = model.mass_band.copy()
    b = np.zeros((1, U0.size))
    newton.apply_constraints(algebraic, np.zeros(U0.size), mass, b)
    A0 = BandedLowRank(mass, b, 0.0).solve(F)
    return State(t=float(t0), U=U0, V=V0, A=A0)


@register
@dataclass(frozen=True)
class Newmark:
    """Newmark-β with parameters ``beta``, ``gamma`` and Newton settings."""

    name = "newmark"
    order = 2
    conserves_energy = False

    beta: float = 0.25
    gamma: float = 0.5
    newton: NewtonSettings = field(default_factory=NewtonSettings)

    def __post_init__(self):
        if not (math.isfinite(self.gamma) and self.gamma >= 0.5):
            raise ValueError(f"Newmark 'gamma' = {self.gamma!r} is not allowed: must be >= 0.5 (unconditional stability)")
        g = 0.5 + self.gamma  # a product, not ** 2: a huge gamma gives inf, not OverflowError
        if not (math.isfinite(self.beta) and self.beta >= 0.25 * g * g - 1e-15):
            raise ValueError(f"Newmark 'beta' = {self.beta!r} is not allowed: must be >= (1/2 + gamma)^2 / 4")

    @property
    def dissipative(self) -> bool:
        return self.gamma > 0.5

    def prepare(self, model: Model, dt: float) -> "NewmarkStepper":
        return NewmarkStepper(self, model, dt)


class NewmarkStepper(loop.StagedStepper):
    """Newmark steps of fixed size ``dt`` [s] on one model (the compiled stage of
    :mod:`femmelan.integrators.loop`).

    Damping ``C V₁`` with ``V₁ = Ṽ + c_v (U₁ − Ũ)``, ``Ṽ = V₀ + dt (1 − γ) A₀``, ``c_v = γ/(β dt)``:
    ``c_v C`` joins the Newton system and ``C (Ṽ − c_v Ũ)`` leaves the right-hand side.
    """

    kind = loop.NEWMARK

    def __init__(self, scheme: Newmark, model: Model, dt: float):
        self.scheme = scheme
        ok = math.isfinite(dt) and dt
        super().__init__(model, dt, scheme.newton, 1.0 / (scheme.beta * dt * dt) if ok else 0.0,
                         c_damping=scheme.gamma / (scheme.beta * dt) if ok else 0.0)

    def stage_params(self) -> np.ndarray:
        return loop.pack_params(self.scheme.beta, self.scheme.gamma, self.c_mass)
