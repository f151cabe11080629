"""The static problem: ``femmelan static`` (deflection theory under the case's constant loads,
optionally an influence line of a moving load)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from .common import (EXIT_FAILED, EXIT_OK, UsageError, case_arguments, command, figure_path, json_argument, load,
                     print_json)

__all__ = ["add_parsers", "cmd_static"]


def add_parsers(sub) -> None:
    """Add ``static`` to ``femmelan``'s subparsers."""
    from ..defaults import INFLUENCE_QUANTITIES as QUANTITIES

    p = command(sub, "static", cmd_static,
                "static equilibrium under the case's time-independent loads (Newton with load increments)")
    case_arguments(p)
    p.add_argument("-o", "--output", metavar="OUT.h5", help="write /static/... (fields, loads, increments) to OUT.h5")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--figure", metavar="FIG.png", help="deflection and rotation along the span (and the influence line)")
    p.add_argument("--increments", type=int, default=4, help="initial number of load increments (default 4)")
    g = p.add_argument_group("influence line")
    g.add_argument("--influence", choices=sorted(QUANTITIES),
                   help="move a short patch load across the span and tabulate this quantity")
    g.add_argument("--load", type=float, metavar="P", help="total load of the moving patch [N] (with --influence)")
    g.add_argument("--width", type=float, metavar="M", help="its length [m] (default L/100)")
    g.add_argument("--eccentricity", type=float, default=0.0, metavar="E", help="its lateral position e [m] (default 0)")
    g.add_argument("--points", type=int, default=41, help="positions across the span (default 41)")
    json_argument(p, "the results")


def _lines(s: dict, increments, wall: float) -> list[str]:
    its = sum(i.iterations for i in increments)
    steps = ", ".join(f"{i.factor:.4g}{'' if i.converged else ' (rejected)'}" for i in increments) or "none (no load)"
    return [
        f"load increments: {steps}; {its} Newton iterations, {wall * 1e3:.1f} ms",
        f"w_mid = {s['w_mid']:.6g} m; w_max = {s['w_max']:.6g} m at x = {s['x_w_max']:.6g} m; "
        f"w_min = {s['w_min']:.6g} m at x = {s['x_w_min']:.6g} m (downward positive)",
        f"theta_maxabs = {s['theta_maxabs']:.6g} rad at x = {s['x_theta_maxabs']:.6g} m; theta_mid = "
        f"{s['theta_mid']:.6g} rad",
        f"cable tension increments (A Ec/Lc) Gamma: {s['tension_increment_plus']:.6g} N (+), "
        f"{s['tension_increment_minus']:.6g} N (-)",
        f"hangers (MODEL.md section 7): min T = {s['T_plus_min']:.6g} N (+), {s['T_minus_min']:.6g} N (-); "
        f"min h = {s['h_plus_min']:.6g} N/m at {s['x_h_plus_min']:.6g} m (+), {s['h_minus_min']:.6g} N/m at "
        f"{s['x_h_minus_min']:.6g} m (-): {'valid' if s['valid'] else 'NOT VALID (slack hanger or cable)'}",
    ]


def cmd_static(args) -> int:
    from ..integrators.equilibrium import EquilibriumError
    from ..static import influence_line, save_static, solve_static

    case = load(args)
    if args.increments < 1:
        raise UsageError(f"--increments {args.increments!r} is not allowed: must be >= 1")
    if (args.influence is None) != (args.load is None):
        raise UsageError("--influence and --load go together: the quantity and the moving load [N]")
    if args.load is not None and not math.isfinite(args.load):
        raise UsageError(f"--load {args.load!r} is not allowed: must be a finite number of N")
    L, ell = case.bridge.L, case.bridge.ell
    if args.width is not None and not 0 < args.width < L:
        raise UsageError(f"--width {args.width!r} is not allowed: must be in (0, L) = (0, {L:g}) m")
    if abs(args.eccentricity) > ell:
        raise UsageError(f"--eccentricity {args.eccentricity!r} is not allowed: must be in [-ell, ell] = "
                         f"[{-ell:g}, {ell:g}] m")
    if args.points < 2:
        raise UsageError(f"--points {args.points!r} is not allowed: must be >= 2")
    output = Path(args.output) if args.output else None
    if output is not None:
        if output.exists() and not args.force:
            raise UsageError(f"output file {str(output)!r} exists: pass --force to replace it, or -o another path")
        if not output.parent.is_dir():
            raise UsageError(f"output directory {str(output.parent)!r} does not exist")
    figure = figure_path(args.figure, "--figure")
    try:
        result = solve_static(case, increments=args.increments)
        line = (influence_line(case, args.influence, args.load, points=args.points, width=args.width,
                               e=args.eccentricity) if args.influence else None)
    except EquilibriumError as err:
        print(f"femmelan static: {err}", file=sys.stderr)
        return EXIT_FAILED
    data = result.as_dict()
    if line is not None:
        data["influence"] = line.as_dict()
    if output is not None:
        save_static(output, result, line, overwrite=args.force)
        data["output"] = str(output)
    if figure is not None:
        from ..io.static import read_static
        from ..plot.static import static_figure

        static_figure(read_static(output) if output else _as_file_data(result, line), title=case.name).savefig(figure)
        data["figure"] = str(figure)
    if args.json:
        print_json(data)
        return EXIT_OK
    print(f"static equilibrium of {case.name!r}: {len(result.loads)} time-independent loads, "
          f"{result.model.space.n_elements} elements")
    for text in _lines(result.summary, result.increments, result.wall_time):
        print(text)
    if line is not None:
        print(f"influence line of {line.quantity} [{line.unit}] for {line.load:g} N on {line.width:g} m "
              f"(base value {line.base:.6g}):")
        print(f"{'position [m]':>13s} {line.quantity:>14s}")
        for xp, v in zip(line.positions, line.values):
            print(f"{xp:13.2f} {v:14.6g}")
    for key in ("output", "figure"):
        if key in data:
            print(f"{key}: {data[key]}")
    return EXIT_OK


def _as_file_data(result, line) -> dict:
    """What :func:`~femmelan.io.static.read_static` would give for ``result`` (a figure without a file)."""
    import tempfile

    from ..io.static import read_static
    from ..static import save_static

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "static.h5"
        save_static(path, result, line)
        return read_static(path)
