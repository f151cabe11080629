"""Prototype, not femmelan's algorithm: Newton reusing the band factor *across steps*, measured.

    PYTHONPATH=. python scripts/proto_stale_factor.py N DT AMPLITUDE T_END [REPEATS]

Newmark steps of the Tacoma case (mode 9 at AMPLITUDE [m]) in one compiled loop, twice:
with femmelan's ``newton_solve`` (variant 0) and with ``newton_stale`` (variant 1), whose
iterations solve with the Cholesky factor of an *earlier* band (any earlier step's) and
fresh cable rows (``solve_lowrank_factored``) as long as each residual falls a
thousandfold (else it assembles and factors the tangent there), and which stops a run of
chord steps by a linear-convergence estimate (error after δ_k ≈ δ_k q/(1 − q), q = δ_k/δ_{k−1},
≤ tol_inc/10, the iterate before within the residual test).  It prints the time per step
(medians), the assemblies, factorizations and chord solves, and how far apart the two end
states are.  Issue 14's note quotes its numbers (N = 128, dt = 2.5 ms: 0.70 of the time
per step at 1.69 m, 0.82 at 3.87 m; N = 64, dt = 5 ms, 0.5 m: 0.65; N = 512, dt = 10 ms,
3.87 m: 1.08, slower).  What a real implementation needs (restarts bit for bit, the
ensembles' lanes, the failure recovery) is in that note.
"""
import math
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np
from femmelan.case import load_case
from femmelan.runners import FERun
from femmelan.integrators import loop, forcing
from femmelan.integrators.newton import _assemble, solve_in, CONVERGED, MAX_ITERATIONS, NON_FINITE, SINGULAR_TANGENT
from femmelan.linalg import OK, SINGULAR, dot, factor_solve_lowrank, solve_lowrank_factored

@nb.njit(cache=False)
def newton_stale(U0, U, rhs, ws, state, counts):
    """state[0]: 1 if ws's chol holds a factor of an earlier band. counts: [tangent assemblies, factorizations,
    residual-only assemblies, chord solves, gate failures]."""
    (A, A_tan, slots, constrained, force_scale, tol_res, tol_inc, max_iter, dg, algebraic, mass, res, band, b, kc, dU,
     history, U_mid, scratch, lr_w, chol, lu, ipiv, rhs3, rhs_t, ints, chars, small, pivot_row, reuse_flag) = ws
    f_ref = max(force_scale, math.sqrt(dot(rhs, rhs)))
    inc = math.inf
    inc_prev = math.inf
    have = state[0] == 1
    r_prev = math.nan
    chord_last = False
    for it in range(max_iter + 1):
        # a chord's linear convergence: error after the last increment ~ inc * q/(1-q), q = inc/inc_prev
        if it >= 2 and chord_last and history[it - 1, 0] <= tol_res and inc <= tol_inc:
            q = inc / inc_prev
            if q <= 0.1 and inc * q / (1.0 - q) <= 0.1 * tol_inc:
                state[0] = 1 if have else 0
                return CONVERGED, it
        if it >= 2 and not chord_last and history[it - 1, 0] <= tol_res and inc <= tol_inc and inc <= 0.1 * inc_prev \
                and inc * inc * inc <= tol_inc * inc_prev * inc_prev:
            state[0] = 1 if have else 0
            return CONVERGED, it
        chord = have
        rnorm = _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, dg, U_mid, scratch,
                          not chord, lr_w, algebraic, mass) / f_ref
        if chord:
            counts[2] += 1
        else:
            counts[0] += 1
        history[it, 0] = rnorm
        if not math.isfinite(rnorm):
            return NON_FINITE, it
        if it > 0 and rnorm <= tol_res and inc <= tol_inc:
            state[0] = 1 if have else 0
            return CONVERGED, it
        if chord and it > 0 and not (rnorm <= tol_res or rnorm <= 1e-3 * r_prev):
            counts[4] += 1
            chord = False
            _assemble(U0, U, A, A_tan, rhs, slots, constrained, res, band, b, kc, dg, U_mid, scratch, True, lr_w,
                      algebraic, mass)
            counts[0] += 1
        if it == max_iter:
            return MAX_ITERATIONS, it
        for i in range(res.size):
            res[i] *= -1.0
        if chord:
            status = solve_lowrank_factored(chol, kc, b, res, dU, rhs3, small)
            counts[3] += 1
        else:
            status = factor_solve_lowrank(band, kc, b, res, dU, chol, lu, ipiv, rhs3, rhs_t, ints, chars, small,
                                          pivot_row)
            counts[1] += 1
            have = status == OK
        if status == SINGULAR:
            return SINGULAR_TANGENT, it
        chord_last = chord
        r_prev = rnorm
        inc_prev = inc
        U += dU
        inc = np.max(np.abs(dU))
        history[it, 1] = inc
    return MAX_ITERATIONS, max_iter

