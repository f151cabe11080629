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

from ..linalg import OK, SINGULAR, band_matvec_add, dot, factor_solve_lowrank, solve_lowrank_factored
from ..model import assembly

CONVERGED, MAX_ITERATIONS, NON_FINITE, SINGULAR_TANGENT = 0, 1, 2, 3
STATUS_TEXT = {
    CONVERGED: "converged",
    MAX_ITERATIONS: "iteration limit reached",
    NON_FINITE: "non-finite residual",
    SINGULAR_TANGENT: "singular tangent",
}


@nb.njit(cache=True)
def apply_constraints(constrained, res, band, b):
    """Identity rows/columns, zero residual and zero cable gradients at constrained DOFs."""
    n, kd1 = band.shape
    kd = kd1 - 1
    for i in constrained:
        res[i] = 0.0
        b[:, i] = 0.0
        band[i, :kd] = 0.0
        for d in range(1, kd + 1):
            if i + d < n:
                band[i + d, kd - d] = 0.0
        band[i, kd] = 1.0


@nb.njit(cache=True)
def _reduced_discrete_gradient(U0, U, slots, res, band, bm, km, with_band, algebraic, mass, U_mid, scratch):
    """The discrete gradient of a model with algebraic (massless) DOFs ``v``, added to ``res``.

    The plain midpoint discrete gradient asks ``F̄_v(U₀, U₁) = 0`` on those rows, a condition
    on the step's mean that lets ``v`` ring with period 2, undamped (|R(∞)| = 1 on the
    algebraic part of a DAE), which every slackening hanger kicks.  Instead ``v₁`` is put
    in equilibrium at the end of the step, ``F_v(U₁) = 0`` (rows ``½ F_v(U₁)``: the caller
    doubles), and the other rows get a discrete gradient of the reduced energy
    ``Π_red(d) = Π(d, v*(d))``:

        G_d = F̄_d(U₀, U₁) + c 𝕄 ΔU,   c = F̄_v · Δv / (ΔUᵀ 𝕄 ΔU),

    (𝕄 is zero on ``v``) so that ``G_d · Δd = F̄ · ΔU = Π(U₁) − Π(U₀)``: the energy is
    conserved exactly, the correction is O(ΔU²), symmetric in ``U₀, U₁``.  The Newton
    matrix is the tangent at ``U₁`` (exact on the ``v`` rows, O(ΔU) off on the deck rows,
    where ``4𝕄/dt²`` dominates); the derivative of ``c`` is left out.
    """
    assembly.add_nonlinear_discrete_gradient(U0, U, slots, res)
    power = 0.0
    for i in algebraic:
        power += res[i] * (U[i] - U0[i])
    for i in range(U.size):
        U_mid[i] = U[i] - U0[i]
        scratch[i] = 0.0
    band_matvec_add(mass, U_mid, scratch)
    norm = dot(U_mid, scratch)
    c = power / norm if norm > 0.0 else 0.0
    for i in range(U.size):
        res[i] += c * scratch[i]
        scratch[i] = 0.0
    assembly.add_nonlinear(U, slots, scratch, band, bm, km, with_band)
    for i in algebraic:
        res[i] = 0.5 * scratch[i]


