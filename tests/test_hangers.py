"""The extensible one-sided hangers of MODEL.md §8.

Truths: the exact rest equilibrium (the static stretch δ₀ = Mg/(2k_h) and 2Hy'' + Mg = 0),
finite differences of the energy and of the force (away from the kink, and one-sided at
it), the exact energy identity of the discrete gradient, the inextensible model of §3 as
the limit k_h → ∞ with its theoretical rate O(1/k_h), conservation of energy, Newmark's
order 2, and the closed-form hanger-stiffness profile of docs/hangers.md.
"""
import math

import numpy as np
import pytest

from femmelan.bridge import Bridge, HangerSettings
from femmelan.fem import HermiteSpace
from femmelan.initial import ModalInitialData
from femmelan.integrators import DiscreteGradient, Newmark, NewtonSettings, initial_state
from femmelan.linalg import band_matvec_add
from femmelan.modal.projection import SineProjector
from femmelan.model import Model, assembly, hanger_kernels
from femmelan.model.hangers import ElasticHangers, elastic_space

BRIDGE = Bridge()
ELASTIC = HangerSettings(model="elastic")
LENGTH = HangerSettings(model="elastic", profile="hanger-length")
TIGHT = NewtonSettings(tol_residual=1e-11, tol_increment=1e-9)


def graded_nodes(L, n, seed):
    rng = np.random.default_rng(seed)
    h = 0.3 + rng.uniform(0, 1, n)
    return np.concatenate([[0.0], np.cumsum(h)]) * (L / h.sum())


def elastic_model(n=12, settings=ELASTIC, nodes=None):
    space = elastic_space(BRIDGE.L, n) if nodes is None else elastic_space(BRIDGE.L, n, mesh_nodes=tuple(nodes))
    return Model(BRIDGE, space, hangers=settings)


def qp_values(model, U):
    """``(x, e₊, e₋, k)`` at the quadrature points, computed here with numpy (not the kernels)."""
    s = model.space
    x = s.quadrature()[0]
    f = {name: (s.qp_operator(name) @ U).reshape(x.shape) for name in ("w", "theta", "v_plus", "v_minus")}
    k = model.hangers.stiffness_at(x, BRIDGE)
    d0 = BRIDGE.M * BRIDGE.g / (2 * k)
    ell = BRIDGE.ell
    return x, f["w"] + ell * np.sin(f["theta"]) - f["v_plus"] + d0, f["w"] - ell * np.sin(f["theta"]) - f["v_minus"] + d0, k


def random_elastic_state(model, rng, slack=0.5):
    """Deck ``w, θ`` random and large, cables near the deck edges, offset so that about half
    of the hangers are slack; a state with every ``|e±| > 1 mm`` (clear of the kink)."""
    s = model.space
    for _ in range(100):
        U = np.zeros(s.n_dofs)
        U[s.dofs("w")] = rng.uniform(-4, 4, s.n_nodes)
        U[s.dofs("w_x")] = rng.uniform(-1, 1, s.n_nodes) * 0.1
        U[s.dofs("theta")] = rng.uniform(-0.8, 0.8, s.n_nodes)
        U[s.dofs("theta_x")] = rng.uniform(-1, 1, s.n_nodes) * 0.01
        for sign, name in ((1, "v_plus"), (-1, "v_minus")):
            u = U[s.dofs("w")] + sign * BRIDGE.ell * np.sin(U[s.dofs("theta")])
            U[s.dofs(name)] = u + rng.uniform(-slack, slack, s.n_nodes)
            U[s.dofs(name + "_x")] = rng.uniform(-1, 1, s.n_nodes) * 0.1
        U[s.constrained] = 0.0
        _, ep, em, _ = qp_values(model, U)
        if min(np.abs(ep).min(), np.abs(em).min()) > 1e-3:
            return U
    raise AssertionError("no state clear of the kink")  # pragma: no cover


# ---------------------------------------------------------------- rest state and profile

