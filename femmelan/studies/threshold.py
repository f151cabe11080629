"""Instability thresholds (MODEL.md §5): a coarse scan, then a parallel bisection.

    result = threshold(case, mode=9, lo=0.25, hi=10.0, tol=0.01, executor=ex, cache=RunCache())
    result.threshold, result.bracket          # a_th [m]; [stable, unstable] amplitudes [m]

**Definition** (MODEL.md §5).  The verdict need not be monotone in the amplitude a.  The
scan evaluates ``n_scan`` equally spaced amplitudes of ``[lo, hi]``; ``a_th`` starts from
the *smallest unstable grid point* and is refined by bisection against the stable grid
point just below it (the largest stable grid point below it).  Each round evaluates
``points_per_round`` equally spaced interior points of the bracket at once (in parallel
on the executor) and keeps the bracket [largest stable point below the first unstable
one, first unstable one], so the bracket shrinks by ``points_per_round + 1`` per round,
until its width is ≤ ``tol``.  The reported **threshold is the unstable end of the final
bracket**: an amplitude at which a run was seen to fire the criterion, within ``tol``
above an amplitude seen stable.  (``midpoint`` is reported too.)

Besides the threshold, the result reports the whole map the search saw: the scan's
verdicts, the unstable intervals of the scan grid, the *tongues* (unstable grid
intervals closed by a stable grid point above them, the first of which contains a_th
when the map is not monotone), the *stable windows* (stable grid intervals above a_th),
the *sustained onset* (the smallest grid amplitude from which every grid point up to
``hi`` is unstable) and every evaluation made (amplitude, verdict, phase).  A tongue
narrower than the scan spacing can be missed by the scan: a_th is a property of the
grid as §5 says, so report the grid with it.

:func:`scan_and_bisect` works on any verdict function ``amplitude -> bool``
(``True``: unstable), which is how it is tested; :func:`threshold` applies it to runs of
a case with ``initial.mode = j``, ``initial.amplitude = a`` through
:func:`~femmelan.studies.runs.run_summary` and the run cache; :func:`stability_map`
searches several modes at once, batching all their runs of a round on the executor.

Beside each threshold, the slack amplitude of the hangers (MODEL.md §7) by the same
search on the same runs: :mod:`femmelan.studies.slack`.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import time as _time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Generator, Iterable, Sequence

import numpy as np

from ..case import Case
from ..defaults import THRESHOLD_RANGE, THRESHOLD_SCAN
from .cache import RunCache
from . import slack as slack_search
from .executors import executor_workers
from .runs import run_many, run_summary
from .tables import write_csv

logger = logging.getLogger(__name__)

__all__ = ["scan_and_bisect", "threshold", "stability_map", "ThresholdResult", "StabilityMap", "expected_rounds",
           "DEFAULT_RANGE", "DEFAULT_SCAN"]

#: default amplitude range [m] and scan points of a threshold search (spacing 0.25 m; :mod:`femmelan.defaults`)
DEFAULT_RANGE = THRESHOLD_RANGE
DEFAULT_SCAN = THRESHOLD_SCAN

_EPS = 1e-9  # relative slack of the bracket-width test (floating-point interior points)


# ------------------------------------------------------------------ the search

@dataclass
class ThresholdResult:
    """The outcome of a threshold search (see the module docstring for the definitions).

    ``threshold``: a_th [m], the unstable end of the final bracket (None when no grid
    point was unstable, or when ``lo`` already was); ``bracket``: [stable, unstable] [m]
    (None on a side that the range did not find); ``status``: ``"found"``,
    ``"stable on the range"`` or ``"unstable at the lower end"``; ``scan``: the grid's
    ``[amplitude, unstable]``; ``evaluations``: every ``{amplitude, unstable, phase}`` in
    the order made; ``rounds``: bisection rounds.  Intervals are ``[first, last]`` grid
    amplitudes.  ``runs``: the run summaries behind the verdicts (real runs only).
    ``slack``, ``slack_at_threshold``, ``first_slack_time_at_threshold``: the hangers
    (:func:`femmelan.studies.slack.attach`).
    """

    threshold: float | None
    bracket: list
    status: str
    lo: float
    hi: float
    n_scan: int
    tol: float
    points_per_round: int
    rounds: int
    scan: list
    evaluations: list
    unstable_intervals: list
    tongues: list
    stable_windows: list
    sustained_onset: float | None
    stable_above_threshold: list
    unstable_below_bracket: list
    mode: int | None = None
    solver: str | None = None
    runs: list = field(default_factory=list)
    wall_time: float = 0.0
    failed: list = field(default_factory=list)
    slack: "ThresholdResult | None" = None
    slack_at_threshold: bool | None = None
    first_slack_time_at_threshold: float | None = None

    @property
    def slack_amplitude(self) -> float | None:
        """The slack amplitude [m] (the slack end of the slack search's bracket), or None."""
        return None if self.slack is None else self.slack.threshold

    @property
    def midpoint(self) -> float | None:
        s, u = self.bracket
        return None if s is None or u is None else 0.5 * (s + u)

    @property
    def n_evaluations(self) -> int:
        return len(self.evaluations)

    def as_dict(self, runs: bool = True) -> dict:
        d = asdict(self)
        d["midpoint"] = self.midpoint
        d["n_evaluations"] = self.n_evaluations
        d["slack_amplitude"] = self.slack_amplitude
        if self.slack is not None:
            d["slack"] = self.slack.as_dict(runs=runs)
        if not runs:
            d.pop("runs")
        return d


def expected_rounds(width: float, tol: float, points_per_round: int) -> int:
    """Bisection rounds that shrink a bracket of ``width`` to ≤ ``tol``."""
    rounds = 0
    while width > tol * (1 + _EPS):
        width /= points_per_round + 1
        rounds += 1
    return rounds


def _intervals(points: list[tuple[float, bool]], unstable: bool) -> list[list[float]]:
    """Maximal runs of consecutive grid points with verdict ``unstable``, as [first, last]."""
    out: list[list[float]] = []
    run: list[float] | None = None
    for a, v in points:
        if v == unstable:
            if run is None:
                run = [a, a]
                out.append(run)
            run[1] = a
        else:
            run = None
    return out


def _check(lo: float, hi: float, n_scan: int, tol: float, points_per_round: int) -> None:
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"range [{lo!r}, {hi!r}] is not allowed: must be finite with lo < hi")
    if isinstance(n_scan, bool) or not isinstance(n_scan, (int, np.integer)) or n_scan < 2:
        raise ValueError(f"n_scan = {n_scan!r} is not allowed: must be an integer >= 2")
    if not (math.isfinite(tol) and tol > 0):
        raise ValueError(f"tol = {tol!r} is not allowed: must be a number > 0")
    if isinstance(points_per_round, bool) or not isinstance(points_per_round, (int, np.integer)) \
            or points_per_round < 1:
        raise ValueError(f"points_per_round = {points_per_round!r} is not allowed: must be an integer >= 1")


