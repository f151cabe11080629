"""Batched ensembles (femmelan.integrators.ensemble): each member is its single run, bit for bit.

The truths: the scalar kernels and the single run's compiled loop (themselves tested
against finite differences, dense solves and the Python steps of every scheme), and the
Python steps of the schemes for the split of the compiled stage into predict/correct.
"""

import dataclasses
import logging

import numpy as np
import pytest

from conftest import random_state
from femmelan.case import load_case
from femmelan.integrators import batched, lanes, loop
from femmelan.integrators.ensemble import DONE, FAILED, RUNNING, STOPPED, Ensemble, Members
from femmelan.integrators.newton import KEEP_ANCHORED, KEEP_PERIOD, _assemble
from femmelan.integrators.watch import watch_rows, watch_table
from femmelan.linalg import LinearWorkspace, factor_solve_lowrank
from femmelan.monitors import Observer
from femmelan.runners import FERun
from femmelan.runners.base import _criterion, validated_initial_state
from femmelan.simulation import SimulationError, simulate
from femmelan.studies.runs import plan_batches, run_batch, run_many, run_summary


def small_case(*extra, elements=8, dt=0.01, t_end=3.0):
    return load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}",
                            "output.modes_w=6", "output.modes_theta=6", *extra])


class Last(Observer):
    every_step = False

    def update(self, state, row):
        self.state = state


def single(case):
    """The single run of ``case``: its Result and last state."""
    last = Last()
    try:
        result = simulate(case, observers=[last])
    except SimulationError as err:
        result = err.result
    return result, getattr(last, "state", None)


def ensemble_of(cases, widths=(4,), min_fill=0.25):
    """Members and the ensemble of ``cases`` (one mesh and step size), run."""
    runs = list(cases)
    head = FERun(runs[0])
    head.monitor.start(head.info)
    m = head.monitor
    states = [validated_initial_state(c, head.model) for c in runs]
    members = Members.start(states, [_criterion(c).level for c in runs],
                            [c.stability.stop_when_unstable for c in runs], m.max_theta.size, m.max_w.size,
                            m.onset.size)
    members.watch_initial(m.P_theta, m.P_w, head.criterion.horizon)
    ens = Ensemble(head._stepper(0), m.P_theta, m.P_w, head.n_steps, head.criterion.horizon, widths, min_fill)
    ens.run(members, ticks=7)  # a few passes per call: the lanes' state survives the calls
    return members, ens, head


#: Rayleigh damping: two more constant low-rank rows in every Newton system (rank 4)
DAMPED = ("damping.alpha=0.02", "damping.beta=0.002")


@pytest.mark.parametrize("damped", [False, True], ids=["undamped", "damped"])
def test_batched_kernels_equal_the_scalar_ones(damped):
    """Assembly, solve and watch over 5 lanes (large random states, one lane's band
    indefinite: the LU path) reproduce the scalar kernels bit for bit, with the damping's
    constant low-rank rows (rank 4) too."""
    run = FERun(small_case(*(DAMPED if damped else ())))
    stepper = run._stepper(0)
    ws = stepper.newton.workspace
    A, A_tan, slots, cons = (ws[i] for i in range(4))
    rank, rows, lr_w, kc_rows = ws[13].shape[0], ws[13][2:], ws[19], ws[14][2:]
    assert rank == (4 if damped else 2) and lr_w.size == rank - 2 and (not damped or np.abs(rows).max() > 0)
    rng = np.random.default_rng(3)
    n, kd1, L = run.space.n_dofs, A.shape[1], 5
    U = np.stack([random_state(run.space, rng) for _ in range(L)])
    rhs = rng.standard_normal((L, n)) * 1e6
    want = [np.zeros((L, n)), np.zeros((L, n, kd1)), np.zeros((L, rank, n)), np.zeros((L, rank)), np.zeros(L)]
    want[2][:, 2:], want[3][:, 2:] = rows, kc_rows  # the Newton system's constant rows
    for m in range(L):
        want[4][m] = _assemble(U[m], U[m], A, A_tan, rhs[m], slots, cons, want[0][m], want[1][m], want[2][m],
                               want[3][m], False, np.zeros(n), np.zeros(n), True, lr_w,
                               np.zeros(0, np.int64), run.model.mass_band)
    got = [np.zeros((n, L)), np.zeros((n, kd1, L)), np.zeros((n, rank, L)), np.zeros((rank, L)), np.zeros(L)]
    batched.batch_cable_terms(np.ascontiguousarray(U.T), A, A_tan, np.ascontiguousarray(rhs.T), slots, cons, *got,
                              batched.cable_work(slots, L), rows, lr_w, kc_rows, True)
    assert np.array_equal(got[0].T, want[0]) and np.array_equal(np.moveaxis(got[1], 2, 0), want[1])
    assert np.array_equal(np.transpose(got[2], (2, 1, 0)), want[2]) and np.array_equal(got[3].T, want[3])
    assert np.array_equal(got[4], want[4])

    want[1][2][:, -1] *= -1.0  # lane 2: an indefinite band (Cholesky fails, LU solves)
    ens = Ensemble(stepper, run.projector.P_theta, run.projector.P_w, 10, 10.0)
    lw, bw = ens._buffers(L)
    bw[2][:], bw[3][:], bw[4][:], bw[5][:] = want[0].T, np.moveaxis(want[1], 0, 2), np.transpose(want[2], (2, 1, 0)), \
        want[3].T
    need = np.ones(L, np.bool_)
    lanes._solve(need, bw)
    R, z = bw[8], bw[12]
    assert not bw[9][2] and bw[9][[0, 1, 3, 4]].all()  # the Cholesky flags
    for m in range(L):
        x = np.zeros(n)
        factor_solve_lowrank(want[1][m], want[3][m], want[2][m], want[0][m], x,
                             *LinearWorkspace(n, kd1 - 1, rank).as_tuple())
        mine = R[:, 0, m].copy()
        for r in range(rank):
            mine -= z[r, m] * R[:, r + 1, m]
        assert np.array_equal(mine, x), m


