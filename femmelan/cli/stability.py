"""The linear-stability commands of ``femmelan``: ``growth`` and ``floquet``.

``femmelan growth CASE`` is the linear torsional criterion of a case
(:func:`femmelan.stability.growth.growth`); ``femmelan floquet CASE --mode J`` (or
``--modes 1-10``) the stability chart of the periodic vertical orbits
(:func:`femmelan.stability.chart.floquet_chart`).
"""

from __future__ import annotations

import math
import sys

from .common import (EXIT_FAILED, EXIT_OK, UsageError, case_arguments, figure_path, json_argument, load,
                     load_with_solver, print_json)

__all__ = ["add_parsers", "cmd_growth", "cmd_floquet", "parse_amplitudes"]


def parse_amplitudes(text: str) -> tuple[float, float]:
    """``"LO:HI"`` -> (lo, hi) with 0 <= lo < hi, finite; ValueError otherwise (amplitudes in m)."""
    parts = text.split(":")
    try:
        if len(parts) != 2:
            raise ValueError
        lo, hi = (float(x) for x in parts)
    except ValueError:
        raise ValueError(f"{text!r} is not allowed: must look like LO:HI with numbers, e.g. 0:10") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"{text!r} is not allowed: must have 0 <= LO < HI (m), finite")
    return lo, hi


def add_parsers(sub) -> None:
    """Add ``growth`` and ``floquet`` to ``femmelan``'s subparsers."""
    from ..defaults import CHART as DEFAULTS, WORST_MODES as DEFAULT_WORST_MODES

    p = sub.add_parser("growth", help="linear torsional criterion: growth of θ along the case's vertical motion "
                                      "(worst case over unit-energy data, fastest mode)")
    p.set_defaults(handler=cmd_growth)
    case_arguments(p)
    p.add_argument("--worst-modes", default=str(DEFAULT_WORST_MODES), metavar="M",
                   help=f"torsional modes spanning the worst-case data, or 'all' (default {DEFAULT_WORST_MODES})")
    json_argument(p, "the result")

    p = sub.add_parser("floquet", help="stability chart: Floquet multipliers of the periodic vertical orbits of a "
                                       "mode, tongues in the amplitude")
    p.set_defaults(handler=cmd_floquet)
    case_arguments(p)
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--mode", type=int, metavar="J", help="vertical mode j")
    which.add_argument("--modes", metavar="LIST", help="several modes, e.g. 1-10 or 1,3,9")
    default_range = f"{DEFAULTS['lo']:g}:{DEFAULTS['hi']:g}"
    p.add_argument("--range", dest="amplitude_range", default=default_range, metavar="LO:HI",
                   help=f"amplitude range [m] (default {default_range})")
    p.add_argument("--points", type=int, default=DEFAULTS["points"], metavar="N",
                   help=f"scan points, ends included (default {DEFAULTS['points']})")
    p.add_argument("--tol", type=float, default=DEFAULTS["tol"],
                   help=f"unstable when the spectral radius exceeds 1 + TOL (default {DEFAULTS['tol']:g})")
    p.add_argument("--xtol", type=float, default=DEFAULTS["xtol"],
                   help=f"width of the final bracket of each edge [m] (default {DEFAULTS['xtol']:g})")
    p.add_argument("--steps", type=int, default=DEFAULTS["steps"],
                   help=f"time steps per period of the orbits (even, default {DEFAULTS['steps']})")
    p.add_argument("--solver", choices=("fe", "modal"), help="solver (default: the case's solver.kind)")
    p.add_argument("--threshold-only", action="store_true",
                   help="stop the scan at the first unstable point (the threshold and the edges below it)")
    p.add_argument("--workers", type=int, default=1, metavar="N", help="modes in parallel processes (default 1)")
    p.add_argument("--figure", metavar="OUT.png", help="write the chart (Ince–Strutt style)")
    json_argument(p, "the chart(s)")


def _fmt(v, spec: str = ".4g") -> str:
    return "-" if v is None else format(v, spec)


