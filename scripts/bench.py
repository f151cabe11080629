"""Benchmark of the FE core: cost per Newton iteration against N, whole runs, output cost.

    python scripts/bench.py [--repeats 5] [--quick] [--processes] [--steps-only] [--hangers] [--runs] [--kernels] [--writer]
                               [--step-parts] [--batch] [--floor] [--bare-parts] [--index] [--lanes]

``--runs``: the tables of the README's speed paragraph in one run: whole ``femmelan run``
processes with the default output against none and against a bare compiled loop of the
same run (one call, no rows), the Newton iteration inside a run
against the isolated one, the batch throughput of ensembles (run-seconds per
core-second) against one run at a time and B = 1, the modal run.

Reports medians of repeated timings (the machine is shared and noisy) and ratios
against a baseline measured in the same run: the same Newton linear solve done with
scipy's Python-level banded Cholesky (``scipy.linalg.solveh_banded``) plus Woodbury in
numpy.  "One Newton iteration" = assemble residual + local tangent + cable gradients,
factor the band, solve with three right-hand sides and apply Woodbury.  Last row: the
120 s modal run, compiled DOP853 against ``solve_ivp`` (``scripts/bench_modal.py``).

``--hangers``: the elastic one-sided hangers (MODEL.md §8, 8 DOFs per node, half-bandwidth
13) against the inextensible model at the same N and dt, whole runs interleaved, with
taut hangers (mode 9 at 0.3 m) and slack ones (the Tacoma case, mode 9 at 3.87 m), and
the slack case with ζ = 0.5 % Rayleigh damping (on the deck of both models).

``--writer``: in one process, runs with the default output written by the writer's
background thread, with the same blocks written in the run's own thread, and without output.

``--kernels``: the pieces of one Newton iteration of both hanger models at a slack state
(the Tacoma case after 3 s), each timed in a compiled loop (no call overhead), interleaved:
the band factorization unrolled for the model's half-bandwidth against the generic loop
(same bits) and LAPACK's ``dpbtrf`` (scipy, its call included), the substitutions, the
nonlinear assembly and its hanger part, and the whole iteration.

``--step-parts``: one step of the compiled time loop (``loop.advance``) at N = 64 and 512
broken down, each piece timed in a compiled loop: the step with and without the validity
monitor's sampling, its stage, Newton, one plain iteration, the criterion's watch (and the
plain watch over every DOF that it replaced), one validity check.

``--batch``: the batch throughput of ``--runs`` alone, with a damped row (ζ = 0.5 %).

``--bare-parts``: in one process, a run (``simulate`` without output) against the bare
compiled loop of the same steppers in one call, in one call per output row, and with the
validity monitor's checks between rows inside the loop.

``--lanes``: 32 stable runs one at a time, as lanes with the batched assembly and as lanes
that assemble one by one (Newmark forced so, the discrete gradient): why studies batch
only the former.

``--index``: the XDMF index of a 1200-s run (12 000 rows): its rewrites and their share of
the wall time, as written now against rewritten with every block.

``--floor``: a process's fixed cost at N = 64, dt = 10 ms: the interpreter alone, ``import
numba``, every import of a run, ``femmelan run`` over 4 steps, and the 120 s run.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba as nb
import numpy as np
import scipy.linalg as sl

from femmelan.model import assembly
from femmelan.bridge import Bridge
from femmelan.case import load_case
from femmelan.fem import HermiteSpace
from femmelan.initial import ModalInitialData
from femmelan.integrators import Newmark, initial_state
from femmelan.integrators import forcing, loop
from femmelan.integrators.newton import _assemble, apply_constraints, solve_in
from femmelan.integrators.watch import watch_rows
from femmelan.banded import band_cholesky, band_cholesky_solve
from femmelan.linalg import LinearWorkspace, factor_solve_lowrank
from femmelan.model import hanger_kernels
from femmelan.model import Model
from femmelan.monitors import Observer
from femmelan.simulation import simulate

from bench_modal import compare_methods  # scripts/bench_modal.py (scripts/ is on sys.path when run as a script)


def median_time(fn, repeats: int, inner: int, clock=time.perf_counter) -> float:
    samples = []
    for _ in range(repeats):
        t0 = clock()
        for _ in range(inner):
            fn()
        samples.append((clock() - t0) / inner)
    return statistics.median(samples)


def newton_iteration_costs(n_elements, repeats, clock=time.perf_counter):
    bridge = Bridge()
    model = Model(bridge, HermiteSpace(bridge.L, n_elements))
    U0, V0 = ModalInitialData().dof_vectors(model.space)
    state = initial_state(model, U0, V0)
    stepper = Newmark().prepare(model, 0.01)
    for _ in range(10):
        state = stepper.step(state)
    n = model.space.n_dofs
    res, band, b, x = np.zeros(n), np.zeros_like(stepper.newton.A), np.zeros((2, n)), np.zeros(n)
    kc = np.zeros(2)
    work = LinearWorkspace(n, 7, 2).as_tuple()
    U = state.U

    def iteration():
        res[:] = 0.0
        band[:, :] = stepper.newton.A
        assembly.add_nonlinear(U, model.slots, res, band, b, kc, True)
        apply_constraints(model.space.constrained, res, band, b)
        factor_solve_lowrank(band, kc, b, res, x, *work)

    def baseline_solve():  # the linear solve alone, scipy + numpy
        ab = np.ascontiguousarray(band.T)  # LAPACK upper form (kd+1, n)
        Y = sl.solveh_banded(ab, np.column_stack([res, b[0], b[1]]))
        S = np.eye(2) + model.kc * b @ Y[:, 1:]
        z = np.linalg.solve(S, model.kc * b @ Y[:, 0])
        return Y[:, 0] - Y[:, 1:] @ z

    def kernel_solve():
        factor_solve_lowrank(band, kc, b, res, x, *work)

    iteration()
    inner = max(1, 20000 // n_elements)
    t_it = median_time(iteration, repeats, inner, clock)
    t_solve = median_time(kernel_solve, repeats, inner, clock)
    t_base = median_time(baseline_solve, repeats, inner, clock)
    np.testing.assert_allclose(baseline_solve(), x, rtol=1e-8, atol=1e-12 * np.abs(x).max())
    return t_it, t_solve, t_base


def whole_run(elements, dt, repeats, t_end=120.0):
    case = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}",
                            "output.interval=1.0"])
    samples, result = [], None
    for _ in range(repeats):
        result = simulate(case)
        samples.append(result.wall_time)
    return statistics.median(samples), result


PROCESS_SCRIPT = """
from femmelan.case import load_case
from femmelan.simulation import simulate
simulate(load_case({case!r}, {sets!r}), output={output!r}, overwrite=True)
"""

#: the baseline: the same run as one call of the compiled time loop (the criterion's watch
#: inside), no output rows, no observers, no summary; its steppers are the run's
#: (``FERun._stepper``: the factor kept across steps is refreshed at the output rows' period,
#: the step index decides, so the loop makes the run's iterations bit for bit)
BARE_SCRIPT = """
from femmelan.case import load_case
from femmelan.runners.fe import FERun
run = FERun(load_case({case!r}, {sets!r}))
run.monitor.start(run.info)
state, _ = run._chunk(run.initial, run.n_steps)
assert state.step == run.n_steps
"""

#: the whole-process rows: N, dt [s], t_end [s] (N = 4096 for 12 s: 1200 steps, 120 rows)
PROCESS_RUNS = ((64, 0.01, 120.0), (512, 0.01, 120.0), (4096, 0.01, 12.0))


def whole_process(elements, dt, t_end, variant: str) -> float:
    """Wall time [s] of a whole process that runs the Tacoma case (imports and the kernel
    cache load included): ``"cli"`` as a user starts it, ``femmelan run CASE -o OUT.h5
    --force --no-progress`` with the default output (HDF5 + XDMF, fields, a row every
    0.1 s); ``"output"`` the same ``simulate`` call with that output in a bare script;
    ``"none"`` the script without an output file (the run alone); ``"bare"`` the whole run as
    one compiled call (:data:`BARE_SCRIPT`)."""
    case = str(Path(__file__).resolve().parents[1] / "cases" / "tacoma.toml")
    sets = [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}"]
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "run.h5")
        if variant == "cli":
            cmd = [sys.executable, "-m", "femmelan", "run", case, "-o", out, "--force", "--no-progress"]
            for item in sets:
                cmd += ["--set", item]
        elif variant == "bare":
            cmd = [sys.executable, "-c", BARE_SCRIPT.format(case=case, sets=sets)]
        else:
            script = PROCESS_SCRIPT.format(case=case, sets=sets, output=out if variant == "output" else None)
            cmd = [sys.executable, "-c", script]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        return time.perf_counter() - t0


#: the stages of a process's fixed cost (:func:`process_floor`): what each child runs
FLOOR_STAGES = (
    ("python", "pass"),
    ("import numba", "import numba"),
    ("all imports of a run", "import femmelan.cli.main, femmelan.simulation, femmelan.io"),
)


def process_floor(repeats: int, elements: int = 64, dt: float = 0.01) -> None:
    """What a process costs before it steps: the interpreter, ``import numba``, every import
    of a run, then ``femmelan run`` (default output) over 4 steps (numba's first use, the
    kernel cache loads, model, projector, initial state, file) against the 120 s run:
    wall and CPU seconds of the children, medians, interleaved."""
    import resource

    def children_cpu():
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    case = str(Path(__file__).resolve().parents[1] / "cases" / "tacoma.toml")
    with tempfile.TemporaryDirectory() as tmp:
        def cli(t_end):
            return [sys.executable, "-m", "femmelan", "run", case, "-o", str(Path(tmp) / "run.h5"), "--force",
                    "--no-progress", "--set", f"mesh.elements={elements}", "--set", f"time.dt={dt}", "--set",
                    f"time.t_end={t_end}"]
        commands = {name: [sys.executable, "-c", code] for name, code in FLOOR_STAGES}
        commands["femmelan run, 4 steps"] = cli(4 * dt)
        commands["femmelan run, 120 s"] = cli(120.0)
        subprocess.run(commands["femmelan run, 4 steps"], check=True, capture_output=True)  # the kernel cache
        wall, cpu = {name: [] for name in commands}, {name: [] for name in commands}
        for _ in range(repeats):
            for name, cmd in commands.items():
                t0, c0 = time.perf_counter(), children_cpu()
                subprocess.run(cmd, check=True, capture_output=True)
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(children_cpu() - c0)
    print(f"a process's fixed cost, N = {elements}, dt = {dt} s (median of {repeats}, interleaved; seconds)")
    for name in commands:
        print(f"  {name:24s} {statistics.median(wall[name]):6.3f} wall {statistics.median(cpu[name]):6.3f} CPU")
    run, floor = (statistics.median(wall[f"femmelan run, {k}"]) for k in ("120 s", "4 steps"))
    print(f"  the 120 s run beyond the 4-step process: {run - floor:.3f} s wall")


def _bare_chunks(case, per_row: bool, checks: bool, dispatched: bool = False) -> float:
    """CPU time [s] of a bare run of ``case`` (:data:`BARE_SCRIPT`'s compiled loop, in this
    process): one call for all steps, or one call per output row (``per_row``; with
    ``dispatched`` each through numba's dispatcher, not ``loop.DirectCall``'s direct call),
    with the validity monitor's checks between rows inside the loop (``checks``, their records
    taken by the monitor), nothing else (no observers, rows, energies)."""
    from femmelan.integrators import loop
    from femmelan.runners.fe import FERun

    run = FERun(case)
    run.monitor.start(run.info)
    if checks:
        run.validity.start(run.info)
        run._vd = run.validity.loop_sampling(run.every // run.validity.every + 2)
    state = run.initial
    t0 = time.process_time()
    if dispatched:  # the chunks' first call sets the run's loop up; then numba's dispatcher every time
        state, _ = run._chunk(state, run.every)
        run._advance_call = lambda key, *args: loop.advance(*args)
    while state.step < run.n_steps:
        state, _ = run._chunk(state, run.every if per_row else run.n_steps)
    return time.process_time() - t0


def bare_loop_parts(repeats: int, runs=((64, 0.01, 120.0), (512, 0.01, 60.0))) -> None:
    """What a run costs beyond the bare compiled loop of the same algorithm (same steppers,
    the kept factor refreshed at the same steps), in one process, interleaved, CPU time: the
    loop in one call, one call per output row (through numba's dispatcher, and called
    directly as runs do), with the validity checks between rows, and the whole ``simulate``
    without an output file (observers, rows, energies, summary)."""
    print(f"a run against its bare compiled loop, in one process (CPU time, median of {repeats}, interleaved)")
    for elements, dt, t_end in runs:
        case = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}"])
        simulate(case.with_values(time={"t_end": 4 * dt}))  # kernels loaded

        def whole():
            c0 = time.process_time()
            simulate(case)
            return time.process_time() - c0

        variants = {"one call": lambda: _bare_chunks(case, False, False),
                    "a call per row, dispatched": lambda: _bare_chunks(case, True, False, True),
                    "a call per row": lambda: _bare_chunks(case, True, False),
                    "+ validity checks": lambda: _bare_chunks(case, True, True),
                    "simulate, no output": whole}
        samples = {name: [] for name in variants}
        for _ in range(repeats):
            for name, fn in variants.items():
                samples[name].append(fn())
        med = {name: statistics.median(v) for name, v in samples.items()}
        base = med["one call"]
        print(f"N = {elements}, dt = {dt:g} s, {t_end:g} s: " + "; ".join(
            f"{name} {t:.3f} s ({t / base:.3f})" for name, t in med.items()))


def output_cost(repeats: int) -> None:
    """Whole processes with the default output against the same run without an output file."""
    print(f"whole processes, 120 s Tacoma runs (N = 4096: 12 s), default output against none "
          f"(wall time, median of {repeats}, the variants interleaved)")
    print(f"{'N':>6s} {'dt':>6s} {'t_end':>6s} {'femmelan run':>13s} {'script+output':>14s} {'no output':>10s} "
          f"{'bare loop':>10s} {'run/none':>9s} {'output/none':>12s} {'run/bare':>9s}")
    for elements, dt, t_end in PROCESS_RUNS:
        whole_process(elements, dt, t_end, "none")  # warm the kernel cache and the file system
        samples = {v: [] for v in ("cli", "output", "none", "bare")}
        for _ in range(repeats):
            for variant in samples:
                samples[variant].append(whole_process(elements, dt, t_end, variant))
        cli, out, none, bare = (statistics.median(samples[v]) for v in ("cli", "output", "none", "bare"))
        print(f"{elements:6d} {dt:6.3f} {t_end:6.0f} {cli:11.2f} s {out:12.2f} s {none:8.2f} s {bare:8.2f} s "
              f"{cli / none:9.3f} {out / none:12.3f} {cli / bare:9.3f}")


def writer_cost(repeats: int, runs=((64, 0.01, 120.0), (512, 0.01, 120.0))) -> None:
    """The writer's background thread against the same blocks written in the run's thread:
    ``simulate`` in this process with the default output, with the output's blocks written
    synchronously (``HDF5Writer._hand_off`` replaced by :meth:`~HDF5Writer.flush`, i.e. the
    writer before the thread), and without output; interleaved, wall-time medians."""
    from femmelan.io import writer as writer_module

    def synchronous(self):
        self.flush()
        return True

    threaded = writer_module.HDF5Writer._hand_off
    print(f"output written by the writer's thread against in the run's thread (one process, wall time, "
          f"median of {repeats}, interleaved)")
    print(f"{'N':>6s} {'dt':>6s} {'t_end':>6s} {'thread':>9s} {'in run':>9s} {'no output':>10s} "
          f"{'thread/none':>12s} {'in run/none':>12s}")
    for elements, dt, t_end in runs:
        case = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}"])
        samples = {v: [] for v in ("thread", "in run", "none")}
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "run.h5"
            simulate(case)  # compile / load the kernels
            for _ in range(repeats):
                for variant in samples:
                    writer_module.HDF5Writer._hand_off = synchronous if variant == "in run" else threaded
                    t0 = time.perf_counter()
                    simulate(case, output=None if variant == "none" else out, overwrite=True)
                    samples[variant].append(time.perf_counter() - t0)
            writer_module.HDF5Writer._hand_off = threaded
        thread, sync, none = (statistics.median(samples[v]) for v in samples)
        print(f"{elements:6d} {dt:6.3f} {t_end:6.0f} {thread:7.3f} s {sync:7.3f} s {none:8.3f} s "
              f"{thread / none:12.3f} {sync / none:12.3f}")


def index_cost(repeats: int, elements: int = 64, t_end: float = 1200.0) -> None:
    """The XDMF index of a long run (N = 64, dt = 10 ms, 12 000 rows, amplitude 0.5 m): its
    rewrites and their share of the run's wall time, as written now (a slow index waits
    ``INDEX_SPACING`` times its last rewrite) against rewritten with every block
    (``INDEX_QUICK = inf``, the writer before); one process, interleaved, medians."""
    from femmelan.io import writer as writer_module
    from femmelan.io import xdmf

    write, quick = xdmf.XdmfIndex.write, writer_module.INDEX_QUICK
    spent = []

    def timed(self):
        t0 = time.perf_counter()
        write(self)
        spent.append(time.perf_counter() - t0)

    case = load_case(None, [f"mesh.elements={elements}", "time.dt=0.01", f"time.t_end={t_end}",
                            "initial.amplitude=0.5"])
    samples = {v: [] for v in ("now", "every block")}
    xdmf.XdmfIndex.write = timed
    try:
        with tempfile.TemporaryDirectory() as tmp:
            simulate(case.with_values(time={"t_end": 0.04}), output=Path(tmp) / "w.h5", overwrite=True)
            for _ in range(repeats):
                for variant in samples:
                    writer_module.INDEX_QUICK = quick if variant == "now" else float("inf")
                    spent.clear()
                    t0 = time.perf_counter()
                    simulate(case, output=Path(tmp) / "run.h5", overwrite=True)
                    samples[variant].append((time.perf_counter() - t0, len(spent), sum(spent)))
    finally:
        xdmf.XdmfIndex.write, writer_module.INDEX_QUICK = write, quick
    print(f"the XDMF index of a {t_end:g}-s run, N = {elements}, dt = 10 ms (median of {repeats}, interleaved)")
    for variant, runs in samples.items():
        wall, count, index = (statistics.median(r[i] for r in runs) for i in range(3))
        print(f"  {variant:12s} wall {wall:7.2f} s, {count:4.0f} rewrites, {index:6.3f} s ({100 * index / wall:.1f} %)")


def run_cpu_time(case, short):
    """CPU seconds of ``simulate(case)`` less those of ``simulate(short)`` (the same case over
    4 steps: model, projector, initial state), with both results."""
    c0 = time.process_time()
    result = simulate(case)
    c1 = time.process_time()
    setup = simulate(short)
    c2 = time.process_time()
    return (c1 - c0) - (c2 - c1), result, setup


def in_run_iteration_costs(repeats: int) -> None:
    """CPU time per element of one Newton iteration inside whole runs (the run's CPU time,
    less that of a 4-step run of the same case (the setup), divided by its Newton
    iterations: predictor, convergence checks, the criterion's watch and the validity
    monitor included) against the isolated iteration of :func:`newton_iteration_costs`,
    measured in the same run."""
    print(f"Newton iteration per element, inside a run (no output) against isolated (CPU time, median of {repeats})")
    print(f"{'N':>6s} {'dt':>6s} {'t_end':>6s} {'its/step':>9s} {'in a run':>10s} {'isolated':>10s} {'ratio':>6s}")
    for elements, dt, t_end in ((64, 0.01, 120.0), (512, 0.01, 30.0), (4096, 0.01, 5.0)):
        case = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}"])
        short = case.with_values(time={"t_end": 4 * dt})  # the setup (model, projector, initial state)
        simulate(short)  # kernels loaded
        runs, isolated = [], []
        for _ in range(repeats):
            cpu, res, setup = run_cpu_time(case, short)
            runs.append(cpu / (res.newton_iterations - setup.newton_iterations) / elements)
            isolated.append(newton_iteration_costs(elements, 1, clock=time.process_time)[0] / elements)
        a, b = statistics.median(runs), statistics.median(isolated)
        print(f"{elements:6d} {dt:6.3f} {t_end:6.0f} {res.newton_iterations / res.steps:9.2f} {a * 1e6:8.3f}us "
              f"{b * 1e6:8.3f}us {a / b:6.2f}")


def stable_cases(base, members: int) -> list:
    """``members`` stable threshold runs of ``base``: amplitudes 0.25 … 1.5 m of its mode."""
    return [base.with_values(initial={"amplitude": float(a)}) for a in np.linspace(0.25, 1.5, members)]


def throughputs(variants: dict, repeats: int) -> dict[str, float]:
    """Run-seconds per core-second of each variant (a callable returning run summaries with
    ``t_final``), the variants interleaved ``repeats`` times, medians; CPU time of this process."""
    rates = {name: [] for name in variants}
    for _ in range(repeats):
        for name, fn in variants.items():
            c0 = time.process_time()
            out = fn()
            rates[name].append(sum(o["t_final"] for o in out) / (time.process_time() - c0))
    return {name: statistics.median(v) for name, v in rates.items()}


def batch_throughput(repeats: int, members: int = 32, damped: bool = True) -> None:
    """Run-seconds per core-second of ``members`` stable threshold runs (mode 9, 0.25 … 1.5 m;
    10 s at N = 64, 4 s at N = 128, and with ``damped`` 10 s at N = 64 with ζ = 0.5 %,
    ``DAMPING``) one at a time (``run_summary``) and as ensembles of B lanes
    (:func:`femmelan.studies.runs.run_batch`; B = 1 is the ensemble machinery on one lane),
    the variants interleaved; CPU time of this process (single-threaded)."""
    from femmelan.studies.runs import run_batch, run_summary

    print(f"batch throughput, {members} stable runs (run-seconds per core-second, median of {repeats})")
    rows = [(64, 0.005, 10.0, []), (128, 0.0025, 4.0, [])] + ([(64, 0.005, 10.0, DAMPING)] if damped else [])
    for elements, dt, t_end, extra in rows:
        base = load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}", *extra])
        cases = stable_cases(base, members)
        variants = {"one at a time": lambda: [run_summary(c) for c in cases]}
        for B in (1, 4, 8, 16, 32):
            variants[f"B = {B}"] = (lambda B: lambda: run_batch(cases, widths=(B,), min_fill=1.0 / B))(B)
        run_batch(cases[:4], widths=(4,), min_fill=0.25)
        run_summary(cases[0])  # kernels loaded
        rates = throughputs(variants, repeats)
        one, b1 = rates["one at a time"], rates["B = 1"]
        print(f"N = {elements}, dt = {dt:g} s, {t_end:g} s runs{', damped' if extra else ''}: " + "; ".join(
            f"{name} {v:.1f} ({v / one:.2f}x, {v / b1:.2f}x B=1)" for name, v in rates.items()))


def lane_assembly(repeats: int, members: int = 32) -> None:
    """Why studies send only batched-assembly cases to the lanes: 32 stable 10-s runs
    (mode 9, 0.25 … 1.5 m, N = 64, dt = 5 ms) one at a time, as an ensemble of 32 lanes with
    the batched assembly (Newmark), and as one whose lanes assemble one by one with the
    scalar kernels (Newmark forced so, and the discrete gradient, whose lanes always do);
    run-seconds per core-second, one process, interleaved, medians."""
    import femmelan.studies.runs as runs_module
    from femmelan.integrators.ensemble import Ensemble
    from femmelan.studies.runs import run_batch, run_summary

    class LaneByLane(Ensemble):
        """An ensemble that ``run_batch`` accepts (``plain``) but whose lanes assemble one by one."""

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.plain = True

        def run(self, *args, **kwargs):
            self.plain = False
            return super().run(*args, **kwargs)

    def lanes(cases, one_by_one):
        runs_module.Ensemble = LaneByLane if one_by_one else Ensemble
        try:
            return run_batch(cases, widths=(members,), min_fill=1.0 / members)
        finally:
            runs_module.Ensemble = Ensemble

    print(f"lanes assembled batched against one by one, {members} stable runs (run-seconds per core-second, "
          f"median of {repeats})")
    for scheme in ("newmark", "discrete-gradient"):
        base = load_case(None, ["mesh.elements=64", "time.dt=0.005", "time.t_end=10", f"time.scheme={scheme}"])
        cases = stable_cases(base, members)
        variants = {"one at a time": lambda: [run_summary(c) for c in cases],
                    "lanes one by one": lambda: lanes(cases, True)}
        if scheme == "newmark":
            variants["lanes batched"] = lambda: lanes(cases, False)
        for fn in variants.values():
            fn()  # kernels loaded
        rates = throughputs(variants, repeats)
        one = rates["one at a time"]
        print(f"  {scheme}: " + "; ".join(f"{name} {v:.1f} ({v / one:.2f}x)" for name, v in rates.items()))


def modal_run(repeats: int) -> None:
    """The modal 120 s run (10 + 4 modes, mode 9 at 3.87 m): the compiled DOP853 against
    solve_ivp's, wall and CPU time (``scripts/bench_modal.py``, interleaved runs)."""
    modal = compare_methods(repeats=repeats)
    fast, ivp = modal["dop853-compiled"], modal["DOP853"]
    print(f"modal 10 + 4 run of 120 s (median of {repeats}): dop853-compiled {fast['wall']:.3f} s wall, "
          f"{fast['cpu']:.3f} s CPU; solve_ivp DOP853 {ivp['wall']:.3f} s wall, {ivp['cpu']:.3f} s CPU; "
          f"ratio {ivp['cpu'] / fast['cpu']:.1f} (CPU)")