def test_watch_is_the_plain_sum_over_every_dof():
    """The compiled watch (nonzero columns only, modes side by side) gives, on large random
    states, the sums Σⱼ P[k, j] U[j] over every DOF in increasing j bit for bit (here in
    Python floats), their running maxima and the onsets of |θ̄_k| ≥ level within the horizon."""
    run = FERun(small_case())
    P_theta, P_w = run.projector.P_theta, run.projector.P_w
    table = watch_table(P_theta, P_w)
    n = run.space.n_dofs
    assert table[0].size < n and table[2].size < n  # the other field's columns are left out
    rng = np.random.default_rng(5)

    def plain(P, U):
        sums = []
        for k in range(P.shape[0]):
            acc = 0.0
            for j in range(U.size):
                acc += float(P[k, j]) * float(U[j])
            sums.append(abs(acc))
        return np.array(sums)

    for level, t in ((1e-9, 0.5), (1e9, 0.5), (1e-9, 2.0)):  # all fire; none fire; after the horizon (1 s)
        max_theta, max_w, onset = np.zeros(P_theta.shape[0]), np.zeros(P_w.shape[0]), np.full(4, np.nan)
        want_theta, want_w = np.zeros_like(max_theta), np.zeros_like(max_w)
        for _ in range(3):
            U = random_state(run.space, rng)
            fired = watch_rows(U, t, *table, max_theta, max_w, onset, level, 1.0)
            want_theta, want_w = np.maximum(want_theta, plain(P_theta, U)), np.maximum(want_w, plain(P_w, U))
            assert np.array_equal(max_theta, want_theta) and np.array_equal(max_w, want_w)
            expect = t if (t <= 1.0 and level < 1.0) else np.nan
            assert np.array_equal(onset, np.full(4, expect), equal_nan=True) and fired == (expect == expect)


#: damping and a moving, eccentric, pulsating load: every forcing part of the compiled stage
FORCED = ("damping.alpha=0.02", "damping.beta=0.002", "load.0.p=2e4", "load.0.e=3.0", "load.0.x0=0.0",
          "load.0.x1=200.0", "load.0.speed=40.0", "load.0.frequency=0.3", "load.1.p=5e3", "load.1.shape='mode'",
          "load.1.mode=3", "load.1.frequency=0.2")


