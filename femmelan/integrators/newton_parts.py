"""The compiled pieces of :func:`femmelan.integrators.newton.newton_solve`: the Newton system's
assembly (:func:`_assemble`: residual, tangent band and low-rank rows, constrained) and the
rules of the iteration (when to stop without a further assembly, when a factorization
serves again within a step, and when one is kept across steps: the ``keep`` state and its
anchor).  The ensembles' lanes (:mod:`femmelan.integrators.lanes`) apply the same rules.
"""

from __future__ import annotations

import math

import numba as nb

from ..linalg import band_cholesky, band_matvec_add, dot
from ..model import assembly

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
    which it saves (one residual assembly per step); see :func:`~femmelan.integrators.newton.newton_solve` for the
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

#: steps of full Newton after a chord step on a kept factor failed its gate (then a new anchor)
KEEP_COOLDOWN = 8
#: solves of a step begun on a kept factor from which its anchor is dropped (a new one at the next
#: step): where the chord steps need three, full Newton's tangent, factorization and two solves cost as much
KEEP_MAX_SOLVES = 3
#: the fields of a Newton system's ``keep`` array (:func:`~femmelan.integrators.newton.newton_solve`): an anchor is set, full
#: Newton steps left before the next anchor, the anchor period [steps] (0: no factor kept across
#: steps), ``chol`` holds the anchor's factor
KEEP_ANCHORED, KEEP_COOLDOWN_LEFT, KEEP_PERIOD, KEEP_BUILT = 0, 1, 2, 3
#: the anchor period of a Newton system that no runner has given one (a new factor at step 0 only)
KEEP_FOREVER = 2 ** 62


@nb.njit(cache=True, inline="always")
def start_step(keep, step):
    """Before the step ``step`` (from ``step · dt``): at the multiples of the anchor period
    (``keep[KEEP_PERIOD]`` > 0) the factor kept across steps is dropped, so that the step
    begins with a new tangent (and a restart from an output row repeats the run bit for bit)."""
    period = keep[KEEP_PERIOD]
    if period > 0 and step % period == 0:
        keep[KEEP_ANCHORED] = 0
        keep[KEEP_COOLDOWN_LEFT] = 0
        keep[KEEP_BUILT] = 0


#: what :func:`kept_at_entry` finds: no factor kept, the anchor's factor in ``chol``, to be rebuilt
KEPT_NONE, KEPT_READY, KEPT_TO_BUILD = 0, 1, 2


@nb.njit(cache=True, inline="always")
def kept_at_entry(keep) -> int:
    """Newton's entry (after :func:`start_step`) for the factor kept across steps: during a
    cooldown it is counted down and there is none (:data:`KEPT_NONE`), else the anchor's
    factor is there (:data:`KEPT_READY`), to be rebuilt (:data:`KEPT_TO_BUILD`), or none."""
    if keep[KEEP_COOLDOWN_LEFT] > 0:
        keep[KEEP_COOLDOWN_LEFT] -= 1
        keep[KEEP_ANCHORED] = 0
        keep[KEEP_BUILT] = 0
        return KEPT_NONE
    if keep[KEEP_ANCHORED] == 1:
        return KEPT_READY if keep[KEEP_BUILT] == 1 else KEPT_TO_BUILD
    return KEPT_NONE


@nb.njit(cache=True, inline="always")
def linear_stop(rnorm_before, inc, inc_prev, tol_res, tol_inc) -> bool:
    """Whether Newton may accept its current iterate after a chord step (a solve with a kept
    factor, which converges linearly with the rate ``q = inc / inc_prev``): the iterate
    before passed the residual test, the last increment the increment test, ``q <= 1/10``
    and the error left, ``inc q / (1 − q)``, is at most ``tol_inc`` (as :func:`quadratic_stop`
    asks of its estimate)."""
    if not (rnorm_before <= tol_res and inc <= tol_inc and inc <= 0.1 * inc_prev):
        return False
    q = inc / inc_prev
    return inc * q <= tol_inc * (1.0 - q)


@nb.njit(cache=True, inline="always")
def chord_holds(rnorm, rnorm_before, tol_res) -> bool:
    """Whether a chord step on a kept factor may go on: its iterate's residual
    ``rnorm = ||R||₂ / f_ref`` passes the residual test or fell a thousandfold from the
    iterate before's (``rnorm_before``)."""
    return rnorm <= tol_res or rnorm <= 1e-3 * rnorm_before


@nb.njit(cache=True)
def _factor_anchor(anchor, A, A_tan, rhs, slots, constrained, res, band, b, kc, U_mid, scratch, lr_w, algebraic,
                   mass, chol, pivot_row) -> bool:
    """The Cholesky factor of the tangent band at ``anchor`` into ``chol`` (the band a full
    Newton iteration at that iterate assembles and factors, bit for bit); False if the band
    is not positive definite.  ``res``, ``b``, ``kc`` are overwritten (scratch)."""
    _assemble(anchor, anchor, A, A_tan, rhs, slots, constrained, res, band, b, kc, False, U_mid, scratch, True, lr_w,
              algebraic, mass)
    chol[:, :] = band
    return band_cholesky(chol, pivot_row)
