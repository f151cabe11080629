"""Time-integration framework: states, Newton settings, the scheme registry, the state stream.

A scheme is a frozen dataclass with ``prepare(model, dt) -> stepper``; a stepper's
``step(state) -> State`` advances one step of the size it was prepared for.  States are
immutable; :func:`stream` yields them so that output, progress and stop criteria are
consumers of the stream, never part of the stepper.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any, Iterator, Mapping, Protocol

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["State", "NewtonSettings", "NewtonError", "SCHEMES", "register", "get_scheme", "scheme_from_settings", "stream", "Stepper"]


@dataclass(frozen=True, eq=False)
class State:
    """The discrete state at time ``t`` [s]: displacements ``U``, velocities ``V`` and
    accelerations ``A`` (DOF vectors in m, rad, and their slopes), step index, the
    Newton iterations the last step took, and the energy [J] the damping took
    (``dissipated``, ``D(t) = ∫ VᵀCV``) and the live loads brought (``work``,
    ``W(t) = ∫ Vᵀ f_L``) since the start (:mod:`femmelan.integrators.forcing`)."""

    t: float
    U: np.ndarray
    V: np.ndarray
    A: np.ndarray
    step: int = 0
    newton_iterations: int = 0
    dissipated: float = 0.0
    work: float = 0.0


@dataclass(frozen=True)
class NewtonSettings:
    """Newton convergence: ``||R||₂ <= tol_residual · f_ref`` and ``||ΔU||_∞ <= tol_increment`` [m, rad].

    ``f_ref = max(||f_dead||₂, ||rhs||₂)``: the larger of the dead-load vector and the
    step's right-hand side (inertia included), so that the test sits above round-off.
    Newton converges quadratically here: the error of the accepted iterate is about
    ``C ||ΔU||²`` with ``C ≈ 3e-3 1/m`` measured on the Tacoma case (increments 1.7e-4 m
    then 9.4e-11 m), so the default 1e-8 m leaves an error at round-off level.
    """

    tol_residual: float = 1e-9
    tol_increment: float = 1e-8
    max_iterations: int = 25
    #: an iteration in Newton's quadratic end game solves with the band factorization of the one
    #: before, one reuse per factorization (:func:`~femmelan.integrators.newton.reuses_factor`); False:
    #: a new tangent every iteration (the Newton of femmelan before this setting)
    reuse_factor: bool = True
    #: the band factorization is kept across steps (chord steps on the tangent of an earlier
    #: iterate while they contract a thousandfold, :func:`~femmelan.integrators.newton.newton_solve`),
    #: for the models and forms where ``reuse_factor`` acts; False: a new tangent every step
    keep_factor: bool = True

    def __post_init__(self):
        for name in ("tol_residual", "tol_increment"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"Newton '{name}' = {v!r} is not allowed: must be a number > 0")
        if not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise ValueError(f"Newton 'max_iterations' = {self.max_iterations!r} is not allowed: must be an integer >= 1")
        for name in ("reuse_factor", "keep_factor"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Newton '{name}' = {getattr(self, name)!r} is not allowed: must be true or false")


class NewtonError(RuntimeError):
    """Newton's method failed on one time step; says where and how."""

    def __init__(self, step: int, t: float, dt: float, reason: str, history: np.ndarray):
        self.step, self.t, self.dt, self.reason = step, t, dt, reason
        self.history = np.asarray(history)
        rows = ", ".join(f"{r:.3e}/{d:.3e}" for r, d in self.history)
        super().__init__(
            f"Newton failed at step {step} (t = {t:.6g} s -> {t + dt:.6g} s, dt = {dt:g} s): {reason}; "
            f"relative residual / increment per iteration: {rows}"
        )


class Stepper(Protocol):
    dt: float

    def step(self, state: State) -> State: ...


SCHEMES: dict[str, type] = {}


def register(cls):
    """Class decorator: add a scheme to :data:`SCHEMES` under ``cls.name``."""
    SCHEMES[cls.name] = cls
    return cls


def get_scheme(name: str, **settings):
    """A scheme instance by name; unknown names list the allowed ones."""
    if name not in SCHEMES:
        raise KeyError(f"time scheme {name!r} is unknown: allowed are {', '.join(sorted(SCHEMES))}")
    return SCHEMES[name](**settings)


def scheme_from_settings(settings: Mapping[str, Any]):
    """A scheme from flat settings (a case's [time] section): ``settings["scheme"]`` names it,
    the keys that match its dataclass fields (``beta``, ``gamma``, ``rho_inf``, …) configure
    it, and ``tol_residual``, ``tol_increment``, ``max_iterations``, ``reuse_factor``, ``keep_factor`` make its Newton settings.
    Raises ValueError (KeyError for an unknown name) naming the bad value."""
    name = settings["scheme"]
    if name not in SCHEMES:
        raise KeyError(f"time scheme {name!r} is unknown: allowed are {', '.join(sorted(SCHEMES))}")
    cls = SCHEMES[name]
    newton = NewtonSettings(**{k: settings[k] for k in ("tol_residual", "tol_increment", "max_iterations",
                                                        "reuse_factor", "keep_factor") if k in settings})
    own = {f.name: settings[f.name] for f in dataclasses.fields(cls) if f.name != "newton" and f.name in settings}
    return cls(newton=newton, **own)


def stream(stepper: Stepper, state: State, t_end: float) -> Iterator[State]:
    """Yield ``state`` and then every state of steps of ``stepper.dt`` until ``t_end`` [s].

    The number of steps is ``round((t_end - t0) / dt)``, so the last state lands on
    ``t_end`` up to round-off when ``dt`` divides the interval.
    """
    n_steps = int(round((t_end - state.t) / stepper.dt))
    yield state
    t0, step0 = state.t, state.step
    for k in range(1, n_steps + 1):
        state = stepper.step(state)
        # avoid round-off accumulation in t
        state = dataclasses.replace(state, t=t0 + k * stepper.dt, step=step0 + k)
        yield state
