"""Live loads as a term (MODEL.md §9): −∫ p (w + e sin θ) on patches, in time, in case files.

Truths: exact integrals of cubic fields over arbitrary patches, finite differences of the
load potential (force and tangent) on a non-uniform mesh, the exact discrete-gradient
identity, closed-form time factors and patch positions, one-line errors for bad input.
"""
import json
import math

import numpy as np
import pytest
from test_model_terms import random_mesh

from femmelan.actions import LineLoad, RayleighDamping
from femmelan.bridge import Bridge
from femmelan.case import CaseError, load_case
from femmelan.fem import HermiteSpace
from femmelan.model import Model
from femmelan.model.loads import LiveLoads, add_load_discrete_gradient

BRIDGE = Bridge()
L = BRIDGE.L


def loaded_model(loads, mesh=None, n=12):
    space = HermiteSpace.from_nodes(mesh) if mesh is not None else HermiteSpace(L, n)
    return Model(BRIDGE, space, extra_terms=(LiveLoads(tuple(loads)),))


def random_U(space, rng, theta=0.8):
    U = np.zeros(space.n_dofs)
    for name, scale in (("w", 2.0), ("w_x", 0.02), ("theta", theta), ("theta_x", 0.01)):
        U[space.dofs(name)] = rng.uniform(-scale, scale, space.n_nodes)
    U[space.constrained] = 0.0
    return U


def test_the_load_vector_integrates_cubics_exactly_on_any_patch():
    """f_w · U = ∫_patch p w for a cubic w(x) (interpolated exactly), patch edges inside elements."""
    rng = np.random.default_rng(1)
    model = loaded_model([LineLoad(p=1234.5, x0=37.1, x1=611.3)], random_mesh(L, 9, rng))
    c = rng.standard_normal(4) * np.array([1, 1e-2, 1e-4, 1e-6])
    w = lambda x: c[0] + c[1] * x + c[2] * x**2 + c[3] * x**3  # noqa: E731
    w_x = lambda x: c[1] + 2 * c[2] * x + 3 * c[3] * x**2  # noqa: E731
    U = model.space.interpolate(w, w_x)
    f = model.external_force(0.0) - model.dead_load
    a, b = 37.1, 611.3
    exact = 1234.5 * (c[0] * (b - a) + c[1] * (b**2 - a**2) / 2 + c[2] * (b**3 - a**3) / 3 + c[3] * (b**4 - a**4) / 4)
    assert f @ U == pytest.approx(exact, rel=1e-12)
    # the potential agrees: Π_L = −∫ p w when θ = 0
    assert model.live_load_potential(U, 0.0) == pytest.approx(-exact, rel=1e-12)


def test_a_modal_load_has_the_sine_integral():
    model = loaded_model([LineLoad(p=500.0, shape="mode", mode=3)], n=64)
    f = model.external_force(0.0) - model.dead_load
    # Σ over the w value DOFs = ∫ p sin(3πx/L) dx = 2 p L / (3π) (Gauss with 4 points per element)
    assert f[model.space.dofs("w")].sum() == pytest.approx(2 * 500.0 * L / (3 * math.pi), rel=1e-8)


def test_force_and_tangent_are_the_derivatives_of_the_load_potential():
    """F − f_w is the gradient of Π + Π_L, the tangent its Hessian (central differences), at large θ."""
    rng = np.random.default_rng(2)
    loads = [LineLoad(p=2e4, x0=100.3, x1=400.7, e=2.0), LineLoad(p=1e4, e=-3.0, shape="mode", mode=3)]
    model = loaded_model(loads, random_mesh(L, 10, rng))
    U = random_U(model.space, rng)
    V = random_U(model.space, rng)
    t = 0.0

    def total(U):
        return model.potential_energy(U) + model.live_load_potential(U, t)

    def force(U):
        return model.internal_force(U) - (model.external_force(t) - model.dead_load)

    eps = 1e-6
    fd = (total(U + eps * V) - total(U - eps * V)) / (2 * eps)
    assert force(U) @ V == pytest.approx(fd, rel=1e-7)
    fd_force = (force(U + eps * V) - force(U - eps * V)) / (2 * eps)
    np.testing.assert_allclose(model.tangent(U).matvec(V), fd_force, rtol=0, atol=1e-6 * np.abs(fd_force).max())
    # the load force f_L = −∇Π_L
    fL = model.live_load_force(U, t)
    fd_L = -(model.live_load_potential(U + eps * V, t) - model.live_load_potential(U - eps * V, t)) / (2 * eps)
    assert fL @ V == pytest.approx(fd_L, rel=1e-7)