#: (N, dt [s], amplitude [m], damped) of the hanger-model rows; damped: ζ = 0.5 % (``DAMPING``),
#: on the deck of both models
HANGER_RUNS = ((64, 0.01, 0.3, False), (64, 0.01, 3.87, False), (128, 0.005, 0.3, False), (128, 0.005, 3.87, False),
               (64, 0.01, 3.87, True))


def hanger_costs(repeats: int, t_end: float = 10.0) -> None:
    """Cost per step [ms] of the elastic-hanger model against the inextensible one: whole
    ``simulate`` runs (no output file) over ``t_end``, interleaved, medians of ``repeats``;
    CPU time (other processes' turns on a shared machine are not counted), less that of a
    4-step run of the same case (the setup: model, cable equilibrium, projector).  The
    ratio is the median of the per-repeat ratios (the two runs of a repeat back to back,
    their order alternating): on a shared machine the slow samples come in bursts."""
    print(f"hanger models, CPU time per step over {t_end:g} s (medians of {repeats}, interleaved; ratio: the median "
          f"of the repeats' elastic / inextensible)")
    print(f"{'N':>5s} {'dt':>7s} {'a (m)':>6s} {'damped':>6s} {'inextensible':>13s} {'elastic':>9s} {'ratio':>6s} "
          f"{'iter/step':>12s} {'max iter':>9s} {'slack max':>10s}")
    for elements, dt, amplitude, damped in HANGER_RUNS:
        sets = [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}", "output.interval=1.0",
                f"initial.amplitude={amplitude}", *(DAMPING if damped else [])]
        cases = (load_case(None, sets), load_case(None, [*sets, "hangers.model=elastic"]))
        shorts = [case.with_values(time={"t_end": 4 * dt}) for case in cases]
        for case in cases:
            simulate(case)  # warm the kernel cache
        samples, results = ([], []), [None, None]
        for r in range(repeats):
            for k in (0, 1) if r % 2 == 0 else (1, 0):  # alternate the order within a pair
                cpu, results[k], setup = run_cpu_time(cases[k], shorts[k])
                samples[k].append(cpu / (results[k].steps - setup.steps))
        t_in, t_el = (statistics.median(v) * 1e3 for v in samples)
        ratio = statistics.median(e / i for i, e in zip(*samples))  # paired: the two runs of one repeat
        r_in, r_el = results
        slack = _slack_fraction(cases[1])
        print(f"{elements:5d} {dt:7.4f} {amplitude:6.2f} {'yes' if damped else 'no':>6s} {t_in:10.3f} ms {t_el:6.3f} ms {ratio:6.2f} "
              f"{r_in.newton_iterations / r_in.steps:5.2f} {r_el.newton_iterations / r_el.steps:5.2f} "
              f"{r_in.max_newton_iterations:4d} {r_el.max_newton_iterations:4d} {slack:10.2f}")