_Search = Generator[list[float], list[bool], ThresholdResult]


def _search(lo: float, hi: float, n_scan: int, tol: float, points_per_round: int) -> _Search:
    """The search as a generator: yields amplitudes to evaluate, receives their verdicts,
    returns the :class:`ThresholdResult` (so that several searches can share batches)."""
    _check(lo, hi, n_scan, tol, points_per_round)
    p = int(points_per_round)
    evaluations: list[dict] = []
    grid = [float(a) for a in np.linspace(lo, hi, int(n_scan))]
    verdicts = yield grid
    scan = [(a, bool(v)) for a, v in zip(grid, verdicts)]
    evaluations += [{"amplitude": a, "unstable": v, "phase": "scan"} for a, v in scan]
    first = next((i for i, (_, v) in enumerate(scan) if v), None)
    rounds = 0
    if first is None:
        status, bracket = "stable on the range", [grid[-1], None]
    elif first == 0:
        status, bracket = "unstable at the lower end", [None, grid[0]]
    else:
        status = "found"
        s, u = grid[first - 1], grid[first]
        while u - s > tol * (1 + _EPS):
            rounds += 1
            points = [s + (u - s) * i / (p + 1) for i in range(1, p + 1)]
            verdicts = yield points
            got = [(a, bool(v)) for a, v in zip(points, verdicts)]
            evaluations += [{"amplitude": a, "unstable": v, "phase": f"round {rounds}"} for a, v in got]
            known = [(s, False), *got, (u, True)]
            k = next(i for i, (_, v) in enumerate(known) if v)  # the first unstable point
            s = max(a for a, v in known[:k] if not v)
            u = known[k][0]
        bracket = [s, u]
    a_th = bracket[1] if status == "found" else None
    sustained = None
    if scan[-1][1]:
        i = len(scan) - 1
        while i > 0 and scan[i - 1][1]:
            i -= 1
        sustained = scan[i][0]
    unstable_iv = _intervals(scan, True)
    tongues = [iv for iv in unstable_iv if iv[1] < grid[-1]]
    windows = [iv for iv in _intervals(scan, False) if a_th is not None and iv[0] > a_th]
    stable_above = sorted({e["amplitude"] for e in evaluations
                           if not e["unstable"] and a_th is not None and e["amplitude"] > a_th})
    unstable_below = sorted({e["amplitude"] for e in evaluations
                             if e["unstable"] and bracket[0] is not None and e["amplitude"] < bracket[0]})
    return ThresholdResult(threshold=a_th, bracket=bracket, status=status, lo=float(lo), hi=float(hi),
                           n_scan=int(n_scan), tol=float(tol), points_per_round=p, rounds=rounds,
                           scan=[list(x) for x in scan], evaluations=evaluations, unstable_intervals=unstable_iv,
                           tongues=tongues, stable_windows=windows, sustained_onset=sustained,
                           stable_above_threshold=stable_above, unstable_below_bracket=unstable_below)