def test_the_discrete_gradient_of_the_torque_is_exact():
    rng = np.random.default_rng(3)
    model = loaded_model([LineLoad(p=3e4, x0=50.0, x1=700.0, e=5.0)], random_mesh(L, 8, rng))
    U0, U1 = random_U(model.space, rng, 1.5), random_U(model.space, rng, 1.5)
    data = model.slot("loads")
    fw = model.external_force(0.0) - model.dead_load
    res = np.zeros_like(U0)
    add_load_discrete_gradient(U0, U1, data, res)
    # Π_L = −f_w·U + Π_θ:  (F̄_θ − f_w)·(U₁ − U₀) = Π_L(U₁) − Π_L(U₀)
    lhs = (res - fw) @ (U1 - U0)
    rhs = model.live_load_potential(U1, 0.0) - model.live_load_potential(U0, 0.0)
    assert lhs == pytest.approx(rhs, rel=1e-13)
    same = np.zeros_like(U0)
    add_load_discrete_gradient(U0, U0, data, same)
    np.testing.assert_allclose(same - fw, -model.live_load_force(U0, 0.0), rtol=1e-13, atol=1e-9)


def test_the_cables_discrete_gradient_takes_the_torque_of_its_own_points():
    """The discrete gradient of the cables with the ``torque`` table plus the load term
    without the whole elements' points equals the two apart (to round-off), and so keeps
    the exact energy identity of the load potential."""
    from femmelan.model import kernels

    rng = np.random.default_rng(4)
    model = loaded_model([LineLoad(p=3e4, x0=50.0, x1=700.0, e=5.0), LineLoad(p=1e4, e=-3.0, shape="mode", mode=3)],
                         random_mesh(L, 8, rng))
    model.set_time(0.0)
    U0, U1 = random_U(model.space, rng, 1.5), random_U(model.space, rng, 1.5)
    data = model.slot("loads")
    geo, H, ell, k_cable = model.slot("cables")[:4]

    def gradient(torque, cables_took_them):
        res = np.zeros_like(U0)
        kernels.add_cable_discrete_gradient(U0, U1, geo, H, ell, k_cable, res, torque)
        add_load_discrete_gradient(U0, U1, data, res, cables_took_them)
        return res

    apart, fused = gradient(np.zeros((0, data[10].shape[1])), False), gradient(data[10], True)
    assert (data[7][: data[9][1], 1] >= 0).any()
    np.testing.assert_allclose(fused, apart, rtol=0, atol=1e-12 * np.abs(apart).max())
    without = gradient(np.zeros_like(data[10]), True)  # the table really carries the whole elements' torque
    assert np.abs(apart - without).max() > 1e3


def test_time_factor_and_moving_patch():
    load = LineLoad(p=100.0, x0=-50.0, x1=0.0, frequency=0.5, phase=0.3, t_on=2.0, t_off=10.0, speed=25.0)
    assert load.factor(1.9) == 0.0 and load.factor(10.0) == 0.0
    assert load.factor(4.0) == pytest.approx(math.cos(2 * math.pi * 0.5 * 4.0 + 0.3))
    assert load.patch(2.0, L) == (0.0, 0.0)  # about to enter
    assert load.patch(4.0, L) == (0.0, 50.0)
    assert load.patch(6.0, L) == pytest.approx((50.0, 100.0))
    # the load vector follows the patch: its total is p · factor · (loaded length)
    model = loaded_model([load], n=16)
    for t in (3.0, 4.0, 7.3):
        lo, hi = load.patch(t, L)
        f = model.external_force(t)
        total = (f - model.dead_load)[model.space.dofs("w")].sum()
        assert total == pytest.approx(100.0 * load.factor(t) * (hi - lo), rel=1e-12, abs=1e-9)


def test_external_force_is_filled_in_place():
    model = loaded_model([LineLoad(p=1.0, frequency=1.0)], n=8)
    a = model.external_force(0.1)
    b = model.external_force(0.2)
    assert a is b
    unloaded = Model(BRIDGE, HermiteSpace(L, 8))
    assert unloaded.external_force(3.0) is unloaded.dead_load