def _slack_fraction(case) -> float:
    """The largest fraction of slack hanger quadrature points over the first second of an elastic run."""
    from femmelan.integrators import get_scheme
    from femmelan.model.hangers import ElasticHangers
    from femmelan.runners import build_model

    model = build_model(case)
    state = initial_state(model, *case.initial.dof_vectors(model.space))
    stepper = get_scheme("newmark").prepare(model, case.time.dt)
    worst = 0.0
    for _ in range(int(round(1.0 / case.time.dt))):
        state = stepper.step(state)
        _, hp, hm = ElasticHangers.tensions(model, state.U)
        worst = max(worst, float(np.mean(hp == 0)), float(np.mean(hm == 0)))
    return worst


#: the variants of the step-cost rows: plain; Rayleigh damping (ζ = 0.5 % at modes 2 and 9);
#: a harmonic modal load (the driven runs of docs/loads.md); a fixed eccentric lane load
#: (e = 2 m over the whole span: the torque term in every Newton iteration); damping and
#: the modal load together
DAMPING = ["damping.ratio=0.005", "damping.frequencies=[0.13033,0.69033]"]
MODAL_LOAD = ["load.0.p=500.0", "load.0.shape='mode'", "load.0.mode=9", "load.0.frequency=0.6903"]
STEP_VARIANTS = {"plain": [], "damping": DAMPING, "modal load": MODAL_LOAD,
                 "eccentric load": ["load.0.p=9340.0", "load.0.e=2.0"], "damped driven": DAMPING + MODAL_LOAD}