def _drive(searches: dict[Any, _Search], evaluate: Callable[[list[tuple[Any, float]]], list[bool]]) -> dict:
    """Run several searches in lockstep: each round's requests of all of them go to
    ``evaluate`` as one batch of ``(search key, amplitude)``."""
    pending = {key: next(gen) for key, gen in searches.items()}
    results: dict = {}
    while pending:
        requests = [(key, a) for key, points in pending.items() for a in points]
        verdicts = list(evaluate(requests))
        if len(verdicts) != len(requests):
            raise RuntimeError(f"{len(verdicts)} verdicts for {len(requests)} amplitudes")
        following, i = {}, 0
        for key, points in pending.items():
            got, i = verdicts[i:i + len(points)], i + len(points)
            try:
                following[key] = searches[key].send(got)
            except StopIteration as stop:
                results[key] = stop.value
        pending = following
    return results


def scan_and_bisect(verdict: Callable[[float], bool], lo: float, hi: float, n_scan: int = DEFAULT_SCAN,
                    tol: float = 0.01, executor: cf.Executor | None = None,
                    points_per_round: int | None = None) -> ThresholdResult:
    """Threshold of a verdict function ``amplitude -> bool`` (True: unstable) on ``[lo, hi]``.

    ``n_scan`` grid points, then rounds of ``points_per_round`` interior points
    (default: the executor's workers) evaluated with ``executor.map`` (inline if None;
    ``verdict`` must then be picklable for a process or dask executor) until the
    bracket is ≤ ``tol``.  See the module docstring for what is reported.
    """
    p = points_per_round if points_per_round is not None else executor_workers(executor)

    def evaluate(requests):
        amplitudes = [a for _, a in requests]
        if executor is None:
            return [bool(verdict(a)) for a in amplitudes]
        return [bool(v) for v in executor.map(verdict, amplitudes)]

    t0 = _time.perf_counter()
    result = _drive({0: _search(lo, hi, n_scan, tol, p)}, evaluate)[0]
    result.wall_time = _time.perf_counter() - t0
    return result


# ------------------------------------------------------------------ real runs

def _case_at(case: Case, mode: int, amplitude: float) -> Case:
    return case.with_values(initial={"mode": int(mode), "amplitude": float(amplitude)})


def _search_runs(case: Case, modes: Sequence[int], lo: float, hi: float, tol: float, n_scan: int,
                 executor: cf.Executor | None, cache: RunCache | None, points_per_round: int,
                 run: Callable[[Case], dict], slack: bool = True, batch: bool = True) -> dict[int, ThresholdResult]:
    """Threshold searches of ``modes`` (and, if ``slack``, the slack searches on the same
    grid, whose scan runs are the threshold's), all in lockstep, one batch per round."""
    kinds = ("threshold", "slack") if slack else ("threshold",)
    runs: dict[tuple[int, str], list[dict]] = {(m, k): [] for m in modes for k in kinds}
    unreported: set[int] = set()  # modes whose runs report no validity
    for m in modes:  # every case is valid (modal mode counts, ...) before any run
        _case_at(case, m, lo)

    def evaluate(requests):
        cases = [_case_at(case, m, a) for (m, _), a in requests]
        summaries = run_many(cases, run, executor, cache, batch)  # the shared scans run once
        verdicts = []
        for ((m, kind), _), s in zip(requests, summaries):
            runs[m, kind].append(s)
            verdicts.append(bool(s["unstable"]) if kind == "threshold" else slack_search.verdict(s, m, unreported))
        return verdicts

    t0 = _time.perf_counter()
    searches = {(m, k): _search(lo, hi, n_scan, tol, points_per_round) for m in modes for k in kinds}
    found = _drive(searches, evaluate)
    wall = _time.perf_counter() - t0
    for (m, kind), r in found.items():
        r.mode, r.solver, r.wall_time = int(m), case.solver.kind, wall
        r.runs = sorted(runs[m, kind], key=lambda s: s["amplitude"])
        r.failed = sorted(s["amplitude"] for s in r.runs if s.get("failed"))
        if r.failed and kind == "threshold":
            logger.warning("mode %d: %d runs failed (counted unstable): a = %s m", m, len(r.failed),
                           ", ".join(f"{a:g}" for a in r.failed))
    results = {m: found[m, "threshold"] for m in modes}
    slack_search.attach(results, found, slack, unreported)
    return results


