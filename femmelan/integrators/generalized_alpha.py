"""Generalized-α (Chung & Hulbert 1993) with controlled high-frequency dissipation.

Convention (Chung–Hulbert's, with α weighting the *old* values):

    M a_{n+1−α_m} + F(u_{n+1−α_f}) = 0,   x_{n+1−α} = (1 − α) x_{n+1} + α x_n,
    α_m = (2ρ∞ − 1)/(ρ∞ + 1),  α_f = ρ∞/(ρ∞ + 1),  γ = ½ − α_m + α_f,  β = ¼ (1 − α_m + α_f)²,

plus Newmark's updates for u_{n+1}, v_{n+1} with these β, γ.  ``rho_inf`` = ρ∞ ∈ [0, 1] is
the spectral radius at infinite frequency: 1 dissipates nothing, 0 annihilates the
highest frequencies in one step.  Second order for every ρ∞.  Dissipation damps the
slow modal energy exchange that the instability criterion measures (PITFALLS.md):
threshold studies should use a non-dissipative scheme.

Newton unknown: ``z = u_{n+1−α_f}``, so the system has the same banded + rank-two form
``(c M + K_s) z + F_c(z) = rhs``, ``c = (1 − α_m)/(β dt² (1 − α_f))``.  Damping acts at
the same point, ``C v_{n+1−α_f}`` with ``v_{n+1−α_f} = γ/(β dt) z + (known)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..model import Model
from . import loop
from .base import NewtonSettings, register

__all__ = ["GeneralizedAlpha"]


@register
@dataclass(frozen=True)
class GeneralizedAlpha:
    """Generalized-α (Chung–Hulbert), ρ∞ = ``rho_inf``: order 2, dissipative when ρ∞ < 1."""

    name = "generalized-alpha"
    order = 2
    conserves_energy = False

    rho_inf: float = 0.9
    newton: NewtonSettings = field(default_factory=NewtonSettings)

    def __post_init__(self):
        if not (isinstance(self.rho_inf, (int, float)) and 0.0 <= self.rho_inf <= 1.0):
            raise ValueError(f"generalized-alpha 'rho_inf' = {self.rho_inf!r} is not allowed: must be in [0, 1]")

    @property
    def dissipative(self) -> bool:
        return self.rho_inf < 1.0

    @property
    def parameters(self) -> dict[str, float]:
        """``alpha_m, alpha_f, beta, gamma`` of the Chung–Hulbert convention."""
        r = self.rho_inf
        am, af = (2 * r - 1) / (r + 1), r / (r + 1)
        return {"alpha_m": am, "alpha_f": af, "gamma": 0.5 - am + af, "beta": 0.25 * (1 - am + af) ** 2}

    def prepare(self, model: Model, dt: float) -> "GeneralizedAlphaStepper":
        return GeneralizedAlphaStepper(self, model, dt)


class GeneralizedAlphaStepper(loop.StagedStepper):
    """Generalized-α steps of fixed size ``dt`` [s]; the Newton unknown is ``u_{n+1−α_f}``
    (the compiled stage of :mod:`femmelan.integrators.loop`)."""

    kind = loop.GENERALIZED_ALPHA

    def __init__(self, scheme: GeneralizedAlpha, model: Model, dt: float):
        self.scheme = scheme
        p = scheme.parameters
        self.am, self.af, self.beta, self.gamma = p["alpha_m"], p["alpha_f"], p["beta"], p["gamma"]
        ok = math.isfinite(dt) and dt
        c = (1 - self.am) / (self.beta * dt * dt * (1 - self.af)) if ok else 0.0
        # v_{1−α_f} = c_v z + (known), c_v = γ/(β dt)
        super().__init__(model, dt, scheme.newton, c, c_damping=self.gamma / (self.beta * dt) if ok else 0.0)
        self.c = self.c_mass

    def stage_params(self) -> np.ndarray:
        return loop.pack_params(self.am, self.af, self.beta, self.gamma, self.c)
