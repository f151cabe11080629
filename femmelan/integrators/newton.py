"""Compiled Newton iteration for ``A U + F_nl(U) = rhs`` with a banded + low-rank tangent.

``A`` is a constant symmetric band (for Newmark: ``M/(β dt²) + K_s``), ``F_nl`` the force
of the model's nonlinear terms, assembled by :mod:`femmelan.model.assembly` from the
model's kernel slots (the integrators never name a term).  Each iteration assembles the residual and the local
tangent in one pass, applies the hinged-end constraints (identity rows), and solves the
Newton system with one banded factorization and Sherman–Morrison–Woodbury
(:mod:`femmelan.linalg`).  Everything runs in one compiled call that allocates nothing.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..linalg import OK, SINGULAR, dot, factor_solve_lowrank, solve_lowrank_factored
from ..model import assembly
from .newton_parts import (KEEP_ANCHORED, KEEP_BUILT, KEEP_COOLDOWN, KEEP_COOLDOWN_LEFT, KEEP_FOREVER,  # noqa: F401
                           KEEP_MAX_SOLVES, KEEP_PERIOD, KEPT_NONE, KEPT_READY, KEPT_TO_BUILD, _assemble,
                           _factor_anchor, _quadratic_regime, apply_constraints, chord_holds, kept_at_entry,
                           linear_stop, may_reuse_factor, quadratic_stop, reuses_factor, start_step)

CONVERGED, MAX_ITERATIONS, NON_FINITE, SINGULAR_TANGENT = 0, 1, 2, 3
STATUS_TEXT = {
    CONVERGED: "converged",
    MAX_ITERATIONS: "iteration limit reached",
    NON_FINITE: "non-finite residual",
    SINGULAR_TANGENT: "singular tangent",
}


@nb.njit(cache=True)
def newton_solve(U0, U, A, A_tan, rhs, slots, constrained, force_scale, tol_res, tol_inc, max_iter,
                 discrete_gradient, algebraic, mass, res, band, b, kc, dU, history, U_mid, scratch, lr_w,
                 chol, lu, ipiv, rhs3, rhs_t, ints, chars, small, pivot_row, reuse_factor, keep, anchor):
    """Newton's method in place on ``U``; returns ``(status, iterations)``.

    ``U0`` (the previous state) and ``A_tan`` serve the discrete-gradient form, see
    :func:`_assemble`; there the tangent is the midpoint one, so the iteration is a
    quasi-Newton one whose contraction factor is of the order of the step's ``ΔU``.

    Converged when, after at least one update, ``||R||₂ / f_ref <= tol_res`` and the last
    increment ``||ΔU||_∞ <= tol_inc`` [m, rad], with ``f_ref = max(force_scale, ||rhs||₂)``.
    On fine meshes the increment can reach its round-off floor above ``tol_inc``
    (cond(K) ~ h⁻⁴: 2e-10 m at N = 4096); an increment that no longer halves while the
    residual test holds and ``||ΔU||_∞ <= 100 tol_inc`` is accepted as that floor.  In
    the quadratic regime (the last increment ``δ_k <= δ_{k−1}/10``) the error of the current
    iterate is about the next increment, ``δ_k³/δ_{k−1}²``; that estimate ``<= tol_inc``
    passes the increment test too.  It saves the verification iteration where the first
    guess is poor: the massless cables of the elastic-hanger model, whose equilibrium
    moves with every hanger that slackens (first increments ~1e-2 m, then ~1e-7 m, then
    ~1e-15 m).  It is used only for models with algebraic DOFs (``algebraic`` not empty:
    the models of before keep their iterations bit for bit) and not for the discrete
    gradient, whose quasi-Newton iteration converges only linearly (and whose energy
    conservation to round-off rests on that last iteration).  For the same models, three
    iterates in a row with ``||R||₂ / f_ref <= tol_res / 100`` are accepted whatever the
    increments do: at a cable without tension (MODEL.md §7, ``T± → 0`` with slack hangers)
    the cable's shape is undetermined, the tangent nearly singular, and semismooth Newton
    cycles through equilibria (residuals 1e-13–1e-11, increments of millimetres, seen at
    the Tacoma case's 14.74 s) instead of converging; any of them is an equilibrium.
    For the other models (no algebraic DOFs, not the discrete gradient) an iterate that
    :func:`quadratic_stop` accepts is returned without the residual assembly that would
    confirm it: in the Tacoma case at N = 128, dt = 2.5 ms (48 000 steps) every step stopped
    at the same iterate as with that assembly, whose residual was at most 1.2e-7 × the
    tolerance; at N = 512, dt = 10 ms (3 000 steps) the same, at most 1.5e-4 × (the other
    quarter of the steps, whose first iterate's residual was above the tolerance, still
    assemble it).
    With ``reuse_factor`` (the same models) an iteration in the quadratic end game solves
    with the band factorization of the iteration before (:func:`may_reuse_factor`,
    :func:`reuses_factor`): its assembly is the residual's (the cables' rank-two part comes
    fresh with it), not the tangent band's.
    With an anchor period (``keep[KEEP_PERIOD]`` > 0; the same models) the band factorization
    is kept *across steps*: the factor of the tangent band at the *anchor* (the iterate of
    the last full Newton iteration that factored one by Cholesky, in ``anchor``) serves every
    iteration after it, this step's and the next steps' (chord steps: the residual and the
    cables' rank-two part fresh, the band old), while each chord's residual falls a
    thousandfold (:func:`chord_holds`, checked from the second iteration of a step on) and
    until :func:`start_step` drops it at a multiple of the period.  A chord step that fails
    the gate makes the iteration a full one (a new anchor) and the next
    :data:`KEEP_COOLDOWN` steps full Newton; a step begun on a kept factor that needed
    :data:`KEEP_MAX_SOLVES` solves drops it (the anchor has aged: the next step begins with
    a new tangent); a chord step is accepted by :func:`linear_stop`.
    The factor's state is ``keep`` (:data:`KEEP_ANCHORED` …) and ``anchor``: whoever has them
    can rebuild the factor (``keep[KEEP_BUILT]`` = 0: :func:`_factor_anchor`, bit for bit),
    which the ensembles' lanes and a run continued from a member do.
    ``history[k] = (||R_k||₂ / f_ref, ||ΔU_k||_∞)`` (an accepted iterate's residual: NaN).
    """
    stale = keep[KEEP_PERIOD] > 0 and algebraic.size == 0 and not discrete_gradient
    have = False  # chol holds the factor of the anchor's band
    if stale:
        kept = kept_at_entry(keep)
        if kept == KEPT_TO_BUILD:
            built = _factor_anchor(anchor, A, A_tan, rhs, slots, constrained, res, band, b, kc, U_mid, scratch,
                                   lr_w, algebraic, mass, chol, pivot_row)
            keep[KEEP_BUILT] = keep[KEEP_ANCHORED] = 1 if built else 0
            kept = KEPT_READY if built else KEPT_NONE
        have = kept == KEPT_READY
    status, it = _iterate(U0, U, A, A_tan, rhs, slots, constrained, force_scale, tol_res, tol_inc, max_iter,
                          discrete_gradient, algebraic, mass, res, band, b, kc, dU, history, U_mid, scratch, lr_w, chol,
                          lu, ipiv, rhs3, rhs_t, ints, chars, small, pivot_row, reuse_factor, stale, have, keep, anchor)
    if status != CONVERGED or (have and it >= KEEP_MAX_SOLVES):
        keep[KEEP_ANCHORED] = 0
        keep[KEEP_BUILT] = 0
    return status, it


@nb.njit(cache=True)
def _iterate(U0, U, A, A_tan, rhs, slots, constrained, force_scale, tol_res, tol_inc, max_iter, discrete_gradient,
             algebraic, mass, res, band, b, kc, dU, history, U_mid, scratch, lr_w, chol, lu, ipiv, rhs3, rhs_t, ints,
             chars, small, pivot_row, reuse_factor, stale, have, keep, anchor):
    """The iterations of :func:`newton_solve`; ``stale``: the factor is kept across steps
    (``have``: ``chol`` holds the anchor's factor at the start)."""
    f_ref = max(force_scale, math.sqrt(dot(rhs, rhs)))
    inc = math.inf
    inc_prev = math.inf
    equilibria = 0  # consecutive iterates far inside the residual test (models with algebraic DOFs)
    plain = algebraic.size == 0 and not discrete_gradient
    factored = False  # chol holds the Cholesky factor of this call's last tangent band
    chord_last = False  # the last increment was a chord step on the anchor's factor
    for it in range(max_iter + 1):
        if plain and it >= 2:
            if chord_last:
                stop = linear_stop(history[it - 1, 0], inc, inc_prev, tol_res, tol_inc)
            else:
                stop = quadratic_stop(history[it - 1, 0], inc, inc_prev, tol_res, tol_inc)
            if stop:
                history[it, 0] = math.nan
                history[it, 1] = math.nan
                return CONVERGED, it
        # after an increment below tolerance convergence is likely: assemble the residual
        # alone first, and the tangent only if the test still fails
        quadratic = (algebraic.size > 0 and not discrete_gradient and math.isfinite(inc_prev)
                     and _quadratic_regime(inc, inc_prev, tol_inc))
        likely = inc <= tol_inc or quadratic
        may = reuse_factor and plain and not stale and may_reuse_factor(factored, inc, inc_prev)
        chord = have
        with_band = not (likely or may or chord)
        rnorm = _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, discrete_gradient, U_mid,
                          scratch, with_band, lr_w, algebraic, mass) / f_ref
        history[it, 0] = rnorm
        history[it, 1] = math.nan
        if not math.isfinite(rnorm):
            return NON_FINITE, it
        at_floor = inc <= 100.0 * tol_inc and inc > 0.5 * inc_prev
        if it > 0 and rnorm <= tol_res and (inc <= tol_inc or at_floor or quadratic):
            return CONVERGED, it
        equilibria = equilibria + 1 if (algebraic.size > 0 and it > 0 and rnorm <= 0.01 * tol_res) else 0
        if equilibria >= 3:
            return CONVERGED, it
        reuse = may and reuses_factor(may, rnorm, history[it - 1, 0], tol_res)  # may: it >= 1
        if chord and it > 0 and not chord_holds(rnorm, history[it - 1, 0], tol_res):
            chord = False  # the kept factor no longer contracts: a new one, and full Newton for a while
            keep[KEEP_COOLDOWN_LEFT] = KEEP_COOLDOWN
        if not with_band and not (reuse or chord) and it < max_iter:
            _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, discrete_gradient, U_mid, scratch,
                      True, lr_w, algebraic, mass)
        if it == max_iter:
            return MAX_ITERATIONS, it
        scale = -2.0 if discrete_gradient else -1.0
        for i in range(res.size):
            res[i] *= scale
        if reuse or chord:
            status = solve_lowrank_factored(chol, kc, b, res, dU, rhs3, small)
            factored = False  # one chord step per factorization
        else:
            status = factor_solve_lowrank(band, kc, b, res, dU, chol, lu, ipiv, rhs3, rhs_t, ints, chars, small,
                                          pivot_row)
            factored = status == OK
            if stale:  # this iterate is the new anchor (or there is none: not positive definite)
                have = factored
                keep[KEEP_ANCHORED] = 1 if factored else 0
                keep[KEEP_BUILT] = keep[KEEP_ANCHORED]
                if factored:
                    anchor[:] = U
        if status == SINGULAR:
            return SINGULAR_TANGENT, it
        chord_last = chord
        inc_prev = inc
        inc = 0.0
        for i in range(U.size):
            U[i] += dU[i]
            inc = max(inc, abs(dU[i]))
        history[it, 1] = inc
        if not math.isfinite(inc):
            return NON_FINITE, it
    return MAX_ITERATIONS, max_iter


class NewtonStepper:
    """What every implicit stepper prepares once per step size: the check of ``dt`` [s], the
    Newton system on the constant band ``c_mass 𝕄 + c_stiffness K_s`` and a right-hand-side
    buffer.  Subclasses implement ``step(state) -> State``; ``dt`` may be negative only for
    the sub-steps of a composition (``negative_dt=True``).
    """

    def __init__(self, model, dt: float, settings, c_mass: float, c_stiffness: float = 1.0, *,
                 c_damping: float = 0.0, discrete_gradient: bool = False, negative_dt: bool = False):
        ok = math.isfinite(dt) and (dt != 0 if negative_dt else dt > 0)
        if not ok:
            allowed = "a finite non-zero number of s" if negative_dt else "> 0 s"
            raise ValueError(f"time step dt = {dt!r} is not allowed: must be {allowed}")
        self.model, self.dt, self.c_mass = model, float(dt), float(c_mass)
        A = self.c_mass * model.mass_band + c_stiffness * model.stiffness_band
        # damping: the scheme's velocity is c_damping · U + (known), so c_damping C joins the system
        C = model.damping_operator if c_damping else None
        self.damping, self.c_damping = C, float(c_damping) if C is not None else 0.0
        if C is not None:
            A = A + self.c_damping * C.band
        self.newton = NewtonSystem(model, A, settings, discrete_gradient=discrete_gradient,
                                   rows=None if C is None else C.rows,
                                   weights=None if C is None else self.c_damping * C.weights)
        self._rhs = np.zeros(model.space.n_dofs)

    @property
    def history(self):
        return self.newton.history

    @property
    def total_iterations(self) -> int:
        return self.newton.total_iterations


class NewtonSystem:
    """The compiled Newton iteration for one model and one constant band, with all workspaces.

    Solves ``A U + F_c(U) = rhs`` (or its discrete-gradient form) in place on ``U``;
    raises :class:`~femmelan.integrators.base.NewtonError` with the residual history
    when it does not converge.
    """

    def __init__(self, model, A, settings, *, discrete_gradient=False, rows=None, weights=None):
        from ..linalg import LinearWorkspace

        n = model.space.n_dofs
        self.model, self.settings, self.discrete_gradient = model, settings, bool(discrete_gradient)
        self.A = np.ascontiguousarray(A)
        self.A_tan = np.ascontiguousarray(2.0 * A if discrete_gradient else A)
        self.history = np.zeros((settings.max_iterations + 1, 2))
        # constant low-rank rows of A (weights lr_w), after the model's own RANK rows
        extra = 0 if rows is None else rows.shape[0]
        rank = assembly.RANK + extra
        b, kc = np.zeros((rank, n)), np.zeros(rank)
        self._lr_w = np.zeros(0) if rows is None else np.ascontiguousarray(weights, dtype=float)
        if extra:
            b[assembly.RANK:] = rows
            b[assembly.RANK:, model.space.constrained] = 0.0
            kc[assembly.RANK:] = (2.0 if discrete_gradient else 1.0) * self._lr_w
        # res, band, low-rank rows and weights, dU
        self._arrays = (np.zeros(n), np.zeros_like(self.A), b, kc, np.zeros(n))
        self._mid = (np.zeros(n), np.zeros(n))  # U_mid, scratch
        self._work = LinearWorkspace(n, self.A.shape[1] - 1, rank).as_tuple()
        self._constrained = model.space.constrained.astype(np.int64)
        # massless DOFs: the discrete gradient keeps them in equilibrium at each step's end
        self._algebraic = np.setdiff1d(model.massless_dofs, self._constrained).astype(np.int64)
        self._mass = np.ascontiguousarray(model.mass_band)
        self.total_iterations = 0
        # the factor kept across steps (newton_solve): its state and the anchor [m, rad]
        self.keep = np.zeros(4, dtype=np.int64)
        self.keep[KEEP_PERIOD] = KEEP_FOREVER if settings.keep_factor else 0
        self.anchor = np.zeros(n)

    def keep_period(self, steps: int) -> None:
        """Drop the factor kept across steps at every multiple of ``steps`` (the output rows'
        period: a restart from a row repeats the run bit for bit), if the settings keep it;
        0: keep none (the failure recovery's half steps)."""
        self.keep[:] = 0
        if self.settings.keep_factor:
            self.keep[KEEP_PERIOD] = max(int(steps), 0)

    def resume_kept(self, keep: np.ndarray, anchor: np.ndarray) -> None:
        """Take over another system's factor kept across steps (its ``keep`` and ``anchor``,
        e.g. an ensemble member's, :attr:`~femmelan.integrators.ensemble.Members.keep`): the
        factor is rebuilt from the anchor at the next solve, bit for bit."""
        if int(keep[KEEP_PERIOD]) != int(self.keep[KEEP_PERIOD]):
            raise ValueError(f"kept factor: anchor period {int(keep[KEEP_PERIOD])} steps is not this system's "
                             f"{int(self.keep[KEEP_PERIOD])}")
        self.keep[:] = keep
        self.keep[KEEP_BUILT] = 0
        self.anchor[:] = anchor

    @property
    def workspace(self) -> tuple:
        """Everything :func:`solve_in` needs besides ``U₀, U, rhs``, as one tuple for compiled callers."""
        s, m = self.settings, self.model
        return (self.A, self.A_tan, m.slots, self._constrained, m.force_scale, s.tol_residual, s.tol_increment,
                s.max_iterations, self.discrete_gradient, self._algebraic, self._mass, *self._arrays, self.history,
                *self._mid, self._lr_w, *self._work, bool(s.reuse_factor), self.keep, self.anchor)

    def solve(self, U0, U, rhs, *, step: int, t: float, dt: float) -> int:
        """Newton on ``U`` (in place) for the step ``step`` from ``t`` [s]; returns the iterations."""
        from .base import NewtonError

        status, iters = solve_in(U0, U, rhs, self.workspace)
        if status != CONVERGED:
            raise NewtonError(step, t, dt, STATUS_TEXT[status], self.history[: iters + 1])
        self.total_iterations += iters
        return iters


@nb.njit(cache=True)
def solve_in(U0, U, rhs, ws):
    """:func:`newton_solve` with the workspace tuple of :attr:`NewtonSystem.workspace`."""
    return newton_solve(U0, U, ws[0], ws[1], rhs, ws[2], ws[3], ws[4], ws[5], ws[6], ws[7], ws[8], ws[9], ws[10],
                        ws[11], ws[12], ws[13], ws[14], ws[15], ws[16], ws[17], ws[18], ws[19], ws[20], ws[21],
                        ws[22], ws[23], ws[24], ws[25], ws[26], ws[27], ws[28], ws[29], ws[30], ws[31])


@nb.njit(cache=True)
def settle_algebraic(algebraic, dt, U0, V0, A0, U, V, A):
    """On the algebraic (massless) DOFs (the cables of the elastic-hanger model), ``V``, ``A``
    in place as backward differences of the displacements: ``D = (U − U₀)/dt``,
    ``A = (D − (V₀ − ½ dt A₀))/dt``, ``V = D + ½ dt A`` (second-order velocity).

    Their rows are algebraic (the cable equilibrium, solved by Newton with ``U``), so the
    schemes' velocity and acceleration recurrences have no meaning there; left alone they
    carry an undamped period-2 oscillation, which every slackening hanger kicks and which
    spoils the next first guess.  With these values the first guess ``U + dt V + ½ dt² A``
    is the quadratic extrapolation ``3U − 3U₀ + U₋₁``.  They serve that guess and the
    output; they enter no equation and no energy (zero mass)."""
    for i in algebraic:
        d = (U[i] - U0[i]) / dt
        A[i] = (d - (V0[i] - 0.5 * dt * A0[i])) / dt
        V[i] = d + 0.5 * dt * A[i]

