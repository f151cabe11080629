"""Many runs of cases on an executor, through the run cache: :func:`run_many`, and the
small summary of one run that threshold searches and sweeps keep (:func:`run_summary`).

**Batches** (:func:`run_batch`, ``[run_summary(c) for c in cases]`` with the same
verdicts bit for bit): cases that differ only in their ``[initial]`` section
(:func:`batch_key`: the amplitudes and modes of a threshold scan or a stability map) run
as one :class:`~femmelan.integrators.ensemble.Ensemble` (the FE solver, a scheme with a
compiled loop, constant loads, no damping).  Each member's states, Newton iterations and
criterion watch are those of its single run, bit for bit; a member whose Newton fails,
and the members left when too few remain to fill the lanes, are finished by the single
run's path (:class:`~femmelan.runners.fe.FERun` continued from the member's last
completed step, with its failure recovery).  Cases the ensemble cannot run go through
:func:`run_summary` one by one.  :func:`plan_batches` deals a round's cases into one
batch per worker; :func:`run_many` does so for :func:`run_summary`.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import logging
import math
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from ..case import Case
from ..criterion import watched_modes
from ..integrators import loop
from ..integrators.ensemble import DONE, MIN_FILL, RUNNING, STOPPED, WIDTHS, Ensemble, Members
from .cache import RunCache, case_key
from .executors import SerialExecutor, executor_workers

logger = logging.getLogger(__name__)

__all__ = ["run_summary", "run_many", "threshold_case", "summarize", "VALIDITY_KEYS", "batch_key", "plan_batches",
           "run_batch", "MIN_BATCH"]


def threshold_case(case: Case) -> Case:
    """The case as a threshold run makes it: stop as soon as the criterion fires."""
    if case.stability.stop_when_unstable:
        return case
    return case.with_values(stability={"stop_when_unstable": True})


def run_summary(case: Case) -> dict[str, Any]:
    """Run ``case`` (no output file, stopping once the criterion fires) and return a small
    JSON-able summary: ``mode``, ``amplitude`` [m], ``solver``, ``unstable``, ``failed``,
    ``status``, ``growth`` (max |θ̄_k| / θ̄₀ per watched mode), ``max_growth``, ``onset`` [s]
    (None if never), ``max_abs_theta`` [rad] (watched modes), ``t_final`` [s], ``steps``,
    ``wall_time`` [s], ``error`` (None or the failure's message), and the run's validity
    (:data:`VALIDITY_KEYS`: ``hangers_slack``, ``first_slack_time`` [s], ``first_slack_x``
    [m], ``min_hanger_ratio``, ``cables_slack``, ``first_cable_slack_time`` [s],
    ``overturned``, ``first_overturn_time`` [s]; None when the run reported none).

    A failed run (:class:`~femmelan.simulation.SimulationError`, e.g. Newton did not
    converge) does not raise: it is returned with ``failed = True`` and counted as
    **unstable** (a run that did not reach the end of the horizon cannot show stability).
    """
    from ..simulation import SimulationError, simulate

    run_case = threshold_case(case)
    error = None
    try:
        result = simulate(run_case)
    except SimulationError as err:
        result, error = err.result, str(err)
        logger.warning("run mode %d, a = %g m failed: %s", case.initial.mode, case.initial.amplitude, err)
    return summarize(case, result, error)


#: the cache's name of :func:`run_summary`: the name it had when first released (moving the
#: function between modules keeps the runs cached), "+validity" since its summaries carry
#: :data:`VALIDITY_KEYS` (the earlier ones lack them: a slack search cannot use them)
run_summary.cache_tag = "femmelan.analysis.threshold.run_summary+validity"
#: the run's validity summary (MODEL.md §7) copied into a run summary
VALIDITY_KEYS = ("hangers_slack", "first_slack_time", "first_slack_x", "min_hanger_ratio", "cables_slack",
                 "first_cable_slack_time", "overturned", "first_overturn_time")


def summarize(case: Case, result, error: str | None = None) -> dict[str, Any]:
    """The summary dict of :func:`run_summary` from a :class:`~femmelan.simulation.Result`."""
    stab = result.stability
    n = watched_modes(case)
    growth = [float(g) for g in (stab.get("growth") or [])][:n]
    return {
        "mode": case.initial.mode, "amplitude": case.initial.amplitude, "solver": case.solver.kind,
        "unstable": bool(stab.get("unstable")) or error is not None, "failed": error is not None,
        "status": result.status, "growth": growth, "max_growth": max(growth) if growth else None,
        "onset": list(stab.get("onset") or [])[:n],
        "max_abs_theta": [float(v) for v in (stab.get("max_abs_theta_modal") or [])][:n],
        "t_final": float(result.t_final), "steps": int(result.steps), "wall_time": float(result.wall_time),
        "error": error, **{key: (getattr(result, "validity", None) or {}).get(key) for key in VALIDITY_KEYS},
    }


def _run_tag(run: Callable) -> str:
    """What the cache calls a run function: its ``cache_tag`` attribute, else its qualified name."""
    tag = getattr(run, "cache_tag", None)
    if tag is not None:
        return str(tag)
    return f"{getattr(run, '__module__', '?')}.{getattr(run, '__qualname__', repr(run))}"


def run_many(cases: Sequence[Case], run: Callable[[Case], dict] = run_summary, executor: cf.Executor | None = None,
             cache: RunCache | None = None, batch: bool = True) -> list[dict]:
    """``[run(c) for c in cases]`` on ``executor`` (inline if None), through ``cache``.

    Cached cases are not run; identical cases in one call run once; each finished run is
    stored as soon as it completes (in this process), so an interruption loses only the
    runs in flight.  The summaries come back in the order of ``cases``, each with
    ``cached`` (bool) added.  An exception of ``run`` cancels what has not started and is
    re-raised after the finished runs are stored.  With ``batch`` and ``run`` =
    :func:`run_summary`, the runs of one mesh and step size go to the workers as one
    batch each (:func:`run_batch`: ensembles, the same summaries;
    an interruption then loses the batches in flight).
    """
    tag = _run_tag(run)
    keys = [cache.key(c, tag) if cache is not None else case_key(c, tag) for c in cases]
    out: list[dict | None] = [None] * len(cases)
    todo: dict[str, list[int]] = {}
    for i, (c, key) in enumerate(zip(cases, keys)):
        hit = cache.get(c, tag) if cache is not None else None
        if hit is not None:
            out[i] = {**hit, "cached": True}
        else:
            todo.setdefault(key, []).append(i)
    if todo:
        logger.info("%d runs to do, %d from the cache", len(todo), len(cases) - sum(map(len, todo.values())))

    def store(key: str, summary: dict) -> None:
        first = todo[key][0]
        if cache is not None:
            cache.put(cases[first], summary, tag)
        for i in todo[key]:
            out[i] = {**summary, "cached": False}

    if batch and run is run_summary:  # jobs of several runs each, one summary per run
        keys = list(todo)
        jobs = [[keys[i] for i in b] for b in plan_batches([cases[todo[k][0]] for k in keys],
                                                             executor_workers(executor))]
        call, arg = run_batch, lambda ks: [cases[todo[k][0]] for k in ks]
    else:
        jobs = [[k] for k in todo]
        call, arg = run, lambda ks: cases[todo[ks[0]][0]]

    def done(ks: list[str], result) -> None:
        for k, summary in zip(ks, result if call is not run else [result]):
            store(k, summary)

    if executor is None or isinstance(executor, SerialExecutor):  # inline: store each job as it ends
        for ks in jobs:
            done(ks, call(arg(ks)))
    else:
        futures = {executor.submit(call, arg(ks)): i for i, ks in enumerate(jobs)}
        try:
            for fut in cf.as_completed(futures):
                done(jobs[futures[fut]], fut.result())
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return out  # type: ignore[return-value]


# ------------------------------------------------------------------ batches

#: a smaller batch runs one case at a time (an ensemble that does not fill its lanes is slower)
MIN_BATCH = math.ceil(MIN_FILL * min(WIDTHS))


def batch_key(case: Case) -> str | None:
    """What the cases of one ensemble share: every key but ``[initial]`` and the name
    (None for a case of the modal solver, which has no ensemble)."""
    if case.solver.kind != "fe":
        return None
    raw = case.as_dict()
    raw.pop("initial")
    return json.dumps(raw, sort_keys=True)


def plan_batches(cases: Sequence[Case], workers: int) -> list[list[int]]:
    """Indices of ``cases`` in batches: per :func:`batch_key`, ``workers`` batches dealt in
    order of amplitude (round robin, so that each worker gets small and large amplitudes
    alike), each ordered by amplitude (the long stable runs of small amplitudes first);
    cases without a key, and groups of fewer than :data:`MIN_BATCH` per worker, as batches of one."""
    groups: dict[str, list[int]] = {}
    out: list[list[int]] = []
    for i, c in enumerate(cases):
        key = batch_key(c)
        if key is None:
            out.append([i])
        else:
            groups.setdefault(key, []).append(i)
    for idx in groups.values():
        idx = sorted(idx, key=lambda i: (cases[i].initial.amplitude, cases[i].initial.mode))
        n = max(1, int(workers))
        if len(idx) < n * MIN_BATCH:  # too few to fill the lanes of every worker: one by one
            out.extend([i] for i in idx)
        else:
            out.extend(idx[k::n] for k in range(n))
    return out


def _ensemble_ready(run, stepper) -> bool:
    """Whether the ensemble runs this model and scheme exactly as the single run does."""
    massless = getattr(run.model, "massless_dofs", None)
    return loop.compiled(stepper) and run.model.constant_loads and (massless is None or np.size(massless) == 0)


def run_batch(cases: Sequence[Case], widths: tuple = WIDTHS, min_fill: float = MIN_FILL) -> list[dict[str, Any]]:
    """:func:`run_summary` of each case (all of one :func:`batch_key`), the runs advanced
    together; ``wall_time`` is the batch's time shared out in proportion to the steps of
    each run (plus its own recovery, if it had one).  Cases whose lanes would assemble one
    by one (:attr:`~femmelan.integrators.ensemble.Ensemble.plain` False: the discrete
    gradient, compositions, loads beside the cables) run one at a time, which is faster."""
    from ..runners import FERun
    from ..runners.base import _criterion, checked, validated_initial_state

    if len(cases) < min_fill * min(widths) or len({batch_key(c) for c in cases}) != 1 or batch_key(cases[0]) is None:
        return [run_summary(c) for c in cases]
    t0 = _time.perf_counter()
    runs = [threshold_case(c) for c in cases]
    head = FERun(runs[0])
    stepper = head._stepper(0)
    if not _ensemble_ready(head, stepper):
        return [run_summary(c) for c in cases]
    monitor = head.monitor
    monitor.start(head.info)
    criteria = [_criterion(c) for c in runs]
    states = [checked(validated_initial_state, c, head.model) for c in runs]
    members = Members.start(states, [k.level for k in criteria], [c.stability.stop_when_unstable for c in runs],
                            monitor.max_theta.size, monitor.max_w.size, monitor.onset.size)
    members.watch_initial(monitor.P_theta, monitor.P_w, head.criterion.horizon)
    if head.n_steps == 0:
        members.status[members.status == RUNNING] = DONE
    validity = _Validity(head, members)
    ensemble = Ensemble(stepper, monitor.P_theta, monitor.P_w, head.n_steps, head.criterion.horizon, widths, min_fill,
                        validity.sample_every, head.every)
    if not ensemble.plain:  # lanes assembled one by one lose to single runs (Ensemble's docstring)
        return [run_summary(c) for c in cases]
    ensemble.run(members, on_samples=validity.on_samples)
    wall = _time.perf_counter() - t0
    total = max(int(members.step.sum()), 1)
    single = np.isin(members.status, (DONE, STOPPED), invert=True)
    logger.info("batch of %d runs: %d steps in %.2f s (%s assembly), %d to finish one by one", len(cases), total, wall,
                "batched" if ensemble.batched else "lane-by-lane", int(np.count_nonzero(single)))
    out = []
    for m, (case, run) in enumerate(zip(cases, runs)):
        share = wall * members.step[m] / total
        if single[m]:  # failed, or left over when the lanes emptied
            out.append(_finish_single(case, run, members, m, share, validity.monitors[m]))
        else:
            validity.final(members, m)
            out.append(_member_summary(case, run, head, members, m, share, criteria[m], validity.monitors[m]))
    return out


class _Validity:
    """Each member's :class:`~femmelan.monitors.validity.ValidityMonitor`, handed the states
    its single run hands it: the initial one, every ``sample_every``-th step, the output
    rows and the last state (the runner's steps and rows, :meth:`FERun.items
    <femmelan.runners.fe.FERun.items>`)."""

    _ROW = object()  # a row: the monitor only asks whether there is one

    def __init__(self, head, members: Members):
        from ..monitors.validity import ValidityMonitor

        self.monitors = []
        for _ in range(members.status.size):
            self.monitors.append(ValidityMonitor())
            self.monitors[-1].start(head.info)
        every = self.monitors[0].step_interval if self.monitors else 0
        self.sample_every = every if 0 < every < head.every else 0
        self.rows, self.dt, self.n_steps = head.every, head.dt, head.n_steps
        self.last = np.full(members.status.size, -1)
        for m in range(members.status.size):
            self._check(m, 0, members.U[m], True)

    def _check(self, m: int, step: int, U: np.ndarray, row: bool) -> None:
        state = _Sample(step, step * self.dt, U)
        self.monitors[m].update(state, self._ROW if row else None)
        self.last[m] = step

    def on_samples(self, members: Members) -> None:
        for m in np.flatnonzero(members.sample_step >= 0):
            step = int(members.sample_step[m])
            self._check(m, step, members.samples[m], step % self.rows == 0 or step == self.n_steps)
            members.sample_step[m] = -1

    def final(self, members: Members, m: int) -> None:
        """The member's last state (a row: it stopped or ended there), unless just checked."""
        if self.last[m] != members.step[m]:
            self._check(m, int(members.step[m]), members.U[m], True)


@dataclass(frozen=True)
class _Sample:
    step: int
    t: float
    U: np.ndarray


def _member_summary(case: Case, run_case: Case, head, members: Members, m: int, wall: float, criterion,
                    validity) -> dict:
    """The summary of member ``m`` from the ensemble's record."""
    from ..monitors import StabilityMonitor
    from ..runners import Result

    monitor = StabilityMonitor(criterion, run_case.stability.stop_when_unstable)
    monitor.max_theta, monitor.max_w, monitor.onset = members.max_theta[m], members.max_w[m], members.onset[m]
    step = int(members.step[m])
    monitor.t_last = step * head.dt
    status = "stopped: unstable" if members.status[m] == STOPPED else "completed"
    result = Result(status=status, t_final=step * head.dt, steps=step,
                    newton_iterations=int(members.iterations[m, 0]),
                    max_newton_iterations=int(members.iterations[m, 1]), wall_time=wall,
                    stability=monitor.summary(), energy={}, validity=validity.summary())
    return summarize(case, result)


def _finish_single(case: Case, run_case: Case, members: Members, m: int, wall: float, validity) -> dict:
    """Member ``m`` (failed, or left over) finished by :class:`~femmelan.runners.fe.FERun` of
    its case continued from its last completed step (the checkpoint a restart would read),
    so that a failed step is redone with the failure recovery, exactly as in its single run."""
    from ..io.reader import Checkpoint
    from ..monitors import EnergyMonitor
    from ..runners import FERun, SimulationError

    step = int(members.step[m])
    run = FERun(run_case)
    run.kept_factor = (members.keep[m].copy(), members.anchor[m].copy())
    values = {"max_abs_theta_modal": members.max_theta[m].copy(), "max_abs_w_modal": members.max_w[m].copy(),
              "onset": members.onset[m].copy(), "newton": members.iterations[m, :2].copy(),
              "energy": np.full(3, math.nan), **validity.checkpoint()}
    checkpoint = Checkpoint(path=Path("<ensemble>"), row=0, step=step, t=step * run.dt, U=members.U[m].copy(),
                            V=members.V[m].copy(), A=members.A[m].copy(), values=values, rejections=[],
                            case_json=run_case.to_json(), solver="fe", status="running", summary={}, n_rows=0)
    energy = EnergyMonitor()
    error = None
    why = "left over when the lanes emptied" if members.status[m] == RUNNING else \
        f"Newton failed in the ensemble at step {step + 1}"
    logger.info("mode %d, a = %g m: %s, finished by the single run's path", case.initial.mode, case.initial.amplitude,
                why)
    try:
        result = run.execute([energy], energy, checkpoint)
    except SimulationError as err:
        result, error = err.result, str(err)
        logger.warning("run mode %d, a = %g m failed: %s", case.initial.mode, case.initial.amplitude, err)
    result.wall_time += wall
    return summarize(case, result, error)
