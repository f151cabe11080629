"""The commands on single runs and result files: ``run``, ``modes``, ``plot``, ``info``, ``schemes``."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .common import EXIT_FAILED, EXIT_OK, UsageError, case_arguments, command, json_argument, load, print_json
from .common import result_file as _open

__all__ = ["add_parsers", "cmd_run", "cmd_modes", "cmd_plot", "cmd_info", "cmd_schemes", "ProgressBar"]


def add_parsers(sub) -> None:
    """Add ``run``, ``modes``, ``plot``, ``info`` and ``schemes`` to ``femmelan``'s subparsers."""
    p = command(sub, "run", cmd_run, "run a case and write its HDF5 (+ XDMF) output")
    case_arguments(p)
    p.add_argument("-o", "--output", help="output HDF5 file (default: <case name>.h5 in the current directory)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--restart", metavar="OUT.h5",
                   help="continue the killed or failed run recorded in OUT.h5 (same case), appending to it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    json_argument(p, "the summary")

    p = command(sub, "modes", cmd_modes, "linearized natural frequencies at rest")
    case_arguments(p)
    p.add_argument("--vertical", type=int, default=10, help="number of vertical modes to list (default 10)")
    p.add_argument("--torsional", type=int, default=4, help="number of torsional modes to list (default 4)")
    json_argument(p, "the table")

    p = command(sub, "plot", cmd_plot, "figures (PNG) from a result file")
    p.add_argument("result", help="HDF5 result file written by `femmelan run`")
    p.add_argument("-d", "--directory", help="where to write the PNGs (default: beside the result)")

    p = command(sub, "info", cmd_info, "what a result file holds")
    p.add_argument("result", help="HDF5 result file written by `femmelan run`")
    json_argument(p)

    p = command(sub, "schemes", cmd_schemes, "list the time integrators")
    json_argument(p)


class ProgressBar:
    """A tqdm bar over simulated time with steps per second and ETA (an observer of rows)."""

    every_step = False

    def __init__(self, enabled: bool = True, every: float = 0.5):
        self.enabled, self.every = enabled, every

    def start(self, run):
        from tqdm import tqdm

        self.bar = tqdm(total=round(run.n_steps * run.dt, 6), disable=not self.enabled, desc="simulated",
                        bar_format="{desc}: {n:.1f}/{total:.1f} s |{bar}| {elapsed}<{remaining}{postfix}",
                        file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
        self.t_shown = 0.0
        self.n_steps = run.n_steps

    def update(self, state, row):
        if state.t - self.t_shown >= self.every or state.step == self.n_steps:
            self.bar.update(state.t - self.t_shown)
            self.t_shown = state.t
            elapsed = self.bar.format_dict["elapsed"]
            if elapsed > 0:
                self.bar.set_postfix_str(f", {state.step / elapsed:.0f} steps/s", refresh=False)
        return False

    def finish(self, status, summary):
        self.bar.close()


def _format_summary(result) -> str:
    from ..monitors.validity import describe as describe_validity

    s = result.stability
    x = result.extra
    modal = x.get("solver") == "modal"
    how = (f"modal {x['modes_w']} + {x['modes_theta']} modes, {x['method']}, rtol = {x['rtol']:g}, "
           f"atol = {x['atol']:g}; output on {x['elements']} elements" if modal
           else f"{x['elements']} elements, dt = {x['dt']:g} s, {x['scheme']}")
    lines = [f"status: {result.status}",
             f"simulated: {result.t_final:g} s in {result.steps} {'adaptive ' if modal else ''}steps ({how})"]
    w = s.get("max_abs_w_modal", [])
    th = s.get("max_abs_theta_modal", [])
    if w:
        k = max(range(len(w)), key=lambda i: w[i])
        lines.append(f"largest |w_k|: {w[k]:.4g} m (k = {k + 1});  " +
                     " ".join(f"{v:.3g}" for v in w[:10]) + " m for k = 1..10")
    if th:
        k = max(range(len(th)), key=lambda i: th[i])
        lines.append(f"largest |theta_k|: {th[k]:.4g} rad (k = {k + 1});  " +
                     " ".join(f"{v:.3g}" for v in th[:4]) + " rad for k = 1..4")
    verdict = "UNSTABLE" if s.get("unstable") else "stable"
    onset = [f"theta_{k + 1} at {t:.2f} s" for k, t in enumerate(s.get("onset", [])) if t is not None]
    lines.append(f"torsional stability (max |theta_k| >= {s['level']:.3g} rad within the horizon): {verdict}"
                 + (f" ({', '.join(onset)})" if onset else ""))
    if s.get("fastest_mode") is not None and s.get("fastest_growth") is not None:
        t = s.get("fastest_onset")
        lines.append(f"fastest torsional mode of the {len(th)} projected: k = {s['fastest_mode']}, growth "
                     f"{s['fastest_growth']:.4g}" + (f", onset {t:.2f} s" if t is not None else ""))
    lines.append(describe_validity(result.validity))
    e = result.energy
    if e:
        lines.append(f"energy: E(0) = {e['initial']:.6g} J, drift {e['relative_drift']:+.3e} (relative), "
                     f"largest deviation {e['max_relative_deviation']:.3e}")
        if "balance" in e:
            lines.append(f"energy balance: dissipated D = {e['dissipated']:.6g} J, external work W = "
                         f"{e['external_work']:.6g} J, E + D - W - E(0) = {e['relative_balance']:+.3e} of "
                         f"{e['balance_scale']:.4g} J (largest {e['max_relative_balance']:.3e})")
    if modal:
        lines.append(f"RHS evaluations: {x['rhs_evaluations']}, {x['rhs_evaluations'] / max(result.steps, 1):.2f} "
                     "per step")
    else:
        mean = result.newton_iterations / max(result.steps, 1)
        lines.append(f"Newton: {result.newton_iterations} iterations, {mean:.2f} per step, at most "
                     f"{result.max_newton_iterations}")
    lines.append(f"wall time: {result.wall_time:.2f} s ({result.steps / max(result.wall_time, 1e-9):.0f} steps/s)")
    if result.output:
        xdmf = Path(result.output).with_suffix(".xdmf")
        lines.append(f"output: {result.output}" + (f" and {xdmf}" if xdmf.exists() else ""))
    return "\n".join(lines)


def cmd_run(args) -> int:
    import numpy as np

    from ..case import CaseError
    from ..io import OutputExistsError, ResultFileError
    from ..simulation import RestartError, SimulationError, Terminated, simulate

    case = load(args)
    restart = args.restart is not None
    if restart:
        if args.force:
            raise UsageError("--restart continues OUT.h5 and --force replaces it: pass one of them")
        if args.output and Path(args.output) != Path(args.restart):
            raise UsageError(f"--restart {args.restart!r} appends to that file: -o {args.output!r} must name it "
                             "or be left out")
        output = Path(args.restart)
        if not output.is_file():
            raise UsageError(f"--restart {args.restart!r}: no such result file")
    else:
        output = Path(args.output) if args.output else Path(f"{case.name}.h5")
        if output.exists() and not args.force:
            raise UsageError(f"output file {str(output)!r} exists: pass --force to replace it, or -o another path")
        if not output.parent.is_dir():
            raise UsageError(f"output directory {str(output.parent)!r} does not exist")
        if output.is_dir():
            raise UsageError(f"output {str(output)!r} is a directory")
    progress = ProgressBar(enabled=not args.no_progress and not args.json and sys.stderr.isatty())
    try:
        # non-finite numbers are detected explicitly (Newton's status, every state, the
        # model and initial state): numpy's warnings would only add lines to stderr
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            result = simulate(case, output=output, observers=[progress] if progress.enabled else [],
                              overwrite=args.force, restart=restart)  # no bar: tqdm not even imported
    except (CaseError, ResultFileError, RestartError, OutputExistsError) as err:
        raise UsageError(" ".join(str(err).split())) from None
    except (PermissionError, IsADirectoryError, NotADirectoryError, FileNotFoundError) as err:
        raise UsageError(f"output {str(output)!r} cannot be written: {' '.join(str(err).split())}") from None
    except OSError as err:  # e.g. the disk filled up during the run: the status in the file says so
        print(f"femmelan: writing {output} failed: {' '.join(str(err).split())}", file=sys.stderr)
        return EXIT_FAILED
    except SimulationError as err:
        print(f"femmelan: {err}", file=sys.stderr)
        print(f"femmelan: output until t = {err.result.t_final:g} s kept in {output}", file=sys.stderr)
        if args.json:
            print_json(err.result.as_dict())
        return EXIT_FAILED
    except Terminated as err:
        print(f"femmelan: {err} at t = {err.result.t_final:g} s; output kept in {output}, "
              f"continue it with --restart {output}", file=sys.stderr)
        if args.json:
            print_json(err.result.as_dict())
        return 128 + err.signal
    if args.json:
        print_json(result.as_dict())
    elif result.extra.get("restart") == "nothing to continue":
        print(f"{output}: the run is already {result.status}; nothing to continue")
    else:
        if "restarted_from" in result.extra:
            print(f"restarted from step {result.extra['restarted_from']['step']} "
                  f"(t = {result.extra['restarted_from']['t']:g} s)")
        print(_format_summary(result))
    return EXIT_OK


def cmd_modes(args) -> int:
    from ..stability.frequencies import natural_modes
    from ..simulation import build_model

    case = load(args)
    if args.vertical < 0 or args.torsional < 0:
        raise UsageError("--vertical and --torsional must be >= 0")
    model = build_model(case)
    count = 2 * (args.vertical + args.torsional) + 6
    modes = natural_modes(model, count)
    table = [m for m in modes if m.kind == "vertical"][: args.vertical]
    table += [m for m in modes if m.kind == "torsional"][: args.torsional]
    rows = [{"kind": m.kind, "sine_index": m.sine_index, "omega_rad_s": m.omega, "hz": m.hz,
             "cycles_per_minute": m.cycles_per_minute, "vertical_fraction": m.vertical_fraction} for m in table]
    if args.json:
        print_json({"case": case.name, "elements": case.mesh.elements, "modes": rows})
        return EXIT_OK
    print(f"linearized natural modes at rest of {case.name!r} ({case.mesh.description})")
    print(f"{'kind':10s} {'sine k':>6s} {'f [Hz]':>9s} {'cycles/min':>11s} {'omega [rad/s]':>14s}")
    for r in rows:
        print(f"{r['kind']:10s} {r['sine_index']:6d} {r['hz']:9.4f} {r['cycles_per_minute']:11.2f} "
              f"{r['omega_rad_s']:14.5f}")
    return EXIT_OK


def cmd_plot(args) -> int:
    from ..io import ResultFileError
    from ..plot import make_figures

    _open(args.result)  # validates the file with a clear message
    if args.directory and not Path(args.directory).is_dir():
        raise UsageError(f"--directory {args.directory!r} is not a directory")
    try:
        paths = make_figures(args.result, args.directory)
    except ResultFileError as err:
        raise UsageError(str(err)) from None
    for p in paths:
        print(p)
    return EXIT_OK


def cmd_info(args) -> int:
    res = _open(args.result)
    try:
        case = res.case.to_json()
    except Exception as err:  # noqa: BLE001 - an unreadable case is reported, not fatal
        case = f"unreadable ({err})"
    times = res.time
    info = {
        "file": str(res.path),
        "size_bytes": Path(res.path).stat().st_size,
        "status": res.status,
        "femmelan_version": res.attrs.get("femmelan_version"),
        "rows": res.n_rows,
        "t_first": float(times[0]) if times.size else None,
        "t_last": float(times[-1]) if times.size else None,
        "nodes": int(res.x.size),
        "modes": {name: int(a.shape[1]) if a.ndim == 2 else 0 for name, a in res.modal.items()},
        "energy_terms": sorted(res.energy),
        "bridge": {name: {"value": v, "unit": u} for name, (v, u) in res.bridge.items()},
        "summary": res.summary,
        "case": json.loads(case) if case.startswith("{") else case,
        "restarts": int(res.attrs.get("restarts", 0)),
        "restart_history": json.loads(res.attrs.get("restart_history", "[]")),
        "rejections": res.rejections,
    }
    # what a run reports beyond the isolated-bridge defaults, when the file has it
    for key in ("validity", "load", "damping"):  # [[load]] tables and [damping] of the case
        value = res.summary.get(key, info["case"].get(key) if isinstance(info["case"], dict) else None)
        if key == "damping" and isinstance(value, dict) and not any(value.values()):
            value = None  # undamped: every coefficient zero
        if value:
            info[key] = value
    if args.json:
        print_json(info)
        return EXIT_OK
    summary = info.pop("summary")
    for key in ("file", "size_bytes", "status", "femmelan_version", "rows", "t_first", "t_last", "nodes", "modes",
                "energy_terms", "restarts"):
        print(f"{key}: {info[key]}")
    for entry in info["restart_history"]:
        print(f"  restart at {entry.get('time')}: from step {entry.get('from_step')} "
              f"({entry.get('previous_status')}) to t_end = {entry.get('t_end'):g} s")
    rejections = info["rejections"]
    print(f"rejected steps: {len(rejections)}" + (f" (first at t = {rejections[0]['t']:.6g} s: "
                                                  f"{rejections[0]['reason']})" if rejections else ""))
    print("bridge: " + ", ".join(f"{n} = {d['value']:.6g} {d['unit']}" for n, d in info["bridge"].items()))
    if summary:
        stab = summary.get("stability", {})
        print(f"unstable: {stab.get('unstable')}; wall time: {summary.get('wall_time', float('nan')):.2f} s; "
              f"energy drift: {summary.get('energy', {}).get('relative_drift', float('nan')):+.3e}")
    if "validity" in info:
        from ..monitors.validity import describe as describe_validity

        print(describe_validity(info["validity"]))
    for key in ("load", "damping"):
        if key in info:
            print(f"{key}: {json.dumps(info[key])}")
    print(f"case: {json.dumps(info['case'])}")
    return EXIT_OK


def cmd_schemes(args) -> int:
    from ..integrators import SCHEMES

    rows = [{"name": name, "order": cls.order, "conserves_energy": cls.conserves_energy,
             "dissipative": bool(cls().dissipative), "description": (cls.__doc__ or "").strip().splitlines()[0]}
            for name, cls in sorted(SCHEMES.items())]
    if args.json:
        print_json({"schemes": rows})
    else:
        for r in rows:
            print(f"{r['name']:12s} order {r['order']}  energy-conserving: {r['conserves_energy']!s:5s} "
                  f" dissipative: {r['dissipative']!s:5s}  {r['description']}")
    return EXIT_OK
