"""The compiled core of :mod:`femmelan.integrators.ensemble`: lanes that each run one member.

A *pass* (:func:`run_lanes`) fills idle lanes from the queue of members, assembles every
busy lane's Newton system (all at once with :func:`~femmelan.integrators.batched.batch_cable_terms`,
or lane by lane with the scalar :func:`~femmelan.integrators.newton._assemble`), applies
Newton's tests (:func:`_check`, the order of :func:`~femmelan.integrators.newton.newton_solve`),
solves the systems of the lanes that need it together (:func:`_solve`) and adds the
increments.  A lane whose stage converged predicts its next stage or step and assembles
it in the next pass.  The data travel as tuples: ``mb`` the members (see
:meth:`Members._tuple <femmelan.integrators.ensemble.Members>`), ``sh`` what all lanes
share (scheme, bands, slots, tolerances, projections), ``lw`` the lanes' own arrays
(member, stage, iteration, Newton norms, work rows, per-lane system) and ``bw`` the
lane-innermost arrays of the batched assembly and solve.  The Newton factor a member keeps
across steps (:func:`~femmelan.integrators.newton.newton_solve`'s ``keep`` and anchor) travels
with it: a lane works on its copy (``lw[9]``, ``lw[10]``), commits it with each completed step
and rebuilds the factor from the anchor when a member enters the lane (:func:`_build`).

The lanes' functions are one module because they are one state machine over shared layouts
(``mb``, ``sh``, ``lw``, ``bw``) that mirrors :func:`~femmelan.integrators.newton.newton_solve`
test by test, in its order: split, the mirror could no longer be read against its original.
"""

from __future__ import annotations

import math

import numba as nb

from ..linalg import SINGULAR, _band_solve, band_cholesky, dot
from ..model.assembly import RANK
from . import batched, batched_linalg, forcing, loop
from .newton import (CONVERGED, KEEP_ANCHORED, KEEP_BUILT, KEEP_COOLDOWN, KEEP_COOLDOWN_LEFT, KEEP_MAX_SOLVES,
                     KEEP_PERIOD, KEPT_READY, KEPT_TO_BUILD, MAX_ITERATIONS, NON_FINITE, SINGULAR_TANGENT, _assemble,
                     _factor_anchor, chord_holds, kept_at_entry, linear_stop, may_reuse_factor, quadratic_stop,
                     reuses_factor, start_step)
from .watch import watch_rows

__all__ = ["run_lanes", "RUNNING", "DONE", "STOPPED", "FAILED", "ROWS"]

#: member status: waiting or in a lane, all steps done, stopped by the criterion, Newton failed
RUNNING, DONE, STOPPED, FAILED = 0, 1, 2, 3
#: a lane's work rows: stage start and end state, predictor, right-hand side, residual, midpoint, scratch
_U0, _V0, _A0, _U1, _V1, _A1, _UP, _RHS, _RES, _MID, _SCR = range(11)
ROWS = 11
#: a lane's Newton numbers ``lw[4]``: f_ref, the last two increments, the residuals of the iterate
#: and the one before, a new factor of this stage (within-step reuse), and for the factor kept
#: across steps: the lane's ``chol`` holds the anchor's, the last increment was a chord step on
#: it, the stage began on it, it is to be rebuilt from the anchor before the first assembly
FL = 10
_FREF, _INC, _INC_PREV, _RN, _FACTORED, _RN_BEFORE, _HAVE, _CHORD_LAST, _HAD, _BUILD = range(FL)
#: a batched pass assembles (factors) every lane's tangent band when more than 1/BANDED_PASS of its
#: lanes make a full iteration (factor a new band); else those lanes' come from the scalar kernels,
#: lane by lane
BANDED_PASS = 4