@nb.njit(cache=False)
def steps(n, variant, dt, U, V, A, kind, p, ws, mass, stiffness, constrained, fc, scratch, counts, its_out):
    U0, V0, A0, U1, V1, A1, U_pred, rhs = scratch[0], scratch[1], scratch[2], scratch[3], scratch[4], scratch[5], scratch[6], scratch[7]
    state = np.zeros(1, dtype=np.int64)
    for k in range(n):
        t = k * dt
        U0[:] = U
        V0[:] = V
        A0[:] = A
        load = forcing.external_at(fc, t + dt)
        loop.predict(kind, p, dt, U0, V0, A0, U1, V1, U_pred, rhs, mass, stiffness, load, constrained)
        if variant == 0:
            status, its = solve_in(U0, U1, rhs, ws)
        else:
            status, its = newton_stale(U0, U1, rhs, ws, state, counts)
        if status != CONVERGED:
            return k, status
        its_out[k] = its
        loop.correct(kind, p, dt, U0, V0, A0, U1, V1, A1, U_pred)
        U[:] = U1
        V[:] = V1
        A[:] = A1
    return n, 0

def main():
    N, dt, amp, t_end = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
    reps = int(sys.argv[5]) if len(sys.argv) > 5 else 3
    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "tacoma.toml", [f"mesh.elements={N}", f"time.dt={dt}", f"initial.amplitude={amp}",
                                                       f"time.t_end={t_end}"])
    run = FERun(case)
    stepper = run._stepper(0)
    kind, params, wss, stages, stage_dt, fc = loop.chunk_data(stepper)
    assert stages.size == 1
    n = int(round(t_end / dt))
    res = {}
    for variant in (0, 1):  # compile both paths first (not timed)
        st = run.initial
        steps(1, variant, dt, st.U.copy(), st.V.copy(), st.A.copy(), kind, params[0], wss[0], run.model.mass_band,
              run.model.stiffness_band, run.space.constrained.astype(np.int64), fc, np.zeros((8, st.U.size)),
              np.zeros(5, dtype=np.int64), np.zeros(1, dtype=np.int64))
    for rep in range(reps):
        for variant in (0, 1):
            st = run.initial
            U, V, A = st.U.copy(), st.V.copy(), st.A.copy()
            counts = np.zeros(5, dtype=np.int64)
            its = np.zeros(n, dtype=np.int64)
            scratch = np.zeros((8, U.size))
            t0 = time.perf_counter()
            done, status = steps(n, variant, dt, U, V, A, kind, params[0], wss[0], run.model.mass_band, run.model.stiffness_band,
                                 run.space.constrained.astype(np.int64), fc, scratch, counts, its)
            wall = time.perf_counter() - t0
            res.setdefault(variant, []).append(wall)
            if rep == reps - 1:
                print(f"variant {variant}: {done} steps status {status}, wall {np.median(res[variant]):.3f} s (median of {reps}), "
                      f"{1e6 * np.median(res[variant]) / n:.1f} us/step, iterations/step {its[:done].mean():.3f} max {its[:done].max()}"
                      + (f", tangent assemblies {counts[0]}, factorizations {counts[1]}, residual-only assemblies {counts[2]}, "
                         f"chord solves {counts[3]}, gate failures {counts[4]}" if variant else ""))
                res[f"U{variant}"] = U.copy()
    print("max |U_stale - U_newton| at the end:", np.max(np.abs(res["U1"] - res["U0"])), "m/rad; max |U|", np.max(np.abs(res["U0"])))
    print("ratio stale/newton", np.median(res[1]) / np.median(res[0]))


if __name__ == "__main__":
    main()
