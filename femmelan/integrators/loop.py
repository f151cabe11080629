"""The compiled time loop: many steps of any scheme of the registry in one compiled call.

:func:`advance` runs up to ``n`` steps of a prepared stepper on the state arrays ``U, V, A``
(in place), with the per-step watch of the stability criterion (:mod:`.watch`: running
maxima of ``|θ̄_k|``, ``|w̄_k|`` and the onset times) inside the loop, so that Python is
entered once per output row, not once per step.  It stops early, with the state of the
last completed step, when a step fails (Newton's status, or a non-finite state: the
caller then redoes that step with its failure recovery) or when the criterion fires and
the run asks to stop.  Each step is the same arithmetic as the scheme's Python
``step`` (the results are bit-identical; tests check it).

A step is a sequence of *stages* (one for Newmark, generalized-α and the discrete
gradient; three discrete-gradient sub-steps ``γ₁dt, γ₂dt, γ₁dt`` for the triple jump),
each with its own Newton workspace (:attr:`~femmelan.integrators.newton.NewtonSystem.workspace`).
A stage carries the model's damping and live loads, with the energy ``D`` they dissipate
and the work ``W`` they do (:mod:`femmelan.integrators.forcing`).  The schemes' Python
``step`` (:class:`StagedStepper`) is one call of the same compiled stage: the per-step
path and the loop are one implementation, bit for bit.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from ..linalg import band_matvec_add
from ..model.hanger_kernels import HangerGeometry
from ..model.kernels import CableGeometry
from ..model.tension_kernels import _extrema, elastic_extrema
from . import forcing
from .base import NewtonError, State
from .forcing import DISCRETE_GRADIENT, GENERALIZED_ALPHA, NEWMARK
from .newton import CONVERGED, STATUS_TEXT, NewtonStepper, settle_algebraic, solve_in, start_step
from .watch import watch_rows

__all__ = ["NEWMARK", "GENERALIZED_ALPHA", "DISCRETE_GRADIENT", "advance", "chunk_data", "NON_FINITE_STATE",
           "DirectCall", "STOPPED_UNSTABLE", "StagedStepper", "stage_params", "pack_params", "validity_sampling",
           "NO_SAMPLING", "sample_validity"]

#: status of a step whose Newton converged to a non-finite state
NON_FINITE_STATE = 100
#: status of a loop stopped by the criterion (``stop_when_unstable``)
STOPPED_UNSTABLE = -1


@nb.njit(cache=True)
def predict(kind, p, dt, U0, V0, A0, U, V, U_pred, rhs, mass, stiffness, load, constrained):
    """The part of a stage of size ``dt`` before Newton: from ``(U0, V0, A0)`` the Newton
    unknown's first guess in ``U``, the right-hand side ``rhs`` without damping and the
    predictor ``U_pred`` (``V`` is scratch), ``load`` the external force at the stage's time.
    ``p`` (:func:`stage_params`) = (β, γ, c) for Newmark, (α_m, α_f, β, γ, c) for
    generalized-α, (c,) for the discrete gradient, zero-padded, and the damping factor
    ``c_v`` in ``p[5]``."""
    n = U0.size
    if kind == NEWMARK:
        beta, c = p[0], p[2]
        for i in range(n):
            U_pred[i] = U0[i] + dt * V0[i] + dt * dt * (0.5 - beta) * A0[i]
            U[i] = U0[i] + dt * V0[i] + 0.5 * dt * dt * A0[i]
            rhs[i] = 0.0
        for i in constrained:
            U[i] = 0.0
        band_matvec_add(mass, U_pred, rhs)
        for i in range(n):
            rhs[i] = load[i] + c * rhs[i]
    elif kind == GENERALIZED_ALPHA:
        am, af, beta, c = p[0], p[1], p[2], p[4]
        for i in range(n):
            U_pred[i] = U0[i] + dt * V0[i] + dt * dt * (0.5 - beta) * A0[i]
            rhs[i] = load[i]
        z = U  # the Newton unknown u_{n+1−α_f}
        for i in range(n):
            V[i] = c * (af * U0[i] + (1 - af) * U_pred[i]) - am * A0[i]  # scratch for the mass product
            z[i] = U0[i] + dt * (1 - af) * V0[i]
        band_matvec_add(mass, V, rhs)
        for i in constrained:
            z[i] = 0.0
    else:  # discrete gradient
        c = p[0]
        for i in range(n):
            rhs[i] = load[i]
            U_pred[i] = c * (U0[i] + dt * V0[i])  # scratch for the mass product
        band_matvec_add(mass, U_pred, rhs)
        for i in range(n):
            U_pred[i] = -0.5 * U0[i]
        band_matvec_add(stiffness, U_pred, rhs)
        for i in range(n):
            U[i] = U0[i] + dt * V0[i] + 0.5 * dt * dt * A0[i]
        for i in constrained:
            U[i] = 0.0


@nb.njit(cache=True)
def correct(kind, p, dt, U0, V0, A0, U, V, A, U_pred):
    """The part of a stage after Newton: the end state ``(U, V, A)`` from the converged
    Newton unknown in ``U`` (see :func:`predict`)."""
    n = U0.size
    if kind == NEWMARK:
        gamma, c = p[1], p[2]
        for i in range(n):
            A[i] = c * (U[i] - U_pred[i])
            V[i] = V0[i] + dt * ((1 - gamma) * A0[i] + gamma * A[i])
    elif kind == GENERALIZED_ALPHA:
        af, beta, gamma = p[1], p[2], p[3]
        for i in range(n):
            U[i] = (U[i] - af * U0[i]) / (1 - af)
            A[i] = (U[i] - U_pred[i]) / (beta * dt * dt)
            V[i] = V0[i] + dt * ((1 - gamma) * A0[i] + gamma * A[i])
    else:
        for i in range(n):
            V[i] = 2.0 * (U[i] - U0[i]) / dt - V0[i]
            A[i] = (V[i] - V0[i]) / dt


@nb.njit(cache=True, inline="always")
def _stage_time(kind, p, t, dt):
    """The time [s] at which a stage from ``t`` evaluates its loads: Newmark ``t + dt``,
    generalized-α ``t + (1 − α_f) dt``, the discrete gradient ``t + dt/2``."""
    if kind == NEWMARK:
        return t + dt
    if kind == GENERALIZED_ALPHA:
        return t + (1 - p[1]) * dt
    return t + 0.5 * dt


@nb.njit(cache=True)
def _stage(kind, p, ws, t, dt, U0, V0, A0, U, V, A, U_pred, rhs, mass, stiffness, constrained, fc):
    """One stage of size ``dt`` from ``(U0, V0, A0)`` at ``t`` into ``(U, V, A)``: :func:`predict`
    with the external force at the stage's time and the known damping force, Newton,
    :func:`correct`, and the stage's ``(ΔD, ΔW)`` into ``fc``'s flow
    (:mod:`~femmelan.integrators.forcing`); returns Newton's ``(status, iterations)``."""
    load = forcing.external_at(fc, _stage_time(kind, p, t, dt))
    predict(kind, p, dt, U0, V0, A0, U, V, U_pred, rhs, mass, stiffness, load, constrained)
    forcing.subtract_known_damping(kind, p, dt, fc, U0, V0, A0, U_pred, rhs)
    status, its = solve_in(U0, U, rhs, ws)
    correct(kind, p, dt, U0, V0, A0, U, V, A, U_pred)
    settle_algebraic(ws[9], dt, U0, V0, A0, U, V, A)  # massless DOFs (elastic hangers' cables)
    if status == CONVERGED:
        forcing.add_flow(kind, fc, t, dt, U0, U, V)
    return status, its


