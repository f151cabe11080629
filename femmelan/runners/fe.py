"""The finite-element runner: a scheme of :mod:`femmelan.integrators` on the Hermite space.

- *failure recovery*: a step that Newton cannot complete (iteration limit, non-finite
  residual or state, singular tangent) is rejected and retried as two steps of half the
  size, recursively down to ``case.time.min_step``; the run then goes on at the requested
  ``dt``, so the states handed out stay on the grid ``step · dt``.  Every rejection is a
  :class:`~femmelan.runners.base.Rejection` (in the summary, and for observers through
  ``rejected``).  A step that fails at the smallest size ends the run.
- *restart*: :meth:`FERun.checkpoint` is the running state stored with every output row,
  :meth:`FERun.resume` continues from it bit for bit (``t = step · dt``, steppers
  prepared afresh per step size, which ``prepare`` does deterministically).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from ..case import Case
from ..integrators import NewtonError, State, forcing, loop, scheme_from_settings
from ..modal.projection import SineProjector
from ..model import Model
from ..monitors import Row, StabilityMonitor
from .base import Rejection, RestartError, Run, checked, validated_initial_state

logger = logging.getLogger(__name__)

__all__ = ["FERun", "build_scheme", "MAX_LISTED_REJECTIONS"]


def build_scheme(case: Case):
    """The time scheme of a case, configured by its [time] keys."""
    return scheme_from_settings(dataclasses.asdict(case.time))


def _row(model: Model, projector: SineProjector, state) -> Row:
    energy = model.energy_terms(state.U, state.V)
    energy["total"] = float(sum(energy.values()))
    energy["dissipated"], energy["external_work"] = state.dissipated, state.work  # not in the total
    return Row(state.t, state.step, state.U, state.V, projector.w(state.U), projector.theta(state.U), energy,
               A=state.A)


class FERun(Run):
    """The finite-element run of a case: Newmark (or another scheme) on the Hermite space;
    the stability monitor watches every step (inside the compiled loop), the observers get
    the output rows or every step (see :meth:`items`).

    A step Newton cannot complete is retried as two half steps (recursively, down to
    ``case.time.min_step``); only the states on the grid ``step · dt`` are handed out.
    ``on_reject`` (set by :meth:`~femmelan.runners.base.Run.execute`) gets each :class:`Rejection` as it happens.
    """

    failures = (NewtonError,)

    def __init__(self, case: Case):
        super().__init__(case)
        self.scheme = build_scheme(case)
        self.monitor = StabilityMonitor(self.criterion, case.stability.stop_when_unstable)
        self.observers = [self.monitor]
        self.iterations, self.max_iterations = 0, 0
        self.min_dt = case.time.min_step
        self.rejections: list[Rejection] = []
        self.on_reject = None
        self.start_state: State | None = None  # the state a restart continues from
        #: (keep, anchor) of the Newton factor kept across steps that a run continued from an
        #: ensemble's member takes over (see NewtonSystem.resume_kept); None: its own
        self.kept_factor: tuple | None = None
        self._steppers: dict[int, object] = {}
        self.initial = checked(validated_initial_state, case, self.model)

    def describe(self) -> str:
        return (f"N = {self.space.n_elements} elements, dt = {self.dt:g} s, {self.n_steps} steps, "
                f"scheme {self.scheme.name}")

    # ----- checkpoints -----
    def checkpoint(self) -> dict[str, np.ndarray]:
        """The running state of the run besides U, V, A (stored with every output row)."""
        m = self.monitor
        return {"max_abs_theta_modal": m.max_theta.copy(), "max_abs_w_modal": m.max_w.copy(),
                "onset": m.onset.copy(),
                "newton": np.array([self.iterations, self.max_iterations], dtype=np.int64)}

    def resume(self, checkpoint) -> None:
        """Continue from a :class:`~femmelan.io.Checkpoint` (call after the monitors' ``start``)."""
        v, m = checkpoint.values, self.monitor
        missing = [name for name in self.checkpoint() if name not in v]
        if missing:
            raise RestartError(f"result file '{checkpoint.path}' has no /checkpoint/{missing[0]}: it cannot be "
                               "continued")
        for name, target in (("max_abs_theta_modal", m.max_theta), ("max_abs_w_modal", m.max_w),
                             ("onset", m.onset)):
            if v[name].shape != target.shape:
                raise RestartError(f"result file '{checkpoint.path}': /checkpoint/{name} has shape "
                                   f"{v[name].shape}, this case needs {target.shape}")
            target[:] = v[name]
        self.iterations, self.max_iterations = (int(x) for x in v["newton"])
        step = int(checkpoint.step)
        m.t_last = step * self.dt
        self.rejections = [Rejection(**r) for r in checkpoint.rejections]
        flow = v.get("energy_flow")  # D and W [J] at the row (files of before the energy flow: 0)
        D, W = (float(flow[0]), float(flow[1])) if flow is not None and np.isfinite(flow[:2]).all() else (0.0, 0.0)
        self.start_state = State(t=step * self.dt, U=checkpoint.U, V=checkpoint.V, A=checkpoint.A, step=step,
                                 dissipated=D, work=W)

    # ----- stepping -----
    def _stepper(self, level: int):
        """The stepper of size ``dt / 2**level`` (prepared once: ``prepare`` precomputes)."""
        if level not in self._steppers:
            stepper = self.scheme.prepare(self.model, self.dt / 2 ** level)
            for inner in loop._inner(stepper):  # the factor kept across steps: new at each row, none in recoveries
                if hasattr(inner, "newton"):
                    inner.newton.keep_period(self.every if level == 0 else 0)
                    if level == 0 and self.kept_factor is not None and inner.newton.keep.any():
                        inner.newton.resume_kept(*self.kept_factor)
            self._steppers[level] = stepper
        return self._steppers[level]

    def _reject(self, err: NewtonError) -> None:
        rejection = Rejection.from_error(err)
        self.rejections.append(rejection)
        logger.info("step %d rejected (t = %.9g s, dt = %g s): %s", rejection.step, rejection.t, rejection.dt,
                    rejection.reason)
        if self.on_reject is not None:
            self.on_reject(rejection)

    def _attempt(self, stepper, state: State) -> State:
        """One step of ``stepper``; a non-finite result is a Newton failure too."""
        try:
            new = stepper.step(state)
        except FloatingPointError as err:  # numpy raising instead of producing inf/NaN
            raise NewtonError(state.step + 1, state.t, stepper.dt, f"floating-point error ({err})",
                              np.empty((0, 2))) from None
        if not (np.all(np.isfinite(new.U)) and np.all(np.isfinite(new.V)) and np.all(np.isfinite(new.A))):
            raise NewtonError(state.step + 1, state.t, stepper.dt, "non-finite state", np.empty((0, 2)))
        return new

    def _advance(self, state: State, level: int = 0) -> tuple[State, int]:
        """``state`` advanced by ``dt / 2**level``, halving the step where Newton fails;
        returns the new state (its ``step`` is ``state.step + 1``) and the Newton iterations."""
        stepper = self._stepper(level)
        try:
            new = self._attempt(stepper, state)
        except NewtonError as err:
            self._reject(err)
            half = stepper.dt / 2
            if half < self.min_dt * (1 - 1e-12):
                note = (f"no step reduction (time.min_dt = {self.min_dt:g} s >= dt)" if level == 0 else
                        f"also with the step halved {level} times; time.min_dt = {self.min_dt:g} s allows no "
                        f"smaller step")
                note += _cable_note(self.model, state)
                raise NewtonError(err.step, err.t, err.dt, f"{err.reason} ({note})", err.history) from None
            first, it1 = self._advance(state, level + 1)
            first = dataclasses.replace(first, t=state.t + half, step=state.step)
            second, it2 = self._advance(first, level + 1)
            return dataclasses.replace(second, newton_iterations=it1 + it2), it1 + it2
        self.iterations += new.newton_iterations
        self.max_iterations = max(self.max_iterations, new.newton_iterations)
        return new, new.newton_iterations

    #: the validity monitor's checks between output rows inside the compiled loop (False: a
    #: return to Python for each, as before; the results are the same, tests check it)
    sample_in_loop = True

    def items(self):
        """The states handed to the observers: every step when an observer wants each one
        (``every_step``) or the scheme has no compiled stage, else the output rows only, the
        steps between them advanced in one compiled call (:func:`femmelan.integrators.loop.advance`),
        and every ``sample_every``-th step if an observer asks for it (``step_interval``: the
        validity monitor), in compiled calls of that many steps, unless the validity monitor
        is the only one that asks and its checks can run inside the loop
        (:meth:`~femmelan.monitors.validity.ValidityMonitor.loop_sampling`): then the loop
        goes row to row and hands its checks to the monitor before each state.  All paths
        compute the same states, bit for bit, and the same validity."""
        if self.start_state is None:
            state = self.initial
            stop = self.monitor.update(state, None)
            yield state, _row(self.model, self.projector, state), stop
        else:
            state = self.start_state
        compiled = loop.compiled(self._stepper(0))
        every = 1 if self.every_step or not compiled else self.every
        sample = self.sample_every if 0 < self.sample_every < every else 0  # the monitors' steps between rows
        # the validity monitor's checks between rows inside the compiled loop, if it is the only
        # observer that asks for steps and can: then the loop goes row to row
        self._vd = loop.NO_SAMPLING
        in_loop = 0  # the validity monitor's sampling period when the loop does its checks
        if sample and self.sample_in_loop and self.step_askers == (self.validity,):
            vd = self.validity.loop_sampling(every // sample + 2)
            if vd is not None:
                self._vd, in_loop, sample = vd, sample, 0
        while state.step < self.n_steps:
            target = min((state.step // every + 1) * every, self.n_steps)
            if sample:
                target = min(target, (state.step // sample + 1) * sample)
            state, stop = self._chunk(state, target - state.step)
            recovered = state.step < target and not stop
            if recovered:  # a step failed in the compiled loop: the recovery
                new, iterations = self._advance(state)
                state = dataclasses.replace(new, t=new.step * self.dt, newton_iterations=iterations)
                stop = self.monitor.update(state, None)
            record = stop or state.step % self.every == 0 or state.step == self.n_steps
            # a recovered step is not the loop's: the monitor checks it as a handed-out state
            asked = sample if sample else (in_loop if recovered else 0)
            if record or every == 1 or (asked and state.step % asked == 0):
                yield state, (_row(self.model, self.projector, state) if record else None), stop

    def _chunk(self, state: State, n: int) -> tuple[State, bool]:
        """``state`` advanced by up to ``n`` steps of ``dt`` in one compiled call; stops
        before a step that fails (returned with fewer steps) or when the criterion stops
        the run (returned with True)."""
        stepper = self._stepper(0)
        if not loop.compiled(stepper):  # a stepper without a compiled form: its own step, one by one
            new, iterations = self._advance(state)
            new = dataclasses.replace(new, t=new.step * self.dt, newton_iterations=iterations)
            return new, self.monitor.update(new, None)
        if not hasattr(self, "_loop"):
            m = self.monitor
            self._loop = (*loop.chunk_data(stepper), self.model.mass_band, self.model.stiffness_band,
                          self.space.constrained.astype(np.int64), m.table,
                          m.max_theta, m.max_w, m.onset, float(self.criterion.level), float(self.criterion.horizon),
                          bool(self.case.stability.stop_when_unstable),
                          np.zeros((8, self.space.n_dofs)), np.zeros(5, dtype=np.int64))
            self._advance_call = loop.DirectCall(loop.advance)  # one call per output row
        U, V, A = (np.array(a, dtype=float) for a in (state.U, state.V, state.A))
        out, flow = self._loop[-1], self._loop[5][11]
        flow[:2] = state.dissipated, state.work
        vd = getattr(self, "_vd", loop.NO_SAMPLING)
        self._advance_call(vd, int(n), int(state.step), float(self.dt), U, V, A, *self._loop, vd)
        if vd[14][0]:  # the validity checks the loop made, before any state goes out
            if vd[14][0] > vd[13].shape[0]:
                raise RuntimeError(f"validity records: {vd[14][0]} checks for {vd[13].shape[0]} rows")
            self.validity.take_records(vd[13][: vd[14][0]])
            vd[14][0] = 0
        forcing.forget_time(self.model)
        done, status, total, largest, last = (int(v) for v in out)
        self.iterations += total
        self.max_iterations = max(self.max_iterations, largest)
        step = state.step + done
        if done:
            self.monitor.t_last = step * self.dt
        new = State(t=step * self.dt, U=U, V=V, A=A, step=step, newton_iterations=last if done else 0,
                    dissipated=float(flow[0]), work=float(flow[1]))
        return (new if done else state), status == loop.STOPPED_UNSTABLE

    @property
    def unstable(self) -> bool:
        return self.monitor.unstable

    def summary(self, state) -> dict:
        """Result fields that depend on the solver (``state``: the last state handed out, or None)."""
        return {"steps": state.step if state is not None else 0, "newton_iterations": self.iterations,
                "max_newton_iterations": self.max_iterations, "stability": self.monitor.summary(),
                "extra": {"solver": "fe", "elements": self.space.n_elements, "dt": self.dt,
                          "scheme": self.scheme.name, "min_dt": self.min_dt,
                          "rejected_steps": len(self.rejections),
                          "rejections": [r.as_dict() for r in self.rejections[:MAX_LISTED_REJECTIONS]]}}


def _cable_note(model: Model, state: State) -> str:
    """For elastic hangers whose cables are near zero tension, why Newton fails (else "")."""
    if not model.elastic:
        return ""
    from ..model.hangers import FreeCables

    tension = FreeCables.min_tension(model, state.U)
    if tension > 0.05 * model.bridge.H:
        return ""
    return (f"; the cable tension is down to {tension:.3g} N (H = {model.bridge.H:.3g} N) at t = {state.t:.6g} s: "
            "the cables go slack, where neither hanger model holds (MODEL.md §7)")


#: rejections listed in a run's summary (the HDF5 file's /rejections table holds all)
MAX_LISTED_REJECTIONS = 100