@pytest.mark.parametrize("settings", [ELASTIC, LENGTH], ids=["uniform k_h", "k_h(x)"])
@pytest.mark.parametrize("nodes", [None, graded_nodes(BRIDGE.L, 14, 5)], ids=["uniform mesh", "graded mesh"])
def test_rest_is_an_exact_discrete_equilibrium(settings, nodes):
    m = elastic_model(14, settings, nodes)
    U = np.zeros(m.space.n_dofs)
    F = m.internal_force(U)
    F[m.space.constrained] = 0.0
    assert np.linalg.norm(F) <= 1e-10 * np.linalg.norm(m.dead_load)
    assert m.energy(U, U) == 0.0
    x, hp, hm = ElasticHangers.tensions(m, U)
    np.testing.assert_allclose(hp, BRIDGE.M * BRIDGE.g / 2, rtol=1e-14)
    np.testing.assert_allclose(hm, BRIDGE.M * BRIDGE.g / 2, rtol=1e-14)
    # and a step from rest stays at rest
    state = initial_state(m, U, U)
    state = Newmark().prepare(m, 0.01).step(state)
    assert np.abs(state.U).max() < 1e-10


def test_hanger_stiffness_profile_against_the_closed_forms():
    """k_h(x) = E_h A_h / (s ℓ_h(x)), ℓ_h = ℓ_mid + f (1 − 2x/L)²: the values of docs/hangers.md
    (7.45e6 N/m² at midspan, 3.03e5 at the towers) and the span average
    (E_h A_h/s) atan(√(f/ℓ_mid)) / √(f ℓ_mid) = 2.1e6 N/m² (Gauss on a fine mesh)."""
    k = LENGTH.stiffness_at(np.array([BRIDGE.L / 2, 0.0, BRIDGE.L]), BRIDGE)
    np.testing.assert_allclose(k, [7.45e6, 3.03e5, 3.03e5], rtol=2e-3)
    space = HermiteSpace(BRIDGE.L, 400)
    x, w, *_ = space.quadrature()
    c = LENGTH.modulus * LENGTH.area / LENGTH.spacing
    f, l0 = BRIDGE.f, LENGTH.length_mid
    mean = np.sum(w * LENGTH.stiffness_at(x, BRIDGE)) / BRIDGE.L
    assert mean == pytest.approx(c * math.atan(math.sqrt(f / l0)) / math.sqrt(f * l0), rel=1e-10)
    assert mean == pytest.approx(2.1e6, rel=0.01)