def threshold(case: Case, mode: int, lo: float = DEFAULT_RANGE[0], hi: float = DEFAULT_RANGE[1],
              tol: float = 0.01, n_scan: int = DEFAULT_SCAN, executor: cf.Executor | None = None,
              cache: RunCache | None = None, points_per_round: int | None = None,
              run: Callable[[Case], dict] = run_summary, slack: bool = True, batch: bool = True) -> ThresholdResult:
    """The instability threshold a_th [m] of longitudinal mode ``mode`` of ``case``
    (its other keys as they are: solver, mesh, time step, criterion), by
    :func:`scan_and_bisect` on runs ``run(case with initial.mode = mode,
    initial.amplitude = a)`` through ``cache``.  ``points_per_round`` defaults to the
    executor's workers.  ``slack``: also search the slack amplitude (:mod:`~femmelan.studies.slack`;
    without it, ``slack_at_threshold`` is still reported).  ``batch``: a round's runs as ensembles
    (:func:`~femmelan.studies.runs.run_many`; the same verdicts).  Raises :class:`~femmelan.case.CaseError`
    for a mode the case cannot run and ValueError for a bad range, scan or tolerance, before any run."""
    if not lo > 0:
        raise ValueError(f"range [{lo!r}, {hi!r}] is not allowed: the amplitudes must be > 0 (at a = 0 the "
                         "criterion's level is 0)")
    p = points_per_round if points_per_round is not None else executor_workers(executor)
    _check(lo, hi, n_scan, tol, p)
    return _search_runs(case, [mode], lo, hi, tol, n_scan, executor, cache, p, run, slack, batch)[mode]


def _csv_cell(key: str, value: Any) -> Any:
    if key in ("tongues", "stable_windows"):
        return ";".join(f"{a:g}-{b:g}" for a, b in value)
    if key == "failed":
        return ";".join(f"{a:g}" for a in value)
    return "" if value is None else value


@dataclass
class StabilityMap:
    """Thresholds of several modes: ``results`` {mode: :class:`ThresholdResult`}."""

    results: dict[int, ThresholdResult]
    solver: str
    wall_time: float

    def rows(self) -> list[dict]:
        """One row per mode: threshold, bracket, status, sustained onset, tongues, windows, runs,
        and the hangers' columns (:func:`femmelan.studies.slack.columns`)."""
        out = []
        for m, r in sorted(self.results.items()):
            out.append({"mode": m, "solver": self.solver, "threshold": r.threshold, "stable": r.bracket[0],
                        "unstable": r.bracket[1], "status": r.status, "sustained_onset": r.sustained_onset,
                        "tongues": r.tongues, "stable_windows": r.stable_windows, "evaluations": r.n_evaluations,
                        "runs_made": sum(1 for s in r.runs if not s.get("cached")), "failed": r.failed,
                        **slack_search.columns(r)})
        return out

    def as_dict(self, runs: bool = False) -> dict:
        return {"solver": self.solver, "wall_time": self.wall_time, "rows": self.rows(),
                "modes": {str(m): r.as_dict(runs=runs) for m, r in sorted(self.results.items())}}

    def write_csv(self, path: str | Path) -> Path:
        """The table of :meth:`rows` as CSV (intervals as ``lo-hi;…``, failed amplitudes as ``a;…``)."""
        return write_csv(self.rows(), path, _csv_cell)


def stability_map(case: Case, modes: Iterable[int], lo: float = DEFAULT_RANGE[0], hi: float = DEFAULT_RANGE[1],
                  tol: float = 0.01, n_scan: int = DEFAULT_SCAN, executor: cf.Executor | None = None,
                  cache: RunCache | None = None, points_per_round: int | None = None,
                  run: Callable[[Case], dict] = run_summary, slack: bool = True, batch: bool = True) -> StabilityMap:
    """The threshold of each mode of ``modes`` (see :func:`threshold`).  The searches run
    together: the scans of all modes form one batch, then each round's interior points
    of every mode.  ``points_per_round`` defaults to ``ceil(workers / modes)``."""
    modes = sorted({int(m) for m in modes})
    if not modes:
        raise ValueError("no modes given")
    if not lo > 0:
        raise ValueError(f"range [{lo!r}, {hi!r}] is not allowed: the amplitudes must be > 0")
    p = points_per_round if points_per_round is not None else max(1, -(-executor_workers(executor) // len(modes)))
    _check(lo, hi, n_scan, tol, p)
    t0 = _time.perf_counter()
    results = _search_runs(case, modes, lo, hi, tol, n_scan, executor, cache, p, run, slack, batch)
    return StabilityMap(results=results, solver=case.solver.kind, wall_time=_time.perf_counter() - t0)
