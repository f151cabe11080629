"""Run a case: build the solver, stream states to observers.

    result = simulate(case, output="run.h5", observers=[...])

``case.solver.kind`` selects the finite elements (``"fe"``: space, model, stepper) or the
modal Galerkin solver of MODEL.md §4 (``"modal"``).  Both hand ``(state, row)`` pairs
to the same observers (monitors, the HDF5 writer, a progress bar), so both write the
same file layout.  The loop itself never opens a file or prints.  The runners are in
:mod:`femmelan.runners` (:class:`~femmelan.runners.fe.FERun`,
:class:`~femmelan.runners.modal.ModalRun`); this module decides which one runs, wires
the observers and handles the result file (output, restart).

A finite-element step that Newton cannot complete is retried with halved steps
(:mod:`femmelan.runners.fe`).  *Restart*: ``simulate(case, output, restart=True)`` continues the run recorded in
  ``output`` from its last complete output row on the output grid (``/state/U``, ``V``,
  ``A``, the step index and the monitors' running state in ``/checkpoint``), appending to
  the same file.  The continuation is bit-for-bit the run that was not interrupted: every
state is a function of the previous one (``t = step · dt``, steppers prepared afresh
per step size, which ``prepare`` does deterministically).  A modal run is re-run from
t = 0 into the same file (its ODE integrator has no restartable state in the file).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Iterable

from .case import Case
from .monitors import EnergyMonitor, Observer
from .runners import (FERun, Rejection, RestartError, Result, SimulationError, Terminated, build_model,
                      build_scheme)

logger = logging.getLogger(__name__)

__all__ = ["simulate", "Result", "SimulationError", "RestartError", "Terminated", "Rejection", "build_model",
           "build_scheme"]


#: statuses of runs that ended as asked: a restart has nothing to continue (a completed
#: run may still be extended to a later ``time.t_end``)
FINISHED = ("completed", "stopped: unstable")
#: the keys in which an extension of a completed run may differ from the file's case
EXTENDABLE = (("time", "t_end"), ("stability", "horizon"))


def _check_restart(case: Case, checkpoint) -> bool:
    """The file must have been written for ``case`` (every key equal; the name may differ),
    or ``case`` extends the completed run of the file: only ``time.t_end`` (later) and
    ``stability.horizon`` differ.  Returns True for an extension."""
    try:
        stored = Case.from_json(checkpoint.case_json)
    except Exception as err:  # noqa: BLE001 - any unreadable case attribute is one message
        raise RestartError(f"result file '{checkpoint.path}': its case cannot be read ({err})") from None
    mine, theirs = case.flat_dict(), stored.flat_dict()  # "section.key", loads as "load.<i>.<key>"
    diff = [tuple(k.split(".", 1)) for k in dict.fromkeys([*mine, *theirs]) if mine.get(k) != theirs.get(k)]
    if not diff:
        return False
    old, new = stored, case
    if set(diff) <= set(EXTENDABLE) and ("time", "t_end") in diff and checkpoint.status == "completed":
        if new.time.t_end <= old.time.t_end:
            raise RestartError(f"result file '{checkpoint.path}' ends at time.t_end = {old.time.t_end:g} s: an "
                               f"extension needs a later t_end, not {new.time.t_end:g} s")
        if new.stability.horizon != old.stability.horizon and old.stability.horizon < old.time.t_end:
            raise RestartError(f"result file '{checkpoint.path}': its criterion watched only t <= "
                               f"{old.stability.horizon:g} s of {old.time.t_end:g} s, so stability.horizon cannot "
                               "grow in an extension; keep it")
        if _output_every(old) != _output_every(new):
            raise RestartError(f"result file '{checkpoint.path}': its output interval exceeds its t_end, so the "
                               "extension would write another output grid; run the longer case afresh")
        return True
    text = [f"{s}.{k} = {theirs.get(f'{s}.{k}')!r} in the file, {mine.get(f'{s}.{k}')!r} requested"
            for s, k in diff]
    more = f" (and {len(text) - 3} more)" if len(text) > 3 else ""
    extend = ("; a completed run can be extended by time.t_end (and stability.horizon) alone"
              if checkpoint.status == "completed" else "")
    raise RestartError(f"result file '{checkpoint.path}' was written for a different case: "
                       f"{'; '.join(text[:3])}{more}; restart with the same case and --set options{extend}")


def _output_every(case: Case) -> int:
    """Time steps between output rows (as the runners compute it)."""
    n_steps = int(round(case.time.t_end / case.time.dt))
    return max(1, min(int(round(case.output.interval / case.time.dt)), n_steps))


def _finished_result(checkpoint, output) -> Result:
    """The :class:`Result` stored in a file whose run already ended (a restart does nothing)."""
    summary = dict(checkpoint.summary)
    names = [f.name for f in dataclasses.fields(Result)]
    known = {k: summary.pop(k) for k in list(summary) if k in names and k != "extra"}
    known.setdefault("status", checkpoint.status)
    for key, default in (("t_final", checkpoint.t), ("steps", checkpoint.step), ("newton_iterations", 0),
                         ("max_newton_iterations", 0), ("wall_time", 0.0), ("stability", {}), ("energy", {})):
        known.setdefault(key, default)
    known["output"] = str(output)
    summary["restart"] = "nothing to continue"
    return Result(**known, extra=summary)


def _restart_point(case: Case, output: str | Path | None):
    """What a restart of ``output`` continues from: its checkpoint, None (a modal run
    restarts from t = 0 into the same file), or the stored :class:`Result` of a run that ended."""
    if output is None:
        raise ValueError("restart=True needs the output file to continue")
    from .io import read_checkpoint

    checkpoint = read_checkpoint(output)  # first: a bad file costs nothing
    extension = _check_restart(case, checkpoint)
    if extension:
        logger.info("%s: extending the completed run to t_end = %g s", output, case.time.t_end)
    elif checkpoint.status in FINISHED:
        logger.info("%s: run already %s, nothing to continue", output, checkpoint.status)
        return _finished_result(checkpoint, output)
    if case.solver.kind == "modal":
        logger.info("%s: a modal run restarts from t = 0", output)
        return None
    if checkpoint.U is None:
        raise RestartError(f"result file '{output}' has no complete output row with the restart data "
                           "(/state/A and /checkpoint); run the case again with --force")
    return checkpoint


def simulate(case: Case, output: str | Path | None = None, observers: Iterable[Observer] = (),
             *, overwrite: bool = False, restart: bool = False) -> Result:
    """Integrate ``case`` from its initial data to ``case.time.t_end`` with the solver of
    ``case.solver.kind``: ``"fe"`` (finite elements, every time step goes to the observers)
    or ``"modal"`` (the Galerkin ODE of MODEL.md §4; the observers get the output rows only,
    as states on the output mesh, so that the file layout is the same).

    ``output``: path of an HDF5 file to write (with an XDMF index beside it if the case
    asks for one); an existing one is refused unless ``overwrite`` (then replaced
    atomically when the new file is ready to take rows).  ``observers`` get every state.
    ``restart``: continue the run recorded in ``output`` (see the module docstring);
    raises :class:`~femmelan.io.ResultFileError` for a file that cannot be read and
    :class:`RestartError` for one of another case; a file whose run ended
    (:data:`FINISHED`) is left alone and its stored summary returned.

    Raises :class:`SimulationError` (with the partial :class:`Result`) when Newton (or
    the modal ODE integrator) fails; the output file then says why.
    """
    checkpoint = None
    if restart:
        checkpoint = _restart_point(case, output)
        if isinstance(checkpoint, Result):
            return checkpoint
        overwrite = overwrite or checkpoint is None
    writer = None
    if output is not None:  # first, so that a refused output costs nothing
        from .io import HDF5Writer

        writer = HDF5Writer(output, xdmf=case.output.xdmf, fields=case.output.fields, overwrite=overwrite,
                            resume=checkpoint, flush_interval=case.output.flush_interval)
    if case.solver.kind == "modal":
        from .runners.modal import ModalRun  # with scipy.integrate, which an FE run does not need

        run = ModalRun(case)
    else:
        run = FERun(case)
    energy = EnergyMonitor()
    others: list[Observer] = [energy]
    if writer is not None:
        writer.checkpoint = lambda: {**run.checkpoint(), **energy.checkpoint(), **run.validity.checkpoint()}
        writer.row_data.append(run.validity)
        others.append(writer)
    others.extend(observers)
    return run.execute(others, energy, checkpoint, output)
