"""The validity monitor (MODEL.md §7) against independent truths.

Truths: the variational derivative of the discrete cable energy with respect to the edge
displacement (central finite differences along a localized smooth bump) is ``h±``; the
rest state carries ``h± = M g/2`` and ``T± = H ξ`` exactly; a single vertical mode
``a sin(jπx/L)`` slackens its hangers at about ``8f/(jπ)²`` (small-slope estimate); a
restarted run is bit-identical to the uninterrupted one.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from femmelan.bridge import Bridge
from femmelan.case import load_case
from femmelan.fem import HermiteSpace
from femmelan.model import Model
from femmelan.monitors.validity import ValidityMonitor, describe, hanger_tensions
from femmelan.simulation import simulate


def make_model(n=128, bridge=None, uniform=True):
    """The Tacoma model on n elements; ``uniform=False``: nodes ``L (s + 0.3 sin(2πs)/(2π))``
    (element lengths from 0.7 to 1.3 times L/n)."""
    b = bridge or Bridge()
    if uniform:
        return Model(b, HermiteSpace(b.L, n))
    s = np.linspace(0.0, 1.0, n + 1)
    nodes = b.L * (s + 0.3 * np.sin(2 * np.pi * s) / (2 * np.pi))
    nodes[-1] = b.L
    return Model(b, HermiteSpace.from_nodes(nodes))


def sines(space, coefficients_w, coefficients_theta):
    """DOF vector of ``w = Σ a_k sin(kπx/L)``, ``θ = Σ b_k sin(kπx/L)`` (exact value and slope at the nodes)."""
    from femmelan.initial import sine_series

    return space.interpolate(*sine_series(np.asarray(coefficients_w, float), space.L),
                             *sine_series(np.asarray(coefficients_theta, float), space.L))


def bump(x0: float, half_width: float, amplitude: float = 1.0):
    """``A (1 − r²)⁴`` for ``|r| = |x − x0| / half_width < 1`` (C³), and its slope."""
    def f(x):
        r = (np.asarray(x) - x0) / half_width
        return np.where(np.abs(r) < 1, amplitude * (1 - r * r) ** 4, 0.0)

    def f_x(x):
        r = (np.asarray(x) - x0) / half_width
        return np.where(np.abs(r) < 1, amplitude * 4 * (1 - r * r) ** 3 * (-2 * r) / half_width, 0.0)

    return f, f_x


def cable_energy(model, U):
    """``Σ± [H ∫ ξ (r± − ξ) + (kc/2) Γ±²]`` [J], the model's own discrete terms."""
    terms = model.potential_energy_terms(U)
    return terms["cable_tension"] + terms["cable_stretch"]


# ------------------------------------------------------------------ rest state

@pytest.mark.parametrize("n,uniform", [(16, True), (128, True), (300, True), (100, False)])
def test_rest_values_are_exact(n, uniform):
    m = make_model(n, uniform=uniform)
    ht = hanger_tensions(m, np.zeros(m.space.n_dofs))
    b = m.bridge
    np.testing.assert_allclose(ht.h, b.M * b.g / 2, rtol=2e-15, atol=0)
    np.testing.assert_allclose(ht.T, np.broadcast_to(b.H * b.xi(ht.x), ht.T.shape), rtol=2e-16, atol=0)
    assert np.all(ht.theta == 0.0)


def test_sincos_series_is_exact_to_round_off():
    """The kernel's sin θ, cos θ (Taylor series for |θ| < 0.05 rad) against the library's."""
    from femmelan.monitors.tensions import _sincos

    for th in np.concatenate([np.linspace(-0.06, 0.06, 2001), [1e-300, -1e-12, 0.0499999, 0.05, 1.0, -3.0]]):
        s, c = _sincos(float(th))
        assert abs(s - math.sin(th)) <= 2.3e-16 * max(abs(th), 1e-300) and abs(c - math.cos(th)) <= 2.3e-16, th


# ------------------------------------------------------------------ h± = δΠ_c/δu±