@nb.njit(cache=True, inline="always")
def _begin(ln, sh, lw):
    """Predictor of the lane's current stage with the known part of its damping force (as
    :func:`~femmelan.integrators.loop._stage` makes them), the stage's weights of the constant
    low-rank rows, and Newton's start (``f_ref``, no increment yet)."""
    kind, params, stages, stage_dt, mass, stiffness, load, constrained, force_scale, kc_rows, fc = \
        sh[0], sh[1], sh[4], sh[5], sh[6], sh[7], sh[8], sh[9], sh[11], sh[29], sh[30]
    stage, it, fl, work, kc = lw[1], lw[2], lw[4], lw[5], lw[8]
    w = work[ln]
    j = stages[stage[ln]]
    h = stage_dt[stage[ln]]
    loop.predict(kind, params[j], h, w[_U0], w[_V0], w[_A0], w[_U1], w[_V1], w[_UP], w[_RHS], mass, stiffness, load,
                 constrained)
    forcing.subtract_known_damping(kind, params[j], h, fc, w[_U0], w[_V0], w[_A0], w[_UP], w[_RHS])
    for r in range(kc_rows.shape[1]):
        kc[ln, RANK + r] = kc_rows[j, r]
    fl[ln, 0] = max(force_scale, math.sqrt(dot(w[_RHS], w[_RHS])))
    fl[ln, 1] = math.inf
    fl[ln, 2] = math.inf
    fl[ln, 3] = math.inf
    fl[ln, 4] = 0.0  # no factor of this stage yet
    it[ln] = 0


@nb.njit(cache=True, inline="always")
def _keeps(sh, keep) -> bool:
    """Whether the lane's member keeps its factor across steps (as :func:`~femmelan.integrators.newton.newton_solve`:
    an anchor period, the plain form, no algebraic DOFs)."""
    return keep[KEEP_PERIOD] > 0 and not sh[15] and sh[25].size == 0


@nb.njit(cache=True, inline="always")
def _enter_kept(ln, step, sh, lw):
    """:func:`~femmelan.integrators.newton.newton_solve`'s entry for the factor kept across
    steps (after :func:`~femmelan.integrators.newton.start_step`), on the lane's copy of its
    member's state (``lw[9]``, ``lw[10]``): the cooldown counted down, or the anchor's factor
    taken (rebuilt first, :func:`_build`, when the lane's ``chol`` does not hold it)."""
    fl, keep = lw[4], lw[9][ln]
    fl[ln, _HAVE] = fl[ln, _CHORD_LAST] = fl[ln, _HAD] = fl[ln, _BUILD] = 0.0
    if not _keeps(sh, keep):
        return
    start_step(keep, step)
    kept = kept_at_entry(keep)
    if kept == KEPT_TO_BUILD:
        fl[ln, _BUILD] = 1.0
    elif kept == KEPT_READY:
        fl[ln, _HAVE] = fl[ln, _HAD] = 1.0


@nb.njit(cache=True)
def _build(ln, sh, lw, bw):
    """The anchor's factor into the lane's ``chol`` (:func:`~femmelan.integrators.newton._factor_anchor`,
    the scalar kernels: the single run's bits); called where :func:`_enter_kept` asked for it
    (``fl[ln, _BUILD]``: the callers test it, a call costs the tuples' reference counts)."""
    fl = lw[4]
    fl[ln, _BUILD] = 0.0
    stages, As, A_tans, constrained, slots = sh[4], sh[2], sh[3], sh[9], sh[10]
    keep, anchor, w, chol1 = lw[9][ln], lw[10][ln], lw[5][ln], bw[17]
    j = stages[lw[1][ln]]
    built = _factor_anchor(anchor, As[j], A_tans[j], w[_RHS], slots, constrained, w[_RES], lw[6][ln], lw[7][ln],
                           lw[8][ln], w[_MID], w[_SCR], sh[22][j], sh[25], sh[6], chol1, bw[14][6])
    keep[KEEP_BUILT] = keep[KEEP_ANCHORED] = 1 if built else 0
    if built:
        bw[7][:, :, ln] = chol1
        fl[ln, _HAVE] = fl[ln, _HAD] = 1.0


@nb.njit(cache=True, inline="always")
def _start_step(ln, mb, sh, lw):
    m = lw[0][ln]
    lw[1][ln] = 0
    lw[3][ln] = 0
    w = lw[5][ln]
    w[_U0, :] = mb[0][m]
    w[_V0, :] = mb[1][m]
    w[_A0, :] = mb[2][m]
    _begin(ln, sh, lw)
    _enter_kept(ln, mb[3][m], sh, lw)