def step_costs(elements, dt, scheme, repeats, t_end=10.0):
    """Median CPU time per step [s] of each :data:`STEP_VARIANTS` entry and its Newton
    iterations per step: whole ``simulate`` runs of ``t_end`` without an output file (the
    compiled time loop, as a user's run), the variants interleaved in every repeat so that
    the machine's load hits them alike; CPU time, not wall time: on a shared machine the
    wall time of a single-threaded loop counts the other processes' turns too."""
    cases = {name: load_case(None, [f"mesh.elements={elements}", f"time.dt={dt}", f"time.t_end={t_end}",
                                    f"time.scheme={scheme!r}", "output.interval=1.0", *extra])
             for name, extra in STEP_VARIANTS.items()}
    for case in cases.values():
        simulate(case)  # compile, warm up
    samples = {name: [] for name in cases}
    iterations = {}
    for _ in range(repeats):
        for name, case in cases.items():
            t0 = time.process_time()
            result = simulate(case)
            samples[name].append((time.process_time() - t0) / result.steps)
            iterations[name] = result.newton_iterations / result.steps
    return {name: statistics.median(v) for name, v in samples.items()}, iterations


def step_cost_table(repeats: int) -> None:
    print(f"CPU time of one time step with damping and live loads, N = 128, dt = 2.5 ms, mode 9 at 3.87 m, "
          f"whole 10 s runs without output (median of {repeats}; Newton iterations per step in brackets)")
    for scheme in ("newmark", "discrete-gradient"):
        c, its = step_costs(128, 0.0025, scheme, repeats)
        print(f"{scheme:18s} " + "  ".join(f"{k} {v * 1e6:6.1f}us [{its[k]:.2f}] {v / c['plain']:.3f}x"
                                           for k, v in c.items()))


