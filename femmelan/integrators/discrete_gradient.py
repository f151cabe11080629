"""Energy-conserving midpoint discrete-gradient scheme, and its fourth-order composition.

    (U₁ − U₀)/dt = (V₀ + V₁)/2
    M (V₁ − V₀)/dt = −∇̄Π(U₀, U₁),   ∇̄Π = K_s (U₀ + U₁)/2 − f_dead + F̄_c(U₀, U₁)

with the discrete gradient ``F̄_c`` of the cable energy
(:func:`femmelan.model.assembly.add_nonlinear_discrete_gradient`), for which
``∇̄Π · (U₁ − U₀) = Π(U₁) − Π(U₀)`` exactly.  Then ``E = ½ VᵀMV + Π`` is conserved to
the Newton tolerance, with no numerical dissipation; the scheme is symmetric
(time-reversible) and second order.  Eliminating ``V₁`` leaves

    (2/dt²) M (U₁ − U₀ − dt V₀) + K_s (U₀ + U₁)/2 + F̄_c(U₀, U₁) = f_dead,

(with damping, ``+ C (U₁ − U₀)/dt`` on the left, ``C V̄``; with live loads their ``w`` part at
``t + dt/2`` on the right and the discrete gradient of their torque in ``F̄``, so that the
balance ``E + D − W`` of :mod:`femmelan.integrators.forcing` is kept to round-off) solved by Newton with the midpoint tangent (banded + rank two, see
:mod:`femmelan.integrators.newton`).

Because it is symmetric, the triple-jump composition (Yoshida 1990) with sub-steps
``γ₁ dt, γ₂ dt, γ₁ dt``, ``γ₁ = 1/(2 − 2^{1/3})``, ``γ₂ = 1 − 2γ₁`` (negative), is fourth
order and still conserves the energy of each sub-step exactly.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..model import Model
from . import loop
from .base import NewtonSettings, State, register

__all__ = ["DiscreteGradient", "TripleJump"]


class DiscreteGradientStepper(loop.StagedStepper):
    """Discrete-gradient steps of fixed size ``dt`` [s] (``dt`` may be negative: composition),
    the compiled stage of :mod:`femmelan.integrators.loop`.  Its ``A`` is the mean
    acceleration of the step, ``(V₁ − V₀)/dt``: only the next first guess uses it."""

    kind = loop.DISCRETE_GRADIENT

    def __init__(self, settings: NewtonSettings, model: Model, dt: float):
        ok = math.isfinite(dt) and dt
        c_mass = 2.0 / (dt * dt) if ok else 0.0
        super().__init__(model, dt, settings, c_mass, 0.5, c_damping=1.0 / dt if ok else 0.0,
                         discrete_gradient=True, negative_dt=True)

    def stage_params(self) -> np.ndarray:
        return loop.pack_params(self.c_mass)


@register
@dataclass(frozen=True)
class DiscreteGradient:
    """Energy-conserving midpoint discrete gradient: order 2, no dissipation."""

    name = "discrete-gradient"
    order = 2
    conserves_energy = True
    dissipative = False

    newton: NewtonSettings = field(default_factory=NewtonSettings)

    def prepare(self, model: Model, dt: float) -> DiscreteGradientStepper:
        return DiscreteGradientStepper(self.newton, model, dt)


class CompositionStepper:
    """A step of size ``dt`` made of sub-steps ``γᵢ dt`` of a symmetric base scheme."""

    def __init__(self, steppers, dt: float):
        self.steppers, self.dt = steppers, float(dt)

    @property
    def total_iterations(self) -> int:
        return sum(s.total_iterations for s in {id(s): s for s in self.steppers}.values())

    @property
    def history(self):
        return self.steppers[-1].history

    def step(self, state: State) -> State:
        t0, step0, iterations = state.t, state.step, 0
        for stepper in self.steppers:
            state = stepper.step(state)
            iterations += state.newton_iterations
        return dataclasses.replace(state, t=t0 + self.dt, step=step0 + 1, newton_iterations=iterations)


@register
@dataclass(frozen=True)
class TripleJump:
    """Yoshida's triple jump of the discrete gradient: order 4, conserves energy, no dissipation."""

    name = "triple-jump"
    order = 4
    conserves_energy = True
    dissipative = False

    newton: NewtonSettings = field(default_factory=NewtonSettings)

    @staticmethod
    def weights() -> tuple[float, float, float]:
        g1 = 1.0 / (2.0 - 2.0 ** (1.0 / 3.0))
        return g1, 1.0 - 2.0 * g1, g1

    def prepare(self, model: Model, dt: float) -> CompositionStepper:
        g1, g2, _ = self.weights()
        outer = DiscreteGradientStepper(self.newton, model, g1 * dt)
        inner = DiscreteGradientStepper(self.newton, model, g2 * dt)
        return CompositionStepper([outer, inner, outer], dt)