@nb.njit(cache=True)
def _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, discrete_gradient, U_mid, scratch,
              with_band, lr_w, algebraic, mass):
    """Residual and (if ``with_band``) tangent band + low-rank vectors, constrained; returns ``||R||₂``.

    Plain (``discrete_gradient`` False): ``R = A U + F_nl(U) − rhs``, tangent
    ``A_tan + K_nl(U)`` with ``A_tan = A``.  Discrete gradient: ``R = A U + F̄_nl(U₀, U) − rhs``,
    and the tangent is approximated by ``2 ∂R/∂U ≈ A_tan + K̄_nl`` with ``A_tan = 2A``:
    ``K̄_nl`` is the midpoint tangent ``K_nl(Ū)``, ``Ū = (U₀ + U)/2``, for smooth terms and the
    secant slope for the hangers' kink
    (:func:`~femmelan.model.assembly.add_nonlinear_discrete_gradient_tangent`); the caller
    doubles the residual in the solve.  With algebraic DOFs (``algebraic`` not empty: the
    massless cables; ``mass`` the mass band) the discrete gradient is that of the reduced
    energy, see :func:`_reduced_discrete_gradient`.
    The rows of ``b`` beyond the model's :data:`~femmelan.model.assembly.RANK` are constant
    low-rank parts of ``A`` (damping): ``A U`` includes ``Σ lr_w[r] b_r (b_r · U)`` and their
    tangent weights are already in ``kc``.
    """
    for i in range(res.size):
        res[i] = -rhs[i]
    band_matvec_add(A, U, res)
    for r in range(lr_w.size):
        c = lr_w[r] * dot(b[assembly.RANK + r], U)
        for i in range(res.size):
            res[i] += c * b[assembly.RANK + r, i]
    bm = b[:assembly.RANK]
    km = kc[:assembly.RANK]
    if with_band:
        band[:, :] = A_tan
    if discrete_gradient and algebraic.size:  # massless DOFs
        _reduced_discrete_gradient(U0, U, slots, res, band, bm, km, with_band, algebraic, mass, U_mid, scratch)
    elif discrete_gradient:
        assembly.add_nonlinear_discrete_gradient(U0, U, slots, res)
        if with_band:
            for i in range(U.size):
                U_mid[i] = 0.5 * (U0[i] + U[i])
            assembly.add_nonlinear_discrete_gradient_tangent(U0, U, U_mid, slots, scratch, band, bm, km)
    else:
        assembly.add_nonlinear(U, slots, res, band, bm, km, with_band)
    apply_constraints(constrained, res, band, b)
    return math.sqrt(dot(res, res))


@nb.njit(cache=True, inline="always")
def _quadratic_regime(inc, inc_prev, tol_inc) -> bool:
    """Whether the last two increments show Newton's quadratic regime: ``inc <= inc_prev / 10``
    and the next increment's estimate ``inc³ / inc_prev² <= tol_inc``."""
    return inc <= 0.1 * inc_prev and inc * inc * inc <= tol_inc * inc_prev * inc_prev


@nb.njit(cache=True, inline="always")
def quadratic_stop(rnorm_before, inc, inc_prev, tol_res, tol_inc) -> bool:
    """Whether Newton may accept its current iterate (two increments behind it) without
    assembling its residual: the iterate before passed the residual test
    (``rnorm_before = ||R||₂ / f_ref <= tol_res``), the last increment passed the increment
    test (``inc <= tol_inc``) and both show the quadratic regime (:func:`_quadratic_regime`).
    The iterate is then the one the residual test would accept at the next assembly,
    which it saves (one residual assembly per step); see :func:`newton_solve` for the
    margins measured."""
    return rnorm_before <= tol_res and inc <= tol_inc and _quadratic_regime(inc, inc_prev, tol_inc)


@nb.njit(cache=True, inline="always")
def may_reuse_factor(factored, inc, inc_prev) -> bool:
    """Whether Newton's next iteration may solve with the factorization of the band of the one
    before (a chord step on the band), so that it assembles the residual alone first: the
    iteration before factored a new band by Cholesky (``factored``; one chord step per
    factorization) and its increment shrank tenfold (after the first, always).  It does so
    if that residual shows the quadratic end game (:func:`reuses_factor`), else it assembles
    the tangent as full Newton does."""
    return factored and inc <= 0.1 * inc_prev