@nb.njit
def _repeat_factor(fn, chol, band, u, m):
    for _ in range(m):
        chol[:, :] = band
        fn(chol, u)


@nb.njit
def _repeat_solve(chol, R, R0, m):
    for _ in range(m):
        R[:, :] = R0
        band_cholesky_solve(chol, R)


@nb.njit
def _repeat_assembly(U, slots, res, band, b, kc, m, with_band=True):
    for _ in range(m):
        assembly.add_nonlinear(U, slots, res, band, b, kc, with_band)


@nb.njit
def _repeat_hangers(U, geo, ell, res, band, m):
    for _ in range(m):
        hanger_kernels.add_hanger_terms(U, geo, ell, res, band, True)


@nb.njit
def _repeat_iteration(U, ws, rhs, m):
    """One plain Newton iteration (``newton._assemble`` with the tangent, then the solve) ``m``
    times; ``ws``: :attr:`~femmelan.integrators.newton.NewtonSystem.workspace`."""
    for _ in range(m):
        _assemble(U, U, ws[0], ws[1], rhs, ws[2], ws[3], ws[11], ws[12], ws[13], ws[14], False, ws[17], ws[18], True,
                  ws[19], ws[9], ws[10])
        factor_solve_lowrank(ws[12], ws[14], ws[13], ws[11], ws[15], ws[20], ws[21], ws[22], ws[23], ws[24], ws[25],
                             ws[26], ws[27], ws[28])


