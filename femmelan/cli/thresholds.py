"""The many-run studies on an executor: ``threshold``, ``stability-map`` and ``sweep``."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from .common import (EXIT_OK, UsageError, case_arguments, check_execution, command, executor, executor_arguments,
                     figure_path, json_argument, load, load_with_solver, print_json, run_cache, save_figure)

__all__ = ["add_parsers", "cmd_threshold", "cmd_stability_map", "cmd_sweep", "parse_range", "parse_modes"]


def add_parsers(sub) -> None:
    """Add ``threshold``, ``stability-map`` and ``sweep`` to ``femmelan``'s subparsers."""
    p = command(sub, "threshold", cmd_threshold, "instability threshold of one mode: scan, then parallel bisection")
    case_arguments(p)
    p.add_argument("--mode", type=int, required=True, metavar="J", help="excited longitudinal mode j")
    _search_arguments(p)
    executor_arguments(p)
    json_argument(p, "the result")

    p = command(sub, "stability-map", cmd_stability_map, "instability thresholds of several modes (table, bar chart)")
    case_arguments(p)
    p.add_argument("--modes", default="1-10", metavar="LIST", help="modes, e.g. 1-10 or 1,3,9 (default 1-10)")
    _search_arguments(p)
    executor_arguments(p)
    p.add_argument("--csv", metavar="OUT.csv", help="write the table as CSV")
    p.add_argument("--figure", metavar="OUT.png", help="write the bar chart")
    json_argument(p, "the map")

    p = command(sub, "sweep", cmd_sweep, "run a sweep file: grid over case keys x variants; table and figures")
    p.add_argument("sweep", help="sweep file (TOML), e.g. cases/sensitivity.toml")
    p.add_argument("-o", "--output", metavar="DIR", help="output directory (default: <sweep name>-sweep)")
    executor_arguments(p)
    p.add_argument("--no-figures", action="store_true", help="write no figure")
    json_argument(p, "the table")


def _search_arguments(p: argparse.ArgumentParser) -> None:
    from ..defaults import THRESHOLD_RANGE as DEFAULT_RANGE, THRESHOLD_SCAN as DEFAULT_SCAN

    p.add_argument("--solver", choices=("fe", "modal"), help="solver (default: the case's solver.kind)")
    default_range = f"{DEFAULT_RANGE[0]:g}:{DEFAULT_RANGE[1]:g}"
    p.add_argument("--range", dest="amplitude_range", metavar="LO:HI", default=default_range,
                   help=f"amplitude range [m] of the scan (default {default_range})")
    p.add_argument("--tol", type=float, default=0.01, help="width of the final bracket [m] (default 0.01)")
    p.add_argument("--scan", type=int, default=DEFAULT_SCAN, metavar="N",
                   help=f"points of the coarse scan, ends included (default {DEFAULT_SCAN})")
    p.add_argument("--points-per-round", type=int, metavar="P",
                   help="amplitudes per bisection round, run in parallel (default: the workers)")
    p.add_argument("--no-slack", action="store_true",
                   help="skip the search for the amplitude at which the hangers first slacken (MODEL.md §7; its "
                        "bisection runs); whether the run at a_th had slack hangers is still reported")


# ---------------------------------------------------------------- argument parsing

def parse_range(text: str) -> tuple[float, float]:
    """``"LO:HI"`` -> (lo, hi) with 0 < lo < hi, finite; ValueError otherwise."""
    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"{text!r} must look like LO:HI, e.g. 0.25:10")
    try:
        lo, hi = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"{text!r} must look like LO:HI with numbers, e.g. 0.25:10") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"{text!r} must have 0 < LO < HI")
    return lo, hi


def parse_modes(text: str) -> list[int]:
    """``"1-10"``, ``"1,3,9"``, ``"1-4,9"`` -> sorted distinct modes >= 1; ValueError otherwise."""
    modes: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                if a > b:
                    raise ValueError
                modes.update(range(a, b + 1))
            else:
                modes.add(int(part))
        except ValueError:
            raise ValueError(f"{text!r} must be modes like 1-10 or 1,3,9") from None
    if not modes or min(modes) < 1:
        raise ValueError(f"{text!r}: modes must be >= 1")
    return sorted(modes)


def _search_setup(args):
    """The case (with --solver) and the search parameters, all checked before any run."""
    case = load_with_solver(args)
    try:
        lo, hi = parse_range(args.amplitude_range)
    except ValueError as err:
        raise UsageError(f"--range {err}") from None
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise UsageError(f"--tol {args.tol!r} is not allowed: must be a number > 0")
    if args.scan < 2:
        raise UsageError(f"--scan {args.scan!r} is not allowed: must be >= 2")
    return case, lo, hi