@nb.njit(cache=True)
def sample_validity(U, t, vd):
    """The validity monitor's reduction of the state ``U`` at ``t`` [s] into the next row of
    the records ``vd[13]`` (t, then the 5 values of :func:`~femmelan.model.tension_kernels._extrema`),
    lowering the per-element minima ``vd[11]`` (``vd``: :data:`NO_SAMPLING`'s layout).  With
    the elastic hangers (``vd[22]``) the values are that model's own tensions
    (:func:`~femmelan.model.tension_kernels.elastic_extrema`, the monitor's reduction).  The count
    goes on past the records' capacity, so that the caller sees a short buffer."""
    records, count = vd[13], vd[14]
    c = count[0]
    count[0] = c + 1
    if c >= records.shape[0]:
        return
    out = vd[12]
    if vd[22]:
        elastic_extrema(U, vd[16], vd[17], vd[9], vd[11], vd[18], vd[19], vd[20], vd[21], out)
    else:
        _extrema(U, vd[0], vd[1], vd[2], vd[3], vd[4], vd[5], vd[6], vd[7], vd[8], vd[9], vd[10], vd[11], out)
    records[c, 0] = t
    for i in range(5):
        records[c, 1 + i] = out[i]


@nb.njit(cache=True, nogil=True)  # nogil: the writer's thread writes while the loop runs
def advance(n, step0, dt, U, V, A, kind, params, workspaces, stages, stage_dt, fc, mass, stiffness, constrained,
            wt, max_theta, max_w, onset, level, horizon, stop_when_unstable, scratch, out, vd):
    """Up to ``n`` steps of size ``dt`` [s] from step ``step0`` (``t = step · dt``), in place on
    ``U, V, A``.  Stage ``s`` of a step uses ``workspaces[stages[s]]`` and ``params[stages[s]]``
    with the sub-step ``stage_dt[s]``; ``fc`` is the model's :func:`~femmelan.integrators.forcing.forcing_data`,
    whose flow ``(D, W)`` [J] the steps done add to; ``wt`` is the criterion's
    :func:`~femmelan.integrators.watch.watch_table`.  ``out`` receives (steps done, status,
    Newton iterations of the steps done, the largest per step, iterations of the last step
    tried).  ``scratch`` is (8, n_dofs): the stage's start and end states (U, V, A each), a
    predictor and a right-hand side.  ``vd`` (:data:`NO_SAMPLING`'s layout): every step whose
    index is a multiple of ``vd[15]`` (> 0) is reduced for the validity monitor
    (:func:`sample_validity`), so that it needs no return to Python."""
    U0, V0, A0 = scratch[0], scratch[1], scratch[2]
    U1, V1, A1 = scratch[3], scratch[4], scratch[5]
    U_pred, rhs = scratch[6], scratch[7]
    flow = fc[11]
    flow[2] = flow[3] = np.nan  # Python may have set other times since
    forcing.prime(kind, fc, U, V, step0 * dt, True)
    total = 0
    largest = 0
    its_step = 0
    for k in range(n):
        t = (step0 + k) * dt
        U0[:] = U
        V0[:] = V
        A0[:] = A
        its_step = 0
        status = CONVERGED
        D0, W0 = flow[0], flow[1]
        forcing.prime(kind, fc, U, V, t, False)  # the loads' start values at k·dt (if not those already)
        for s in range(stages.size):
            start_step(workspaces[stages[s]][30], step0 + k)  # the factor kept across steps
        for s in range(stages.size):
            h = stage_dt[s]
            j = stages[s]
            status, its = _stage(kind, params[j], workspaces[j], t, h, U0, V0, A0, U1, V1, A1, U_pred, rhs, mass,
                                 stiffness, constrained, fc)
            its_step += its
            if status != CONVERGED:
                break
            t += h
            U0[:] = U1
            V0[:] = V1
            A0[:] = A1
        if status == CONVERGED:
            for i in range(U.size):
                if not (math.isfinite(U1[i]) and math.isfinite(V1[i]) and math.isfinite(A1[i])):
                    status = NON_FINITE_STATE
                    break
        if status != CONVERGED:
            flow[0], flow[1] = D0, W0
            out[0], out[1], out[2], out[3], out[4] = k, status, total, largest, its_step
            return
        U[:] = U1
        V[:] = V1
        A[:] = A1
        total += its_step
        largest = max(largest, its_step)
        unstable = watch_rows(U, (step0 + k + 1) * dt, wt[0], wt[1], wt[2], wt[3], wt[4], max_theta, max_w, onset,
                              level, horizon)
        if vd[15] > 0 and (step0 + k + 1) % vd[15] == 0:
            sample_validity(U, (step0 + k + 1) * dt, vd)
        if unstable and stop_when_unstable:
            out[0], out[1], out[2], out[3], out[4] = k + 1, STOPPED_UNSTABLE, total, largest, its_step
            return
    out[0], out[1], out[2], out[3], out[4] = n, CONVERGED, total, largest, largest if n == 0 else its_step