def interleaved_medians(pieces: dict, repeats: int, inner: int) -> dict:
    """µs per call of each ``pieces[name]()`` (a call that runs ``inner`` calls in one compiled
    loop): after one call each (compilation), the median of ``repeats`` samples taken in turn."""
    for fn in pieces.values():
        fn()
    samples = {name: [] for name in pieces}
    for _ in range(repeats):
        for name, fn in pieces.items():
            t0 = time.perf_counter()
            fn()
            samples[name].append((time.perf_counter() - t0) / inner * 1e6)
    return {name: statistics.median(v) for name, v in samples.items()}


def kernel_costs(repeats: int, elements=(128, 512), inner: int = 20) -> None:
    """The table of ``--kernels`` (µs per call: the median of ``repeats`` interleaved samples,
    each the mean of ``inner`` calls in one compiled loop)."""
    from femmelan.banded import _factor_any
    from femmelan.integrators import get_scheme
    from femmelan.runners import build_model

    print(f"pieces of one Newton iteration at a slack state (Tacoma case at 3 s, dt = 10 ms), µs per call, "
          f"median of {repeats} interleaved")
    for n_el in elements:
        for hangers in ("inextensible", "elastic"):
            case = load_case(None, [f"mesh.elements={n_el}", "time.dt=0.01", f"hangers.model={hangers!r}"])
            model = build_model(case)
            state = initial_state(model, *case.initial.dof_vectors(model.space))
            stepper = get_scheme("newmark").prepare(model, 0.01)
            for _ in range(300):
                state = stepper.step(state)
            ws, U, slots = stepper.newton.workspace, state.U.copy(), model.slots
            res, band, b, kc = (a.copy() for a in ws[11:15])
            rhs = np.zeros_like(U)
            _assemble(U, U, ws[0], ws[1], rhs, slots, ws[3], res, band, b, kc, False, ws[17], ws[18], True, ws[19],
                      ws[9], ws[10])  # the iteration's residual and tangent
            tangent, kd = band.copy(), band.shape[1] - 1
            chol, u = np.zeros_like(tangent), np.zeros(kd + 1)
            chol[:, :] = tangent
            band_cholesky(chol, u)
            R0 = np.ascontiguousarray(np.column_stack([res, b[0], b[1]]))
            R = R0.copy()
            ab = np.ascontiguousarray(tangent.T)
            hgeo, hell = slots[3]
            pieces = {
                "factor (unrolled)": lambda: _repeat_factor(band_cholesky, chol, tangent, u, inner),
                "factor (generic loop)": lambda: _repeat_factor(_factor_any, chol, tangent, u, inner),
                "factor (LAPACK dpbtrf)": lambda: [sl.cholesky_banded(ab, check_finite=False) for _ in range(inner)],
                "substitutions (3 columns)": lambda: _repeat_solve(chol, R, R0, inner),
                "nonlinear assembly": lambda: _repeat_assembly(U, slots, res, band, b, kc, inner),
                "  its residual alone": lambda: _repeat_assembly(U, slots, res, band, b, kc, inner, False),
                "  its hanger part": lambda: _repeat_hangers(U, hgeo, hell, res, band, inner),
                "whole iteration": lambda: _repeat_iteration(U, ws, rhs, inner),
            }
            med = interleaved_medians(pieces, repeats, inner)
            print(f"N = {n_el}, {hangers} (n = {model.space.n_dofs}, kd = {kd}): " + ", ".join(
                f"{name} {t:.1f}" for name, t in med.items()))
            print(f"    unrolled factor against the generic loop {med['factor (generic loop)'] / med['factor (unrolled)']:.2f}x, "
                  f"against LAPACK {med['factor (LAPACK dpbtrf)'] / med['factor (unrolled)']:.2f}x")