def cmd_growth(args) -> int:
    from ..case import CaseError
    from ..stability.growth import GrowthError, growth

    case = load(args)
    worst = args.worst_modes if args.worst_modes == "all" else None
    if worst is None:
        try:
            worst = int(args.worst_modes)
        except ValueError:
            raise UsageError(f"--worst-modes {args.worst_modes!r} is not allowed: must be an integer >= 1 or 'all'") \
                from None
    try:
        result = growth(case, worst_modes=worst)
    except CaseError as err:
        raise UsageError(str(err)) from None
    except GrowthError as err:
        print(f"femmelan growth: {err}", file=sys.stderr)
        return EXIT_FAILED
    data = result.as_dict()
    if args.json:
        print_json(data)
        return EXIT_OK
    print(f"linear criterion of {case.name!r}: mode {result.mode}, a = {result.amplitude:g} m, horizon "
          f"{result.horizon:g} s, level {result.level:.3g} rad ({case.stability.factor:g} x {result.theta0:.3g}); "
          f"torsion propagated by {result.scheme}")
    print(f"{'k':>3s} {'growth':>10s} {'onset [s]':>10s}")
    for k, (g, t) in enumerate(zip(result.growth, result.onset), start=1):
        print(f"{k:>3d} {g:>10.4g} {_fmt(t, '.3f'):>10s}")
    print(f"verdict: {'UNSTABLE' if result.unstable else 'stable'}")
    s = result.worst_shape
    print(f"worst case over unit-energy data (first {result.worst_modes} torsional modes): growth "
          f"{result.worst_growth:.4g} at {result.worst_time:g} s, mostly torsional sine {s['dominant_mode']} "
          f"({100 * s['dominant_share']:.0f} % of its energy)")
    print(f"fastest torsional mode of all {len(result.all_growth)}: k = {result.fastest_mode}, growth "
          f"{result.fastest_growth:.4g}, onset {_fmt(result.fastest_onset, '.3f')} s")
    print(f"wall time {result.wall_time:.2f} s ({result.steps} steps)")
    return EXIT_OK


def _print_chart(c: dict) -> None:
    detail = ", ".join(f"[{t['lo']:.4g}, {t['hi']:.4g}] {t['kind']} (rho <= {t['rho_max']:.4g})"
                       f"{' open' if t['open_lo'] or t['open_hi'] else ''}" for t in c["tongue_details"]) or "none"
    print(f"mode {c['mode']} ({c['solver']}, {c['steps']} steps per period, linear period "
          f"{c['linear_period']:.6g} s): threshold {_fmt(c['threshold'], '.5g')} m; tongues: {detail}")
    if c["gaps"]:
        print(f"  no orbit on {', '.join(f'[{a:.4g}, {b:.4g}]' for a, b in c['gaps'])} m (the branch is lost at "
              f"{_fmt(c['branch_end'], '.5g')} m)")
    print(f"  {len(c['orbits'])} orbits, hanger slack at {c['hanger_slack']:.3g} m, {c['wall_time']:.2f} s")


def cmd_floquet(args) -> int:
    from ..case import CaseError
    from ..stability.chart import floquet_chart, stability_chart

    case = load_with_solver(args)
    try:
        lo, hi = parse_amplitudes(args.amplitude_range)
    except ValueError as err:
        raise UsageError(f"--range {err}") from None
    if args.modes is not None:
        from .thresholds import parse_modes

        try:
            modes = parse_modes(args.modes)
        except ValueError as err:
            raise UsageError(f"--modes {err}") from None
    else:
        modes = [args.mode]
    if args.workers < 1:
        raise UsageError(f"--workers {args.workers!r} is not allowed: must be >= 1")
    figure = figure_path(args.figure, "--figure")
    kwargs = dict(lo=lo, hi=hi, points=args.points, tol=args.tol, xtol=args.xtol, steps=args.steps,
                  threshold_only=args.threshold_only)
    try:
        if len(modes) == 1 or args.workers == 1:
            charts = stability_chart(case, modes, **kwargs) if len(modes) > 1 else \
                [floquet_chart(case, modes[0], **kwargs).as_dict()]
        else:
            from ..studies.executors import make_executor

            with make_executor("process", min(args.workers, len(modes))) as ex:
                charts = stability_chart(case, modes, map=ex.map, **kwargs)
    except CaseError as err:
        raise UsageError(" ".join(str(err).split())) from None
    data = charts[0] if args.mode is not None else {"case": case.name, "charts": charts}
    if figure is not None:
        from ..plot.stability import chart_figure

        chart_figure(charts, title=f"{case.name}: torsional stability of the vertical orbits").savefig(figure, dpi=150)
        data["figure"] = str(figure)
    if args.json:
        print_json(data)
        return EXIT_OK
    for c in charts:
        _print_chart(c)
    if figure is not None:
        print(f"figure: {figure}")
    return EXIT_OK