def _fd_and_h(model, U, dU, eps):
    """Central difference of the cable energy along ``dU`` and ``Σ± ∫ h± δu±`` with
    ``δu± = δw ± ℓ cos θ δθ`` (the linearized edge displacement) at the quadrature points."""
    fd = (cable_energy(model, U + eps * dU) - cable_energy(model, U - eps * dU)) / (2 * eps)
    space = model.space
    x, wq, *_ = space.quadrature()
    theta = (space.qp_operator("theta") @ U).reshape(x.shape)
    dw = (space.qp_operator("w") @ dU).reshape(x.shape)
    dth = (space.qp_operator("theta") @ dU).reshape(x.shape)
    ell = model.bridge.ell
    du = np.stack([dw + ell * np.cos(theta) * dth, dw - ell * np.cos(theta) * dth])
    ht = hanger_tensions(model, U)
    weights = np.broadcast_to(wq, x.shape)
    return fd, np.sum(weights * ht.h * du, axis=(1, 2))


@pytest.mark.parametrize("side", [0, 1])
def test_hanger_tension_is_the_variational_derivative_of_the_cable_energy(side):
    """Untwisted deck (θ = 0), bent in modes 1, 3, 9: perturbing one edge only
    (δw = φ/2, δθ = ±φ/(2ℓ), so δu∓ = 0) gives ``dΠ_c = ∫ h± φ``."""
    m = make_model(128)
    U = sines(m.space, [1.5, 0, 0.8, 0, 0, 0, 0, 0, 0.3], [])
    for x0 in (180.0, 426.72, 700.0):
        phi, phi_x = bump(x0, 40.0)
        sign = 1 if side == 0 else -1
        ell = m.bridge.ell
        dU = m.space.interpolate(lambda x: phi(x) / 2, lambda x: phi_x(x) / 2,
                                 lambda x: sign * phi(x) / (2 * ell), lambda x: sign * phi_x(x) / (2 * ell))
        fd, per_side = _fd_and_h(m, U, dU, 1e-4)
        assert abs(per_side[1 - side]) < 1e-12 * abs(per_side[side])  # the other edge does not move
        print(f"side {side}, bump at {x0} m: relative error {abs(fd - per_side[side]) / abs(fd):.2e}")
        assert abs(fd - per_side[side]) < 2e-9 * abs(fd), (x0, fd, per_side)


@pytest.mark.parametrize("uniform", [True, False])
def test_hanger_tension_with_twist_and_stretched_cables(uniform):
    """A twisted (|θ| up to 0.6 rad) and bent deck with Γ± ≠ 0, bumps in w and θ
    separately: ``dΠ_c = Σ± ∫ h± δu±``; also on a non-uniform mesh."""
    m = make_model(128, uniform=uniform)
    U = sines(m.space, [2.0, 0.5, 0.4, 0, 0.2], [0.6, 0.2, 0.1])
    assert min(abs(g) for g in m.cable_lengths(U)) > 0.1  # the nonlocal term matters
    errors = []
    for x0, field in ((250.0, "w"), (430.0, "theta"), (610.0, "w")):
        phi, phi_x = bump(x0, 50.0, 1.0 if field == "w" else 0.05)
        args = (phi, phi_x, None, None) if field == "w" else (None, None, phi, phi_x)
        dU = m.space.interpolate(*args)
        fd, per_side = _fd_and_h(m, U, dU, 1e-4)
        errors.append(abs(fd - per_side.sum()) / abs(fd))
    print("twisted: relative errors", " ".join(f"{e:.2e}" for e in errors))
    assert max(errors) < 2e-9, errors


# ------------------------------------------------------------------ single modes

#: a quarter of the period of the linearized vertical mode (5.37, 1.45, 1.26 s for j = 3, 9, 10)
QUARTER_PERIOD = {3: 1.3, 9: 0.36, 10: 0.31}


def _short_run(mode: int, amplitude: float) -> dict:
    """Validity summary of a quarter period of mode ``mode`` at ``amplitude``, ε = 1e-6."""
    case = load_case(None, ["mesh.elements=128", "time.dt=0.01", f"time.t_end={QUARTER_PERIOD[mode]}",
                            f"output.interval={QUARTER_PERIOD[mode]}", f"initial.mode={mode}",
                            f"initial.amplitude={amplitude}", "initial.perturbation=1e-6"])
    mon = ValidityMonitor(sample_interval=0.0)
    simulate(case, observers=[mon])
    return mon.summary()