@nb.njit(cache=True, inline="always")
def _load(ln, mb, sh, lw) -> bool:
    """Give lane ``ln`` the next waiting member; False when none is left."""
    status, queue = mb[4], mb[12]
    q = queue[0]
    while q < status.size and status[q] != RUNNING:
        q += 1
    queue[0] = q + 1
    if q >= status.size:
        lw[0][ln] = -1
        return False
    lw[0][ln] = q
    lw[9][ln, :] = mb[15][q]  # the member's factor state after its last completed step
    lw[9][ln, KEEP_BUILT] = 0  # not in this lane's chol
    lw[10][ln, :] = mb[16][q]
    _start_step(ln, mb, sh, lw)
    return True


@nb.njit(cache=True, inline="always")
def _leave(ln, mb, lw, status, failure):
    m = lw[0][ln]
    mb[4][m] = status
    mb[11][m] = failure
    lw[0][ln] = -1


@nb.njit(cache=True, inline="always")
def _finish_step(ln, mb, sh, lw):
    """The lane's step is complete: check it, store it, watch it, keep it for the caller if it
    is a sampled step (a multiple of ``sh[23]`` or ``sh[24]``); the member leaves
    when it fires the criterion with ``stop`` set or has done all its steps, else its next
    step starts."""
    U, V, A, step, iters, max_theta, max_w, onset, level, stop = \
        mb[0], mb[1], mb[2], mb[3], mb[5], mb[6], mb[7], mb[8], mb[9], mb[10]
    dt, n_steps, Pt_theta, Pt_w, horizon = sh[16], sh[17], sh[18], sh[19], sh[20]  # watch_table, rows in sh[26:28]
    m, its, w = lw[0][ln], lw[3][ln], lw[5][ln]
    U1, V1, A1 = w[_U1], w[_V1], w[_A1]
    for i in range(U1.size):
        if not (math.isfinite(U1[i]) and math.isfinite(V1[i]) and math.isfinite(A1[i])):
            _leave(ln, mb, lw, FAILED, loop.NON_FINITE_STATE)
            return
    U[m, :] = U1
    V[m, :] = V1
    A[m, :] = A1
    mb[15][m, :] = lw[9][ln]  # the factor kept across steps, as the step left it
    mb[16][m, :] = lw[10][ln]
    step[m] += 1
    iters[m, 0] += its
    iters[m, 1] = max(iters[m, 1], its)
    iters[m, 2] = its
    unstable = watch_rows(U[m], step[m] * dt, sh[26], Pt_theta, sh[27], Pt_w, sh[21], max_theta[m], max_w[m], onset[m],
                          level[m], horizon)
    every, rows = sh[23], sh[24]
    if (every > 0 and step[m] % every == 0) or (rows > 0 and step[m] % rows == 0):
        mb[13][m, :] = U1  # a state the caller's monitors sample (one per call at most: see Ensemble.run)
        mb[14][m] = step[m]
    if unstable and stop[m]:
        _leave(ln, mb, lw, STOPPED, CONVERGED)
    elif step[m] >= n_steps:
        _leave(ln, mb, lw, DONE, CONVERGED)
    else:
        _start_step(ln, mb, sh, lw)


@nb.njit(cache=True, inline="always")
def _converged(ln, mb, sh, lw):
    """The lane's stage converged: correct it, then predict the next stage or finish the step."""
    kind, params, stages, stage_dt = sh[0], sh[1], sh[4], sh[5]
    stage, it, its, work = lw[1], lw[2], lw[3], lw[5]
    s = stage[ln]
    w = work[ln]
    its[ln] += it[ln]
    keep = lw[9][ln]
    if lw[4][ln, _HAD] != 0.0 and it[ln] >= KEEP_MAX_SOLVES:  # the anchor has aged (newton_solve)
        keep[KEEP_ANCHORED] = 0
        keep[KEEP_BUILT] = 0
    loop.correct(kind, params[stages[s]], stage_dt[s], w[_U0], w[_V0], w[_A0], w[_U1], w[_V1], w[_A1], w[_UP])
    if s + 1 < stages.size:
        stage[ln] = s + 1
        w[_U0, :] = w[_U1]
        w[_V0, :] = w[_V1]
        w[_A0, :] = w[_A1]
        _begin(ln, sh, lw)
    else:
        _finish_step(ln, mb, sh, lw)