class _LastState(Observer):
    """Keeps the last state a run hands out (rows only)."""

    every_step = False

    def update(self, state, row):
        self.state = state
        return False


@nb.njit
def _repeat_advance(m, step0, dt, U, V, A, data, vd):
    """``m`` steps of the run's compiled loop from ``(U, V, A)`` (in place)."""
    (kind, params, workspaces, stages, stage_dt, fc, mass, stiffness, constrained, wt, max_theta, max_w,
     onset, level, horizon, _, scratch, out) = data
    loop.advance(m, step0, dt, U, V, A, kind, params, workspaces, stages, stage_dt, fc, mass, stiffness,
                 constrained, wt, max_theta, max_w, onset, level, horizon, False, scratch, out, vd)
    vd[14][0] = 0


@nb.njit
def _repeat_stage(m, kind, p, ws, t, dt, U0, V0, A0, scratch, mass, stiffness, constrained, fc):
    """``m`` times the same stage from ``(U0, V0, A0)``: predictor, Newton, corrector, flow;
    returns the Newton iterations of one."""
    its = 0
    for _ in range(m):
        status, its = loop._stage(kind, p, ws, t, dt, U0, V0, A0, scratch[3], scratch[4], scratch[5], scratch[6],
                                  scratch[7], mass, stiffness, constrained, fc)
    return its


@nb.njit
def _repeat_newton(m, U0, U_guess, U, rhs, ws):
    """``m`` times Newton from the same first guess (``newton_solve``: its iterations and the
    residual-only assembly that accepts the last one)."""
    for _ in range(m):
        U[:] = U_guess
        solve_in(U0, U, rhs, ws)


@nb.njit
def _plain_maxima(P, U, maxima):
    for k in range(P.shape[0]):
        acc = 0.0
        for j in range(U.size):
            acc += P[k, j] * U[j]
        maxima[k] = max(maxima[k], abs(acc))


@nb.njit
def _repeat_plain_watch(m, U, P_theta, P_w, max_theta, max_w):
    """The baseline of ``watch_rows``, the watch it replaced: each mode's sum over every DOF,
    one mode after the other (the onset tests left out)."""
    for _ in range(m):
        _plain_maxima(P_theta, U, max_theta)
        _plain_maxima(P_w, U, max_w)


@nb.njit
def _repeat_watch_rows(m, U, t, wt, max_theta, max_w, onset, level, horizon):
    for _ in range(m):
        watch_rows(U, t, wt[0], wt[1], wt[2], wt[3], wt[4], max_theta, max_w, onset, level, horizon)


@nb.njit
def _repeat_validity(m, U, t, vd):
    for _ in range(m):
        vd[14][0] = 0
        loop.sample_validity(U, t, vd)
    vd[14][0] = 0