def validity_sampling(geo, coefficients, inv_q, ws, element_min, every: int, capacity: int,
                      elastic: tuple | None = None) -> tuple:
    """The ``vd`` argument of :func:`advance`: the validity monitor's tables (``geo`` its
    :class:`~femmelan.monitors.tensions.PointTables`, ``coefficients`` ``(H, ℓ, kc, c₂)``,
    ``inv_q``, workspace, per-element minima), an output buffer, ``capacity`` record rows,
    their count and the sampling period ``every`` [steps] (0: none); then ``elastic``, the
    elastic-hanger model's ``(hanger geometry, ℓ [m], free-cable geometry, H min ξ [N], kc [N/m])``
    (None: the inextensible model's tensions of MODEL.md §7), a buffer and the flag."""
    hanger, ell, cables, h_xi, kc = _NO_ELASTIC if elastic is None else elastic
    return (*geo, *(float(c) for c in coefficients), float(inv_q), ws, element_min, np.empty(5),
            np.zeros((capacity, 6)), np.zeros(1, dtype=np.int64), int(every),
            hanger, float(ell), cables, float(h_xi), float(kc), np.empty(4), elastic is not None)


def _empty_geometry(kind, n_pos: int):
    """A geometry of ``kind`` with no elements (the same array types: one compiled loop)."""
    arrays = {"N": np.zeros((1, 4)), "N_s": np.zeros((1, 4)), "weights": np.zeros(1), "h": np.zeros(0),
              "yp": np.zeros((0, 1)), "xi": np.zeros((0, 1)), "k": np.zeros((0, 1)), "delta0": np.zeros((0, 1)),
              "pos": np.zeros(n_pos, dtype=np.int64), "scatter": np.zeros((3, 0), dtype=np.int64),
              "W_t": np.zeros((1, 0)), "yp_t": np.zeros((1, 0)), "xi_t": np.zeros((1, 0)), "N_t": np.zeros((1, 4, 0)),
              "Nx_t": np.zeros((1, 4, 0))}
    return kind(*(arrays[name] for name in kind._fields))