@nb.njit(cache=True, inline="always")
def _accepts_unassembled(ln, sh, lw) -> bool:
    """Whether the lane's iterate is accepted without its assembly, as
    :func:`~femmelan.integrators.newton.newton_solve` accepts it (the plain form, no
    algebraic DOFs: :func:`~femmelan.integrators.newton.quadratic_stop`)."""
    fl = lw[4]
    if sh[15] or sh[25].size or lw[2][ln] < 2:
        return False
    if fl[ln, _CHORD_LAST] != 0.0:
        return linear_stop(fl[ln, 3], fl[ln, 1], fl[ln, 2], sh[12], sh[13])
    return quadratic_stop(fl[ln, 3], fl[ln, 1], fl[ln, 2], sh[12], sh[13])


@nb.njit(cache=True, inline="always")
def _check(ln, rnorm, mb, sh, lw) -> bool:
    """Newton's tests after the lane's assembly (``rnorm = ||R||₂``), in the order of
    :func:`~femmelan.integrators.newton.newton_solve`: True if the lane goes on to a solve.
    A converged stage is completed here (the next stage or step is predicted), a failure
    makes the member leave."""
    tol_res, tol_inc, max_iter = sh[12], sh[13], sh[14]
    it, fl = lw[2], lw[4]
    rn = rnorm / fl[ln, 0]
    fl[ln, 5] = fl[ln, 3]  # the iterate before's
    fl[ln, 3] = rn
    inc, inc_prev = fl[ln, 1], fl[ln, 2]
    if not math.isfinite(rn):
        _leave(ln, mb, lw, FAILED, NON_FINITE)
        return False
    at_floor = inc <= 100.0 * tol_inc and inc > 0.5 * inc_prev
    if it[ln] > 0 and rn <= tol_res and (inc <= tol_inc or at_floor):
        _converged(ln, mb, sh, lw)
        return False
    if it[ln] == max_iter:
        _leave(ln, mb, lw, FAILED, MAX_ITERATIONS)
        return False
    return True


@nb.njit(cache=True, inline="always")
def _may_reuse(ln, sh, lw) -> bool:
    """Whether the lane's next solve may reuse its band factorization, as
    :func:`~femmelan.integrators.newton.newton_solve` decides (``reuse_factor``, the plain form:
    :func:`~femmelan.integrators.newton.may_reuse_factor`); it does if its residual then shows
    the quadratic end game (:func:`~femmelan.integrators.newton.reuses_factor`, after :func:`_check`)."""
    fl = lw[4]
    return (sh[31] and not sh[15] and not _keeps(sh, lw[9][ln])
            and may_reuse_factor(fl[ln, 4] != 0.0, fl[ln, 1], fl[ln, 2]))


@nb.njit(cache=True, inline="always")
def _chord_gate(ln, chord, sh, lw) -> bool:
    """Whether the lane's chord step on its kept factor goes on after :func:`_check` (from
    its second iteration, :func:`~femmelan.integrators.newton.chord_holds`); if not, the
    cooldown starts and the iteration is a full one."""
    fl = lw[4]
    if chord and lw[2][ln] > 0 and not chord_holds(fl[ln, 3], fl[ln, 5], sh[12]):
        lw[9][ln, KEEP_COOLDOWN_LEFT] = KEEP_COOLDOWN
        return False
    return chord


