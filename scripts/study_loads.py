"""Study: live loads, damping and driven motion of the Tacoma case (issue 13, docs/loads.md).

    python scripts/study_loads.py [--parts static,influence,resonance,threshold,...] [--workers 2] [--out docs/loads]

Parts (results in ``<out>/<part>.json``; docs/loads.md quotes them):

- ``static``: equilibria at N = 128 under the live loads of physical_data.md §3 (HL-93
  lanes full and half span, one eccentric lane, Eurocode LM1 as a heavy check), each
  with the linearized deflection theory 𝕂₀ U = f beside it; the figures of the first
  three cases;
- ``influence``: influence lines of w_mid and θ_max for the LM1 tandem (6e5 N on 8.5 m)
  moved across the span, on the axis and at e = 2 m;
- ``resonance``: steady amplitude of w̄₉ under the modal load p₀ sin(9πx/L) sin(2πft),
  p₀ = 100 N/m, with ζ = 0.5 % (cases/driven9.toml), at frequencies around f₉; each run
  260 s, the amplitude fitted over the last 30 s (a cos + b sin + c at the forcing
  frequency), against the single-mode formula of the linearized mode 9;
- ``threshold``: the forcing amplitude p at which the driven mode 9 turns torsional
  (cases/driven9.toml: criterion of MODEL.md §5 on the seed of 1e-5 rad, 120 s): a scan
  and a bisection with femmelan's scan_and_bisect, the runs through the run cache;
- ``driven``: the histories w̄₉, w̄₁, |θ̄₁| of the driven case at three forcing amplitudes
  (below, at and above the threshold of ``threshold``), figure ``driven.png``;
- ``classical``: the classical deflection theory (femmelan/studies/deflection.py: constant H,
  ξ = 1, sine series) beside the nonlinear and linearized FE solutions of ``static``, with the
  series' convergence in the number of sines, figure ``classical.png``;
- ``backbone``: the frequency of the free undamped mode 9 against its amplitude (N = 64);
- ``threshold_frequency``: the driven threshold p_th at the forcing frequencies f₉·``--factors``
  (120 s), and the peak |w̄₉| of the run just above each threshold, figure
  ``threshold_frequency.png``;
- ``threshold_horizon``: the driven threshold at f₉·``--horizon-factors`` (default f₉) with each of
  ``--horizons`` (default 240 s) as the run's end and the criterion's horizon.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from femmelan.case import load_case
from femmelan.io import open_result, to_json

ROOT = Path(__file__).resolve().parents[1]
DRIVEN = ROOT / "cases" / "driven9.toml"
STATIC_CASES = {  # name -> overrides of the Tacoma case (physical_data.md §3)
    "full span, two HL-93 lanes": ["load.0.p=18680.0"],
    "half span, two HL-93 lanes": ["load.0.p=18680.0", "load.0.x1=426.72"],
    "one lane at e = 2 m": ["load.0.p=9340.0", "load.0.e=2.0"],
    "Eurocode LM1 UDL, full span": ["load.0.p=34500.0"],
}
KEYS = ("w_mid", "w_max", "x_w_max", "w_min", "x_w_min", "theta_maxabs", "x_theta_maxabs",
        "tension_increment_plus", "tension_increment_minus", "T_plus_min", "h_min", "valid")


def part_static(out: Path) -> dict:
    from femmelan.io.static import read_static
    from femmelan.plot.static import static_figure
    from femmelan.static import linearized, save_static, solve_static, static_summary

    rows = []
    for i, (name, sets) in enumerate(STATIC_CASES.items()):
        case = load_case(ROOT / "cases" / "tacoma.toml", sets)
        solve_static(case)  # compile
        res = solve_static(case)
        lin = static_summary(res.model, linearized(res.model))
        rows.append({"case": name, "overrides": sets, "wall_time": res.wall_time,
                     "increments": len(res.increments), "newton_iterations": sum(x.iterations for x in res.increments),
                     "nonlinear": {k: res.summary[k] for k in KEYS}, "linear": {k: lin[k] for k in KEYS}})
        if i < 3:
            path = save_static(out / f"static_{i}.h5", res, overwrite=True)
            static_figure(read_static(path), title=name).savefig(out / f"static_{i}.png")
            path.unlink()
        print(f"{name}: w_mid {res.summary['w_mid']:.4f} m (linear {lin['w_mid']:.4f}), w_max "
              f"{res.summary['w_max']:.4f} (linear {lin['w_max']:.4f}), theta {res.summary['theta_maxabs']:.4g}")
    return {"elements": 128, "cases": rows}


def _classical_loads(case) -> list[tuple[float, float, float, float]]:
    """The case's static loads as ``(p [N/m], x0 [m], x1 [m], e [m])`` patches of the classical theory."""
    from femmelan.static import static_loads

    L = case.bridge.L
    loads = []
    for ld in static_loads(case):
        if ld.shape != "uniform":
            raise ValueError("the classical series here takes uniform patches only")
        loads.append((ld.p * math.cos(ld.phase), ld.x0, ld.end(L), ld.e))
    return loads


