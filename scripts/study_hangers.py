"""Study: the Tacoma case and the mode-9 threshold with elastic, slackening hangers (issue 11, 5b–c).

    python scripts/study_hangers.py tacoma [--variants base,fine,...] [--out docs/hangers]
    python scripts/study_hangers.py thresholds [--workers 2] [--elements 64] [--dt 0.005]
    python scripts/study_hangers.py map [--stiffness 2e6,2e5] [--workers 2] [--elements 64] [--dt 0.005]
    python scripts/study_hangers.py horizon [--t-end 480] [--workers 2] [--variants checks|checks2]
    python scripts/study_hangers.py damped [--workers 2] [--variants driven_f9_120s,...|peaks|checks|backbone]

``tacoma``: mode 9 at 3.87 m over 120 s (cases/tacoma.toml) with the inextensible hangers
and with elastic ones (MODEL.md §8; uniform k_h = 2e6 N/m², its ÷10 and ×10, the
hanger-length profile k_h(x), a cable mass of ρ_steel A = 964 kg/m), every time step
recorded: the largest |θ| on the span, the slack share of the span per side, the smallest
cable tension ``min T± = H + kc min Γ±``, the modal amplitudes; events: first slack
hanger (time, place, side), first ``|θ| > π/2``, first ``T± <= 0``.  Results in
``<out>/tacoma.json`` and figures ``tacoma_*.png``.

``thresholds``: ``femmelan threshold`` for mode 9 (scan 0.25..5 m, 20 points, tol 1 cm)
with the inextensible hangers and elastic ones at k_h = 2e5, 2e6, 2e7 N/m² (the
``--set`` keys of the command, on the process pool), into ``<out>/threshold_mode9.json``;
the variants ``*_240s`` (a 240 s horizon) and ``*_fine`` (N = 128, dt = 2.5 ms, scan
1..2.5 m) measure how the thresholds depend on the horizon and the resolution.

``map``: ``femmelan stability-map`` of modes 1–10 (scan 0.25..10 m, 40 points, tol 1 cm:
the grid of docs/thresholds.md's maps) with elastic hangers at each ``--stiffness`` [N/m²],
into ``<out>/map_elastic_<k>.json``, and the figure ``map_elastic.png`` beside the
inextensible FE map of ``docs/thresholds/fe.json`` (same N and dt).

``horizon``: single mode-9 runs of 480 s (k_h = 2e6 N/m² and inextensible) that go on past
the onset, at amplitudes around the thresholds: the tenfold time of each watched torsional
mode, into ``<out>/horizon_mode9.json``; ``--variants checks``: the elastic run at 1 m again
with dt = 2.5 ms, with the discrete gradient, and at N = 128 / dt = 2.5 ms
(``horizon_checks.json``; ``checks2``: 1.25 and 1.5 m at dt = 2.5 ms, ``horizon_checks2.json``).

``damped``: the damped bridge of docs/loads.md (cases/driven9.toml: ζ = 0.5 %, N = 64,
dt = 5 ms) with elastic hangers (k_h = 2e6 N/m²; Rayleigh damping on the deck, as in the
inextensible model): the driven threshold p_th [N/m] at f₉, 1.03, 0.98, 0.96 and 0.94 f₉ (scan
2..26 kN/m in 7 points, tol 250 N/m: docs/loads.md's scans; 0.98–0.94 f₉ at 480 s only) and the damped free-vibration threshold of
mode 9 (p = 0, scan 1..8 m in 8 points, tol 5 cm), at the horizons 120, 240, 480 s,
into ``<out>/damped.json`` (variants already there are skipped).  The inextensible
numbers they stand beside are docs/loads.md's (``*_inextensible`` variants rerun them).
``--variants peaks``: single driven runs of both models (``PEAKS``) for their vertical
response, growth and validity; ``--variants checks``: the elastic run at 10 kN/m, f₉, again
at dt/2, at N = 128 / dt/2 and with the discrete gradient; ``--variants backbone``: the
frequency of the free undamped mode 9 with elastic hangers against its amplitude.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from femmelan.case import load_case
from femmelan.io import to_json
from femmelan.monitors import Observer
from femmelan.simulation import SimulationError, simulate

ROOT = Path(__file__).resolve().parents[1]
TACOMA = ROOT / "cases" / "tacoma.toml"
STEEL = 7850.0  # kg/m³: the cable mass ρ A of MODEL.md's A = 0.1228 m² (steel only, an ESTIMATE)

#: name -> (label, --set overrides) of the Tacoma variants
VARIANTS = {
    "inextensible": ("inextensible (MODEL.md §3)", []),
    "base": ("elastic, k_h = 2e6 N/m², massless cables", ["hangers.model=elastic"]),
    "soft": ("elastic, k_h = 2e5 N/m²", ["hangers.model=elastic", "hangers.stiffness=2e5"]),
    "stiff": ("elastic, k_h = 2e7 N/m²", ["hangers.model=elastic", "hangers.stiffness=2e7"]),
    "length": ("elastic, k_h(x) from the hanger lengths", ["hangers.model=elastic", "hangers.profile=hanger-length"]),
    "mass": ("elastic, k_h = 2e6, cable mass 964 kg/m", ["hangers.model=elastic",
                                                         f"hangers.cable_mass={STEEL * 0.1228:.0f}"]),
    "fine": ("elastic, k_h = 2e6, N = 128, dt = 2.5 ms", ["hangers.model=elastic"]),
    "inextensible_fine": ("inextensible, N = 128, dt = 2.5 ms", []),
    "mass_fine": ("elastic, k_h = 2e6, cable mass 964 kg/m, dt = 2.5 ms",
                  ["hangers.model=elastic", f"hangers.cable_mass={STEEL * 0.1228:.0f}"]),
    "base_long": ("elastic, k_h = 2e6 N/m², massless cables, 300 s", ["hangers.model=elastic"]),
    "fine_long": ("elastic, k_h = 2e6, N = 128, dt = 2.5 ms, 300 s", ["hangers.model=elastic"]),
    "mass_dg": ("elastic, k_h = 2e6, cable mass 964 kg/m, discrete gradient, dt = 2.5 ms",
                ["hangers.model=elastic", f"hangers.cable_mass={STEEL * 0.1228:.0f}", "time.scheme=discrete-gradient"]),
}
#: name -> (N, dt [s], t_end [s] or None for --t-end) where a variant differs from the defaults
RESOLUTION = {"fine": (128, 0.0025, None), "inextensible_fine": (128, 0.0025, None), "mass_fine": (64, 0.0025, None),
              "base_long": (64, 0.005, 300.0), "fine_long": (128, 0.0025, 300.0), "mass_dg": (64, 0.0025, None)}
COLORS = {"inextensible": "0.2", "inextensible_fine": "0.6", "base": "C0", "fine": "C9", "base_long": "C0",
          "mass": "C1", "mass_fine": "C3", "mass_dg": "C6", "fine_long": "C9", "length": "C2", "soft": "C4", "stiff": "C5"}


class Record(Observer):
    """Per time step: max |θ|, slack share of the span per side, min cable tension, modal
    amplitudes; per output row an element-wise slack map; the events of the module docstring."""

    def start(self, run):
        self.model, self.projector, self.every = run.model, run.projector, run.output_every
        space = self.model.space
        self.theta_dofs = space.dofs("theta")
        x, self.wq, *_ = space.quadrature()
        self.xq = x
        self.series = {k: [] for k in ("t", "max_abs_theta", "slack_plus", "slack_minus", "min_tension",
                                       "theta_modal", "w9")}
        self.slack_map, self.map_t = [], []
        self.events = {"first_slack": None, "first_overturn": None, "first_zero_tension": None}

    def update(self, state, row):
        m, U = self.model, state.U
        th = float(np.abs(U[self.theta_dofs]).max())
        s = self.series
        s["t"].append(state.t)
        s["max_abs_theta"].append(th)
        s["theta_modal"].append(self.projector.theta(U)[:4].tolist())
        s["w9"].append(float(self.projector.w(U)[8]))
        if m.elastic:
            from femmelan.model.hangers import ElasticHangers, FreeCables

            _, hp, hm = ElasticHangers.tensions(m, U)
            s["slack_plus"].append(float(np.sum(self.wq * (hp == 0)) / m.space.L))
            s["slack_minus"].append(float(np.sum(self.wq * (hm == 0)) / m.space.L))
            tension = FreeCables.min_tension(m, U)
            s["min_tension"].append(tension)
            ev = self.events
            if ev["first_slack"] is None and (hp.min() == 0 or hm.min() == 0):
                side, h = ("+", hp) if hp.min() == 0 else ("-", hm)
                ev["first_slack"] = {"t": state.t, "x": float(self.xq.ravel()[np.argmin(h.ravel())]), "side": side}
            if ev["first_zero_tension"] is None and tension <= 0:
                ev["first_zero_tension"] = {"t": state.t}
            if row is not None:
                self.map_t.append(state.t)
                self.slack_map.append(np.minimum(hp, hm).min(axis=1) == 0)
        if self.events["first_overturn"] is None and th > math.pi / 2:
            self.events["first_overturn"] = {"t": state.t}
        return False


def run_variant(name: str, t_end: float, elements: int, dt: float) -> tuple[dict, Record]:
    label, sets = VARIANTS[name]
    n, step, t_own = RESOLUTION.get(name, (elements, dt, None))
    t_end = t_own or t_end
    case = load_case(TACOMA, [*sets, f"mesh.elements={n}", f"time.dt={step}", f"time.t_end={t_end}",
                              "output.interval=0.1"])
    rec = Record()
    t0 = time.perf_counter()
    error = None
    try:
        result = simulate(case, observers=[rec])
    except SimulationError as err:
        result, error = err.result, str(err)
    wall = time.perf_counter() - t0
    s = rec.series
    theta = np.array(s["max_abs_theta"])
    summary = {
        "name": name, "label": label, "elements": n, "dt": step, "status": result.status, "error": error,
        "t_final": result.t_final, "wall_time": wall, "steps": result.steps,
        "newton_per_step": result.newton_iterations / max(result.steps, 1),
        "max_newton": result.max_newton_iterations, "rejected_steps": result.extra.get("rejected_steps", 0),
        "unstable": result.stability.get("unstable"), "onset": result.stability.get("onset"),
        "growth": result.stability.get("growth"), "max_abs_theta": float(theta.max()),
        "t_max_abs_theta": float(s["t"][int(theta.argmax())]),
        "energy_max_relative_deviation": result.energy.get("max_relative_deviation"), **rec.events,
    }
    if s["slack_plus"]:
        slack = np.maximum(s["slack_plus"], s["slack_minus"])
        tension = np.array(s["min_tension"])
        summary.update({"max_slack_share": float(slack.max()), "mean_slack_share": float(slack.mean()),
                        "min_tension": float(tension.min()), "t_min_tension": float(s["t"][int(tension.argmin())]),
                        "H": case.bridge.H,
                        "time_below_10pct_H": float(np.sum(tension < 0.1 * case.bridge.H) * step)})
    return summary, rec


def tacoma(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "tacoma.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    records = {}
    for name in args.variants.split(","):
        print(f"{name}: {VARIANTS[name][0]} ...", flush=True)
        summary, rec = run_variant(name, args.t_end, args.elements, args.dt)
        done[name] = summary
        records[name] = rec
        print(json.dumps({k: v for k, v in summary.items() if k not in ("growth", "onset")}), flush=True)
        path.write_text(to_json(done) + "\n")
        np.savez_compressed(out / f"tacoma_{name}.npz", **{k: np.array(v) for k, v in rec.series.items() if v},
                            slack_map=np.array(rec.slack_map), map_t=np.array(rec.map_t))
    figures(out, done)


def figures(out: Path, done: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = {n: np.load(out / f"tacoma_{n}.npz") for n in done if (out / f"tacoma_{n}.npz").exists()}
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for name, s in series.items():
        if name.endswith("_long"):
            continue
        style = {"color": COLORS.get(name), "label": VARIANTS[name][0]}
        axes[0].semilogy(s["t"], s["max_abs_theta"], lw=0.8, **style)
        if "slack_plus" in s:
            axes[1].plot(s["t"], np.maximum(s["slack_plus"], s["slack_minus"]), lw=0.5, **style)
            axes[2].plot(s["t"], s["min_tension"] / done[name]["H"], lw=0.5, **style)
    axes[0].axhline(math.pi / 2, color="k", ls="--", lw=0.8)
    axes[0].set_ylabel("max |θ| on the span [rad]")
    axes[0].legend(fontsize=7)
    axes[1].set_ylabel("slack share of the span")
    axes[2].axhline(0, color="k", lw=0.8)
    axes[2].set_ylabel("min cable tension / H")
    axes[2].set_xlabel("t [s]")
    fig.suptitle("Tacoma, mode 9 at 3.87 m: inextensible and elastic hangers")
    fig.tight_layout()
    fig.savefig(out / "tacoma_history.png", dpi=120)
    plt.close(fig)
    if "base" in series and series["base"]["slack_map"].size:
        s = series["base"]
        fig, ax = plt.subplots(figsize=(9, 4))
        n_el = s["slack_map"].shape[1]
        ax.imshow(s["slack_map"].T, aspect="auto", origin="lower", cmap="Greys",
                  extent=[s["map_t"][0], s["map_t"][-1], 0, 853.44])
        ax.set_xlabel("t [s]")
        ax.set_ylabel("x [m]")
        ax.set_title(f"elastic hangers, k_h = 2e6 N/m²: elements with a slack hanger (black), N = {n_el}")
        fig.tight_layout()
        fig.savefig(out / "tacoma_slack_map.png", dpi=120)
        plt.close(fig)
    if "base_long" in series:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for name in ("base_long", "fine_long"):
            if name in series:
                s = series[name]
                ax.semilogy(s["t"], s["max_abs_theta"], lw=0.6, color=COLORS[name], label=VARIANTS[name][0])
        ax.legend(fontsize=7)
        ax.axhline(math.pi / 2, color="k", ls="--", lw=0.8)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("max |θ| [rad]")
        fig.tight_layout()
        fig.savefig(out / "tacoma_long.png", dpi=120)
        plt.close(fig)


def thresholds(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "threshold_mode9.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    base = ["--set", f"mesh.elements={args.elements}", "--set", f"time.dt={args.dt}"]
    elastic = {k: ["--set", "hangers.model=elastic", "--set", f"hangers.stiffness={k}"] for k in ("2e5", "2e6", "2e7")}
    long = ["--set", "time.t_end=240", "--set", "stability.horizon=240", "--no-slack"]
    fine = ["--set", "mesh.elements=128", "--set", "time.dt=0.0025", "--no-slack"]
    near = ["--range", "1:2.5", "--scan", "7"]  # the fine runs scan only around the N = 64 thresholds (1.69-1.76 m)
    variants = {"inextensible": [], **{f"elastic_{k}": v for k, v in elastic.items()},
                # the horizon and the resolution (what is left in docs/hangers.md): 240 s, and N = 128 / 2.5 ms
                "inextensible_240s": long, "elastic_2e6_240s": [*long, *elastic["2e6"]],
                "inextensible_fine": [*fine, *near], "elastic_2e6_fine": [*fine, *near, *elastic["2e6"]],
                "elastic_2e7_240s": [*long, *elastic["2e7"]],
                # 480 s: at most the 240 s threshold (1.21 m), so the scan stops at 1.25 m
                "elastic_2e6_480s": ["--set", "time.t_end=480", "--set", "stability.horizon=480", "--no-slack",
                                     "--range", "0.25:1.25", "--scan", "5", *elastic["2e6"]]}
    for name in args.variants.split(",") if args.variants else variants:
        if name in done:
            continue
        extra = variants[name]
        scan = [] if "--range" in extra else ["--range", "0.25:5", "--scan", "20"]
        cmd = [sys.executable, "-m", "femmelan", "threshold", str(TACOMA), "--mode", "9", *scan,
               "--tol", "0.01", "--workers", str(args.workers), "--json", *base, *extra]
        print(" ".join(cmd[2:]), flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        result = json.loads(proc.stdout)
        result["wall_time"] = time.perf_counter() - t0
        result["command"] = "femmelan " + " ".join(cmd[3:])
        done[name] = result
        path.write_text(json.dumps(done, indent=1) + "\n")
        print(f"{name}: a_th = {result.get('threshold')} m, {result['wall_time']:.0f} s", flush=True)


def _horizon_run(job: tuple) -> dict:
    """One mode-9 run ``(model, a [m], t_end [s], N, dt [s], *--set keys)`` that does not stop at the onset:
    the tenfold times of the watched torsional modes over the whole horizon."""
    model, a, t_end, elements, dt, *extra = job
    sets = [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}", f"stability.horizon={t_end}",
            "stability.stop_when_unstable=false", "output.interval=1.0", f"initial.amplitude={a}",
            *(["hangers.model=elastic"] if model == "elastic" else []), *extra]
    t0 = time.perf_counter()
    try:
        result, error = simulate(load_case(TACOMA, sets)), None
    except SimulationError as err:
        result, error = err.result, str(err)
    st = result.stability
    onsets = [v for v in st["onset"] if v is not None]
    return {"model": model, "amplitude": a, "t_end": t_end, "elements": elements, "dt": dt, "sets": extra,
            "energy_max_relative_deviation": result.energy.get("max_relative_deviation"),
            "t_final": result.t_final, "error": error,
            "onset": st["onset"], "first_onset": min(onsets) if onsets else None, "growth": st["growth"],
            "cables_slack": result.validity.get("cables_slack"), "max_abs_theta": result.validity.get("max_abs_theta"),
            "wall_time": time.perf_counter() - t0}


def horizon(args) -> None:
    """Mode-9 runs over a long horizon (``--t-end``, default 480 s here) at the amplitudes
    around the 120 s and 240 s elastic thresholds, both hanger models, into ``<out>/horizon_mode9.json``."""
    from concurrent.futures import ProcessPoolExecutor

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "horizon_mode9.json"
    t_end = args.t_end or 480.0
    if args.variants == "checks":  # is the late onset at 1 m the model's or the discretization's?
        path = out / "horizon_checks.json"
        jobs = [("elastic", 1.0, t_end, 64, 0.0025), ("elastic", 1.0, t_end, 64, 0.005, "time.scheme=discrete-gradient"),
                ("elastic", 1.0, t_end, 128, 0.0025)]
    elif args.variants == "checks2":  # the same at 1.25 and 1.5 m, where the onset comes at ~200 s
        path = out / "horizon_checks2.json"
        jobs = [("elastic", a, t_end, 64, 0.0025) for a in (1.25, 1.5)]
    else:
        jobs = [("elastic", a, t_end, args.elements, args.dt) for a in (0.75, 1.0, 1.1, 1.2, 1.25, 1.5, 1.75)]
        jobs += [("inextensible", a, t_end, args.elements, args.dt) for a in (1.0, 1.25, 1.5, 1.6, 1.7)]
    with ProcessPoolExecutor(args.workers) as pool:
        rows = []
        for row in pool.map(_horizon_run, jobs):
            rows.append(row)
            print(json.dumps({k: v for k, v in row.items() if k not in ("growth",)}), flush=True)
            path.write_text(to_json({"elements": args.elements, "dt": args.dt, "runs": rows}) + "\n")


#: name -> (kind, f/f₉ or None, horizon [s], hanger model) of the ``damped`` variants
DAMPED = {f"{kind}_{tag}_{h}s{suffix}": (kind, factor, float(h), model)
          for kind, tag, factor, horizons in (("driven", "f9", 1.0, (120, 480, 240)),
                                              ("driven", "103", 1.03, (120, 480, 240)),
                                              ("driven", "098", 0.98, (480,)), ("driven", "096", 0.96, (480,)),
                                              ("driven", "094", 0.94, (480,)),
                                              ("free", "f9", None, (120, 480, 240)))
          for h in horizons for suffix, model in (("", "elastic"), ("_inextensible", "inextensible"))}


#: (f/f₉, p [N/m], horizon [s]) of the ``damped`` part's single driven runs (``peaks``), both hanger models:
#: the onset times within 120 s and 480 s from one run each (not stopped at the onset)
PEAKS = [(f, p, 480.0) for f in (1.0, 1.03) for p in (5260.0, 14444.0, 26000.0)]


def damped(args) -> None:
    """Driven and free thresholds of the damped bridge with elastic hangers (``DAMPED``); the
    variants ``peaks`` and ``checks``: single driven runs (``PEAKS``, both models; the checks of
    the elastic 10 kN/m run), not stopped at the onset, with their largest |w̄₉|, its amplitude
    over the last 30 s, the growth and the validity; ``backbone``: the elastic mode 9's
    frequency against its amplitude."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from study_loads import DRIVEN, F9, _driven_peak, _threshold, backbone

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "damped.json"
    done = json.loads(path.read_text()) if path.exists() else {}
    if args.variants == "backbone":  # the free undamped mode 9 of the elastic model, as docs/loads.md's backbone
        done["backbone"] = backbone(sets=("hangers.model=elastic",))
        path.write_text(to_json(done) + "\n")
        return
    if args.variants in ("peaks", "checks"):
        import tempfile
        from concurrent.futures import ProcessPoolExecutor

        def driven_sets(f, p, h, model, *extra):
            return (f"load.0.frequency={F9 * f!r}", f"load.0.p={p}", f"time.t_end={h}", f"stability.horizon={h}",
                    "stability.stop_when_unstable=false", *(["hangers.model=elastic"] if model == "elastic" else []),
                    *extra)

        if args.variants == "peaks":
            jobs = [driven_sets(f, p, h, m) for f, p, h in PEAKS for m in ("inextensible", "elastic")]
        else:  # the elastic run at 10 kN/m, f₉ (onset at 164 s) at dt/2, at N = 128 / dt/2, with the discrete gradient
            jobs = [driven_sets(1.0, 10000.0, 480.0, "elastic", *extra) for extra in (
                ("time.dt=0.0025",), ("mesh.elements=128", "time.dt=0.0025"), ("time.scheme=discrete-gradient",))]
        with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.workers) as pool:
            done[args.variants] = list(pool.map(_driven_peak, [(job, tmp) for job in jobs]))
        path.write_text(to_json(done) + "\n")
        return
    names = args.variants.split(",") if args.variants else [n for n in DAMPED if not n.endswith("_inextensible")]
    for name in names:
        if name in done:
            continue
        kind, factor, horizon, model = DAMPED[name]
        sets = [f"time.t_end={horizon}", f"stability.horizon={horizon}",
                *(["hangers.model=elastic"] if model == "elastic" else [])]
        t0 = time.perf_counter()
        if kind == "driven":
            sets = [f"load.0.frequency={F9 * factor!r}", *sets]
            result = _threshold(args.workers, str(ROOT / ".femmelan-cache"), 2000.0, 26000.0, 7, 250.0, tuple(sets))
        else:
            cmd = [sys.executable, "-m", "femmelan", "threshold", str(DRIVEN), "--mode", "9", "--range", "1:8",
                   "--scan", "8", "--tol", "0.05", "--workers", str(args.workers), "--no-slack", "--json",
                   "--set", "load.0.p=0.0", *[a for k in sets for a in ("--set", k)]]
            print(" ".join(cmd[2:]), flush=True)
            result = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
            result["command"] = "femmelan " + " ".join(cmd[3:])
        result.update(kind=kind, factor=factor, horizon=horizon, hangers=model, wall_time=time.perf_counter() - t0)
        done[name] = result
        path.write_text(to_json(done) + "\n")
        print(f"{name}: threshold {result.get('threshold')}, bracket {result.get('bracket')}, "
              f"{result['wall_time']:.0f} s", flush=True)


