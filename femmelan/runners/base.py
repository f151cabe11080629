"""What the finite-element and the modal runner share.

A :class:`Run` holds a case's output space and grid, the projector's columns, the
criterion and the :class:`~femmelan.monitors.RunInfo` the observers get; its
:meth:`Run.execute` streams the run's ``(state, row)`` pairs to the observers and returns
the small :class:`Result` (or raises :class:`SimulationError` with it).  The runners:
:class:`~femmelan.runners.fe.FERun` and :class:`~femmelan.runners.modal.ModalRun`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import signal
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..case import Case, CaseError
from ..criterion import watched_modes
from ..fem.meshes import space_nodes
from ..fem.space import HermiteSpace
from ..integrators import NewtonError, State, initial_state
from ..modal.projection import SineProjector
from ..model import Model
from ..monitors import Criterion, EnergyMonitor, Observer, RunInfo
from ..monitors.validity import ValidityMonitor

logger = logging.getLogger(__name__)

__all__ = ["Run", "Result", "SimulationError", "RestartError", "Rejection", "build_model", "build_space", "checked",
           "validated_initial_state"]


class SimulationError(RuntimeError):
    """A run that could not complete; ``result`` holds what was obtained until then."""

    def __init__(self, message: str, result: "Result"):
        super().__init__(message)
        self.result = result


class Terminated(RuntimeError):
    """A run stopped by a termination signal (SIGTERM, SIGHUP): its rows are flushed, its
    status says so, and it can be continued with a restart; ``result`` is what was obtained,
    ``signal`` the signal's number (the command exits with 128 + it)."""

    def __init__(self, signum: int, result: "Result"):
        super().__init__(f"terminated by {signal.Signals(signum).name}")
        self.signal, self.result = int(signum), result