CLASSICAL_KEYS = ("w_mid", "w_max", "x_w_max", "w_min", "x_w_min", "theta_maxabs", "x_theta_maxabs",
                  "tension_increment_plus", "tension_increment_minus")


def part_classical(out: Path) -> dict:
    """The classical deflection theory (femmelan/studies/deflection.py: H constant, ξ = 1) and
    Melan's nonlinear one (H + h± on the deflection, with and without the second-order stretch)
    beside the FE's nonlinear and linearized static solutions (N = 128) for the loads of
    ``static``; the series' convergence in the number of sines; figure ``classical.png``."""
    from matplotlib.figure import Figure

    from femmelan.static import linearized, solve_static, static_summary
    from femmelan.studies.deflection import (ClassicalBridge, deflection_series, deflection_summary,
                                             melan_series, series_values)

    rows = []
    fig = Figure(figsize=(8, 8), layout="constrained", dpi=110)
    axes = fig.subplots(len(STATIC_CASES), 1, sharex=True)
    for ax, (name, sets) in zip(axes, STATIC_CASES.items()):
        case = load_case(ROOT / "cases" / "tacoma.toml", sets)
        res = solve_static(case)
        U_lin = linearized(res.model)
        lin = static_summary(res.model, U_lin)
        K0 = res.model.tangent(np.zeros(res.model.space.n_dofs))  # b₀± = ∂Γ±/∂U at rest (rank-two rows)
        lin["tension_increment_linear_plus"], lin["tension_increment_linear_minus"] = \
            (float(v) for v in res.model.kc * (K0.b @ U_lin))
        cb = ClassicalBridge.from_bridge(case.bridge)
        loads = _classical_loads(case)
        t0 = time.perf_counter()
        series = {n: deflection_series(cb, loads, n) for n in (125, 250, 500, 1000, 2000, 4000)}
        sums = {n: deflection_summary(s) for n, s in series.items()}
        wall = time.perf_counter() - t0
        ref = sums[4000]
        melan = {"with stretch": melan_series(cb, loads, 4000), "without": melan_series(cb, loads, 4000, stretch=False)}
        melan_sums = {k: deflection_summary(m) for k, m in melan.items()}
        convergence = {n: max(abs(sm[k] - ref[k]) / max(abs(ref[k]), 1e-300)
                              for k in ("w_mid", "w_max", "w_min", "theta_maxabs") if abs(ref[k]) > 0)
                       for n, sm in sums.items() if n < 4000}
        x = np.linspace(0, cb.L, 1025)
        sp = res.model.space
        curves = {"nonlinear": sp.evaluate(res.U, "w", x), "FE linearized": sp.evaluate(U_lin, "w", x),
                  "classical": series_values(series[4000].w, x, cb.L),
                  "Melan (H + h, stretch)": series_values(melan["with stretch"].w, x, cb.L)}
        at = {k: np.interp([cb.L / 16, cb.L / 8, cb.L / 4], x, v).tolist() for k, v in curves.items()}
        rows.append({"case": name, "overrides": sets, "terms": 4000, "series_wall_time_all_n": wall,
                     "series_convergence_max_rel": convergence,
                     "nonlinear": {k: res.summary[k] for k in CLASSICAL_KEYS},
                     "linear": {k: lin[k] for k in (*CLASSICAL_KEYS, "tension_increment_linear_plus",
                                                    "tension_increment_linear_minus")}, "classical": ref,
                     "melan": melan_sums["with stretch"], "melan_without_stretch": melan_sums["without"],
                     "w_at_L16_L8_L4": at})
        for (label, v), style in zip(curves.items(), ("-", "--", ":", "-.")):
            ax.plot(x, v, style, lw=1.2, label=label)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("w [m] (down)")
        ax.invert_yaxis()
        ax.grid(alpha=0.3)
        print(f"{name}: classical w_mid {ref['w_mid']:.4f}, w_max {ref['w_max']:.4f} at {ref['x_w_max']:.1f}, "
              f"theta {ref['theta_maxabs']:.5f}, h {ref['tension_increment_plus']:.4g} "
              f"{ref['tension_increment_minus']:.4g}; series {convergence}")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("x [m]")
    fig.suptitle("Tacoma, N = 128: FE nonlinear, FE linearized (H/ξ², rank two); classical linear and Melan (ξ = 1)",
                 fontsize=10)
    fig.savefig(out / "classical.png")
    return {"elements": 128, "cases": rows}