@nb.njit(cache=True)
def _assemble_lane(ln, mb, sh, lw, bw) -> bool:
    """Lane ``ln``'s assembly with the scalar kernels (:func:`~femmelan.integrators.newton._assemble`:
    the residual alone when convergence is likely, then the tangent if it is not) and its
    tests; a lane that goes on to a solve gets its system into the lanes' arrays."""
    stages, As, A_tans, constrained, slots, tol_inc, dg = sh[4], sh[2], sh[3], sh[9], sh[10], sh[13], sh[15]
    stage, fl, work, band, b, kc = lw[1], lw[4], lw[5], lw[6], lw[7], lw[8]
    res_t, band_s, Bt, kcw = bw[2], bw[3], bw[4], bw[5]
    if fl[ln, _BUILD] != 0.0:
        _build(ln, sh, lw, bw)
    j = stages[stage[ln]]
    w = work[ln]
    likely = fl[ln, 1] <= tol_inc
    may = _may_reuse(ln, sh, lw)
    chord = fl[ln, _HAVE] != 0.0
    rnorm = _assemble(w[_U0], w[_U1], As[j], A_tans[j], w[_RHS], slots, constrained, w[_RES], band[ln], b[ln],
                      kc[ln], dg, w[_MID], w[_SCR], not (likely or may or chord), sh[22][j], sh[25], sh[6])
    if not _check(ln, rnorm, mb, sh, lw):
        return False
    reuse = reuses_factor(may, fl[ln, 3], fl[ln, 5], sh[12])  # _check stored ||R|| / f_ref
    banded = not (likely or may or chord)
    chord = _chord_gate(ln, chord, sh, lw)
    fl[ln, _CHORD_LAST] = 1.0 if chord else 0.0
    bw[19][ln] = reuse or chord
    if not banded and not (reuse or chord):
        _assemble(w[_U0], w[_U1], As[j], A_tans[j], w[_RHS], slots, constrained, w[_RES], band[ln], b[ln], kc[ln],
                  dg, w[_MID], w[_SCR], True, sh[22][j], sh[25], sh[6])
    scale = -2.0 if dg else -1.0
    res, bl, bb = w[_RES], band[ln], b[ln]
    n, kd1 = bl.shape
    for i in range(n):
        res[i] *= scale
        res_t[i, ln] = res[i]
        for d in range(kd1):
            band_s[i, d, ln] = bl[i, d]
        for r in range(bb.shape[0]):
            Bt[i, r, ln] = bb[r, i]
    for r in range(bb.shape[0]):
        kcw[r, ln] = kc[ln, r]
    return True


@nb.njit(cache=True)
def _assemble_batched(mb, sh, lw, bw, need) -> None:
    """All lanes' assemblies in one :func:`~femmelan.integrators.batched.batch_cable_terms`
    (single-stage plain schemes), then each active lane's tests."""
    member, work = lw[0], lw[5]
    Ut, rhst, res_t, band_s, Bt, kcw, rnorm, cw = bw[0], bw[1], bw[2], bw[3], bw[4], bw[5], bw[6], bw[16]
    n, L = Ut.shape
    full = 0  # lanes whose iteration is a full one (no kept factor): more than a quarter, and the
    for ln in range(L):  # pass assembles every lane's band, else theirs come from the scalar kernels
        if member[ln] >= 0:
            if lw[4][ln, _BUILD] != 0.0:  # (a call costs the tuples' reference counts)
                _build(ln, sh, lw, bw)
            full += lw[4][ln, _HAVE] == 0.0
    banded = BANDED_PASS * full > L
    for i in range(n):
        for m in range(L):
            busy = member[m] >= 0
            Ut[i, m] = work[m, _U1, i] if busy else 0.0
            rhst[i, m] = work[m, _RHS, i] if busy else 0.0
    batched.batch_cable_terms(Ut, sh[2][0], sh[3][0], rhst, sh[10], sh[9], res_t, band_s, Bt, kcw, rnorm, cw, sh[28],
                              sh[22][0], sh[29][0], banded)
    for ln in range(L):
        may = member[ln] >= 0 and _may_reuse(ln, sh, lw)  # before the tests: a converged lane moves on
        chord = member[ln] >= 0 and lw[4][ln, _HAVE] != 0.0
        need[ln] = member[ln] >= 0 and _check(ln, rnorm[ln], mb, sh, lw)
        if need[ln]:
            chord = _chord_gate(ln, chord, sh, lw)
            lw[4][ln, _CHORD_LAST] = 1.0 if chord else 0.0
        bw[19][ln] = need[ln] and (reuses_factor(may, lw[4][ln, 3], lw[4][ln, 5], sh[12]) or chord)
        if need[ln] and not banded and not bw[19][ln]:  # a full iteration in a pass without bands: its own band
            _lane_band(ln, sh, lw, bw)
        if need[ln]:
            for i in range(n):
                res_t[i, ln] *= -1.0