@pytest.mark.parametrize("forced", [False, True], ids=["free", "damped-loaded"])
@pytest.mark.parametrize("scheme", ["newmark", "generalized-alpha", "discrete-gradient", "triple-jump"])
def test_compiled_loop_is_the_python_step(scheme, forced):
    """loop.advance (loads at the stage's time, predict, damping, Newton, correct, the energy
    flow) over 30 steps gives 30 of the scheme's Python steps bit for bit, D and W included."""
    case = small_case(f"time.scheme=\"{scheme}\"", "initial.amplitude=4.0", *(FORCED if forced else ()))
    run = FERun(case)
    stepper = run._stepper(0)
    state = run.initial
    U, V, A = (np.array(x) for x in (state.U, state.V, state.A))
    run.monitor.start(run.info)
    m = run.monitor
    out = np.zeros(5, np.int64)
    data = loop.chunk_data(stepper)
    loop.advance(30, 0, run.dt, U, V, A, *data, run.model.mass_band, run.model.stiffness_band,
                 run.space.constrained.astype(np.int64), m.table, m.max_theta, m.max_w, m.onset, 1e9, 10.0,
                 False, np.zeros((8, run.space.n_dofs)), out, loop.NO_SAMPLING)
    D, W = data[5][11][:2]
    for _ in range(30):  # on the grid t = step · dt, as the runner's states (the loads see t)
        state = dataclasses.replace(stepper.step(state), t=(state.step + 1) * run.dt)
    assert out[0] == 30 and np.array_equal(U, state.U) and np.array_equal(V, state.V) and np.array_equal(A, state.A)
    assert (D, W) == (state.dissipated, state.work)
    assert (D > 0 and W != 0) if forced else (D == W == 0)


@pytest.mark.parametrize("damped", [False, True], ids=["undamped", "damped"])
@pytest.mark.parametrize("scheme", ["newmark", "generalized-alpha", "triple-jump"])
def test_members_are_their_single_runs(scheme, damped):
    """Verdict, max |θ̄_k|, |w̄_k|, onset, steps, Newton iterations and the last state of
    every member equal its single run's, bit for bit; members that fire stop there (stop
    on) or run on (stop off) while the others continue.  Damped: the triple jump's
    sub-steps (one negative) weigh the damping's rows each with its own c_v."""
    base = small_case(f"time.scheme=\"{scheme}\"", "stability.factor=3", *(DAMPED if damped else ()), t_end=6.0)
    amplitudes = (0.5, 1.5, 4.0, 8.0, 10.0, 3.0)
    cases = [base.with_values(initial={"amplitude": a}, stability={"stop_when_unstable": k % 2 == 0})
             for k, a in enumerate(amplitudes)]
    members, ens, head = ensemble_of(cases)
    assert ens.batched == (scheme != "triple-jump")  # lanes one by one for a composition
    assert (head.model.damping_operator is not None) == damped
    assert set(members.status) <= {DONE, STOPPED} and STOPPED in members.status and DONE in members.status
    # the factor kept across steps (a row's period: 10 steps) is the plain schemes' (their chord steps mirrored)
    assert (members.keep[:, KEEP_PERIOD] == 10).all() and (members.keep[:, KEEP_ANCHORED] == 1).any() == (
        scheme != "triple-jump")
    for k, case in enumerate(cases):
        result, state = single(case)
        stab = result.stability
        assert members.step[k] == result.steps == state.step
        assert (members.status[k] == STOPPED) == (result.status == "stopped: unstable")
        if members.status[k] == STOPPED:
            assert members.step[k] < head.n_steps
        assert list(members.max_theta[k]) == stab["max_abs_theta_modal"]
        assert list(members.max_w[k]) == stab["max_abs_w_modal"]
        assert [None if np.isnan(t) else t for t in members.onset[k]] == stab["onset"]
        assert members.iterations[k, 0] == result.newton_iterations
        assert members.iterations[k, 1] == result.max_newton_iterations
        for got, want in ((members.U[k], state.U), (members.V[k], state.V), (members.A[k], state.A)):
            assert np.array_equal(got, want)


def test_batched_assembly_passes_its_self_check():
    cases = [small_case("time.scheme=\"newmark\"", "stability.factor=3", t_end=6.0)
             .with_values(initial={"amplitude": a}) for a in (0.5, 1.5, 4.0)]
    assert ensemble_of(cases)[1].batched


def failing_cases():
    """a = 10 m: one rejected step, recovered by halving; a = 20 m: Newton fails for good."""
    base = small_case("time.max_iterations=4", "time.min_dt=0.025", "stability.factor=1e9", dt=0.05, t_end=5.0)
    return [base.with_values(initial={"amplitude": a}) for a in (1.0, 2.0, 10.0, 20.0, 5.0)]