def part_influence(out: Path) -> dict:
    from femmelan.static import influence_line

    case = load_case(ROOT / "cases" / "tacoma.toml")
    lines = []
    for quantity, e in (("w_mid", 0.0), ("w_max", 0.0), ("theta_max", 2.0)):
        t0 = time.perf_counter()
        line = influence_line(case, quantity, 6e5, points=21, e=e)
        lines.append({**line.as_dict(), "e_m": e, "wall_time": time.perf_counter() - t0})
        print(quantity, e, np.round(line.values, 4))
    return {"elements": 128, "lines": lines}


def _steady_amplitude(path: Path, frequency: float, window: float) -> float:
    """Amplitude of w̄₉ over the last ``window`` s, least squares on a cos + b sin + c at ``frequency``."""
    res = open_result(path)
    t, w9 = res.time, res.modal["w"][:, 8]
    keep = t >= t[-1] - window
    om = 2 * math.pi * frequency
    X = np.column_stack([np.cos(om * t[keep]), np.sin(om * t[keep]), np.ones(keep.sum())])
    (a, b, _), *_ = np.linalg.lstsq(X, w9[keep], rcond=None)
    return float(math.hypot(a, b))


def _resonance_run(args) -> dict:
    from femmelan.simulation import simulate

    f, p0, t_end, directory = args
    case = load_case(DRIVEN, [f"load.0.p={p0}", f"load.0.frequency={f}", f"time.t_end={t_end}",
                              "output.interval=0.05", "output.fields=false", "output.xdmf=false",
                              "initial.amplitude=0.0"])
    path = Path(directory) / f"res_{f:.6f}.h5"
    result = simulate(case, output=path, overwrite=True)
    return {"frequency": f, "amplitude": _steady_amplitude(path, f, 30.0), "wall_time": result.wall_time,
            "balance": result.energy.get("max_relative_balance")}


