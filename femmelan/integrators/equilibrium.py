"""Static equilibrium under the live loads by Newton's method with load increments.

Solves ``F(U) = λ f_L(U)`` for the load factor ``λ`` from 0 (the rest state, an exact
equilibrium under the dead load) to 1: with the linear stiffness ``K_s`` as the constant
band of :class:`~femmelan.integrators.newton.NewtonSystem`,

    K_s U + F_nl(U; λ) = f_dead + λ f_w ,

where ``F_nl`` holds the cables and the ``U``-dependent part ``−λ ∫ p e cos θ N_θ`` of the
loads (their kernel slot), ``f_w`` the loads' ``w`` part.  Each increment starts from the
Euler predictor along the path's tangent ``dU/dλ = K⁻¹ f_L`` at the last equilibrium.  An
increment that Newton cannot complete is halved, down to ``min_increment``; so is one whose
equilibrium lies farther from the prediction than :data:`JUMP` times the predicted
increment (Newton found another branch: on a smooth path the correction shrinks like
``Δλ / (λ_c − λ)`` with the increment, so only a limit point ``λ_c`` within the smallest
increment stops the path).  Then :class:`EquilibriumError` says at which load factor the
path ends.  Only the model's time-independent loads belong here: the model is built with
the loads of the static problem.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..linalg import BandedLowRank, LinAlgFailure
from .base import NewtonError, NewtonSettings
from .newton import NewtonSystem, apply_constraints

logger = logging.getLogger(__name__)

__all__ = ["Increment", "EquilibriumError", "solve_equilibrium", "load_term", "JUMP"]

#: an increment whose equilibrium lies farther than JUMP times the predicted increment from
#: the tangent's prediction has left the branch (passed a limit point): it is rejected and halved
JUMP = 1.0


@dataclass(frozen=True)
class Increment:
    """One accepted (or, with ``converged`` False, rejected) load increment."""

    factor: float  # load factor λ reached (or tried) [-]
    iterations: int  # Newton iterations
    residual: float  # last relative residual ||R||₂ / f_ref
    converged: bool = True


class EquilibriumError(RuntimeError):
    """No equilibrium beyond the load factor ``factor`` (a limit point of the load path)."""

    def __init__(self, message: str, factor: float, increments: list[Increment], U: np.ndarray):
        super().__init__(message)
        self.factor, self.increments, self.U = factor, increments, U


def load_term(model):
    """The model's live-load term (:class:`~femmelan.model.loads.LiveLoads`), or None."""
    return next((t for t in model.terms if t.slot == "loads"), None)


def _path_tangent(model, loads, U, lam, constrained):
    """``dU/dλ = K(U)⁻¹ f_L(U)`` at the equilibrium ``U`` of the load factor ``lam``: the
    tangent of the load path (``K`` the full tangent at ``lam``, band + low rank)."""
    loads.set_scale(model, 1.0)
    f = model.live_load_force(U, 0.0)
    loads.set_scale(model, lam)
    model.set_time(0.0)
    K = model.tangent(U)
    band, b = K.band.copy(), K.b.copy()
    apply_constraints(constrained, f, band, b)
    return BandedLowRank(band, b, K.kc).solve(f)


def solve_equilibrium(model, settings: NewtonSettings | None = None, *, increments: int = 4,
                      min_increment: float = 1.0 / 4096, U_start: np.ndarray | None = None):
    """The equilibrium ``U`` [m, rad] of ``model`` under its live loads (factor 1), and the
    list of :class:`Increment` that led there.

    ``increments``: the initial number of equal load increments; ``U_start``: the
    equilibrium at factor 0 (default: the rest state).  Raises :class:`EquilibriumError`.
    """
    settings = settings or NewtonSettings(max_iterations=30, reuse_factor=False)  # from far: full Newton
    if not (isinstance(increments, int) and increments >= 1):
        raise ValueError(f"increments = {increments!r} is not allowed: must be an integer >= 1")
    n = model.space.n_dofs
    loads = load_term(model)
    system = NewtonSystem(model, model.stiffness_band, settings)
    constrained = model.space.constrained.astype(np.int64)
    rhs = np.empty(n)
    U = np.zeros(n) if U_start is None else model.constrain(U_start)
    lam, step, history = 0.0, 1.0 / increments, []
    if loads is None:
        return U, history
    while lam < 1.0:
        try:
            slope = _path_tangent(model, loads, U, lam, constrained)
        except LinAlgFailure:
            _fail(model, loads, lam, step / 2, "the tangent is singular", history, U)
        while True:
            target = min(1.0, lam + step)
            loads.set_scale(model, target)
            rhs[:] = model.external_force(0.0)
            predicted = U + (target - lam) * slope  # Euler predictor along the path's tangent
            guess = predicted.copy()
            try:
                iters = system.solve(guess, guess, rhs, step=len(history) + 1, t=target, dt=target - lam)
                moved = float(np.abs(predicted - U).max())
                correction = float(np.abs(guess - predicted).max())
                reason = None
                if correction > JUMP * moved + settings.tol_increment:
                    reason = (f"the state jumped off the path ({correction:.3g} m from the tangent's prediction of a "
                              f"{moved:.3g} m increment: another branch)")
            except NewtonError as err:
                iters, reason = len(err.history) - 1, f"Newton fails ({err.reason})"
            if reason is None:
                break
            history.append(Increment(target, iters, float(system.history[iters, 0]), False))
            logger.info("load increment %.6g -> %.6g rejected: %s", lam, target, reason)
            step /= 2
            if step < min_increment:
                _fail(model, loads, lam, step, reason, history, U)
        history.append(Increment(target, iters, float(system.history[iters, 0])))
        U, lam = guess, target
        step = min(2 * step, 1.0 / increments) if iters <= 4 else step
    return U, history


def _fail(model, loads, lam, step, reason, history, U):
    loads.set_scale(model, lam)
    model.external_force(0.0)
    raise EquilibriumError(
        f"no equilibrium beyond load factor {lam:.6g}: {reason} on every increment down to {step * 2:.3g} of "
        f"the load, so the load path has a limit point (or the tangent turns singular) between {lam:.6g} and "
        f"{lam + 2 * step:.6g} of the load", lam, history, U)