@pytest.mark.parametrize("mode", [3, 9, 10])
def test_single_mode_slack_amplitude(mode):
    """``w = a sin(jπx/L)``, a > 0 (downward positive): the hangers slacken first at the
    raised crest (``sin = −1``) nearest midspan, x*, when ``u_xx = a (jπ/L)²`` reaches
    ``c₂ [1 + H y' p r²/(ξ T)] ≈ c₂ ξ(x*)²`` (small slopes, T ≈ H ξ): at
    ``a ≈ ξ(x*)² 8f/(jπ)²``.  x* = L/2 for j = 3 (ξ = 1), 7L/18 (or 11L/18) for j = 9
    (ξ² = 1.0053), 0.45 L (or 0.55 L) for j = 10 (ξ² = 1.0011); the other sign of an odd
    mode raises other crests (1.042 · 8f/(jπ)² for j = 3, at x = L/6).  Within a quarter
    period the initial shape is the most curved one."""
    b = Bridge()
    estimate = 8 * b.f / (mode * math.pi) ** 2
    crests = np.array([(4 * i + 3) / (2 * mode) for i in range(mode)]) * b.L  # sin(jπx/L) = −1
    crests = crests[crests < b.L]
    x_star = crests[np.argmin(np.abs(crests - b.L / 2))]
    refined = estimate * float(b.xi(x_star)) ** 2
    below, above = _short_run(mode, 0.95 * estimate), _short_run(mode, 1.05 * estimate)
    assert below["hangers_slack"] is False and below["min_hanger_ratio"] > 0
    assert above["hangers_slack"] is True and above["first_slack_time"] == 0.0
    assert min(abs(above["first_slack_x"] - x_star), abs(above["first_slack_x"] - (b.L - x_star))) < b.L / 128
    # the slack amplitude by the secant through both runs (h is nearly linear in a)
    r0, r1 = below["min_hanger_ratio"], above["min_hanger_ratio"]
    a_slack = estimate * (0.95 + 0.1 * r0 / (r0 - r1))
    print(f"mode {mode}: slack at a = {a_slack:.4f} m = {a_slack / estimate:.4f} x 8f/(j pi)^2, "
          f"refined estimate {refined / estimate:.4f}")
    assert abs(a_slack / refined - 1) < 5e-3


# ------------------------------------------------------------------ summary