def single_mode(p0: float, frequencies: np.ndarray) -> tuple[dict, np.ndarray]:
    """w̄₉ amplitude of the single-mode model: the linearized mode φ₉ (𝕂₀ φ = ω² 𝕄 φ) with its
    modal mass m, force Q = φᵀf and ζ₉ = α/2ω + βω/2, times φ's sine-9 content."""
    from femmelan.modal.projection import SineProjector
    from femmelan.runners.base import build_model
    from femmelan.stability.frequencies import natural_modes

    case = load_case(DRIVEN, [f"load.0.p={p0}"])
    model = build_model(case)
    modes, shapes = natural_modes(model, 30, vectors=True)
    k = next(i for i, m in enumerate(modes) if m.kind == "vertical" and m.sine_index == 9)
    phi, omega = shapes[:, k], modes[k].omega
    from femmelan.fem import band_to_sparse

    m = float(phi @ (band_to_sparse(model.mass_band) @ phi))
    model.set_time(0.25 / case.loads[0].frequency)  # sin = 1: the amplitude of the load vector
    Q = float(phi @ (model.external_force(0.25 / case.loads[0].frequency) - model.dead_load))
    zeta = case.damping.rayleigh.ratio(omega)
    c9 = float(SineProjector(model.space, 10, 1).w(phi)[8])
    Om = 2 * math.pi * np.asarray(frequencies)
    amp = np.abs(c9 * Q / (m * np.sqrt((omega**2 - Om**2) ** 2 + (2 * zeta * omega * Om) ** 2)))
    return {"omega": omega, "hz": omega / (2 * math.pi), "zeta": zeta, "modal_mass": m, "modal_force": Q,
            "sine9_content": c9}, amp


def part_resonance(out: Path, workers: int) -> dict:
    from concurrent.futures import ProcessPoolExecutor

    p0, t_end = 100.0, 260.0
    info, _ = single_mode(p0, [1.0])
    f9, zeta = info["hz"], info["zeta"]
    offsets = np.array([-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4])  # in units of ζ f₉ (half-power points at ±1)
    freqs = f9 * (1 + offsets * zeta)
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(workers) as pool:
        runs = list(pool.map(_resonance_run, [(float(f), p0, t_end, tmp) for f in freqs]))
    _, formula = single_mode(p0, freqs)
    for r, a in zip(runs, formula):
        r["single_mode"] = float(a)
        print(f"f = {r['frequency']:.5f} Hz: {r['amplitude']:.5f} m (single mode {a:.5f}), {r['wall_time']:.1f} s")
    _figure_resonance(runs, info, p0, out / "resonance.png")
    return {"p0": p0, "t_end": t_end, "fit_window": 30.0, "mode9": info, "runs": runs}


def _figure_resonance(runs, info, p0, path):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.5, 4), layout="constrained", dpi=110)
    ax = fig.subplots()
    f = np.array([r["frequency"] for r in runs])
    fine = np.linspace(f.min(), f.max(), 400)
    _, amp = single_mode(p0, fine)
    ax.plot(fine, amp, color="C1", label=f"single mode: ω₉ = {info['omega']:.4f} rad/s, ζ₉ = {info['zeta']:.4%}")
    ax.plot(f, [r["amplitude"] for r in runs], "o", color="C0", label="FE, N = 64, dt = 5 ms (steady, last 30 s)")
    ax.set_xlabel("forcing frequency [Hz]")
    ax.set_ylabel(r"amplitude of $\bar w_9$ [m]")
    ax.set_title("mode 9 under 100 N/m · sin(9πx/L) sin(2πft), ζ = 0.5 % Rayleigh", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path)


class _Verdict:
    """Picklable verdict ``p -> unstable`` of the driven case (with the overrides ``sets``), through
    the run cache."""

    def __init__(self, cache_dir: str, sets: tuple[str, ...] = ()):
        self.cache_dir = cache_dir
        self.sets = tuple(sets)

    def case(self, p: float):
        return load_case(DRIVEN, [*self.sets, f"load.0.p={p}"])

    def __call__(self, p: float) -> bool:
        from femmelan.studies.cache import RunCache
        from femmelan.studies.runs import run_many

        return bool(run_many([self.case(p)], cache=RunCache(self.cache_dir))[0]["unstable"])