def test_tensions_are_k_times_the_positive_stretch():
    m = elastic_model(10, LENGTH)
    U = random_elastic_state(m, np.random.default_rng(3))
    _, ep, em, k = qp_values(m, U)
    x, hp, hm = ElasticHangers.tensions(m, U)
    np.testing.assert_allclose(hp, k * np.maximum(ep, 0), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(hm, k * np.maximum(em, 0), rtol=1e-12, atol=1e-9)
    assert 0.2 < np.mean(hp == 0) < 0.8 and 0.2 < np.mean(hm == 0) < 0.8
    # the energy of the hangers is Σ± ∫ (k/2)([e]⁺² − δ₀²)
    w = m.space.quadrature()[1]
    d0 = BRIDGE.M * BRIDGE.g / (2 * k)
    expected = np.sum(w * 0.5 * k * (np.maximum(ep, 0) ** 2 + np.maximum(em, 0) ** 2 - 2 * d0**2))
    assert m.potential_energy_terms(U)["hanger"] == pytest.approx(expected, rel=1e-11)


# ---------------------------------------------------------------- derivatives

@pytest.mark.parametrize("seed", [0, 1])
def test_force_and_tangent_are_derivatives_away_from_the_kink(seed):
    m = elastic_model(12, LENGTH, graded_nodes(BRIDGE.L, 12, seed))
    rng = np.random.default_rng(seed)
    U = random_elastic_state(m, rng)
    F, T = m.internal_force(U), m.tangent(U)
    for _ in range(2):
        V = rng.normal(size=m.space.n_dofs)
        V[m.space.constrained] = 0.0
        eps = 1e-6  # the stretch moves by < 1e-5 m: no hanger crosses the kink (all |e| > 1 mm)
        fd_energy = (m.potential_energy(U + eps * V) - m.potential_energy(U - eps * V)) / (2 * eps)
        assert abs(fd_energy - F @ V) < 1e-7 * abs(F @ V)
        fd_force = (m.internal_force(U + eps * V) - m.internal_force(U - eps * V)) / (2 * eps)
        assert np.linalg.norm(fd_force - T.matvec(V)) < 1e-7 * np.linalg.norm(fd_force)


def test_the_tangent_is_one_sided_at_the_kink():
    """With δ₀ = 0 and U = 0 every hanger sits exactly at e = 0.  In a direction that
    stretches all of them the force grows by exactly the tangent (the taut side); in the
    opposite one it does not change at all (the slack side)."""
    m = elastic_model(10)
    geo, ell = m.slot("hangers")
    geo = geo._replace(delta0=np.zeros_like(geo.delta0))
    s = m.space
    n = s.n_dofs

    def force_and_band(U):
        res, band = np.zeros(n), np.zeros((n, s.kd + 1))
        hanger_kernels.add_hanger_terms(U, geo, ell, res, band, True)
        return res, band

    d = s.interpolate(lambda x: np.sin(np.pi * x / s.L), lambda x: np.pi / s.L * np.cos(np.pi * x / s.L))
    F0, band0 = force_and_band(np.zeros(n))
    assert not F0.any()
    Kd = np.zeros(n)
    band_matvec_add(band0, d, Kd)
    eps = 1e-3
    forward = (force_and_band(eps * d)[0] - F0) / eps
    backward = (F0 - force_and_band(-eps * d)[0]) / eps
    assert np.linalg.norm(Kd) > 0
    np.testing.assert_allclose(forward, Kd, rtol=1e-12, atol=1e-12 * np.abs(Kd).max())
    assert not backward.any()


def test_quotient_slope_is_the_derivative_of_the_quotient():
    k = 3.0
    for e0, e1 in [(0.4, 0.9), (-0.3, 0.5), (0.5, -0.3), (-0.2, -0.7), (0.0, 0.3)]:
        h = 1e-7
        fd = (hanger_kernels._quotient(e0, e1 + h, k) - hanger_kernels._quotient(e0, e1 - h, k)) / (2 * h)
        assert hanger_kernels._quotient_slope(e0, e1, k) == pytest.approx(2 * fd, rel=1e-7, abs=1e-9)


def discrete_gradient(m, U0, U1):
    """The full discrete gradient ∇̄Π(U₀, U₁) = K_s Ū − f + F̄_nl(U₀, U₁)."""
    r = -m.dead_load.copy()
    band_matvec_add(m.stiffness_band, 0.5 * (U0 + U1), r)
    assembly.add_nonlinear_discrete_gradient(U0, U1, m.slots, r)
    return r


@pytest.mark.parametrize("step", ["large", "small"])
def test_discrete_gradient_identity_across_the_kink(step):
    """Between two random states, and for a small step that moves the cables by 0.2 m (and
    the deck by 1 % of a random change): F̄·(U₁ − U₀) = Π(U₁) − Π(U₀) to round-off."""
    m = elastic_model(12, LENGTH)
    rng = np.random.default_rng(7)
    U0 = random_elastic_state(m, rng)
    if step == "large":
        U1 = random_elastic_state(m, rng)
    else:
        U1 = U0 + 0.01 * (random_elastic_state(m, rng) - U0)
        for name in ("v_plus", "v_minus"):
            U1[m.space.dofs(name)] += 0.2
        U1[m.space.constrained] = 0.0
    _, e0p, e0m, _ = qp_values(m, U0)
    _, e1p, e1m, _ = qp_values(m, U1)
    assert np.sum((e0p > 0) != (e1p > 0)) + np.sum((e0m > 0) != (e1m > 0)) >= 5  # hangers cross the kink
    G = discrete_gradient(m, U0, U1)
    size = sum(abs(v) for v in m.potential_energy_terms(U1).values())
    assert abs(G @ (U1 - U0) - (m.potential_energy(U1) - m.potential_energy(U0))) < 1e-13 * size
    np.testing.assert_allclose(discrete_gradient(m, U1, U0), G, rtol=1e-12, atol=1e-12 * np.abs(G).max())
    F = m.internal_force(U0)
    np.testing.assert_allclose(discrete_gradient(m, U0, U0), F, rtol=1e-12, atol=1e-12 * np.abs(F).max())


# ---------------------------------------------------------------- dynamics

def test_initial_state_puts_the_cables_in_equilibrium():
    """Tacoma's mode 9 at 3.87 m: most hangers start slack; the cable rows of F vanish, A₀ = 0 there."""
    m = elastic_model(32)
    U0, V0 = ModalInitialData().dof_vectors(m.space)
    state = initial_state(m, U0, V0)
    cable = np.setdiff1d(m.cable_dofs, m.space.constrained)  # the towers carry reactions
    F = m.internal_force(state.U)
    assert np.linalg.norm(F[cable]) < 1e-10 * m.force_scale
    assert not state.A[m.cable_dofs].any()
    deck = np.setdiff1d(np.arange(m.space.n_dofs), m.cable_dofs)
    np.testing.assert_array_equal(state.U[deck], m.constrain(U0)[deck])  # the deck fields as given
    _, hp, _ = ElasticHangers.tensions(m, state.U)
    assert np.mean(hp == 0) > 0.3
    # the cable velocities solve the differentiated equilibrium: F_v(U + εV) = O(ε²)
    eps = 1e-4
    F_eps = m.internal_force(state.U + eps * state.V)[cable]
    assert np.linalg.norm(F_eps) < 1e-3 * eps * np.linalg.norm(m.tangent(state.U).matvec(state.V))


def sine_history(model, dt, t_end, mode=9, amplitude=0.3):
    P = SineProjector(model.space, 10, 4)
    U0, V0 = ModalInitialData(mode=mode, amplitude=amplitude).dof_vectors(model.space)
    state = initial_state(model, U0, V0)
    stepper = Newmark(newton=NewtonSettings(tol_residual=1e-12, tol_increment=1e-11)).prepare(model, dt)
    w, th = [P.w(state.U)], [P.theta(state.U)]
    for _ in range(int(round(t_end / dt))):
        state = stepper.step(state)
        w.append(P.w(state.U))
        th.append(P.theta(state.U))
    return np.array(w), np.array(th), state


def test_inextensible_limit_at_rate_one_over_k():
    """Taut hangers (mode 9 at 0.3 m, below the slack amplitude 0.71 m): the elastic model
    is the inextensible one plus a penalty k_h ∫ (v − u + ...)², whose constraint force h
    stays bounded, so v − u = O(1/k_h) and so is the difference of the solutions (the
    frequencies shift by κ_c/k_h, κ_c ≈ H (9π/L)² the cable's stiffness to mode 9).
    Measured on w̄_k(t), θ̄_k(t), k ≤ 10 / 4, over 10 s: observed rate 1.000."""
    n, dt, t_end = 32, 0.02, 10.0
    w_ref, th_ref, _ = sine_history(Model(BRIDGE, HermiteSpace(BRIDGE.L, n)), dt, t_end)
    errors = []
    for k in (2e7, 8e7, 3.2e8):
        model = Model(BRIDGE, elastic_space(BRIDGE.L, n), hangers=HangerSettings(model="elastic", stiffness=k))
        w, th, state = sine_history(model, dt, t_end)
        assert ElasticHangers.tensions(model, state.U)[1].min() > 0  # taut
        errors.append((np.abs(w - w_ref).max() / np.abs(w_ref).max(), np.abs(th - th_ref).max() / np.abs(th_ref).max()))
    errors = np.array(errors)
    rates = np.log(errors[:-1] / errors[1:]) / np.log(4.0)
    assert errors[0].max() < 0.05
    np.testing.assert_allclose(rates, 1.0, atol=0.05)


def energy_history(scheme, dt, t_end, n=12, mode=4, amplitude=4.5):
    """Mode 4 at 4.5 m (slack amplitude 8f/(4π)² = 3.58 m): a third of the hangers slacken."""
    m = elastic_model(n)
    U0, V0 = ModalInitialData(mode=mode, amplitude=amplitude).dof_vectors(m.space)
    state = initial_state(m, U0, V0)
    stepper = scheme.prepare(m, dt)
    E0 = m.energy(state.U, state.V)
    deviation, slack, equilibrium = 0.0, 0.0, 0.0
    for _ in range(int(round(t_end / dt))):
        state = stepper.step(state)
        deviation = max(deviation, abs(m.energy(state.U, state.V) - E0))
        slack = max(slack, np.mean(ElasticHangers.tensions(m, state.U)[1] == 0))
        F = m.internal_force(state.U)[np.setdiff1d(m.cable_dofs, m.space.constrained)]
        equilibrium = max(equilibrium, np.linalg.norm(F) / m.force_scale)
    return deviation / abs(E0), slack, equilibrium


def test_discrete_gradient_conserves_energy_with_slack_hangers():
    """60 s, dt = 0.04 s: relative energy error below 1e-8 (measured 8e-11), and the massless
    cables stay in equilibrium at every step's end (no period-2 ringing)."""
    deviation, slack, equilibrium = energy_history(DiscreteGradient(newton=TIGHT), 0.04, 60.0)
    assert slack > 0.25
    assert deviation < 1e-8
    assert equilibrium < 1e-9


def test_newmark_energy_error_is_second_order_with_slack_hangers():
    """Measured ratios 4.04, 3.98 from dt = 0.04 s to 0.01 s over 10 s."""
    errors = [energy_history(Newmark(newton=TIGHT), dt, 10.0)[0] for dt in (0.04, 0.02, 0.01)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    np.testing.assert_allclose(orders, 2.0, atol=0.15)


# ---------------------------------------------------------------- bad input

def test_models_refuse_inconsistent_settings():
    with pytest.raises(ValueError, match="v_plus"):
        Model(BRIDGE, HermiteSpace(BRIDGE.L, 8), hangers=ELASTIC)
    with pytest.raises(ValueError, match="cables"):
        Model(BRIDGE, elastic_space(BRIDGE.L, 8), cables=False, hangers=ELASTIC)
    inextensible = Model(BRIDGE, elastic_space(BRIDGE.L, 8), hangers=HangerSettings())
    assert not inextensible.elastic and inextensible.cable_dofs.size == 0


@pytest.mark.parametrize("key, value, match", [
    ("stiffness", 0.0, "> 0"), ("stiffness", -2e6, "> 0"), ("model", "rubber", "inextensible"),
    ("profile", "linear", "uniform"), ("cable_mass", -1.0, ">= 0"), ("area", float("nan"), "finite"),
])
def test_hanger_settings_refuse_bad_values(key, value, match):
    with pytest.raises(ValueError, match=match):
        HangerSettings(**{key: value})


# ---------------------------------------------------------------- case keys and the command

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
TACOMA = str(ROOT / "cases" / "tacoma.toml")


@pytest.mark.parametrize("overrides, fragment", [
    (["hangers.model=elastic", "hangers.stiffness=0"], "hangers.stiffness = 0.0 is not allowed: must be > 0"),
    (["hangers.model=elastic", "hangers.stiffness=-2e6"], "hangers.stiffness"),
    (["hangers.model=rubber"], "hangers.model = 'rubber' is not allowed: must be one of 'inextensible', 'elastic'"),
    (["hangers.stiffness=3e6"], "with hangers.model = 'inextensible'"),
    (["hangers.cable_mass=964"], "with hangers.model = 'inextensible'"),
    (["hangers.model=elastic", "hangers.modulus=1.6e11"], "with hangers.profile = 'uniform'"),
    (["hangers.model=elastic", "hangers.profile=hanger-length", "hangers.stiffness=3e6"], "hangers.profile"),
    (["hangers.model=elastic", "hangers.cable_mass=-1"], "hangers.cable_mass"),
    (["hangers.model=elastic", "solver.kind=modal"], "solver.kind = 'modal'"),
])
def test_bad_hanger_input_exits_2_with_one_line(capsys, overrides, fragment):
    from femmelan.cli import main

    code = main(["run", TACOMA, *[a for o in overrides for a in ("--set", o)]])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and fragment in err


def test_elastic_run_through_the_command(tmp_path, capsys):
    """A short elastic run: the sine projection, the cable fields and the hanger energy in the file."""
    from femmelan.cli import main
    from femmelan.io import open_result

    out = tmp_path / "elastic.h5"
    code = main(["run", TACOMA, "--set", "hangers.model=elastic", "--set", "hangers.profile=hanger-length",
                 "--set", "mesh.elements=16", "--set", "time.t_end=1", "--set", "time.dt=0.01", "-o", str(out),
                 "--no-progress", "--json"])
    _, err = capsys.readouterr()
    assert code == 0, err
    result = open_result(out)
    assert result.case.hangers.elastic and result.case.hangers.profile == "hanger-length"
    assert result.field("v_plus").shape == result.field("w").shape
    space = elastic_space(BRIDGE.L, 16)  # the deck fields are projected as in the inextensible model
    expected = SineProjector(space, 20, 8).w(ModalInitialData().dof_vectors(space)[0])
    np.testing.assert_allclose(result.modal["w"][0], expected, rtol=1e-12, atol=1e-15)
    assert "hanger" in result.energy
    # the cables start in equilibrium with the deck: not on the deck edges, where hangers are slack
    assert np.abs(result.field("v_plus")[0] - result.field("w")[0]).max() > 0.1


@pytest.mark.parametrize("scheme, damped", [("newmark", False), ("discrete-gradient", False),
                                            ("generalized-alpha", False), ("newmark", True),
                                            ("discrete-gradient", True)])
def test_compiled_loop_gives_the_python_steps_bit_for_bit(scheme, damped):
    """The runner's compiled time loop and the schemes' Python ``step`` (both settle the
    massless cable DOFs the same way) give identical states, with slack hangers, with and
    without Rayleigh damping (on the deck)."""
    from femmelan.integrators import get_scheme
    from femmelan.monitors import Observer
    from femmelan.runners import build_model
    from femmelan.simulation import simulate

    case = __import__("femmelan.case", fromlist=["load_case"]).load_case(None, [
        "hangers.model=elastic", "mesh.elements=12", "time.dt=0.02", "time.t_end=2", "initial.mode=4",
        "initial.amplitude=4.5", "output.interval=0.5", f"time.scheme={scheme}",
        *(["damping.alpha=0.02", "damping.beta=0.01"] if damped else [])])

    class Last(Observer):
        every_step = False

        def update(self, state, row):
            self.state = state

    last = Last()
    simulate(case, observers=[last])
    model = build_model(case)
    state = initial_state(model, *case.initial.dof_vectors(model.space))
    stepper = get_scheme(scheme).prepare(model, case.time.dt)
    for _ in range(100):
        state = stepper.step(state)
    assert np.mean(ElasticHangers.tensions(model, state.U)[1] == 0) > 0.1
    for name in ("U", "V", "A"):
        np.testing.assert_array_equal(getattr(last.state, name), getattr(state, name))
    assert last.state.dissipated == state.dissipated and (state.dissipated > 0) == damped


def test_a_live_load_acts_on_the_deck_of_the_elastic_model():
    """An eccentric lane load (MODEL.md §9) on the elastic model: the load's force on the deck
    DOFs is the inextensible model's (the DOF order differs), none on the cables."""
    from femmelan.case import load_case
    from femmelan.runners import build_model

    sets = ["mesh.elements=12", "load.0.p=9340.0", "load.0.e=2.0"]
    inext = build_model(load_case(None, sets))
    elastic = build_model(load_case(None, [*sets, "hangers.model=elastic"]))
    rng = np.random.default_rng(5)
    U_in = np.zeros(inext.space.n_dofs)
    U_el = np.zeros(elastic.space.n_dofs)
    for name in ("w", "w_x", "theta", "theta_x"):
        values = rng.uniform(-1, 1, inext.space.n_nodes) * (0.01 if name.endswith("_x") else 1.0)
        U_in[inext.space.dofs(name)] = values
        U_el[elastic.space.dofs(name)] = values
    f_in = inext.external_force(0.0) - inext.dead_load
    f_el = elastic.external_force(0.0) - elastic.dead_load
    for name in ("w", "w_x", "theta", "theta_x"):
        np.testing.assert_allclose(f_el[elastic.space.dofs(name)], f_in[inext.space.dofs(name)], rtol=1e-12, atol=1e-6)
    assert not f_el[elastic.cable_dofs].any() and np.abs(f_in).max() > 0
    # the torque term p e cos θ sits in the loads slot: the same in both models on the θ rows
    g_in = inext.internal_force(U_in)[inext.space.dofs("theta")]
    g_el = elastic.internal_force(U_el)[elastic.space.dofs("theta")]
    h_in = Model(inext.bridge, inext.space).internal_force(U_in)[inext.space.dofs("theta")]
    h_el = Model(elastic.bridge, elastic.space, hangers=elastic.hangers).internal_force(U_el)[
        elastic.space.dofs("theta")]
    np.testing.assert_allclose(g_el - h_el, g_in - h_in, rtol=1e-9, atol=1e-6 * np.abs(g_in - h_in).max())


def test_validity_monitor_reads_the_elastic_tensions():
    """For elastic hangers the monitor takes h± = k_h[e±]⁺ and T± = H ξ + kc Γ± of the model
    itself (not the inextensible formula of MODEL.md §7); slack hangers are modelled there,
    the model stops holding only where a cable goes slack."""
    from femmelan.case import load_case
    from femmelan.model.hangers import FreeCables
    from femmelan.monitors import RunInfo
    from femmelan.monitors.validity import ValidityMonitor, describe
    from femmelan.runners import build_model
    from femmelan.simulation import simulate

    case = load_case(None, ["hangers.model=elastic", "mesh.elements=16", "time.t_end=3", "time.dt=0.01"])
    model = build_model(case)
    state = initial_state(model, *case.initial.dof_vectors(model.space))
    monitor = ValidityMonitor()
    monitor.start(RunInfo(case=case, model=model, projector=None, dt=0.01, n_steps=300, output_every=10))
    out = np.empty(5)
    monitor._elastic_extrema(state.U, out)
    _, hp, hm = ElasticHangers.tensions(model, state.U)
    h = np.minimum(hp, hm) / (BRIDGE.M * BRIDGE.g / 2)
    theta = np.abs(model.space.qp_operator("theta") @ state.U).max()
    assert out[0] == h.min() == 0.0 and int(out[1]) == int(np.argmin(h))
    assert out[3] == FreeCables.min_tension(model, state.U) and out[4] == pytest.approx(theta, rel=1e-14)
    validity = simulate(case).validity
    assert validity["hanger_model"] == "elastic" and validity["hangers_slack"] and validity["first_slack_time"] == 0
    assert validity["holds"] and not validity["cables_slack"] and validity["min_cable_tension"] > 0
    assert "slack ones modelled" in describe(validity)