def test_run_command_reports_validity(tmp_path, capsys):
    """``femmelan run`` prints the validity line, ``--json`` carries the object, the file the
    per-row datasets; mode 9 at 3.87 m (cases/tacoma.toml) is 5.5 times its slack amplitude."""
    import json

    from femmelan.cli import main
    from femmelan.io import open_result

    small = ["--set", "mesh.elements=32", "--set", "time.t_end=0.5", "--set", "time.dt=0.01"]
    case = str(Path(__file__).resolve().parents[1] / "cases" / "tacoma.toml")
    assert main(["run", case, *small, "-o", str(tmp_path / "r.h5"), "--no-progress"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("validity:"))
    assert line.startswith("validity: hangers slack from t = 0 s at x = ")
    assert line.endswith("beyond it the inextensible-hanger model does not hold")
    assert main(["run", case, *small, "-o", str(tmp_path / "r.h5"), "--force", "--json"]) == 0
    v = json.loads(capsys.readouterr().out)["validity"]
    assert v["hangers_slack"] and v["first_slack_time"] == 0.0 and v["min_hanger_ratio"] < -1
    res = open_result(tmp_path / "r.h5")
    assert res.validity["hanger_ratio"].shape == (res.n_rows, 32)
    assert res.validity["min_hanger_ratio"].min() == pytest.approx(v["min_hanger_ratio"])


def test_modal_runs_are_watched_at_their_rows():
    case = load_case(None, ["solver.kind=modal", "mesh.elements=32", "time.t_end=1", "time.dt=0.01",
                            "output.interval=0.05", "initial.amplitude=3.87"])
    v = simulate(case).validity
    assert v["sampled"] == "output rows" and v["hangers_slack"] and v["first_slack_time"] == 0.0


def test_monitor_summary_keys_and_describe():
    case = load_case(None, ["mesh.elements=32", "time.t_end=0.5", "time.dt=0.01", "output.interval=0.1",
                            "initial.mode=9", "initial.amplitude=0.3"])
    mon = ValidityMonitor()
    simulate(case, observers=[mon])
    v = mon.summary()
    for key in ("hangers_slack", "first_slack_time", "first_slack_x", "side", "min_hanger_ratio",
                "min_cable_tension", "overturned", "first_overturn_time"):
        assert key in v
    assert v["hangers_slack"] is False and v["first_slack_time"] is None and v["holds"] is True
    assert 0 < v["min_hanger_ratio"] < 1 and v["min_cable_tension"] > 0
    assert "model holds" in describe(v)


# ------------------------------------------------------------------ restart

def test_restart_with_the_monitor_is_bit_identical(tmp_path):
    """Mode 9 at 0.70 m on 32 elements: taut at t = 0 (its raised crests need 0.722 m on this
    mesh), slack at midspan half a period later (0.684 m), after the restart point.  A run
    stopped at step 213 and restarted from its last row (step 200) writes every dataset
    (``/validity`` and ``/checkpoint/validity`` included) bit for bit as the uninterrupted
    run, with the same validity summary."""
    import h5py

    from femmelan.monitors import Observer

    case = load_case(None, ["mesh.elements=32", "time.dt=0.0025", "time.t_end=1.0", "output.interval=0.05",
                            "initial.mode=9", "initial.amplitude=0.70"])

    class StopAt(Observer):
        def update(self, state, row):
            return state.step >= 213

    full = simulate(case, output=tmp_path / "full.h5")
    simulate(case, output=tmp_path / "cut.h5", observers=[StopAt()])
    again = simulate(case, output=tmp_path / "cut.h5", restart=True)
    v = full.validity
    assert v["sampled"].startswith("every 8 time steps") and v["hangers_slack"]
    assert 0.5 < v["first_slack_time"] < 1.0 and abs(v["first_slack_x"] - case.bridge.L / 2) < case.bridge.L / 32
    assert again.extra["restarted_from"]["step"] == 200 and again.validity == v

    def datasets(path):
        out = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
        return out

    a, b = datasets(tmp_path / "full.h5"), datasets(tmp_path / "cut.h5")
    assert a.keys() == b.keys() and "validity/hanger_ratio" in a and "checkpoint/validity" in a
    for name in a:
        assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), name


def test_checks_inside_the_compiled_loop_are_those_of_the_returns_to_python(tmp_path, monkeypatch):
    """Between output rows the validity monitor's checks run inside the compiled loop (no
    return to Python per check); a run so made writes the same ``/validity`` rows and
    summary, bit for bit, as one that returns to Python for every check (``every`` = 2 steps
    at dt = 10 ms; slack hangers, a slack cable and an overturned deck within 12 s; the
    criterion stops the second pair of runs; the elastic hangers' own tensions in the third),
    and the loop really made the checks."""
    import h5py

    from femmelan.runners.fe import FERun

    taken = []
    original = ValidityMonitor.take_records
    monkeypatch.setattr(ValidityMonitor, "take_records", lambda self, r: (taken.append(len(r)), original(self, r)))
    elastic = ["hangers.model=elastic", "time.t_end=4.0"]  # slack hangers from 0.1 s, its own tensions
    for extra in ([], ["stability.stop_when_unstable=true"], elastic):
        case = load_case(None, ["mesh.elements=32", "time.dt=0.01", "time.t_end=12.0", *extra])
        results = {}
        for in_loop in (True, False):
            monkeypatch.setattr(FERun, "sample_in_loop", in_loop)
            taken.clear()
            results[in_loop] = simulate(case, output=tmp_path / f"{in_loop}.h5", overwrite=True)
            assert (sum(taken) > 0) == in_loop
        a, b = results[True], results[False]
        assert a.validity == b.validity and a.validity["hangers_slack"] and a.steps == b.steps
        assert a.validity["hanger_model"] == ("elastic" if extra is elastic else "inextensible")
        if not extra:
            assert a.validity["cables_slack"] and a.validity["overturned"] and a.validity["first_overturn_time"] > 10
        assert a.validity["sampled"].startswith("every 2 time steps")
        with h5py.File(tmp_path / "True.h5") as f, h5py.File(tmp_path / "False.h5") as g:
            assert set(f["validity"]) == set(g["validity"]) and "hanger_ratio" in f["validity"]
            for name in f["validity"]:
                assert f["validity"][name][()].tobytes() == g["validity"][name][()].tobytes(), name
        if extra and extra is not elastic:
            assert a.stability["unstable"] and a.t_final < 12.0  # the criterion stopped the run