def _threshold(workers: int, cache: str, lo: float, hi: float, n_scan: int, tol: float,
               sets: tuple[str, ...] = ()) -> dict:
    """``scan_and_bisect`` of the driven case's forcing amplitude p [N/m] on [lo, hi], with the
    overrides ``sets``; every run it evaluated, with its onset and hanger validity."""
    from concurrent.futures import ProcessPoolExecutor

    from femmelan.studies.cache import RunCache
    from femmelan.studies.runs import run_many
    from femmelan.studies.threshold import scan_and_bisect

    t0 = time.perf_counter()
    verdict = _Verdict(cache, sets)
    with ProcessPoolExecutor(workers) as pool:
        result = scan_and_bisect(verdict, lo, hi, n_scan=n_scan, tol=tol, executor=pool,
                                 points_per_round=workers)
    evaluated = sorted({e["amplitude"] for e in result.evaluations})
    summaries = run_many([verdict.case(p) for p in evaluated], cache=RunCache(cache))
    runs = [{"p": p, "unstable": s["unstable"], "onset": s["onset"], "max_growth": s["max_growth"],
             "t_final": s["t_final"], "run_wall_time": s["wall_time"], "hangers_slack": s.get("hangers_slack"),
             "first_slack_time": s.get("first_slack_time"), "min_hanger_ratio": s.get("min_hanger_ratio"),
             "cables_slack": s.get("cables_slack")} for p, s in zip(evaluated, summaries)]
    return {"overrides": list(sets), "threshold": result.threshold, "bracket": result.bracket,
            "scan": [lo, hi, n_scan], "tol": tol, "runs": runs, "wall_time": time.perf_counter() - t0}


def part_threshold(out: Path, workers: int, cache: str, lo: float, hi: float, n_scan: int, tol: float) -> dict:
    data = _threshold(workers, cache, lo, hi, n_scan, tol)
    print(f"driven threshold p = {data['threshold']} N/m, bracket {data['bracket']}")
    return data


#: forcing frequencies of ``threshold_frequency``, in units of f₉ = 0.6903 Hz: the backbone of mode 9
#: bends up (hardening: +1.3 % at 1 m, +3 % at 1.5 m, +5.8 % at 2 m, ``backbone``), so mostly above f₉
FREQUENCY_FACTORS = (0.96, 0.98, 1.0, 1.01, 1.02, 1.03, 1.04, 1.05, 1.07)
F9 = 0.6903  # Hz, cases/driven9.toml


def _driven_peak(args) -> dict:
    """max |w̄₉| [m] and its time, and the amplitude of w̄₉ over the last 30 s, of one driven run."""
    from femmelan.simulation import simulate

    sets, directory = args
    case = load_case(DRIVEN, [*sets, "output.interval=0.05", "output.fields=false", "output.xdmf=false"])
    path = Path(directory) / f"peak_{abs(hash(tuple(sets)))}.h5"
    result = simulate(case, output=path, overwrite=True)
    res = open_result(path)
    t, w9 = res.time, res.modal["w"][:, 8]
    i = int(np.argmax(np.abs(w9)))
    late = np.abs(w9[t >= t[-1] - 30.0]).max()
    v = result.validity
    return {"overrides": list(sets), "max_abs_w9": float(abs(w9[i])), "t_max_abs_w9": float(t[i]),
            "late_max_abs_w9": float(late), "unstable": result.unstable, "onset": result.stability.get("onset"),
            "growth": list(result.stability["growth"]), "wall_time": result.wall_time,
            **{k: v.get(k) for k in ("hanger_model", "first_slack_time", "min_hanger_ratio", "cables_slack",
                                     "min_cable_tension", "max_abs_theta")}}