def _map_line(result) -> str:
    return "".join("U" if v else "." for _, v in result.scan)


def _intervals(ivs) -> str:
    return ", ".join(f"[{a:g}, {b:g}]" for a, b in ivs) or "none"


def _describe(case) -> str:
    if case.solver.kind == "modal":
        s = case.solver
        return f"modal {s.modes_w} + {s.modes_theta} modes"
    return f"FE, {case.mesh.elements} elements, dt = {case.time.dt:g} s"


def _print_threshold(r, case) -> None:
    if r.status == "found":
        head = (f"threshold a_th = {r.threshold:.6g} m: bracket [{r.bracket[0]:.6g}, {r.bracket[1]:.6g}] m "
                f"(stable, unstable), width <= {r.tol:g} m after {r.rounds} rounds of {r.points_per_round}")
    elif r.status == "stable on the range":
        head = f"no threshold: stable at every scanned amplitude up to {r.hi:g} m"
    else:
        head = f"no threshold: already unstable at {r.lo:g} m (lower the range)"
    print(f"mode {r.mode} ({_describe(case)}, T = {case.time.t_end:g} s): {head}")
    print(f"scan {r.lo:g}..{r.hi:g} m, {r.n_scan} points (U unstable): {_map_line(r)}")
    print(f"unstable intervals of the scan: {_intervals(r.unstable_intervals)}; tongues (closed above): "
          f"{_intervals(r.tongues)}")
    print(f"stable windows above a_th: {_intervals(r.stable_windows)}; sustained onset: "
          f"{'none' if r.sustained_onset is None else format(r.sustained_onset, 'g') + ' m'}")
    made = sum(1 for s in r.runs if not s.get("cached"))
    print(f"runs: {r.n_evaluations} evaluations, {made} made, {r.n_evaluations - made} from the cache; "
          f"wall time {r.wall_time:.1f} s")
    for line in _slack_lines(r):
        print(line)
    if r.failed:
        print(f"warning: {len(r.failed)} runs failed and count as unstable: a = "
              + ", ".join(f"{a:g}" for a in r.failed) + " m", file=sys.stderr)


def _slack_lines(r) -> list[str]:
    """What a threshold result says about the hangers (MODEL.md §7)."""
    lines, sl = [], r.slack
    if sl is not None:
        if sl.status == "found":
            text = (f"hangers slack from a = {sl.threshold:.6g} m: bracket [{sl.bracket[0]:.6g}, "
                    f"{sl.bracket[1]:.6g}] m (taut, slack) after {sl.rounds} rounds")
        elif sl.status == "taut on the range":
            text = f"hangers taut at every scanned amplitude up to {sl.hi:g} m"
        else:
            text = f"hangers already slack at {sl.lo:g} m"
        lines.append(f"validity: {text}; scan (S slack): {''.join('S' if v else '.' for _, v in sl.scan)}")
    if r.slack_at_threshold:
        lines.append(f"the threshold lies in the slack regime: the run at a_th had slack hangers from t = "
                     f"{r.first_slack_time_at_threshold:.4g} s; there the inextensible-hanger model does not hold")
    elif r.slack_at_threshold is not None:
        lines.append("the run at a_th kept its hangers taut until it stopped: the inextensible-hanger model holds "
                     "at the threshold")
    return lines


# ---------------------------------------------------------------- commands

def cmd_threshold(args) -> int:
    from ..studies.threshold import threshold
    from ..case import CaseError

    case, lo, hi = _search_setup(args)
    kind = check_execution(args)
    if args.mode < 1:
        raise UsageError(f"--mode {args.mode!r} is not allowed: must be >= 1")
    try:
        case.with_values(initial={"mode": args.mode})
    except CaseError as err:
        raise UsageError(f"--mode {args.mode}: {err}") from None
    cache = run_cache(args)
    with executor(kind, args) as ex:
        result = threshold(case, args.mode, lo, hi, tol=args.tol, n_scan=args.scan, executor=ex, cache=cache,
                           points_per_round=args.points_per_round, slack=not args.no_slack)
    if args.json:
        data = result.as_dict()
        data.update({"case": case.name, "solver_settings": _describe(case), "executor": kind,
                     "workers": args.workers, "cache": str(cache.directory) if cache else None})
        print_json(data)
    else:
        _print_threshold(result, case)
    return EXIT_OK


