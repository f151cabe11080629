"""Stability charts: the parametric-resonance tongues of vertical mode j in its amplitude a.

For each amplitude the periodic vertical orbit of mode j (:mod:`~femmelan.stability.orbits`,
or :mod:`~femmelan.stability.modal` for the modal solver) is continued from the
previous ones, and the spectral radius ``ρ`` of its torsional monodromy decides: unstable
if ``ρ > 1 + tol``.  A scan of ``points`` amplitudes on ``[lo, hi]`` is refined by
bisection of every change of state (stable, or the kind ``+1``/``-1``/``complex`` of the
critical multiplier) down to ``xtol`` [m] (:func:`~femmelan.stability.floquet.find_tongues`);
a tongue edge is the unstable end of its final bracket.  ``threshold`` is the lower edge
of the lowest tongue.  Where an orbit cannot be found (Newton fails, e.g. at a fold of
the branch near an internal resonance) the chart has a gap from the end of the
computed branch upwards: no tongue is reported there.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable

import numpy as np

from ..case import Case, CaseError
from ..defaults import CHART
from .floquet import find_tongues
from .orbits import OrbitError

logger = logging.getLogger(__name__)

__all__ = ["Chart", "floquet_chart", "stability_chart", "orbit_family", "hanger_slack_amplitude", "DEFAULTS"]

#: defaults of the chart parameters (amplitudes in m; :mod:`femmelan.defaults`)
DEFAULTS = CHART


def hanger_slack_amplitude(case: Case, mode: int) -> float:
    """``8 f / (j π)²`` [m]: the amplitude at which a single vertical mode j slackens the hangers
    (MODEL.md §7, within 0.2 % for j = 8–10; for the low odd modes the cable goes slack first)."""
    return 8.0 * case.bridge.f / (mode * math.pi) ** 2


def orbit_family(case: Case, mode: int, steps: int = DEFAULTS["steps"], solver: str | None = None, **kwargs):
    """The orbit family of ``mode`` for the case's solver (``solver`` overrides ``case.solver.kind``)."""
    kind = solver or case.solver.kind
    if kind == "fe":
        from ..runners import build_model
        from .orbits import VerticalOrbits

        return VerticalOrbits(build_model(case), mode, steps, **kwargs)
    if kind == "modal":
        from .modal import ModalOrbits

        return ModalOrbits(case.bridge, mode, case.solver.modes_w, case.solver.modes_theta, steps, **kwargs)
    raise CaseError(f"solver {kind!r} is not allowed: must be 'fe' or 'modal'")


@dataclass
class Chart:
    """The chart of one mode: every evaluated orbit (``orbits``: amplitude [m], period [s],
    spectral radius, critical torsional sine, state), the ``tongues`` as merged ``[lo, hi]``
    intervals [m] and in detail (``tongue_details``: kind, largest ρ, open ends), the
    ``threshold`` (m or None), the ``gaps`` where no orbit was found, ``branch_end`` (the
    largest amplitude of a converged orbit when the branch was lost), the parameters and
    the wall time [s]."""

    mode: int
    solver: str
    lo: float
    hi: float
    points: int
    tol: float
    xtol: float
    steps: int
    orbits: list
    tongues: list
    tongue_details: list
    threshold: float | None
    gaps: list
    branch_end: float | None
    hanger_slack: float
    linear_period: float
    wall_time: float
    discretization: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _check(mode, lo, hi, points, tol, xtol) -> None:
    if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)) or mode < 1:
        raise CaseError(f"mode = {mode!r} is not allowed: must be an integer >= 1")
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise CaseError(f"amplitude range {lo!r}:{hi!r} is not allowed: must satisfy 0 <= LO < HI (m)")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise CaseError(f"points = {points!r} is not allowed: must be an integer >= 2")
    if not (math.isfinite(tol) and tol >= 0):
        raise CaseError(f"tol = {tol!r} is not allowed: must be a number >= 0")
    if not (math.isfinite(xtol) and 0 < xtol < hi - lo):
        raise CaseError(f"xtol = {xtol!r} is not allowed: must be in (0, HI - LO) m")