#: the elastic part of :func:`validity_sampling` for the inextensible model
_NO_ELASTIC = (_empty_geometry(HangerGeometry, 17), 0.0, _empty_geometry(CableGeometry, 9), 0.0, 0.0)
#: :func:`advance`'s ``vd`` for no sampling inside the loop
NO_SAMPLING = validity_sampling((np.zeros((1, 1, 5, 4)), np.zeros((1, 1)), np.zeros((0, 1)), np.zeros((0, 1)),
                                 np.zeros(9, dtype=np.int64)), (0.0, 0.0, 0.0, 0.0), 0.0, np.zeros((0, 1, 7)),
                                np.zeros(0), 0, 0)


class DirectCall:
    """Repeated calls of a compiled function whose arguments keep their types from call to
    call (a run's chunks of :func:`advance`): the first call goes through numba's dispatcher,
    which types and unboxes every argument on every call (:func:`advance`'s 25, tuples of
    ~70 arrays: 45 µs against 11–18 µs for the compiled overload called directly, measured
    at N = 64), the next ones call the overload it chose.  ``key`` is the one argument object
    whose identity the caller may change between calls (the validity tables ``vd``): another
    one goes through the dispatcher again.  The caller keeps every other argument's type
    (fresh float64 state vectors, Python ints and floats, the same tuples)."""

    def __init__(self, dispatcher):
        self.dispatcher = dispatcher
        self._key = self._entry = None

    def __call__(self, key, *args):
        if self._entry is not None and key is self._key:
            return self._entry(*args)
        result = self.dispatcher(*args)
        overloads = self.dispatcher.overloads
        if len(overloads) == 1:  # the one the dispatcher just chose
            overload = next(iter(overloads.values()))
        else:  # typing the arguments in Python: ~4 ms for advance's, once per key
            overload = overloads.get(tuple(self.dispatcher.typeof_pyval(a) for a in args))
        self._key, self._entry = (key, overload.entry_point) if overload is not None else (None, None)
        return result