#: signals that stop a run the way Ctrl-C does (batch schedulers send SIGTERM)
STOP_SIGNALS = (signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def stop_on_signals():
    """While the block runs, the signals of :data:`STOP_SIGNALS` only set a flag (the
    yielded list gets their numbers); the previous handlers come back afterwards.  The
    handler never raises: an exception raised inside h5py or a compiled call would be lost
    or leave a half-written row.  Outside the main thread nothing is installed."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {sig: signal.signal(sig, lambda signum, frame: received.append(signum)) for sig in STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class RestartError(ValueError):
    """A result file that cannot be continued with the requested case (one-line message)."""


@dataclass(frozen=True)
class Rejection:
    """A time step that Newton could not complete.

    ``step``: the output-grid step being computed (it ends at ``step · dt``); ``t`` [s] and
    ``dt`` [s]: start and size of the rejected (sub-)step; ``reason``: Newton's diagnosis;
    ``iterations``: Newton iterations spent on it; ``residual``: the last relative
    residual (NaN if none was computed).
    """

    step: int
    t: float
    dt: float
    reason: str
    iterations: int = 0
    residual: float = math.nan

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_error(cls, err: NewtonError) -> "Rejection":
        history = np.asarray(err.history, dtype=float).reshape(-1, 2)
        residual = float(history[-1, 0]) if history.size else math.nan
        return cls(int(err.step), float(err.t), float(err.dt), str(err.reason), max(len(history) - 1, 0), residual)


@dataclass
class Result:
    """Small summary of a run (fields live in the output file).

    ``steps``: time steps taken (FE: steps of ``dt``; modal: accepted steps of the adaptive
    ODE integrator).  A modal run has no Newton iterations (0) and reports
    ``extra["rhs_evaluations"]``; ``extra["solver"]`` is ``"fe"`` or ``"modal"``.
    """

    status: str
    t_final: float
    steps: int
    newton_iterations: int
    max_newton_iterations: int
    wall_time: float
    stability: dict
    energy: dict
    validity: dict = field(default_factory=dict)
    output: str | None = None
    extra: dict = field(default_factory=dict)

    @property
    def unstable(self) -> bool:
        return bool(self.stability.get("unstable"))

    def as_dict(self) -> dict:
        return {
            "status": self.status, "t_final": self.t_final, "steps": self.steps,
            "newton_iterations": self.newton_iterations, "max_newton_iterations": self.max_newton_iterations,
            "wall_time": self.wall_time, "stability": self.stability, "energy": self.energy,
            "validity": self.validity, "output": self.output, **self.extra,
        }


def build_space(case: Case) -> HermiteSpace:
    """The Hermite space of a case's ``[mesh]``: uniform, graded or listed nodes (a fresh space)."""
    from ..model.hangers import elastic_space

    m = case.mesh
    nodes = space_nodes(case.bridge.L, m.elements, m.grading, m.nodes)
    nodes = None if nodes is None else tuple(float(v) for v in nodes)
    if case.hangers.elastic:  # the cables' own v± (MODEL.md §8)
        return elastic_space(case.bridge.L, m.elements, m.quadrature, nodes)
    return HermiteSpace(case.bridge.L, m.elements, m.quadrature, mesh_nodes=nodes)


def build_model(case: Case, loads=None) -> Model:
    """The FE model of a case (a fresh space per case): its ``[[load]]`` tables as live
    loads (or ``loads``, a tuple of :class:`~femmelan.actions.LineLoad`), its damping, and
    its hangers (``hangers.model = "elastic"``: the one-sided hangers of MODEL.md §8 on a
    space with the cables' own fields ``v±``)."""
    from ..model.loads import LiveLoads

    loads = case.loads if loads is None else tuple(loads)
    damping = case.damping.rayleigh
    return Model(case.bridge, build_space(case), extra_terms=(LiveLoads(loads),) if loads else (),
                 damping=damping if damping.active else None, hangers=case.hangers if case.hangers.elastic else None)


def _projector(case: Case, space: HermiteSpace) -> SineProjector:
    """The output's sine projector: the number of ``/modal`` columns, the same for both solvers."""
    return SineProjector(space, max(case.output.modes_w, 1), max(case.output.modes_theta, watched_modes(case), 1))


def _criterion(case: Case) -> Criterion:
    s = case.stability
    return Criterion(case.initial.theta0_nominal, s.factor, s.horizon, watched_modes(case))


def checked(build, case: Case, *args):
    """``build(case, *args)`` for a case whose numbers may make no usable model: overflow,
    a singular mass matrix or non-finite values become a :class:`CaseError` (bad input,
    before any work) instead of numpy warnings and a failure later."""
    from ..linalg import LinAlgFailure

    try:
        with np.errstate(all="ignore"):
            return build(case, *args)
    except (ArithmeticError, LinAlgFailure, np.linalg.LinAlgError) as err:
        raise CaseError(f"the case gives no usable model ({type(err).__name__}: {err}): "
                        "check the [bridge] and [initial] values") from None


def validated_initial_state(case: Case, model: Model) -> State:
    """The initial state of the instability experiment, with its acceleration; must be finite.
    With ``initial.from_static`` the data are added to the static equilibrium under the
    case's time-independent loads (:func:`static_start`)."""
    U0, V0 = case.initial.dof_vectors(model.space)
    if case.initial.from_static:
        U0 = U0 + static_start(case)
    state = initial_state(model, U0, V0)
    energy = model.energy_terms(state.U, state.V)
    bad = [name for name, v in (("U", state.U), ("V", state.V), ("A", state.A)) if not np.all(np.isfinite(v))]
    bad += [f"energy term {name!r}" for name, v in energy.items() if not math.isfinite(v)]
    arrays = (model.mass_band, model.stiffness_band, model.dead_load)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        bad.insert(0, "mass, stiffness or dead load")
    if bad:
        raise CaseError(f"the case gives a non-finite model or initial state ({', '.join(bad[:3])}): check the "
                        "[bridge] and [initial] values")
    return state


def static_start(case: Case):
    """The static equilibrium [m, rad] under the case's time-independent loads (rest if it
    has none); :class:`CaseError` if the load path has a limit point before the full load."""
    from ..integrators.equilibrium import EquilibriumError, solve_equilibrium

    static = tuple(load.as_static() for load in case.loads if load.static)
    model = build_model(case, static)
    try:
        U, increments = solve_equilibrium(model)
    except EquilibriumError as err:
        raise CaseError(f"initial.from_static = true is not allowed for this case: {err}") from None
    logger.info("static start: %d loads, %d increments, %d Newton iterations", len(static), len(increments),
                sum(i.iterations for i in increments))
    return U


class Run:
    """What both solvers share: the output space and grid, the projector's columns, the
    criterion and the :class:`RunInfo` the observers get.

    A run's :meth:`items` yields ``(state, row, stop)``: the state handed to the observers,
    its :class:`Row` (or None between output times) and whether the run itself asks to
    stop (the instability criterion); :meth:`summary` gives the solver-dependent fields of
    the :class:`Result`; ``failures`` are the exceptions that mean "the run failed"
    (:class:`SimulationError`), ``observers`` the internal observers to start and finish;
    :meth:`execute` streams it to the observers.  ``validity`` (a
    :class:`~femmelan.monitors.validity.ValidityMonitor`) watches every run: it sees each
    state first, its summary is the result's ``validity``.
    """

    failures: tuple[type[BaseException], ...] = ()
    on_reject = None  # called with each Rejection (set by execute)
    every_step = True  # whether some observer wants every step (set by execute)
    sample_every = 0  # the smallest step_interval an observer asks for (0: none; set by execute)
    step_askers: tuple = ()  # the observers with a step_interval (set by execute)

    def __init__(self, case: Case, **extra):
        self.case = case
        self.model = checked(build_model, case)
        self.space = self.model.space
        self.dt = case.time.dt
        self.n_steps = int(round(case.time.t_end / self.dt))
        # an interval beyond t_end gives the rows of t_end (0 and the last): the same rows
        self.every = max(1, min(int(round(case.output.interval / self.dt)), self.n_steps))
        self.projector = checked(_projector, case, self.space)
        self.criterion = _criterion(case)
        self.info = RunInfo(case=case, model=self.model, projector=self.projector, dt=self.dt,
                            n_steps=self.n_steps, output_every=self.every,
                            extra={"solver": case.solver.kind, **extra})
        self.observers: list[Observer] = []
        self.validity = ValidityMonitor()

    def execute(self, observers: list[Observer], energy: EnergyMonitor, checkpoint=None,
                output: str | Path | None = None) -> Result:
        """Stream the run to its own observers and to ``observers`` (``energy`` among them),
        continuing from ``checkpoint`` if given; the :class:`Result`, or :class:`SimulationError`.

        Every observer is started, sees each ``(state, row)`` and is finished (also when the
        run fails); an exception other than the run's ``failures`` is re-raised after that.
        """
        others = [self.validity, *observers]  # first: the writer records its row values
        all_observers = [*self.observers, *others]
        self.every_step = any(getattr(obs, "every_step", True) for obs in others)

        def rejected(rejection: Rejection) -> None:
            for obs in all_observers:
                hook = getattr(obs, "rejected", None)
                if hook is not None:
                    hook(rejection)

        self.on_reject = rejected
        for obs in all_observers:
            obs.start(self.info)
        # an observer with step_interval = k (after its start) sees at least every k-th step
        self.sample_every = min((int(k) for k in (getattr(obs, "step_interval", 0) for obs in others) if k > 0),
                                default=0)
        self.step_askers = tuple(obs for obs in all_observers if getattr(obs, "step_interval", 0))
        if checkpoint is not None:
            self.resume(checkpoint)
            energy.restore(checkpoint.values)
            self.validity.restore(checkpoint.values)
            logger.info("run %s: restarted from step %d (t = %g s)", self.case.name, checkpoint.step,
                        self.start_state.t)

        logger.info("run %s: %s", self.case.name, self.describe())
        wall0 = _time.perf_counter()
        status, error = "completed", None
        state = getattr(self, "start_state", None)
        try:
            with stop_on_signals() as received:
                for state, row, stop in self.items():
                    for obs in others:
                        stop = bool(obs.update(state, row)) or stop
                    if stop:
                        status = "stopped: unstable" if self.unstable else "stopped by an observer"
                        break
                    if received:
                        status = f"stopped: terminated by {signal.Signals(received[0]).name}"
                        error = received[0]
                        break
        except self.failures as err:
            status, error = f"failed: {err}", err
        except KeyboardInterrupt:
            status = "interrupted"
            error = KeyboardInterrupt()
        except Exception as err:  # an observer or the model failed: record it, then re-raise
            status, error = f"failed: {type(err).__name__}: {err}", err
        wall = _time.perf_counter() - wall0
        result = Result(status=status, t_final=state.t if state is not None else 0.0, wall_time=wall,
                        energy=energy.summary(), validity=self.validity.summary(),
                        output=str(output) if output is not None else None,
                        **self.summary(state))
        if checkpoint is not None:
            result.extra["restarted_from"] = {"step": int(checkpoint.step), "t": float(self.start_state.t)}
        summary = result.as_dict()
        for obs in all_observers:
            obs.finish(status, summary)
        logger.info("run %s: %s at t = %g s after %.2f s wall", self.case.name, status, result.t_final, wall)
        if isinstance(error, int):  # a termination signal
            raise Terminated(error, result)
        if isinstance(error, KeyboardInterrupt) or (error is not None and not isinstance(error, self.failures)):
            raise error
        if error is not None:
            raise SimulationError(str(error), result) from error
        return result