@nb.njit(cache=True)
def _lane_band(ln, sh, lw, bw) -> None:
    """Lane ``ln``'s tangent band at its iterate by the scalar kernels (the batched one's bits:
    the ensemble's self-check) into the lanes' bands, for a pass that assembled none."""
    stages, As, A_tans, constrained, slots = sh[4], sh[2], sh[3], sh[9], sh[10]
    j = stages[lw[1][ln]]
    w, band_s, bl = lw[5][ln], bw[3], lw[6][ln]
    _assemble(w[_U0], w[_U1], As[j], A_tans[j], w[_RHS], slots, constrained, w[_SCR], bl, lw[7][ln], lw[8][ln],
              sh[15], w[_MID], w[_RES], True, sh[22][j], sh[25], sh[6])
    band_s[:, :, ln] = bl


@nb.njit(cache=True)
def _factor_lanes(need, bw) -> None:
    """The bands of the lanes with ``need`` and no ``reuse`` factored one by one with the
    scalar kernel (:func:`femmelan.linalg.band_cholesky`, the batched one's bits) into their
    ``chol``; ``ok`` as :func:`~femmelan.integrators.batched_linalg.batch_cholesky` sets it."""
    band_s, chol, ok, chol1, reuse, pivot_row = bw[3], bw[7], bw[9], bw[17], bw[19], bw[14][6]
    for m in range(chol.shape[2]):
        if not need[m] or reuse[m]:
            continue
        chol1[:, :] = band_s[:, :, m]
        ok[m] = band_cholesky(chol1, pivot_row)
        chol[:, :, m] = chol1


@nb.njit(cache=True)
def _solve(need, bw) -> None:
    """The Newton systems of the lanes with ``need`` (each as :func:`femmelan.linalg.factor_solve_lowrank`,
    or with ``reuse`` its band's factorization of the last solve, as :func:`femmelan.linalg.solve_lowrank_factored`),
    lanes innermost; lane m's increment is then ``R[:, 0, m] − Σᵢ z[i, m] R[:, i + 1, m]``.  ``ok[m]``: the
    lane's factor is a Cholesky one (reusable).  A lane with ``hold`` and no system keeps its factor
    (its member's, kept across steps) through a factorization of the others.  Where at most
    1/:data:`BANDED_PASS` of the lanes factor a new band, they do so one by one
    (:func:`_factor_lanes`) and the other lanes' factors stay where they are."""
    res_t, band_s, Bt, kcw = bw[2], bw[3], bw[4], bw[5]
    chol, R, ok, acc, small, z, status, lu_work, rhs1, band1, reuse, kept, hold = \
        bw[7], bw[8], bw[9], bw[10], bw[11], bw[12], bw[13], bw[14], bw[15], bw[17], bw[19], bw[20], bw[21]
    n, kd1, L = chol.shape
    kd = kd1 - 1
    rank = Bt.shape[1]
    n_fresh = 0  # lanes that factor a new band (none: every lane's factor is kept, no factorization)
    for m in range(L):
        n_fresh += need[m] and not reuse[m]
    fresh = BANDED_PASS * n_fresh > L  # many: all lanes factored at once, else those lanes one by one
    if not fresh and n_fresh:
        _factor_lanes(need, bw)
    for j in range(n):
        for m in range(L):
            if need[m]:
                if fresh:
                    for d in range(kd1):
                        if reuse[m]:  # its factor survives the batched factorization here
                            kept[j, d, m] = chol[j, d, m]
                        else:
                            chol[j, d, m] = band_s[j, d, m]
                R[j, 0, m] = res_t[j, m]
                for i in range(rank):
                    R[j, i + 1, m] = Bt[j, i, m]
            else:  # a lane without a system solves the identity: nothing grows there
                if fresh:
                    for d in range(kd1):
                        if hold[m]:  # the factor its member keeps across steps survives too
                            kept[j, d, m] = chol[j, d, m]
                        chol[j, d, m] = 1.0 if d == kd else 0.0
                for i in range(rank + 1):
                    R[j, i, m] = 0.0
                for i in range(rank):
                    Bt[j, i, m] = 0.0
    if fresh:
        batched_linalg.batch_cholesky(chol, ok)
    for m in range(L):
        if need[m] and reuse[m]:
            ok[m] = True
        if (need[m] and reuse[m]) or (hold[m] and not need[m]):
            if fresh:
                for j in range(n):
                    for d in range(kd1):
                        chol[j, d, m] = kept[j, d, m]
    batched_linalg.batch_solve(chol, R)
    for m in range(L):
        status[m] = 0
        if need[m] and not ok[m]:  # not positive definite: the scalar path's LU, lane by lane
            for j in range(n):
                for d in range(kd1):
                    band1[j, d] = band_s[j, d, m]
                rhs1[j, 0] = res_t[j, m]
                for i in range(rank):
                    rhs1[j, i + 1] = Bt[j, i, m]
            status[m] = _band_solve(band1, lu_work[0], lu_work[1], lu_work[2], rhs1, lu_work[3], lu_work[4],
                                    lu_work[5], lu_work[6])
            for j in range(n):
                for i in range(rank + 1):
                    R[j, i, m] = rhs1[j, i]
    batched_linalg.batch_woodbury(R, Bt, kcw, need, acc, small, z, status)