@pytest.mark.parametrize("options", [["mesh.elements=32"], ["mesh.elements=20", "mesh.grading=0.5"],
                                     ["mesh.elements=16", "hangers.model=elastic"]])
def test_the_loops_validity_tables_have_the_types_of_no_sampling(options):
    """The monitor's tables for the compiled loop (``vd``) have the numba types of
    ``loop.NO_SAMPLING`` on uniform and graded meshes and for either hanger model, so that a
    run with or without checks in the loop calls one compiled overload of ``loop.advance``
    (a read-only weight table had made a second one, 19 s to compile)."""
    import numba

    from femmelan.integrators import loop
    from femmelan.runners.fe import FERun

    run = FERun(load_case(None, options))
    run.validity.start(run.info)
    vd = run.validity.loop_sampling(4)
    assert numba.typeof(vd) == numba.typeof(loop.NO_SAMPLING)


# ------------------------------------------------------------------ thresholds report validity

class SlackRun:
    """A run function: unstable from 2 m, hangers slack from 0.7 m (slack at t = 0.3 s)."""

    cache_tag = "slack-run"

    def __init__(self):
        self.calls = []

    def __call__(self, case):
        a = case.initial.amplitude
        self.calls.append(a)
        return {"amplitude": a, "mode": case.initial.mode, "unstable": a >= 2.0, "failed": False,
                "hangers_slack": a >= 0.7, "first_slack_time": 0.3 if a >= 0.7 else None}


def test_slack_search_shares_the_scan_runs_and_flags_the_threshold(tmp_path):
    import csv

    from femmelan.studies.threshold import stability_map, threshold

    case = load_case(None)
    fake = SlackRun()
    r = threshold(case, 9, 0.25, 4.0, tol=0.05, n_scan=16, run=fake, points_per_round=2)
    assert len(fake.calls) == 16 + 2 * (r.rounds + r.slack.rounds)  # one scan for both searches
    assert r.slack.status == "found" and r.slack.bracket[0] < 0.7 <= r.slack.bracket[1] <= r.slack.bracket[0] + 0.05
    assert r.slack_amplitude == r.slack.bracket[1] and 2.0 <= r.threshold <= 2.05
    assert r.slack_at_threshold is True and r.first_slack_time_at_threshold == 0.3
    alone = SlackRun()
    r2 = threshold(case, 9, 0.25, 4.0, tol=0.05, n_scan=16, run=alone, points_per_round=2, slack=False)
    assert r2.slack is None and r2.slack_at_threshold is True and len(alone.calls) == 16 + 2 * r2.rounds
    smap = stability_map(case, [8, 9], 0.25, 4.0, tol=0.05, n_scan=16, run=SlackRun(), points_per_round=1)
    path = smap.write_csv(tmp_path / "map.csv")
    rows = list(csv.DictReader(open(path)))
    assert [row["slack_at_threshold"] for row in rows] == ["True", "True"]
    assert all(0.65 < float(row["slack_amplitude"]) <= 0.75 and row["slack_status"] == "found" for row in rows)
    assert smap.as_dict()["modes"]["9"]["slack"]["threshold"] == smap.results[9].slack_amplitude


def test_real_slack_search_agrees_with_direct_runs_at_its_bracket_ends():
    """Mode 9 on 32 elements over 3 s: the hangers first slacken at midspan half a period
    after the start (0.684 m for the shape on this mesh); both ends of the bracket checked by
    runs straight from simulate."""
    from femmelan.studies.threshold import threshold

    case = load_case(None, ["mesh.elements=32", "time.dt=0.01", "time.t_end=3", "output.interval=0.5"])
    r = threshold(case, 9, 0.25, 2.0, tol=0.05, n_scan=8, points_per_round=2)
    sl = r.slack
    assert sl.status == "found" and sl.bracket[1] - sl.bracket[0] <= 0.05 + 1e-12
    assert 0.6 < sl.bracket[1] < 0.75 and r.slack_at_threshold in (None, True)
    for a, slack in zip(sl.bracket, (False, True)):
        result = simulate(case.with_values(initial={"mode": 9, "amplitude": a}))
        assert result.validity["hangers_slack"] is slack, a
