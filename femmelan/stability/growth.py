"""The linear torsional-stability criterion of a case: growth of θ along its vertical motion.

While θ is small, the torsional part of a run obeys the linear equation
``M_θ q'' + K_θ(w(t)) q = 0`` (MODEL.md §10) along the vertical motion ``w(t)`` of the
``θ = 0`` subsystem.  :func:`growth` computes that vertical motion with the case's own
scheme and mesh (the run with the θ data set to zero: θ stays exactly 0, the
subsystem is invariant), and along it propagates (:class:`~femmelan.stability.torsion.Propagator`)

(a) the case's own initial θ data: ``growth[k] = max_{t ≤ T} |θ̄_k(t)| / θ̄₀`` for
    ``k ≤ stability.modes`` with the nominal ``θ̄₀ = ε a`` of the criterion (MODEL.md §5),
    the maximum over every time step; ``unstable`` is the criterion applied to it;
(b) the worst case over torsional data of unit energy: the largest singular value
    of the propagator in energy coordinates (``|y|² = 2E`` with the torsional modes at
    rest, ``y = (Λ^{1/2} Φᵀ M q, Φᵀ M v)``), ``worst_growth = max_t σ_max(t)`` — an amplitude
    factor, ``sqrt(E(t)/E(0))`` — at ``worst_time``, with the initial shape that realizes
    it; over the data spanned by the first ``worst_modes`` torsional modes (``"all"``: every
    mode of the mesh), sampled at the output interval;
(c) every torsional sine the mesh resolves (k ≤ number of elements): the
    fastest-growing one (the first to reach the criterion's level ``factor · θ̄₀``, else
    the largest growth), ``fastest_mode``, ``fastest_growth``, ``fastest_onset``.

With the Newmark scheme the propagation is exactly the linearization in θ of the
nonlinear steps, so (a) reproduces the nonlinear run's growth while θ is small (to
``O(θ²)``); with any other scheme the torsional part is propagated by the implicit
midpoint rule (second order, symplectic).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..case import Case, CaseError
from ..criterion import watched_modes
from ..defaults import WORST_MODES
from ..integrators import NewtonError, initial_state
from ..modal.projection import SineProjector
from ..runners import build_model, build_scheme
from .torsion import Block, Propagator, vertical_part

logger = logging.getLogger(__name__)

__all__ = ["growth", "GrowthResult", "GrowthError", "DEFAULT_WORST_MODES"]

#: torsional modes spanning the initial data of the worst case (b) by default
DEFAULT_WORST_MODES = WORST_MODES


class GrowthError(RuntimeError):
    """The vertical motion could not be computed (Newton failed); says when."""


@dataclass
class GrowthResult:
    """The linear criterion of one case (see the module docstring); times in s, θ in rad."""

    case: str
    mode: int
    amplitude: float
    horizon: float
    theta0: float
    level: float
    growth: list
    max_theta: list
    onset: list
    unstable: bool
    worst_growth: float
    worst_time: float
    worst_shape: dict
    worst_modes: int
    fastest_mode: int
    fastest_growth: float
    fastest_onset: float | None
    all_growth: list = field(repr=False)
    scheme: str = "newmark"
    steps: int = 0
    wall_time: float = 0.0
    history: dict | None = field(default=None, repr=False)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.pop("history")
        return d


def _energy_basis(block: Block, m: int):
    """Initial columns spanning the first ``m`` torsional modes at rest, orthonormal in energy
    coordinates, and the map to those coordinates."""
    lam, Phi = block.modes_at_rest()
    M = block.dense(np.zeros(block.model.space.n_dofs))[1]
    s, PhiT_M = np.sqrt(lam), Phi.T @ M
    f = block.free
    Q = np.zeros((block.n, 2 * m))
    V = np.zeros_like(Q)
    Q[f, :m] = Phi[:, :m] / s[:m]
    V[f, m:] = Phi[:, :m]

    def energy(Qt, Vt):
        return np.vstack([s[:, None] * (PhiT_M @ Qt[f]), PhiT_M @ Vt[f]])

    return Q, V, energy, Phi, s


def growth(case: Case, *, worst_modes: int | str = DEFAULT_WORST_MODES, keep_history: bool = False) -> GrowthResult:
    """The linear criterion of ``case`` (finite elements; see the module docstring).

    ``worst_modes``: torsional modes spanning the worst case (b), or ``"all"``;
    ``keep_history``: also return ``θ̄_k(t)`` (k ≤ stability.modes) at every step.
    Raises :class:`~femmelan.case.CaseError` for a modal case or a bad ``worst_modes``,
    :class:`GrowthError` if a vertical time step fails.
    """
    if case.solver.kind != "fe":
        raise CaseError(f"solver.kind = {case.solver.kind!r} is not allowed for the linear criterion: must be 'fe'")
    start = time.perf_counter()
    model = build_model(case)
    space = model.space
    block = Block(model, "theta")
    n_free = block.free.size
    if worst_modes == "all":
        m = n_free
    elif isinstance(worst_modes, bool) or not isinstance(worst_modes, (int, np.integer)) or not 1 <= worst_modes:
        raise CaseError(f"worst_modes = {worst_modes!r} is not allowed: must be an integer >= 1 or 'all'")
    else:
        m = min(int(worst_modes), n_free)
    scheme = build_scheme(case)
    if scheme.name == "newmark":
        prop = Propagator(block, "newmark", case.time.beta, case.time.gamma)
    else:
        prop = Propagator(block, "midpoint")
    dt = case.time.dt
    horizon = min(case.stability.horizon, case.time.t_end)
    n_steps = int(round(horizon / dt))
    every = max(1, int(round(case.output.interval / dt)))

    U0, V0 = case.initial.dof_vectors(space)
    q0, v0 = U0[block.index], V0[block.index]
    Qb, Vb, energy, Phi, sqrt_lam = _energy_basis(block, m)
    Q = np.column_stack([q0, Qb])
    V = np.column_stack([v0, Vb])
    state = initial_state(model, vertical_part(space, U0), vertical_part(space, V0))
    stepper = scheme.prepare(model, dt)
    lin = prop.start(block.scalar_w(state.U), Q, V)

    n_watch = watched_modes(case)
    n_all = max(space.n_elements, n_watch)
    P = SineProjector(space, 1, n_all).P_theta[:, block.index]
    theta0 = case.initial.theta0_nominal
    level = case.stability.factor * theta0
    th = np.abs(P @ q0)
    max_theta = th.copy()
    onset = np.where(th >= level, 0.0, np.nan) if level > 0 else np.full(n_all, np.nan)
    worst, worst_t, worst_vec = 1.0, 0.0, np.eye(2 * m)[:, 0]
    hist_t, hist = [0.0], [P[:n_watch] @ q0]
    W = np.empty((every + 1, block.n))
    step = 0
    while step < n_steps:
        k = min(every, n_steps - step)
        W[0] = block.scalar_w(state.U)
        for i in range(k):
            try:
                state = stepper.step(state)
            except NewtonError as err:
                raise GrowthError(f"vertical motion of case {case.name!r} failed at t = {err.t:.6g} s: "
                                  f"{err.reason}") from None
            W[i + 1] = block.scalar_w(state.U)
        lin, rec = prop.advance(lin, W[: k + 1], dt, record=1)
        thk = np.abs(rec[:, 0, :] @ P.T)  # (k, n_all)
        times = (step + 1 + np.arange(k)) * dt
        np.maximum(max_theta, thk.max(axis=0), out=max_theta)
        fresh = np.isnan(onset) & np.any(thk >= level, axis=0)
        for j in np.flatnonzero(fresh):
            onset[j] = times[np.argmax(thk[:, j] >= level)]
        if keep_history:
            hist_t.extend(times.tolist())
            hist.extend(rec[:, 0, :] @ P[:n_watch].T)
        step += k
        Y = energy(lin.Q[:, 1:], lin.V[:, 1:])
        lam, vec = np.linalg.eigh(Y.T @ Y)  # σ_max² and the right singular vector, from the small Gram matrix
        if lam[-1] > worst * worst:
            worst, worst_t, worst_vec = math.sqrt(lam[-1]), step * dt, vec[:, -1]
    growth_all = max_theta / theta0 if theta0 > 0 else np.full(n_all, math.inf)
    reached = np.flatnonzero(~np.isnan(onset))
    if reached.size:
        fastest = int(reached[np.lexsort((-growth_all[reached], onset[reached]))[0]])
    else:
        fastest = int(np.argmax(growth_all))
    q_w = Phi[:, :m] @ (worst_vec[:m] / sqrt_lam[:m])
    v_w = Phi[:, :m] @ worst_vec[m:]
    qf, vf = np.zeros(block.n), np.zeros(block.n)
    qf[block.free], vf[block.free] = q_w, v_w
    shape_theta, shape_rate = P @ qf, P @ vf
    n_shape = min(n_all, 20)
    share = worst_vec[:m] ** 2 + worst_vec[m:] ** 2  # energy share of each torsional mode at rest
    top = int(np.argmax(share))
    qt = np.zeros(block.n)
    qt[block.free] = Phi[:, top]
    dominant = int(np.argmax(np.abs(P @ qt))) + 1
    result = GrowthResult(
        case=case.name, mode=case.initial.mode, amplitude=case.initial.amplitude, horizon=n_steps * dt,
        theta0=theta0, level=level, growth=growth_all[:n_watch].tolist(), max_theta=max_theta[:n_watch].tolist(),
        onset=[None if math.isnan(v) else float(v) for v in onset[:n_watch]],
        unstable=bool(np.any(max_theta[:n_watch] >= level)) if level > 0 else False,
        worst_growth=worst, worst_time=worst_t,
        worst_shape={"theta": shape_theta[:n_shape].tolist(), "theta_t": shape_rate[:n_shape].tolist(),
                     "dominant_mode": dominant, "dominant_share": float(share[top])},
        worst_modes=m, fastest_mode=fastest + 1, fastest_growth=float(growth_all[fastest]),
        fastest_onset=None if math.isnan(onset[fastest]) else float(onset[fastest]), all_growth=growth_all.tolist(),
        scheme=prop.scheme, steps=n_steps, wall_time=time.perf_counter() - start,
        history={"t": np.array(hist_t), "theta_modal": np.array(hist)} if keep_history else None,
    )
    logger.info("growth of case %s: %d steps, worst %.4g at %.4g s, fastest mode %d (%.4g), %.2f s wall",
                case.name, n_steps, worst, worst_t, result.fastest_mode, result.fastest_growth, result.wall_time)
    return result