def cmd_stability_map(args) -> int:
    from ..case import CaseError
    from ..plot.studies import stability_map_figure
    from ..studies.threshold import stability_map

    case, lo, hi = _search_setup(args)
    kind = check_execution(args)
    try:
        modes = parse_modes(args.modes)
    except ValueError as err:
        raise UsageError(f"--modes {err}") from None
    for m in modes:
        try:
            case.with_values(initial={"mode": m})
        except CaseError as err:
            raise UsageError(f"--modes: mode {m}: {err}") from None
    figure = figure_path(args.figure, "--figure")
    if args.csv is not None and not Path(args.csv).parent.exists():
        raise UsageError(f"--csv: directory {str(Path(args.csv).parent)!r} does not exist")
    cache = run_cache(args)
    with executor(kind, args) as ex:
        smap = stability_map(case, modes, lo, hi, tol=args.tol, n_scan=args.scan, executor=ex, cache=cache,
                             points_per_round=args.points_per_round, slack=not args.no_slack)
    data = smap.as_dict()
    data.update({"case": case.name, "solver_settings": _describe(case), "executor": kind})
    if args.csv is not None:
        data["csv"] = str(smap.write_csv(args.csv))
    save_figure(data, figure, lambda: stability_map_figure(
        smap, title=f"{case.name}: instability thresholds ({_describe(case)})"), dpi=110)
    if args.json:
        print_json(data)
        return EXIT_OK
    print(f"instability thresholds of {case.name!r} ({_describe(case)}, T = {case.time.t_end:g} s), scan "
          f"{lo:g}..{hi:g} m in {args.scan} points, tolerance {args.tol:g} m")
    print(f"{'mode':>4s} {'a_th [m]':>9s} {'stable [m]':>10s} {'sustained':>9s} {'slack [m]':>9s} "
          f"{'at a_th':>7s}  scan (U unstable)")
    for m, r in sorted(smap.results.items()):
        th = "-" if r.threshold is None else f"{r.threshold:.4f}"
        st = "-" if r.bracket[0] is None else f"{r.bracket[0]:.4f}"
        so = "-" if r.sustained_onset is None else f"{r.sustained_onset:g}"
        sa = "-" if r.slack_amplitude is None else f"{r.slack_amplitude:.4f}"
        at = {None: "-", True: "SLACK", False: "taut"}[r.slack_at_threshold]
        print(f"{m:4d} {th:>9s} {st:>10s} {so:>9s} {sa:>9s} {at:>7s}  {_map_line(r)}")
    if any(r.slack_at_threshold for r in smap.results.values()):
        print("SLACK: the run at a_th had slack hangers (MODEL.md §7): the inextensible-hanger model does not hold "
              "at that threshold")
    print(f"wall time {smap.wall_time:.1f} s")
    for key in ("csv", "figure"):
        if key in data:
            print(f"{key}: {data[key]}")
    return EXIT_OK


def cmd_sweep(args) -> int:
    from ..studies.sweep import SweepError, load_sweep, run_sweep

    try:
        sweep = load_sweep(args.sweep)
    except SweepError as err:
        raise UsageError(str(err)) from None
    kind = check_execution(args)
    out = Path(args.output) if args.output else None
    if out is not None and out.exists() and not out.is_dir():
        raise UsageError(f"-o {str(out)!r} exists and is not a directory")
    if out is not None and not out.parent.exists():
        raise UsageError(f"-o: directory {str(out.parent)!r} does not exist")
    cache = run_cache(args)
    with executor(kind, args) as ex:
        result = run_sweep(sweep, out, ex, cache, figures=not args.no_figures)
    if args.json:
        print_json({**result.as_dict(), "sweep": sweep.name, "executor": kind})
        return EXIT_OK
    keys = list(sweep.grid)
    print(f"sweep {sweep.name!r}: {len(result.rows)} runs ({result.as_dict()['runs_made']} made), "
          f"{result.wall_time:.1f} s")
    print(f"{'variant':20s} " + " ".join(f"{k:>18s}" for k in keys) + f" {'verdict':>8s} {'max growth':>10s} "
          f"{'hangers':>7s}")
    for r in result.rows:
        g = "-" if r["max_growth"] is None else f"{r['max_growth']:.3g}"
        verdict = "FAILED" if r["failed"] else "UNSTABLE" if r["unstable"] else "stable"
        hangers = {None: "-", True: "SLACK", False: "taut"}[r.get("hangers_slack")]
        print(f"{r['variant'][:20]:20s} " + " ".join(f"{str(r[k]):>18s}" for k in keys) + f" {verdict:>8s} {g:>10s} "
              f"{hangers:>7s}")
    print(f"table: {result.csv} and {result.hdf5}")
    for p in result.figures:
        print(f"figure: {p}")
    return EXIT_OK