def test_rayleigh_fit_has_the_ratio_at_both_frequencies():
    d = RayleighDamping.from_ratio(0.005, 0.13033, 0.69033)
    for f in (0.13033, 0.69033):
        assert d.ratio(2 * math.pi * f) == pytest.approx(0.005, rel=1e-12)
    assert d.alpha == pytest.approx(6.889e-3, rel=1e-3) and d.beta == pytest.approx(1.9393e-3, rel=1e-4)


@pytest.mark.parametrize("override,fragment", [
    ("load.0.x0=-5.0", "load.0.x0 = -5.0 is not allowed"),
    ("load.0.x1=900.0", "load.0.x1 = 900.0 is not allowed"),
    ("load.0.x0=500.0;load.0.x1=400.0", "load.0.x1 = 400.0 is not allowed: must be > load.0.x0"),
    ("load.0.e=6.5", "load.0.e = 6.5 is not allowed: must be in [-ell, ell]"),
    ("load.0.frequency=-0.1", "load.0.frequency = -0.1 is not allowed: must be >= 0 Hz"),
    ("load.0.speed=20.0", "load.0.speed = 20.0 is not allowed"),
    ("load.0.speed=20.0;load.0.x0=900.0;load.0.x1=950.0", "moves away from the span"),
    ("load.0.shape='point'", "load.0.shape = 'point' is not allowed"),
    ("load.0.q=1.0", "unknown key in [[load]] 0 'q'"),
    ("load.2.p=1.0", "load.2.p is not allowed"),
    ("damping.alpha=-0.1", "damping.alpha = -0.1 is not allowed: must be >= 0"),
    ("damping.beta=-1e-3", "damping.beta = -0.001 is not allowed: must be >= 0"),
    ("damping.ratio=0.01", "damping.frequencies = [] is not allowed"),
    ("damping.ratio=0.01;damping.frequencies=[0.1,0.1]", "two different frequencies"),
    ("damping.ratio=0.01;damping.alpha=0.1;damping.frequencies=[0.1,0.2]", "either alpha, beta or ratio"),
    ("load.0.p=1.0;solver.kind='modal'", "not allowed with solver.kind = 'modal'"),
])
def test_bad_loads_and_damping_are_one_line_case_errors(override, fragment):
    with pytest.raises(CaseError) as info:
        load_case(None, override.split(";"))
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_bad_input_exits_with_status_2(capsys):
    from femmelan.cli import main

    assert main(["run", "cases/tacoma.toml", "--set", "load.0.e=9.0", "-o", "/nonexistent/x.h5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "load.0.e = 9.0 is not allowed" in err and "\n" not in err


def test_case_files_with_loads_round_trip(tmp_path):
    path = tmp_path / "loaded.toml"
    path.write_text('[[load]]\np = 18680.0\nx1 = 426.72\n\n[[load]]\np = 9340.0\ne = 2.0\nfrequency = 0.69\n'
                    't_off = inf\n\n[damping]\nratio = 0.005\nfrequencies = [0.13033, 0.69033]\n')
    case = load_case(path)
    assert [load.p for load in case.loads] == [18680.0, 9340.0] and case.loads[0].x1 == 426.72
    assert case.loads[1].t_off == math.inf
    assert type(case).from_json(case.to_json()) == case
    assert case.with_values(load={"1.p": 1.0}).loads[1].p == 1.0
    assert case.flat_dict()["load.1.frequency"] == 0.69


def test_sweep_keys_of_loads(tmp_path):
    from femmelan.studies.sweep import SweepError, parse_sweep

    (tmp_path / "base.toml").write_text("[[load]]\np = 100.0\nshape = 'mode'\nmode = 9\nfrequency = 0.69\n")
    sweep = parse_sweep({"case": "base.toml", "grid": {"load.0.p": [1e3, 2e3], "load.0.frequency": [0.6, 0.7]}},
                        tmp_path)
    cases = [c for _, _, c in sweep.runs()]
    assert sorted((c.loads[0].p, c.loads[0].frequency) for c in cases) == [(1e3, 0.6), (1e3, 0.7), (2e3, 0.6),
                                                                            (2e3, 0.7)]
    # unquoted dotted keys of TOML reach the same place
    nested = parse_sweep({"case": "base.toml", "grid": {"load": {"0": {"p": [5.0]}}}}, tmp_path)
    assert nested.runs()[0][2].loads[0].p == 5.0
    # one past the last load adds a load; beyond that is an error
    assert len(parse_sweep({"case": "base.toml", "grid": {"load.1.p": [1.0]}}, tmp_path).runs()[0][2].loads) == 2
    with pytest.raises(SweepError, match="load.2.p"):
        parse_sweep({"case": "base.toml", "grid": {"load.2.p": [1.0]}}, tmp_path)


def test_a_driven_damped_run_end_to_end(tmp_path, capsys):
    """femmelan run with loads and damping: the balance closes (discrete gradient), the file
    has D and W, info names the loads, and an extended run continues D and W bit for bit."""
    from femmelan.cli import main
    from femmelan.io import open_result

    sets = ["mesh.elements=8", "time.dt=0.05", "time.scheme=discrete-gradient", "output.interval=0.25",
            "load.0.p=20000.0", "load.0.frequency=0.5", "load.0.e=2.0", "load.1.p=5000.0", "load.1.x0=0.0",
            "load.1.x1=50.0", "load.1.speed=100.0", "damping.alpha=0.05", "damping.beta=0.01"]
    args = [a for s in sets for a in ("--set", s)]
    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    assert main(["run", "cases/tacoma.toml", *args, "--set", "time.t_end=1.0", "-o", str(whole), "--json",
                 "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["energy"]["max_relative_balance"] < 1e-8 and summary["energy"]["dissipated"] > 0
    res = open_result(whole)
    assert res.energy["external_work"][-1] == pytest.approx(summary["energy"]["external_work"], rel=1e-12)
    assert main(["run", "cases/tacoma.toml", *args, "--set", "time.t_end=0.5", "-o", str(part), "--no-progress"]) == 0
    assert main(["run", "cases/tacoma.toml", *args, "--set", "time.t_end=1.0", "--restart", str(part),
                 "--no-progress"]) == 0
    capsys.readouterr()
    ext = open_result(part)
    for name in ("dissipated", "external_work", "total"):
        np.testing.assert_array_equal(ext.energy[name], res.energy[name])
    assert main(["info", str(whole), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [ld["p"] for ld in info["load"]] == [20000.0, 5000.0] and info["damping"]["alpha"] == 0.05


def test_the_cables_pass_takes_the_torque_only_where_the_points_are_its_own():
    """On elements a patch covers whole, the cables' pass adds the load torque and its
    tangent from the ``torque`` table and the load term leaves those points out: cables
    plus the rest of the points equal cables without torque plus all the points (to
    round-off), on a non-uniform mesh with patch edges inside elements and two loads
    overlapping; a zeroed table changes the result (the values are really taken from there)."""
    from femmelan.model import kernels, loads as loads_module

    rng = np.random.default_rng(7)
    model = loaded_model([LineLoad(p=3e4, x0=50.0, x1=700.0, e=5.0), LineLoad(p=1e4, e=-3.0, shape="mode", mode=3)],
                         random_mesh(L, 10, rng))
    model.set_time(0.0)
    U = random_U(model.space, rng, 1.2)
    data = model.slot("loads")
    geo, H, ell, k_cable, P, qp = model.slot("cables")
    n, kd1 = U.size, model.stiffness_band.shape[1]

    def terms(torque, cables_took_them):
        res, band = np.zeros(n), np.zeros((n, kd1))
        kernels.add_cable_terms(U, geo, H, ell, k_cable, res, band, np.zeros((2, n)), True, qp, P, torque)
        loads_module.add_load_terms(U, data, res, band, True, cables_took_them)
        return res, band

    (r0, b0), (r1, b1) = terms(np.zeros((0, qp.shape[1])), False), terms(data[10], True)
    np.testing.assert_allclose(r1, r0, rtol=0, atol=1e-12 * np.abs(r0).max())
    np.testing.assert_allclose(b1, b0, rtol=0, atol=1e-12 * np.abs(b0).max())
    whole = data[7][: data[9][1], 1] >= 0
    assert whole.any() and not whole.all()  # both kinds of points are there
    whole_part = r0 - terms(np.zeros((0, qp.shape[1])), True)[0]  # the torque of the whole elements' points
    assert np.abs(whole_part).max() > 1e3  # [N m]
    r2, _ = terms(np.zeros_like(data[10]), True)  # a zeroed table: exactly that part missing
    np.testing.assert_allclose(r0 - r2, whole_part, rtol=0, atol=1e-12 * np.abs(r0).max())