def pack_params(*values: float) -> np.ndarray:
    """A stage's parameter vector (:func:`predict`): ``values`` zero-padded to 6 numbers."""
    p = np.zeros(6)
    p[: len(values)] = values
    return p


class StagedStepper(NewtonStepper):
    """A stepper whose step is one compiled stage (:func:`_stage`): subclasses set ``kind``
    and :meth:`stage_params`.  :meth:`step` raises
    :class:`~femmelan.integrators.base.NewtonError` (step, time, residual history) when
    Newton fails."""

    kind: int

    def stage_params(self) -> np.ndarray:
        raise NotImplementedError

    def _stage_data(self) -> tuple:
        if not hasattr(self, "_stage_cache"):
            m = self.model
            p = self.stage_params()
            p[5] = self.c_damping
            self._stage_cache = (p, self.newton.workspace, m.mass_band, m.stiffness_band,
                                 m.space.constrained.astype(np.int64), forcing.forcing_data(m))
        return self._stage_cache

    def step(self, state: State) -> State:
        p, ws, mass, stiffness, constrained, fc = self._stage_data()
        U0, V0, A0 = (np.ascontiguousarray(a, dtype=float) for a in (state.U, state.V, state.A))
        U, V, A, U_pred = (np.empty_like(U0) for _ in range(4))
        # the trapezoid's start values are carried from the last step when it returned this
        # state (as in the loop, so that both paths give the same numbers)
        carried = getattr(self, "_last", None) is not None and self._last[0] is state.U and self._last[1] is state.V
        fc[11][0], fc[11][1], fc[11][3] = state.dissipated, state.work, np.nan
        if not carried:
            fc[11][2] = np.nan
        forcing.prime(self.kind, fc, U0, V0, state.t, not carried)
        start_step(ws[30], state.step)
        status, its = _stage(self.kind, p, ws, state.t, self.dt, U0, V0, A0, U, V, A, U_pred, self._rhs, mass,
                             stiffness, constrained, fc)
        forcing.forget_time(self.model)
        if status != CONVERGED:
            raise NewtonError(state.step + 1, state.t, self.dt, STATUS_TEXT[status], self.newton.history[: its + 1])
        self.newton.total_iterations += its
        self._last = (U, V)
        return State(t=state.t + self.dt, U=U, V=V, A=A, step=state.step + 1, newton_iterations=its,
                     dissipated=float(fc[11][0]), work=float(fc[11][1]))


def stage_params(stepper) -> np.ndarray:
    """The stage parameters of a prepared :class:`StagedStepper` (see :func:`predict`)."""
    return stepper._stage_data()[0]


def _inner(stepper) -> tuple:
    """The stage steppers of a step: a composition's sub-steppers, or the stepper itself."""
    return tuple(stepper.steppers) if hasattr(stepper, "steppers") else (stepper,)


def compiled(stepper) -> bool:
    """Whether :func:`advance` can run ``stepper`` (a stepper of the registry's schemes; a
    model whose time-dependent terms the stages carry)."""
    inner = _inner(stepper)
    return all(isinstance(s, StagedStepper) for s in inner) and forcing.supported(inner[0].model)


def chunk_data(stepper) -> tuple:
    """``(kind, params, workspaces, stages, stage_dt, forcing data)`` of a prepared stepper for
    :func:`advance` (the forcing data of the step's first stage: the flow is one per step)."""
    if not compiled(stepper):
        raise TypeError(f"no compiled loop for {type(stepper).__name__}")
    inner = _inner(stepper)
    distinct = list({id(s): s for s in inner}.values())
    stages = np.array([distinct.index(s) for s in inner], dtype=np.int64)
    params = np.stack([stage_params(s) for s in distinct])
    return (inner[0].kind, params, tuple(s.newton.workspace for s in distinct), stages,
            np.array([s.dt for s in inner]), inner[0]._stage_data()[5])
