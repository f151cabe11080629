"""Batched ensembles: many runs of one model and one step size in one compiled call.

    members = Members.start(states, levels, stops, n_theta, n_w, n_onset)
    Ensemble(stepper, P_theta, P_w, n_steps, horizon).run(members)   # in place

The members share the mesh, the model, the scheme and ``dt`` (a threshold scan's runs:
one case at different amplitudes or modes); each has its own state, Newton iteration
and criterion watch.  They run in ``L`` *lanes* (:mod:`femmelan.integrators.lanes`):
each lane holds one member and runs its scheme step by step (:func:`~femmelan.integrators.loop.predict`,
Newton, :func:`~femmelan.integrators.loop.correct`, the watch).  A member leaves its lane
when it has done its steps, when it fires the criterion with ``stop`` set, or when its
Newton fails; the next member waiting takes the lane.  Lanes need not be at the same
step (the loads are constant), so they stay full while members wait.

Per pass every busy lane assembles its Newton system, all lanes at once
(:func:`~femmelan.integrators.batched.batch_cable_terms`) or lane by lane with the
scalar kernels, and the systems are solved together (lane index innermost, so that the
compiler vectorizes over the lanes).  Every lane does exactly the operations of the
single run's compiled Newton (:func:`~femmelan.integrators.newton.newton_solve`,
:func:`femmelan.linalg.factor_solve_lowrank`, :func:`~femmelan.integrators.watch.watch_rows`)
in the same order, without fastmath or fused multiply-adds, and libm's ``cos``/``sin``
per lane: each member's states, Newton iterations and watch are **bit-identical** to its
single run (tests/test_ensemble.py).

A member whose Newton fails keeps the state of its last completed step (status
:data:`FAILED`, ``failure`` the Newton status); so do the members left when too few
remain to fill the lanes (status :data:`RUNNING`).  The caller finishes both with the
single run's path (:mod:`femmelan.runners.fe`: the failure recovery redoes the failed
step exactly as the single run does).  Only schemes with a compiled loop
(:func:`~femmelan.integrators.loop.compiled`) and models whose loads are constant run here,
damped or not (Rayleigh damping: the known part of its force on the right-hand side,
:func:`~femmelan.integrators.forcing.subtract_known_damping`, its band in the Newton matrix
and its two rest-tangent rows as low-rank rows 2, 3 beside the cables' two, as in the
single run; the energy it dissipates is not recorded: a run's summary has none).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..linalg import LinearWorkspace
from ..model import assembly
from . import batched, loop
from .lanes import DONE, FAILED, FL, ROWS, RUNNING, STOPPED, run_lanes
from .newton import KEEP_PERIOD, _assemble
from .watch import watch_rows, watch_table

__all__ = ["Ensemble", "Members", "WIDTHS", "MIN_FILL", "RUNNING", "DONE", "STOPPED", "FAILED", "run_lanes"]

logger = logging.getLogger(__name__)

#: lane counts of an ensemble, widest first: the compiler vectorizes the lane loops by 4
#: doubles unrolled 4 times, so only multiples of 16 run vectorized
WIDTHS = (32, 16)
#: the busy fraction of the lanes below which an ensemble narrows (or hands its members back):
#: measured break-even of 16 lanes against single runs at N = 64 (scripts/bench.py)
MIN_FILL = 0.8


@dataclass
class Members:
    """The members of an ensemble and what :meth:`Ensemble.run` records for each.

    ``U, V, A`` (M, n): the state after the last completed step ``step`` (M,); ``status``
    (:data:`RUNNING`, :data:`DONE`, :data:`STOPPED`, :data:`FAILED`) and ``failure`` (the
    Newton status of a failed step); ``iterations`` (M, 3): Newton iterations of the
    completed steps, the most in one step, those of the last step; the criterion's watch
    ``max_theta``, ``max_w`` [m or rad] and ``onset`` [s] (NaN: not yet) with the member's
    ``level`` [rad] and ``stop`` (leave once it fires); ``samples`` (M, n): ``U`` of the step
    ``sample_step`` (-1: none waiting) for the caller's monitors; ``keep`` (M, 4) and ``anchor``
    (M, n): the Newton factor kept across steps after the last completed step (the
    ``keep`` and ``anchor`` of :func:`~femmelan.integrators.newton.newton_solve`), which a run
    continued from the member takes over.
    """

    U: np.ndarray
    V: np.ndarray
    A: np.ndarray
    step: np.ndarray
    status: np.ndarray
    failure: np.ndarray
    iterations: np.ndarray
    max_theta: np.ndarray
    max_w: np.ndarray
    onset: np.ndarray
    level: np.ndarray
    stop: np.ndarray
    samples: np.ndarray
    sample_step: np.ndarray
    keep: np.ndarray
    anchor: np.ndarray

    @classmethod
    def start(cls, states, levels, stops, n_theta: int, n_w: int, n_onset: int) -> "Members":
        """Members from their initial states (objects with ``U, V, A`` and ``step``)."""
        M = len(states)
        stack = lambda name: np.ascontiguousarray(np.stack([np.asarray(getattr(s, name), float)  # noqa: E731
                                                            for s in states]))
        return cls(U=stack("U"), V=stack("V"), A=stack("A"),
                   step=np.array([s.step for s in states], dtype=np.int64), status=np.zeros(M, np.int64),
                   failure=np.zeros(M, np.int64), iterations=np.zeros((M, 3), np.int64),
                   max_theta=np.zeros((M, n_theta)), max_w=np.zeros((M, n_w)), onset=np.full((M, n_onset), np.nan),
                   level=np.asarray(levels, float).copy(), stop=np.asarray(stops, np.bool_).copy(),
                   samples=np.zeros((M, states[0].U.size)), sample_step=np.full(M, -1, np.int64),
                   keep=np.zeros((M, 4), np.int64), anchor=np.zeros((M, states[0].U.size)))

    def _tuple(self, queue):
        return (self.U, self.V, self.A, self.step, self.status, self.iterations, self.max_theta, self.max_w,
                self.onset, self.level, self.stop, self.failure, queue, self.samples, self.sample_step, self.keep,
                self.anchor)

    def watch_initial(self, P_theta, P_w, horizon: float) -> None:
        """The criterion's watch of the initial states at their time (``step · dt`` = 0), as
        a single run's first row; a member that fires there with ``stop`` set is STOPPED."""
        table = watch_table(P_theta, P_w)
        for m in range(self.status.size):
            if watch_rows(self.U[m], 0.0, *table, self.max_theta[m], self.max_w[m], self.onset[m], self.level[m],
                          horizon) and self.stop[m]:
                self.status[m] = STOPPED


