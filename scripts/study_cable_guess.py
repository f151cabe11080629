"""Newton iterations of the elastic-hanger model against the first guess of its cables (issue 11, speed).

    PYTHONPATH=. python scripts/study_cable_guess.py [--elements 64] [--dt 0.01] [--amplitude 3.87] [--t-end 10]
                                                     [--guesses quadratic,stretch,stretch-linear,taut-linear,cable-1,cable-2,cable-equilibrium]

Newmark steps of the elastic-hanger model (MODEL.md §8, k_h = 2e6 N/m², massless cables)
run stage by stage in Python around the compiled pieces of the time loop
(:func:`~femmelan.integrators.loop.predict`, :func:`~femmelan.integrators.newton.solve_in`,
``correct``, ``settle_algebraic``), with the cables' first guess replaced before Newton:

* ``quadratic``: the code's own, the quadratic extrapolation ``3U − 3U₀ + U₋₁`` of ``v±``;
* ``stretch``: ``v± = v±₀ + Δu±``, the cables moved with the predicted deck edges
  ``u± = w ± ℓ sin θ`` (nodal values and slopes) at constant hanger stretch;
* ``stretch-linear``: the stretch ``u± − v±`` extrapolated linearly from the last two steps;
* ``taut-linear``: that where the hanger is taut at the node, ``quadratic`` elsewhere;
* ``cable-1``, ``cable-2``: one or two Newton iterations on the cable rows alone (the
  deck fixed at its predictor) from ``quadratic``;
* ``cable-equilibrium``: the cable rows solved there (:func:`~femmelan.model.hangers.equilibrate_cables`
  from ``quadratic``, tolerance 1e-6), with the cable iterations it took.

Prints the mean Newton iterations per step (deterministic: counts, not timings) and
their histogram.  ``quadratic`` reproduces the compiled loop's own counts.
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from femmelan.case import load_case
from femmelan.integrators import forcing, get_scheme, loop
from femmelan.integrators.newmark import initial_state
from femmelan.integrators.newton import CONVERGED, settle_algebraic, solve_in
from femmelan.linalg import BandedLowRank
from femmelan.model import hangers
from femmelan.runners import build_model

GUESSES = ("quadratic", "stretch", "stretch-linear", "taut-linear", "cable-1", "cable-2", "cable-equilibrium")
DOF_NAMES = ("w", "w_x", "theta", "theta_x", "v_plus", "v_plus_x", "v_minus", "v_minus_x")


def edges(U, idx, ell) -> dict[str, np.ndarray]:
    """``u± = w ± ℓ sin θ`` and their slopes at the nodes, keyed by the cable DOF names."""
    w, wx, th, thx = (U[idx[n]] for n in ("w", "w_x", "theta", "theta_x"))
    out = {}
    for sign, name in ((1.0, "v_plus"), (-1.0, "v_minus")):
        out[name] = w + sign * ell * np.sin(th)
        out[name + "_x"] = wx + sign * ell * np.cos(th) * thx
    return out


def cable_newton(model, U, iterations: int) -> None:
    """``iterations`` Newton iterations on the cable rows alone, the deck fixed, in place."""
    space = model.space
    free = np.setdiff1d(model.cable_dofs, space.constrained)
    fixed = np.setdiff1d(np.arange(space.n_dofs), free)
    for _ in range(iterations):
        R = model.internal_force(U)
        R[fixed] = 0.0
        T = model.tangent(U)
        hangers._identity_rows(T.band, T.b, fixed)
        U -= BandedLowRank(T.band, T.b, T.kc).solve(R)


def run(guess: str, elements: int, dt: float, amplitude: float, t_end: float) -> tuple[collections.Counter, list]:
    case = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"initial.amplitude={amplitude}",
                            "hangers.model=elastic"])
    model = build_model(case)
    space, ell = model.space, model.bridge.ell
    idx = {n: space.dofs(n) for n in DOF_NAMES}
    delta0 = model.bridge.M * model.bridge.g / (2.0 * case.hangers.stiffness)
    state = initial_state(model, *case.initial.dof_vectors(space))
    stepper = get_scheme("newmark").prepare(model, dt)
    p, ws, mass, stiffness, constrained, fc = stepper._stage_data()
    U0, V0, A0 = state.U.copy(), state.V.copy(), state.A.copy()
    previous = None
    counts, cable_iterations = collections.Counter(), []
    for k in range(int(round(t_end / dt))):
        U, V, A, U_pred = (np.empty_like(U0) for _ in range(4))
        load = forcing.external_at(fc, (k + 1) * dt)
        loop.predict(loop.NEWMARK, p, dt, U0, V0, A0, U, V, U_pred, stepper._rhs, mass, stiffness, load, constrained)
        if guess in ("stretch", "stretch-linear", "taut-linear") and (guess == "stretch" or previous is not None):
            e0, eg = edges(U0, idx, ell), edges(U, idx, ell)
            em = edges(previous, idx, ell) if previous is not None else None
            for name in e0:
                if guess == "stretch":
                    U[idx[name]] = U0[idx[name]] + eg[name] - e0[name]
                    continue
                s0, sm = e0[name] - U0[idx[name]], em[name] - previous[idx[name]]
                linear = eg[name] - (2.0 * s0 - sm)
                if guess == "taut-linear":
                    value = name.removesuffix("_x")
                    taut = e0[value] - U0[idx[value]] + delta0 > 0.0
                    linear = np.where(taut, linear, U[idx[name]])
                U[idx[name]] = linear
        U[constrained] = 0.0
        if guess.startswith("cable-") and guess != "cable-equilibrium":
            cable_newton(model, U, int(guess.split("-")[1]))
        elif guess == "cable-equilibrium":
            U[:] = _equilibrium_from(model, U, cable_iterations)
        status, its = solve_in(U0, U, stepper._rhs, ws)
        if status != CONVERGED:
            raise RuntimeError(f"{guess}: Newton failed at step {k + 1}")
        loop.correct(loop.NEWMARK, p, dt, U0, V0, A0, U, V, A, U_pred)
        settle_algebraic(ws[9], dt, U0, V0, A0, U, V, A)
        counts[its] += 1
        previous, U0, V0, A0 = U0, U, V, A
    return counts, cable_iterations


def _equilibrium_from(model, U, cable_iterations: list) -> np.ndarray:
    """:func:`equilibrate_cables` started from ``U`` itself (not from its inextensible guess);
    appends the cable iterations it took."""
    guess, log = hangers._edge_guess, hangers.logger.debug
    hangers._edge_guess = lambda space, X, ell: None
    hangers.logger.debug = lambda message, it, residual: cable_iterations.append(it)
    try:
        return hangers.equilibrate_cables(model, U, tol=1e-6)[0]
    finally:
        hangers._edge_guess, hangers.logger.debug = guess, log


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, default=64)
    parser.add_argument("--dt", type=float, default=0.01)
    parser.add_argument("--amplitude", type=float, default=3.87)
    parser.add_argument("--t-end", type=float, default=10.0)
    parser.add_argument("--guesses", default=",".join(GUESSES))
    args = parser.parse_args()
    print(f"N = {args.elements}, dt = {args.dt} s, mode 9 at {args.amplitude} m, {args.t_end} s: "
          "Newton iterations per step")
    for guess in args.guesses.split(","):
        counts, cable = run(guess, args.elements, args.dt, args.amplitude, args.t_end)
        mean = sum(k * v for k, v in counts.items()) / sum(counts.values())
        extra = f", cable iterations {np.mean(cable):.2f} per step" if cable else ""
        print(f"{guess:18s} mean {mean:.3f}, max {max(counts)}{extra}; histogram {sorted(counts.items())}", flush=True)


if __name__ == "__main__":
    main()