def part_threshold_frequency(out: Path, workers: int, cache: str, lo: float, hi: float, n_scan: int,
                             tol: float, factors=FREQUENCY_FACTORS) -> dict:
    """The driven threshold p_th at the forcing frequencies f₉·FREQUENCY_FACTORS (120 s), and the
    peak vertical amplitude of the run just above each threshold (or at ``hi`` without one)."""
    from concurrent.futures import ProcessPoolExecutor

    rows = []
    for factor in factors:
        f = F9 * factor
        data = _threshold(workers, cache, lo, hi, n_scan, tol, (f"load.0.frequency={f!r}",))
        data.update(factor=factor, frequency=f)
        rows.append(data)
        print(f"f = {f:.5f} Hz ({factor} f9): p_th = {data['threshold']} N/m, bracket {data['bracket']}, "
              f"{data['wall_time']:.0f} s")
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(workers) as pool:
        jobs = [((f"load.0.frequency={r['frequency']!r}", f"load.0.p={r['bracket'][1] if r['threshold'] else hi}"),
                 tmp) for r in rows]
        for r, peak in zip(rows, pool.map(_driven_peak, jobs)):
            r["peak_run"] = peak
    _figure_threshold_frequency(rows, out / "threshold_frequency.png")
    return {"f9": F9, "rows": rows}