def _cables_only(slots) -> bool:
    """Whether the cable slot is the only active one (what the batched assembly covers).
    A slot this function does not know counts as active."""
    names = assembly.SLOTS
    if not names or names[0] != "cables":
        return False
    inactive = {"loads": lambda data: data[4].shape[0] == 0,  # no live loads
                "free_cables": lambda data: data[1] == 0.0 and data[2] == 0.0,  # inextensible hangers
                "hangers": lambda data: data[0].k.shape[0] == 0}
    return all(name in inactive and inactive[name](data) for name, data in zip(names[1:], slots[1:]))


class Ensemble:
    """A prepared stepper (any scheme of :func:`femmelan.integrators.loop.compiled`) run on
    many members at once: :meth:`run` advances each to ``n_steps`` steps of ``dt`` [s]
    unless it stops or fails first.  ``P_theta, P_w``: the criterion's projections,
    ``horizon`` [s] its time window; ``widths``, ``min_fill``: the lanes (members in flight
    at once) and when to narrow them, see :meth:`width`.  The states of the steps that are
    multiples of ``sample_every`` or ``output_every`` (0: none) are kept for the caller's
    monitors (``Members.samples``, handed to ``on_samples``; a member's last state is in ``U``).

    Single-stage plain schemes (Newmark, generalized-α) of a model whose only nonlinear
    term is the cable slot assemble all lanes in one batched call
    (:func:`~femmelan.integrators.batched.batch_cable_terms`) if it reproduces the scalar
    assembly bit for bit on the members' initial states (:attr:`batched`); otherwise, and
    for the discrete-gradient schemes, lane by lane with the scalar kernels (:attr:`plain`
    False; measured at N = 64, dt = 5 ms, 32 stable 10-s runs, run-seconds per core-second:
    0.91x one run at a time for Newmark forced lane by lane, 0.92x for the discrete
    gradient, against 1.31x batched; studies then run one at a time, :func:`femmelan.studies.runs.run_batch`).
    """

    def __init__(self, stepper, P_theta, P_w, n_steps: int, horizon: float, widths: tuple = WIDTHS,
                 min_fill: float = MIN_FILL, sample_every: int = 0, output_every: int = 0):
        if not loop.compiled(stepper):
            raise TypeError(f"no ensemble for {type(stepper).__name__}: it has no compiled loop")
        inner = stepper.steppers[0] if hasattr(stepper, "steppers") else stepper
        model, first = inner.model, inner.newton
        if not model.constant_loads:
            raise TypeError("no ensemble for a model whose loads vary in time")
        if first._algebraic.size:
            raise TypeError("no ensemble for a model with massless DOFs (elastic hangers)")
        kind, params, workspaces, stages, stage_dt, fc = loop.chunk_data(stepper)
        st = first.settings
        self.dt, self.n_steps = float(stepper.dt), int(n_steps)
        self.widths, self.min_fill = tuple(sorted({int(w) for w in widths if w > 0}, reverse=True)), float(min_fill)
        self.P_theta, self.P_w, self.horizon = np.ascontiguousarray(P_theta), np.ascontiguousarray(P_w), float(horizon)
        rows_theta, Pt_theta, rows_w, Pt_w, acc = watch_table(self.P_theta, self.P_w)
        # the Newton systems' constant low-rank rows (damping; none: zero rows) after the cables'
        # RANK, their weights in the residual (lr_w) and the tangent (kc) per distinct stage
        rank = workspaces[0][13].shape[0]
        self._rows = np.ascontiguousarray(workspaces[0][13][assembly.RANK:])
        lr_w = np.ascontiguousarray(np.stack([ws[19] for ws in workspaces]).reshape(len(workspaces), -1))
        kc_rows = np.ascontiguousarray(np.stack([ws[14][assembly.RANK:] for ws in workspaces]))
        self._shared = (kind, params, np.stack([ws[0] for ws in workspaces]), np.stack([ws[1] for ws in workspaces]),
                        stages, stage_dt, model.mass_band, model.stiffness_band, model.external_force(0.0),
                        model.space.constrained.astype(np.int64), model.slots, float(model.force_scale),
                        float(st.tol_residual), float(st.tol_increment), int(st.max_iterations),
                        bool(first.discrete_gradient), self.dt, self.n_steps, Pt_theta, Pt_w, self.horizon, acc,
                        lr_w, int(sample_every), int(output_every), np.zeros(0, np.int64), rows_theta, rows_w,
                        self._rows, kc_rows, fc, bool(st.reuse_factor))
        # a member completes a step in two passes at the least: calls of at most twice the
        # smallest distance of two sampled steps (their gcd) keep at most one sample per member
        self._max_ticks = 2 * math.gcd(max(int(sample_every), 0), max(int(output_every), 0))
        self._n, self._kd1, self._rank = model.space.n_dofs, first.A.shape[1], rank
        self._keep_period = int(first.keep[KEEP_PERIOD])  # the factor kept across steps, as the single run's
        #: whether the lanes can assemble in one batched call (else lane by lane, which is slower
        #: than single runs: 0.91x their throughput for 32 lanes at N = 64, 0.92x for the discrete gradient)
        self.plain = stages.size == 1 and not first.discrete_gradient and _cables_only(model.slots)
        self.batched = False  # decided by the self-check on the first run's states

    def _buffers(self, L: int):
        n, kd1, rank = self._n, self._kd1, self._rank
        b = np.zeros((L, rank, n))
        b[:, assembly.RANK:] = self._rows  # constant: the lanes' assemblies write the cables' rows only
        lw = (np.full(L, -1, np.int64), np.zeros(L, np.int64), np.zeros(L, np.int64), np.zeros(L, np.int64),
              np.zeros((L, FL)), np.zeros((L, ROWS, n)), np.zeros((L, n, kd1)), b, np.zeros((L, rank)),
              np.zeros((L, 4), np.int64), np.zeros((L, n)))
        lin = LinearWorkspace(n, kd1 - 1, rank)
        bw = (np.zeros((n, L)), np.zeros((n, L)), np.zeros((n, L)), np.zeros((n, kd1, L)), np.zeros((n, rank, L)),
              np.zeros((rank, L)), np.zeros(L), np.zeros((n, kd1, L)), np.zeros((n, rank + 1, L)),
              np.zeros(L, np.bool_), np.zeros((rank, rank + 1, L)), np.zeros((rank, rank + 1)), np.zeros((rank, L)),
              np.zeros(L, np.int64), (lin.chol, lin.lu, lin.ipiv, lin.rhs_t, lin.ints, lin.chars, lin.pivot_row),
              np.zeros((n, rank + 1)), batched.cable_work(self._shared[10], L), np.zeros((n, kd1)),
              np.zeros(L, np.bool_), np.zeros(L, np.bool_), np.zeros((n, kd1, L)), np.zeros(L, np.bool_))
        return lw, bw

    def _self_check(self, members: Members) -> bool:
        """Whether the batched assembly gives the scalar one's residual, band, cable
        gradients and weights bit for bit, on the states of (up to 16) members."""
        sh = self._shared
        A, A_tan, slots, constrained = sh[2][0], sh[3][0], sh[10], sh[9]
        U = members.U[:16]
        L, n = U.shape
        rhs = np.ascontiguousarray(np.roll(U, 1, axis=0) * 1e3 + members.V[:16])  # any right-hand side
        rank, lr_w, kc_rows = self._rank, sh[22][0], sh[29][0]
        want = [np.zeros((L, n)), np.zeros((L, n, self._kd1)), np.zeros((L, rank, n)), np.zeros((L, rank)),
                np.zeros(L)]
        want[2][:, assembly.RANK:] = self._rows  # as the Newton system holds them (see _buffers)
        want[3][:, assembly.RANK:] = kc_rows
        for m in range(L):
            want[4][m] = _assemble(U[m], U[m], A, A_tan, rhs[m], slots, constrained, want[0][m], want[1][m],
                                   want[2][m], want[3][m], False, np.zeros(n), np.zeros(n), True, lr_w,
                                   np.zeros(0, np.int64), np.zeros((0, 0)))
        got = [np.zeros((n, L)), np.zeros((n, self._kd1, L)), np.zeros((n, rank, L)), np.zeros((rank, L)),
               np.zeros(L)]
        batched.batch_cable_terms(np.ascontiguousarray(U.T), A, A_tan, np.ascontiguousarray(rhs.T), slots,
                                  constrained, *got, batched.cable_work(slots, L), self._rows, lr_w, kc_rows, True)
        same = (np.array_equal(got[0].T, want[0]) and np.array_equal(np.transpose(got[1], (2, 0, 1)), want[1])
                and np.array_equal(np.transpose(got[2], (2, 1, 0)), want[2]) and np.array_equal(got[3].T, want[3])
                and np.array_equal(got[4], want[4]))
        if not same:
            logger.warning("the batched cable assembly differs from the scalar kernels: the ensemble assembles "
                           "lane by lane (slower, same results)")
        return bool(same)

    def width(self, running: int) -> int:
        """The lanes for ``running`` members: the widest of :attr:`widths` that they fill to
        at least :attr:`min_fill` (0: too few, the caller runs them one by one)."""
        return next((w for w in self.widths if running >= self.min_fill * w), 0)

    def run(self, members: Members, ticks: int | None = None, on_samples=None) -> Members:
        """Advance the RUNNING members (in place) until each is DONE, STOPPED or FAILED, or
        until too few are left RUNNING to fill the lanes (:meth:`width`; they stay at their
        last completed step, for the caller to finish).  ``ticks``: passes per compiled call;
        ``on_samples(members)`` after each call when a sampled state is waiting
        (``sample_step >= 0``; the callee resets it to -1)."""
        members.keep[:, KEEP_PERIOD] = self._keep_period
        if self.plain and not self.batched and members.status.size:
            self.batched = self._self_check(members)
        ticks = ticks or max(16, 400_000 // self._n)
        if self._max_ticks:
            ticks = min(ticks, self._max_ticks)
        while True:
            L = self.width(int(np.count_nonzero(members.status == RUNNING)))
            if L == 0:
                return members
            lw, bw = self._buffers(L)
            mb = members._tuple(np.zeros(1, np.int64))
            shrink = math.ceil(self.min_fill * L)
            while True:
                busy = run_lanes(ticks, mb, self._shared, lw, bw, self.batched, shrink)
                if on_samples is not None and (members.sample_step >= 0).any():
                    on_samples(members)
                if busy == 0 or (mb[12][0] >= members.status.size and busy < shrink):
                    break  # done, or fewer lanes from here on (the lanes' unfinished steps are redone)