def floquet_chart(case: Case, mode: int, lo: float = DEFAULTS["lo"], hi: float = DEFAULTS["hi"],
                  points: int = DEFAULTS["points"], *, tol: float = DEFAULTS["tol"], xtol: float = DEFAULTS["xtol"],
                  steps: int = DEFAULTS["steps"], solver: str | None = None, threshold_only: bool = False) -> Chart:
    """The stability chart of ``mode`` on ``[lo, hi]`` m (see the module docstring).

    ``steps``: time steps per period of the orbits; ``threshold_only``: stop the scan at the
    first unstable grid point (only the threshold and the edges below it are refined).
    Raises :class:`~femmelan.case.CaseError` for bad parameters (mode out of range, an
    empty or inverted range).
    """
    _check(mode, lo, hi, points, tol, xtol)
    start = time.perf_counter()
    try:
        family = orbit_family(case, mode, steps, solver, max_halvings=4)
    except (ValueError, OrbitError) as err:
        raise CaseError(str(err)) from None
    lost = [math.inf]  # amplitude above which the branch is lost

    def evaluate(a: float):
        if a >= lost[0]:
            raise OrbitError(f"beyond the end of the branch ({lost[0]:.6g} m)")
        try:
            return family.evaluate(a)
        except OrbitError:
            lost[0] = min(lost[0], a)
            raise

    grid = np.linspace(lo, hi, points)
    scan = find_tongues(evaluate, grid, tol=tol, xtol=xtol, failures=(OrbitError, np.linalg.LinAlgError),
                        stop_at_first=threshold_only)
    orbits = []
    for a, state, rho in scan.points:
        if state == "failed":
            continue
        tf = family.evaluate(a)
        orbits.append({**tf.as_dict(), "state": state})
    converged = [a for a in family._orbits]
    branch_end = max(converged) if math.isfinite(lost[0]) and converged else None
    gaps = [[branch_end if branch_end is not None else g[0], g[1]] for g in scan.gaps]
    tongues = scan.intervals
    threshold = scan.threshold
    kind = solver or case.solver.kind
    disc = ({"elements": case.mesh.elements, "quadrature": case.mesh.quadrature} if kind == "fe" else
            {"modes_w": case.solver.modes_w, "modes_theta": case.solver.modes_theta})
    chart = Chart(mode=int(mode), solver=kind, lo=float(lo), hi=float(hi), points=int(points), tol=float(tol),
                  xtol=float(xtol), steps=int(steps), orbits=orbits, tongues=tongues,
                  tongue_details=[t.as_dict() for t in scan.tongues], threshold=threshold, gaps=gaps,
                  branch_end=branch_end, hanger_slack=hanger_slack_amplitude(case, mode),
                  linear_period=family.linear_period(), wall_time=time.perf_counter() - start, discretization=disc)
    logger.info("chart of mode %d (%s): %d orbits, tongues %s, threshold %s, %.2f s", mode, kind, len(orbits),
                tongues, threshold, chart.wall_time)
    return chart


def _chart_job(args) -> dict:
    case, mode, kwargs = args
    return floquet_chart(case, mode, **kwargs).as_dict()


def stability_chart(case: Case, modes: Iterable[int], *, map: Callable = map, **kwargs) -> list[dict]:
    """:func:`floquet_chart` of every mode in ``modes`` (as dicts), through ``map`` (e.g. an
    executor's ``map`` for one process per mode)."""
    modes = list(modes)
    for j in modes:
        _check(j, kwargs.get("lo", DEFAULTS["lo"]), kwargs.get("hi", DEFAULTS["hi"]),
               kwargs.get("points", DEFAULTS["points"]), kwargs.get("tol", DEFAULTS["tol"]),
               kwargs.get("xtol", DEFAULTS["xtol"]))
    return list(map(_chart_job, [(case, j, kwargs) for j in modes]))
