"""What the validity monitor costs (issue 11: under 5 % of a run).

    PYTHONPATH=. python scripts/bench_validity.py [--t-end 120] [--repeats 3] [--sample-interval 0.02] [--set KEY=VALUE ...]

Runs ``cases/tacoma.toml`` (N = 128, dt = 2.5 ms, Newmark, or as ``--set`` changes it; no output file) alternately
without the monitor (every run's :class:`~femmelan.monitors.validity.ValidityMonitor`
replaced by a no-op observer) and with it, ``--repeats`` times each, and prints the
median wall and CPU times and their ratios; and, inside every run with the monitor,
the time spent in the monitor's ``update`` against the run's wall time (the direct cost,
measured under the same load as the run itself), plus the monitor's indirect cost: the
extra compiled calls of the time loop (one per ``step_interval`` steps instead of one per
output row) times the overhead of one call, measured in the same process (none where its
checks run inside the compiled loop, as they do for either hanger model: there the checks
between rows are part of the loop's time and only the A/B ratio counts them).  These are the
robust figures on a shared machine; the A/B ratio holds every cost but is noisy there.
Compare only ratios measured in the same invocation.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from femmelan.case import load_case
from femmelan.monitors import Observer
from femmelan.monitors import validity as validity_module
from femmelan.runners import base
from femmelan.simulation import simulate

ROOT = Path(__file__).resolve().parents[1]


class NoValidity(Observer):
    """Stands in for the monitor: watches nothing (and lets the run go row to row)."""

    every_step = False

    def __init__(self, *args, **kwargs):
        pass

    def checkpoint(self):
        return {}

    def restore(self, values):
        pass

    def summary(self):
        return {}


class TimedValidity(validity_module.ValidityMonitor):
    """The monitor, adding up the wall time of its ``update`` calls [s] in ``spent``."""

    spent: list[float] = []

    def update(self, state, row):
        t0 = time.perf_counter()
        try:
            return super().update(state, row)
        finally:
            TimedValidity.spent[-1] += time.perf_counter() - t0


def timed(case, monitor) -> tuple[float, float]:
    """``(wall time, CPU time of this process)`` [s] of ``simulate(case)`` with ``monitor``."""
    base.ValidityMonitor = monitor
    try:
        cpu = time.process_time()
        wall = simulate(case).wall_time
        return wall, time.process_time() - cpu
    finally:
        base.ValidityMonitor = validity_module.ValidityMonitor


def _best(call, n: int, batches: int = 15) -> float:
    """Seconds per ``call()``: the minimum over ``batches`` batches of ``n`` calls."""
    best = float("inf")
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(n):
            call()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def unit_costs(case, sample_interval: float) -> tuple[float, float, int]:
    """``(one check [s], one compiled call of the loop without steps [s], step_interval)``."""
    from femmelan.runners import FERun

    run = FERun(case.with_values(time={"t_end": 1.0}))
    run.monitor.start(run.info)
    mon = validity_module.ValidityMonitor(sample_interval)
    mon.start(run.info)
    state = run.initial
    run._chunk(state, 1)  # prepares the loop's data
    return _best(lambda: mon.update(state, True), 2000), _best(lambda: run._chunk(state, 0), 2000), mon.step_interval


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--t-end", type=float, default=120.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--sample-interval", type=float, default=0.02, help="the monitor's sampling [s] (0: every step)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="case overrides, e.g. time.dt=0.01")
    args = p.parse_args()
    case = load_case(ROOT / "cases" / "tacoma.toml", [*args.set, f"time.t_end={args.t_end}"])

    def monitor(*a, **k):
        TimedValidity.spent.append(0.0)
        return TimedValidity(args.sample_interval)

    timed(case.with_values(time={"t_end": 0.1}), monitor)  # compile
    times: dict[str, list[tuple[float, float]]] = {"without": [], "with": []}
    for i in range(args.repeats):
        for name, mon in (("without", NoValidity), ("with", monitor)):
            times[name].append(timed(case, mon))
        print(f"repeat {i + 1}: " + ", ".join(f"{name} {w:.2f} s wall, {c:.2f} s CPU"
                                              for name, ((w, c), *_) in ((n, v[-1:]) for n, v in times.items())),
              flush=True)
    n_steps = round(args.t_end / case.time.dt)
    for k, what in ((0, "wall"), (1, "CPU")):
        m0 = statistics.median(t[k] for t in times["without"])
        m1 = statistics.median(t[k] for t in times["with"])
        print(f"median {what} time of {args.repeats}: without {m0:.2f} s, with {m1:.2f} s: ratio {m1 / m0:.4f} "
              f"({100 * (m1 / m0 - 1):+.1f} %), sample interval {args.sample_interval:g} s; one step "
              f"{1e6 * m0 / n_steps:.1f} us")
    check, call, k = unit_costs(case, args.sample_interval)
    rows = n_steps // max(1, round(case.output.interval / case.time.dt))
    from femmelan.runners.fe import FERun

    # with its checks inside the compiled loop (either hanger model) the monitor adds no calls
    in_loop = FERun.sample_in_loop
    extra_calls = 0 if in_loop else max(0, n_steps // k - rows)
    fractions = [spent / wall for spent, (wall, _) in zip(TimedValidity.spent[1:], times["with"])]
    indirect = statistics.median(extra_calls * call / wall for wall, _ in times["with"])
    print("time in the monitor / run wall time, same run: "
          + ", ".join(f"{100 * f:.2f} %" for f in fractions) + f"; median {100 * statistics.median(fractions):.2f} %")
    print(f"extra compiled calls: {extra_calls} x {1e6 * call:.1f} us = {100 * indirect:.2f} % of the median run; "
          f"direct + indirect: {100 * (statistics.median(fractions) + indirect):.2f} %")
    print(f"one check (min of 15 batches): {1e6 * check:.1f} us; step_interval {k}")


if __name__ == "__main__":
    main()