def stability_maps(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k in args.stiffness.split(","):
        path = out / f"map_elastic_{k}.json"
        if path.exists():
            continue
        cmd = [sys.executable, "-m", "femmelan", "stability-map", str(TACOMA), "--modes", "1-10", "--range", "0.25:10",
               "--scan", "40", "--tol", "0.01", "--workers", str(args.workers), "--no-slack", "--json",
               "--set", f"mesh.elements={args.elements}", "--set", f"time.dt={args.dt}",
               "--set", "hangers.model=elastic", "--set", f"hangers.stiffness={k}"]
        print(" ".join(cmd[2:]), flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        result = json.loads(proc.stdout)
        result["wall_time"] = time.perf_counter() - t0
        result["command"] = "femmelan " + " ".join(cmd[3:])
        path.write_text(json.dumps(result, indent=1) + "\n")
        print(f"k_h = {k}: {result['wall_time']:.0f} s", flush=True)
    map_figure(out)


def map_figure(out: Path) -> None:
    """Thresholds of modes 1–10: inextensible (docs/thresholds/fe.json) and elastic maps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = {"inextensible": json.loads((ROOT / "docs" / "thresholds" / "fe.json").read_text())}
    for path in sorted(out.glob("map_elastic_*.json")):
        maps[f"elastic, k_h = {path.stem.split('_')[-1]} N/m²"] = json.loads(path.read_text())
    fig, ax = plt.subplots(figsize=(8, 4))
    width = 0.8 / len(maps)
    drawn = []
    for i, (label, data) in enumerate(maps.items()):
        rows = data["rows"]
        modes = [r["mode"] for r in rows]
        values = [r["threshold"] if r["threshold"] is not None else np.nan for r in rows]
        drawn.append((ax.bar(np.array(modes) + (i - (len(maps) - 1) / 2) * width, values, width, label=label), rows))
    ax.set_xlabel("excited vertical mode j")
    ax.set_ylabel("threshold a_th [m]")
    ax.set_xticks(range(1, 11))
    ax.legend(fontsize=8)
    for bars, rows in drawn:  # the run at a_th failed (slack cables): the model's end, not an instability
        for bar, r in zip(bars, rows):
            if r["threshold"] is not None and r["threshold"] in (r.get("failed") or []):
                bar.set_hatch("///")
                bar.set_edgecolor("black")
    ax.set_title("Tacoma, FE N = 64, dt = 5 ms: torsional thresholds with both hanger models\n"
                 "(hatched: the run at a_th fails at slack cables, the model's end, not an instability)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "map_elastic.png", dpi=110)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("part", choices=("tacoma", "thresholds", "map", "figures", "horizon", "damped"))
    p.add_argument("--stiffness", default="2e6,2e5", help="hanger stiffnesses [N/m²] of the map part")
    p.add_argument("--variants", default=None)
    p.add_argument("--out", default=str(ROOT / "docs" / "hangers"))
    p.add_argument("--t-end", type=float, default=None, help="[s] (tacoma: 120, horizon: 480)")
    p.add_argument("--elements", type=int, default=64)
    p.add_argument("--dt", type=float, default=0.005)
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args()
    if args.part == "tacoma":
        args.variants = args.variants or "inextensible,base,mass,length,soft,stiff,fine"
        args.t_end = args.t_end or 120.0
        tacoma(args)
    elif args.part == "map":
        stability_maps(args)
    elif args.part == "horizon":
        horizon(args)
    elif args.part == "damped":
        damped(args)
    elif args.part == "figures":
        figures(Path(args.out), json.loads((Path(args.out) / "tacoma.json").read_text()))
    else:
        thresholds(args)


if __name__ == "__main__":
    main()