@nb.njit(cache=True, inline="always")
def reuses_factor(may, rnorm, rnorm_before, tol_res) -> bool:
    """Whether the iteration solves with the factor of the one before: it may
    (:func:`may_reuse_factor`) and its iterate shows Newton's quadratic end game, where the
    band of the iterate before is as good as a new one: its residual ``rnorm = ||R||₂ / f_ref``
    passes the residual test or fell a thousandfold from the iterate before's
    (``rnorm_before``).  Measured on the Tacoma case: the first increment ~4e-5 m (N = 64,
    dt = 5 ms), the second (~2e-12 m) as with full Newton to three digits, whose accepted
    iterate it matches to round-off of the state; the residual falls 1e-7 (at most 3e-7;
    N = 512, dt = 10 ms: at most 2e-6) over the first iteration.  On steps whose first
    increments are of metres (a = 10 m, dt = 50 ms, 32 elements; the residual falls
    0.2 over the first iteration) a chord step there diverged, hence the test."""
    return may and (rnorm <= tol_res or rnorm <= 1e-3 * rnorm_before)


@nb.njit(cache=True)
def newton_solve(U0, U, A, A_tan, rhs, slots, constrained, force_scale, tol_res, tol_inc, max_iter,
                 discrete_gradient, algebraic, mass, res, band, b, kc, dU, history, U_mid, scratch, lr_w,
                 chol, lu, ipiv, rhs3, rhs_t, ints, chars, small, pivot_row, reuse_factor):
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
    ``history[k] = (||R_k||₂ / f_ref, ||ΔU_k||_∞)`` (an accepted iterate's residual: NaN).
    """
    f_ref = max(force_scale, math.sqrt(dot(rhs, rhs)))
    inc = math.inf
    inc_prev = math.inf
    equilibria = 0  # consecutive iterates far inside the residual test (models with algebraic DOFs)
    plain = algebraic.size == 0 and not discrete_gradient
    factored = False  # chol holds the Cholesky factor of this call's last tangent band
    for it in range(max_iter + 1):
        if plain and it >= 2 and quadratic_stop(history[it - 1, 0], inc, inc_prev, tol_res, tol_inc):
            history[it, 0] = math.nan
            history[it, 1] = math.nan
            return CONVERGED, it
        # after an increment below tolerance convergence is likely: assemble the residual
        # alone first, and the tangent only if the test still fails
        quadratic = (algebraic.size > 0 and not discrete_gradient and math.isfinite(inc_prev)
                     and _quadratic_regime(inc, inc_prev, tol_inc))
        likely = inc <= tol_inc or quadratic
        may = reuse_factor and plain and may_reuse_factor(factored, inc, inc_prev)
        rnorm = _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, discrete_gradient, U_mid,
                          scratch, not (likely or may), lr_w, algebraic, mass) / f_ref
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
        if (likely or may) and not reuse and it < max_iter:
            _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, discrete_gradient, U_mid, scratch,
                      True, lr_w, algebraic, mass)
        if it == max_iter:
            return MAX_ITERATIONS, it
        scale = -2.0 if discrete_gradient else -1.0
        for i in range(res.size):
            res[i] *= scale
        if reuse:
            status = solve_lowrank_factored(chol, kc, b, res, dU, rhs3, small)
            factored = False  # one chord step per factorization
        else:
            status = factor_solve_lowrank(band, kc, b, res, dU, chol, lu, ipiv, rhs3, rhs_t, ints, chars, small,
                                          pivot_row)
            factored = status == OK
        if status == SINGULAR:
            return SINGULAR_TANGENT, it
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

    @property
    def workspace(self) -> tuple:
        """Everything :func:`solve_in` needs besides ``U₀, U, rhs``, as one tuple for compiled callers."""
        s, m = self.settings, self.model
        return (self.A, self.A_tan, m.slots, self._constrained, m.force_scale, s.tol_residual, s.tol_increment,
                s.max_iterations, self.discrete_gradient, self._algebraic, self._mass, *self._arrays, self.history,
                *self._mid, self._lr_w, *self._work, bool(s.reuse_factor))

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
                        ws[22], ws[23], ws[24], ws[25], ws[26], ws[27], ws[28], ws[29])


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