def step_parts(repeats: int, runs=((64, 0.01), (512, 0.01)), inner: int = 40) -> None:
    """The table of ``--step-parts``: one step of the compiled time loop broken down, µs per
    call, medians of ``repeats`` interleaved samples (each the mean of ``inner`` calls in one
    compiled loop), at the state of the Tacoma case after 3 s (hangers slack: the case's
    Newton counts): the loop's step with and without the validity monitor's sampling, its
    stage (predictor, Newton, corrector, energy flow), Newton alone from the stage's first
    guess, one plain Newton iteration (assembly with tangent + solve), the criterion's watch
    (:func:`~femmelan.integrators.watch.watch_rows`, and the plain sums over every DOF that it
    replaced) and one validity check (made every ``every``-th step)."""
    from femmelan.runners import FERun
    from femmelan.monitors import EnergyMonitor

    print(f"one step of the compiled loop, broken down (Tacoma case at 3 s, Newmark), µs per call, median of {repeats}")
    for n_el, dt in runs:
        case = load_case(None, [f"mesh.elements={n_el}", f"time.dt={dt}", "time.t_end=3.0"])
        run, last = FERun(case), _LastState()
        run.execute([last], EnergyMonitor())
        state, data, vd = last.state, run._loop, run._vd
        every = int(vd[15])
        kind, params, workspaces, stages, stage_dt, fc, mass, stiffness, constrained = data[:9]
        wt, max_theta, max_w, onset, level, horizon = data[9:15]
        scratch = data[16]
        P_theta, P_w = run.monitor.P_theta, run.monitor.P_w
        ws, p, h = workspaces[stages[0]], params[stages[0]], stage_dt[0]
        U0, V0, A0 = (np.array(a, dtype=float) for a in (state.U, state.V, state.A))
        # the stage's first guess and right-hand side, as _stage makes them
        U_guess, V_tmp, U_pred, rhs = (np.empty_like(U0) for _ in range(4))
        load = forcing.external_at(fc, loop._stage_time(kind, p, state.t, h))
        loop.predict(kind, p, h, U0, V0, A0, U_guess, V_tmp, U_pred, rhs, mass, stiffness, load, constrained)
        U_work = np.empty_like(U0)
        U_it, rhs_it = U0.copy(), np.zeros_like(U0)
        no_vd = loop.NO_SAMPLING
        U_m, V_m, A_m = (np.empty_like(U0) for _ in range(3))

        def advance(vd_used):  # the same `inner` steps from the state at 3 s each time
            U_m[:], V_m[:], A_m[:] = U0, V0, A0
            _repeat_advance(inner, state.step, dt, U_m, V_m, A_m, data, vd_used)

        pieces = {
            "loop step, validity sampled": lambda: advance(vd),
            "loop step, no sampling": lambda: advance(no_vd),
            "stage": lambda: _repeat_stage(inner, kind, p, ws, state.t, h, U0, V0, A0, scratch, mass, stiffness,
                                           constrained, fc),
            "Newton (newton_solve)": lambda: _repeat_newton(inner, U0, U_guess, U_work, rhs, ws),
            "one plain iteration": lambda: _repeat_iteration(U_it, ws, rhs_it, inner),
            "watch": lambda: _repeat_watch_rows(inner, U0, state.t, wt, max_theta.copy(), max_w.copy(),
                                                onset.copy(), level, horizon),
            "  plain watch (all DOFs)": lambda: _repeat_plain_watch(inner, U0, P_theta, P_w, max_theta.copy(),
                                                                    max_w.copy()),
            "validity check": lambda: _repeat_validity(inner, U0, state.t, vd),
        }
        med = interleaved_medians(pieces, repeats, inner)
        its = _repeat_stage(1, kind, p, ws, state.t, h, U0, V0, A0, scratch, mass, stiffness, constrained, fc)
        step, stage, newton = med["loop step, no sampling"], med["stage"], med["Newton (newton_solve)"]
        print(f"N = {n_el}, dt = {dt} ({its} Newton iterations in the timed stage; a check every {every} steps): "
              + ", ".join(f"{name} {t:.1f}" for name, t in med.items()))
        print(f"    of the step without sampling: Newton {newton / step:.0%}, its {its} plain iterations "
              f"{its * med['one plain iteration'] / step:.0%}, the rest of the stage (predictor, corrector, flow) "
              f"{(stage - newton) / step:.0%}, watch {med['watch'] / step:.0%}, the loop's own work (copies, "
              f"finiteness) {(step - stage - med['watch']) / step:.0%}; sampling adds "
              f"{(med['loop step, validity sampled'] - step) / step:+.1%} (one check / every = "
              f"{med['validity check'] / every / step:.1%})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="fewer sizes, one whole run")
    parser.add_argument("--processes", action="store_true", help="only the whole-process output-cost table")
    parser.add_argument("--steps-only", action="store_true", help="only the step costs with damping and loads")
    parser.add_argument("--hangers", action="store_true", help="only the elastic-against-inextensible hanger table")
    parser.add_argument("--runs", action="store_true",
                        help="the README's tables: whole processes, iterations inside runs, batch throughput, modal run")
    parser.add_argument("--kernels", action="store_true", help="only the pieces of one Newton iteration of both hanger models")
    parser.add_argument("--writer", action="store_true",
                        help="only the writer's background thread against blocks written in the run's thread")
    parser.add_argument("--step-parts", action="store_true", help="only one step of the compiled loop, broken down")
    parser.add_argument("--batch", action="store_true", help="only the batch throughput (undamped and damped)")
    parser.add_argument("--bare-parts", action="store_true",
                        help="only a run against its bare compiled loop: per-row calls, validity checks, observers")
    parser.add_argument("--lanes", action="store_true",
                        help="only the lanes' throughput with the batched assembly against one by one")
    parser.add_argument("--index", action="store_true",
                        help="only the XDMF index of a long run: rewrites when due against with every block")
    parser.add_argument("--floor", action="store_true",
                        help="only a process's fixed cost: interpreter, imports, a 4-step run against the 120 s one")
    args = parser.parse_args()
    r = args.repeats
    only = {"step_parts": [lambda: step_parts(max(r, 15))], "writer": [lambda: writer_cost(r)],
            "kernels": [lambda: kernel_costs(max(r, 15))], "hangers": [lambda: hanger_costs(r)],
            "runs": [lambda: output_cost(r), lambda: in_run_iteration_costs(r), lambda: batch_throughput(r),
                     lambda: modal_run(r)],
            "batch": [lambda: batch_throughput(r)], "floor": [lambda: process_floor(r)], "index": [lambda: index_cost(r)],
            "lanes": [lambda: lane_assembly(r)],
            "bare_parts": [lambda: bare_loop_parts(r)], "processes": [lambda: output_cost(r)], "steps_only": [lambda: step_cost_table(r)]}
    for flag, tables in only.items():  # a table-selecting flag: those tables alone
        if getattr(args, flag):
            for table in tables:
                table()
            return
    sizes = [16, 64, 256, 1024] if args.quick else [16, 32, 64, 128, 256, 512, 1024, 2048, 4096]
    print("cost of one Newton iteration (median of %d repeats)" % args.repeats)
    print(f"{'N':>6s} {'iteration':>11s} {'per element':>12s} {'solve':>9s} {'scipy solve':>12s} {'ratio':>6s}")
    costs = {}
    for n in sizes:
        t_it, t_solve, t_base = newton_iteration_costs(n, args.repeats)
        costs[n] = t_it
        print(f"{n:6d} {t_it * 1e6:9.1f}us {t_it / n * 1e6:10.3f}us {t_solve * 1e6:7.1f}us {t_base * 1e6:10.1f}us "
              f"{t_base / t_solve:6.1f}x")
    lo, hi = (256, 4096) if 4096 in costs else (256, 1024)
    print(f"exponent of cost in N between {lo} and {hi}: {np.log(costs[hi] / costs[lo]) / np.log(hi / lo):.3f}")
    step_cost_table(args.repeats)
    for elements, dt in ([(64, 0.01)] if args.quick else [(64, 0.01), (128, 0.0025)]):
        t, res = whole_run(elements, dt, 1 if args.quick else 3)
        print(f"120 s run, N = {elements}, dt = {dt}: {t:.2f} s wall (median), {res.steps} steps, "
              f"{res.newton_iterations / res.steps:.2f} Newton iterations/step, "
              f"{t / res.newton_iterations / elements * 1e6:.3f} us per element per iteration incl. overhead")
    modal = compare_methods(repeats=3 if args.quick else 7)  # scripts/bench_modal.py
    fast, ivp = modal["dop853-compiled"], modal["DOP853"]
    print(f"120 s modal run, 10 + 4 modes (solve_modal, mode 9 at 3.87 m): dop853-compiled {fast['wall']:.3f} s, "
          f"solve_ivp DOP853 {ivp['wall']:.3f} s wall (medians, interleaved), ratio {fast['wall'] / ivp['wall']:.2f}")


if __name__ == "__main__":
    main()