@nb.njit(cache=True)
def run_lanes(ticks, mb, sh, lw, bw, use_batched, shrink_below):
    """Up to ``ticks`` passes over the lanes: fill idle lanes from the queue, one assembly
    per busy lane (batched or lane by lane), one solve for the lanes that need it, the
    increments.  Returns the busy lanes: 0 when every member has left, else when the
    ticks are used up, or when the queue is empty and fewer than ``shrink_below`` lanes
    are busy (the caller then continues with fewer lanes)."""
    member, it, fl, work = lw[0], lw[2], lw[4], lw[5]
    R, ok, z, status, need = bw[8], bw[9], bw[12], bw[13], bw[18]
    status_m, queue = mb[4], mb[12]
    L = member.size
    n = work.shape[2]
    rank = z.shape[0]
    busy = 0
    for _ in range(ticks):
        busy = 0
        for ln in range(L):
            if member[ln] >= 0 and _accepts_unassembled(ln, sh, lw):
                _converged(ln, mb, sh, lw)  # its next stage or step is assembled in this pass
            if member[ln] >= 0 or _load(ln, mb, sh, lw):
                busy += 1
        if busy == 0 or (queue[0] >= status_m.size and busy < shrink_below):
            return busy
        if use_batched:
            _assemble_batched(mb, sh, lw, bw, need)
        else:
            for ln in range(L):
                need[ln] = member[ln] >= 0 and _assemble_lane(ln, mb, sh, lw, bw)
        for ln in range(L):  # lanes without a system whose member keeps its factor in chol
            bw[21][ln] = member[ln] >= 0 and not need[ln] and fl[ln, _HAVE] != 0.0
        _solve(need, bw)
        for ln in range(L):
            if not need[ln]:
                continue
            if status[ln] == SINGULAR:
                _leave(ln, mb, lw, FAILED, SINGULAR_TANGENT)
                continue
            fl[ln, 4] = 1.0 if ok[ln] and not bw[19][ln] else 0.0  # a new Cholesky factor (one reuse each)
            U1 = work[ln, _U1]
            keep = lw[9][ln]
            if not bw[19][ln] and _keeps(sh, keep):  # a new factor: this iterate is the anchor (newton_solve)
                fl[ln, _HAVE] = 1.0 if ok[ln] else 0.0
                keep[KEEP_ANCHORED] = keep[KEEP_BUILT] = 1 if ok[ln] else 0
                if ok[ln]:
                    lw[10][ln, :] = U1
            inc = 0.0
            for i in range(n):
                x = R[i, 0, ln]
                for r in range(rank):
                    x -= z[r, ln] * R[i, r + 1, ln]
                U1[i] += x
                inc = max(inc, abs(x))
            fl[ln, 2] = fl[ln, 1]
            fl[ln, 1] = inc
            if not math.isfinite(inc):
                _leave(ln, mb, lw, FAILED, NON_FINITE)
                continue
            it[ln] += 1
    return busy