def _figure_threshold_frequency(rows, path, horizons=()):
    """p_th against the forcing frequency (every run of the scans marked), and the thresholds at
    f₉ with the longer ``horizons`` (rows of ``threshold_horizon``)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 4), layout="constrained", dpi=110)
    ax = fig.subplots()
    for r in rows:
        for run in r["runs"]:
            ax.plot(r["factor"], run["p"] / 1e3, "x" if run["unstable"] else "o", ms=4,
                    color="C3" if run["unstable"] else "C0", mfc="none")
    ok = [r for r in rows if r["threshold"]]
    ax.plot([r["factor"] for r in ok], [r["threshold"] / 1e3 for r in ok], "-", color="k", lw=1.2,
            label="threshold p_th (120 s)")
    colours = {}
    for h in horizons:
        if h["threshold"]:
            c = colours.setdefault(h["horizon"], ("C2", "C4", "C5", "C6")[len(colours) % 4])
            first = list(colours.values()).count(c) == 1 and not any(
                g is not h and g["horizon"] == h["horizon"] for g in horizons[:horizons.index(h)])
            ax.plot(h.get("factor", 1.0), h["threshold"] / 1e3, "s", color=c, ms=6,
                    label=f"p_th, {h['horizon']:.0f} s" if first else None)
    ax.plot([], [], "o", color="C0", mfc="none", label="stable run (120 s)")
    ax.plot([], [], "x", color="C3", label="unstable run (120 s)")
    ax.set_xlabel("forcing frequency / f₉   (f₉ = 0.6903 Hz)")
    ax.set_ylabel("forcing amplitude p [kN/m]")
    ax.set_title("mode 9 driven by p sin(9πx/L) sin(2πft), ζ = 0.5 %: torsional onset within the horizon",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.savefig(path)


def part_threshold_figure(out: Path) -> dict:
    """``threshold_frequency.png`` redrawn from ``threshold_frequency.json`` and
    ``threshold_horizon.json`` (when there)."""
    rows = json.loads((out / "threshold_frequency.json").read_text())["rows"]
    hfile = out / "threshold_horizon.json"
    horizons = json.loads(hfile.read_text())["rows"] if hfile.exists() else ()
    _figure_threshold_frequency(rows, out / "threshold_frequency.png", horizons)
    return {"figure": "threshold_frequency.png"}


def part_threshold_horizon(out: Path, workers: int, cache: str, lo: float, hi: float, n_scan: int,
                           tol: float, horizons=(240.0,), factors=(1.0,)) -> dict:
    """The driven threshold at the forcing frequencies f₉·``factors`` with each of ``horizons`` [s]
    as the run's end and the criterion's horizon."""
    rows = []
    for factor in factors:
        for horizon in horizons:
            sets = (f"time.t_end={horizon}", f"stability.horizon={horizon}")
            if factor != 1.0:
                sets = (f"load.0.frequency={F9 * factor!r}", *sets)
            data = _threshold(workers, cache, lo, hi, n_scan, tol, sets)
            data.update(horizon=horizon, factor=factor, frequency=F9 * factor)
            rows.append(data)
            print(f"driven threshold at {factor} f9, horizon {horizon} s: p = {data['threshold']} N/m, "
                  f"bracket {data['bracket']}, {data['wall_time']:.0f} s")
    return {"f9": F9, "rows": rows}


def backbone(amplitudes=(0.01, 0.5, 1.0, 1.5, 2.0), t_end: float = 30.0, sets=()) -> list[dict]:
    """Free undamped vibration of mode 9 (Tacoma, N = 64, dt = 5 ms) at the amplitudes a [m]: the
    frequency of w̄₉ [Hz] from its zero crossings over ``t_end`` s (the backbone of the resonance);
    ``sets``: more overrides (the hanger model)."""
    from femmelan.simulation import simulate

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for a in amplitudes:
            case = load_case(ROOT / "cases" / "tacoma.toml", ["mesh.elements=64", "time.dt=0.005",
                             f"initial.amplitude={a}", f"time.t_end={t_end}", "output.interval=0.01",
                             "output.fields=false", "output.xdmf=false", *sets])
            path = Path(tmp) / "free.h5"
            simulate(case, output=path, overwrite=True)
            res = open_result(path)
            t, w = res.time, res.modal["w"][:, 8]
            i = np.flatnonzero(np.sign(w[:-1]) * np.sign(w[1:]) < 0)
            tc = t[i] - w[i] * (t[i + 1] - t[i]) / (w[i + 1] - w[i])
            rows.append({"amplitude": a, "frequency": (len(tc) - 1) / (2 * (tc[-1] - tc[0])),
                         "max_abs_w9": float(np.abs(w).max()), "min_w1": float(res.modal["w"][:, 0].min())})
            print(f"a = {a} m: f = {rows[-1]['frequency']:.5f} Hz")
    return rows


def _driven_run(args) -> dict:
    from femmelan.simulation import simulate

    p, directory = args
    case = load_case(DRIVEN, [f"load.0.p={p}", "output.interval=0.05", "output.fields=false",
                              "output.xdmf=false"])
    path = Path(directory) / f"driven_{p:.1f}.h5"
    result = simulate(case, output=path, overwrite=True)
    res = open_result(path)
    t, w9, w1, th1 = res.time, res.modal["w"][:, 8], res.modal["w"][:, 0], res.modal["theta"][:, 0]
    over = np.flatnonzero(np.abs(w9) >= 1.695)
    return {"p": p, "t": t.tolist(), "w9": w9.tolist(), "w1": w1.tolist(), "theta1": th1.tolist(),
            "max_abs_w9": float(np.abs(w9).max()), "max_abs_w1": float(np.abs(w1).max()),
            "first_above_free_threshold": float(t[over[0]]) if over.size else None,
            "onset": result.stability.get("onset"), "unstable": result.unstable,
            "balance": result.energy.get("max_relative_balance"), "wall_time": result.wall_time}


def part_driven(out: Path, workers: int, amplitudes) -> dict:
    from concurrent.futures import ProcessPoolExecutor

    from matplotlib.figure import Figure

    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(workers) as pool:
        runs = list(pool.map(_driven_run, [(float(p), tmp) for p in amplitudes]))
    fig = Figure(figsize=(8, 7), layout="constrained", dpi=110)
    axes = fig.subplots(3, 1, sharex=True)
    for i, r in enumerate(runs):
        label = f"p = {r['p']:.0f} N/m" + (" (unstable)" if r["unstable"] else "")
        axes[0].plot(r["t"], r["w9"], lw=0.5, color=f"C{i}", label=label)
        axes[1].plot(r["t"], r["w1"], lw=0.8, color=f"C{i}")
        axes[2].semilogy(r["t"], np.abs(r["theta1"]), lw=0.6, color=f"C{i}")
        print(f"p = {r['p']:.0f}: max |w9| {r['max_abs_w9']:.3f} m, max |w1| {r['max_abs_w1']:.3f} m, "
              f"onset {r['onset']}, first |w9| >= 1.695 m at {r['first_above_free_threshold']}")
    for y in (1.695, -1.695):
        axes[0].axhline(y, color="k", ls="--", lw=0.7)
    axes[2].axhline(1e-4, color="k", ls="--", lw=0.7)
    axes[2].set_ylim(1e-7, 1e-1)
    axes[0].set_ylabel(r"$\bar w_9$ [m]   (dashed: free $a_{th}$)")
    axes[1].set_ylabel(r"$\bar w_1$ [m]")
    axes[2].set_ylabel(r"$|\bar\theta_1|$ [rad]   (dashed: criterion)")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle("mode 9 driven at f₉ = 0.6903 Hz from near rest, ζ = 0.5 % (cases/driven9.toml)", fontsize=10)
    fig.savefig(out / "driven.png")
    return {"runs": [{k: v for k, v in r.items() if k not in ("t", "w9", "w1", "theta1")} for r in runs]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", default="static,influence,resonance,threshold,driven")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=str(ROOT / "docs" / "loads"))
    parser.add_argument("--cache", default=str(ROOT / ".femmelan-cache"))
    parser.add_argument("--range", default="1000:16000", help="forcing amplitudes [N/m] of the threshold scan")
    parser.add_argument("--scan", type=int, default=6)
    parser.add_argument("--tol", type=float, default=250.0)
    parser.add_argument("--factors", default=",".join(map(str, FREQUENCY_FACTORS)),
                        help="forcing frequencies of threshold_frequency, in units of f9")
    parser.add_argument("--horizons", default="240", help="horizons [s] of threshold_horizon")
    parser.add_argument("--horizon-factors", default="1.0",
                        help="forcing frequencies of threshold_horizon, in units of f9")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lo, hi = (float(v) for v in args.range.split(":"))
    for part in args.parts.split(","):
        t0 = time.perf_counter()
        data = {"static": lambda: part_static(out), "influence": lambda: part_influence(out),
                "resonance": lambda: part_resonance(out, args.workers),
                "threshold": lambda: part_threshold(out, args.workers, args.cache, lo, hi, args.scan, args.tol),
                "driven": lambda: part_driven(out, args.workers, [10000.0, 14444.4, 16000.0]),
                "classical": lambda: part_classical(out),
                "threshold_figure": lambda: part_threshold_figure(out),
                "backbone": lambda: {"runs": backbone()},
                "threshold_frequency": lambda: part_threshold_frequency(
                    out, args.workers, args.cache, lo, hi, args.scan, args.tol,
                    tuple(float(v) for v in args.factors.split(","))),
                "threshold_horizon": lambda: part_threshold_horizon(out, args.workers, args.cache, lo, hi,
                                                                    args.scan, args.tol,
                    tuple(float(v) for v in args.horizons.split(",")),
                    tuple(float(v) for v in args.horizon_factors.split(","))),
                }[part]()
        data["part_wall_time"] = time.perf_counter() - t0
        if part != "threshold_figure":  # a figure from the other parts' files, no data of its own
            (out / f"{part}.json").write_text(json.dumps(json.loads(to_json(data)), indent=1))
        print(f"{part}: {data['part_wall_time']:.1f} s")


if __name__ == "__main__":
    main()