def test_a_member_whose_newton_fails_drops_out_and_is_finished_by_the_single_path():
    cases = failing_cases()
    members, _, _ = ensemble_of(cases)
    assert list(members.status) == [DONE, DONE, FAILED, FAILED, DONE]
    for k in (2, 3):  # the dropped member holds the single run's state of its last completed step
        step = int(members.step[k])
        state = single(cases[k].with_values(time={"t_end": step * 0.05}))[1] if step else FERun(cases[k]).initial
        assert members.step[k] < 100 and np.array_equal(members.U[k], state.U)
        assert np.array_equal(members.A[k], state.A)
    got = run_batch(cases, widths=(4,), min_fill=0.25)
    want = [run_summary(c) for c in cases]
    for g, w in zip(got, want):
        assert {**g, "wall_time": 0} == {**w, "wall_time": 0}
    assert [g["failed"] for g in got] == [False, False, False, True, False] and got[2]["steps"] == 100


@pytest.mark.parametrize("damped", [False, True], ids=["undamped", "damped"])
def test_members_left_when_the_lanes_empty_are_finished_by_the_single_path(caplog, damped):
    cases = [small_case(*(DAMPED if damped else ())).with_values(initial={"amplitude": a})
             for a in (0.5, 1.0, 6.0, 8.0, 9.0)]
    with caplog.at_level(logging.INFO, logger="femmelan.studies.runs"):
        got = run_batch(cases, widths=(4,), min_fill=1.0)
    assert "left over when the lanes emptied" in caplog.text
    for g, c in zip(got, cases):
        assert {**g, "wall_time": 0} == {**run_summary(c), "wall_time": 0}


def test_run_many_batches_a_round_and_gives_the_same_summaries(caplog):
    """14 amplitudes, one worker: one batch (16 lanes), the summaries of the single runs."""
    base = small_case("stability.factor=3", t_end=4.0)
    cases = [base.with_values(initial={"amplitude": float(a)}) for a in np.linspace(0.5, 10.0, 14)]
    assert plan_batches(cases, 1) == [list(np.argsort([c.initial.amplitude for c in cases]))]
    assert plan_batches(cases, 2) == [[i] for i in range(14)]  # 7 per worker cannot fill 16 lanes
    with caplog.at_level(logging.INFO, logger="femmelan.studies.runs"):
        got = run_many(cases)
    assert "batch of 14 runs" in caplog.text
    want = run_many(cases, batch=False)
    assert [{**g, "wall_time": 0} for g in got] == [{**w, "wall_time": 0} for w in want]
    assert {g["unstable"] for g in got} == {True, False}
    # the validity monitor's record (sampled steps, rows, last state) is the single run's too
    assert all(g["min_hanger_ratio"] is not None for g in got) and {g["hangers_slack"] for g in got} == {True, False}


def test_members_start_as_the_first_row_sees_them():
    """A member whose initial state already fires the criterion stops at step 0."""
    case = small_case("stability.factor=1e-6", "stability.stop_when_unstable=true")
    members, _, _ = ensemble_of([case, case.with_values(initial={"amplitude": 2.0})])
    result, _ = single(case)
    assert list(members.status) == [STOPPED, STOPPED] and members.step[0] == result.steps == 0
    assert RUNNING not in members.status


@pytest.mark.parametrize("scheme", ["newmark", "discrete-gradient", "triple-jump"])
def test_run_batch_uses_lanes_only_where_they_assemble_batched(scheme, monkeypatch):
    """``run_batch`` advances an ensemble only where its lanes assemble in one batched call
    (``Ensemble.plain``: Newmark here); the discrete gradient and the triple jump, whose
    lanes would assemble one by one (slower than single runs, measured in the Ensemble's
    docstring), run one at a time, with the single runs' summaries."""
    calls = []
    original = Ensemble.run
    monkeypatch.setattr(Ensemble, "run", lambda self, *a, **k: calls.append(self.plain) or original(self, *a, **k))
    cases = [small_case(f"time.scheme=\"{scheme}\"", "stability.factor=3", t_end=1.0)
             .with_values(initial={"amplitude": a}) for a in (0.5, 1.0, 1.5, 2.0)]
    got = run_batch(cases, widths=(4,), min_fill=0.25)
    assert calls == ([True] if scheme == "newmark" else [])
    for g, w in zip(got, [run_summary(c) for c in cases]):
        assert {**g, "wall_time": 0} == {**w, "wall_time": 0}
