"""Rayleigh damping C = α𝕄 + β𝕂₀ and the energy balance E + D − W = E(0) (MODEL.md §9).

Truths: the modal damping ratio ζ_k = α/(2ω_k) + βω_k/2 of a linear mode (eigenpairs from
an independent dense scipy eigensolve), the single-mode resonance formula for the
steady amplitude under a harmonic load, the exact balance of the discrete gradient and
the observed order 2 of the balance error of Newmark and generalized-α; with the elastic
hangers of MODEL.md §8 (the deck damped as in the inextensible model), the decay of the
modes of a dense condensed eigensolve and the balance with slack hangers.
"""
import math

import numpy as np
import pytest
import scipy.linalg as sl

from femmelan.actions import LineLoad, RayleighDamping
from femmelan.bridge import Bridge, HangerSettings
from femmelan.fem import HermiteSpace, band_to_sparse
from femmelan.initial import ModalInitialData
from femmelan.integrators import NewtonSettings, get_scheme, initial_state, stream
from femmelan.model import Model
from femmelan.model.hangers import ElasticHangers, elastic_space
from femmelan.model.loads import LiveLoads

BRIDGE = Bridge()
N = 16
TIGHT = NewtonSettings(tol_residual=1e-11, tol_increment=1e-9)


@pytest.fixture(scope="module")
def modes():
    """Dense eigenpairs of 𝕂₀ φ = ω² 𝕄 φ on the free DOFs (scipy), φ 𝕄-normalized, full length."""
    model = Model(BRIDGE, HermiteSpace(BRIDGE.L, N))
    n = model.space.n_dofs
    K = model.tangent(np.zeros(n))
    Kd = band_to_sparse(K.band).toarray() + K.b.T @ np.diag(K.kc) @ K.b
    Md = band_to_sparse(model.mass_band).toarray()
    free = np.setdiff1d(np.arange(n), model.space.constrained)
    lam, X = sl.eigh(Kd[np.ix_(free, free)], Md[np.ix_(free, free)])
    phi = np.zeros((n, X.shape[1]))
    phi[free] = X
    return np.sqrt(lam), phi, Md


def lowest_vertical(model, omega, phi, symmetric=False):
    """The lowest vertical mode (antisymmetric: mode 2), or the lowest symmetric one, which
    stretches the cables (b₀·φ ≠ 0: the rank-two part of 𝕂₀ acts on it)."""
    w = model.space.dofs("w")
    b0 = model.tangent(np.zeros(model.space.n_dofs)).b[0]
    for k in range(phi.shape[1]):
        vertical = np.abs(phi[w, k]).max() > 10 * np.abs(phi[w + 2, k]).max()
        stretching = abs(b0 @ phi[:, k]) > 1e-3 * np.abs(b0).sum() * np.abs(phi[:, k]).max()
        if vertical and stretching == symmetric:
            return k, omega[k], phi[:, k]
    raise AssertionError("no such mode")


@pytest.mark.parametrize("symmetric", [False, True])
@pytest.mark.parametrize("share", [1.0, 0.0, 0.5])  # share of ζ from α: α only, β only, both
def test_a_free_vertical_mode_decays_with_its_rayleigh_ratio(modes, share, symmetric):
    omega, phi, Md = modes
    zeta = 0.02
    plain = Model(BRIDGE, HermiteSpace(BRIDGE.L, N))
    k, w_k, phi_k = lowest_vertical(plain, omega, phi, symmetric)
    damping = RayleighDamping(alpha=2 * zeta * w_k * share, beta=2 * zeta * (1 - share) / w_k)
    assert damping.ratio(w_k) == pytest.approx(zeta, rel=1e-12)
    model = Model(BRIDGE, HermiteSpace(BRIDGE.L, N), damping=damping)
    assert free_decay_rate(model, phi_k, Md, w_k) == pytest.approx(zeta * w_k, rel=0.01)


def free_decay_rate(model, phi_k, M, w_k, dt=0.02):
    """The decay rate [1/s] of the mode ``phi_k`` (angular frequency ``w_k``) started at 1 mm
    (linear), over four periods with Newmark, measured on its coordinate ``phi_kᵀ M U``."""
    a = 1e-3 / np.abs(phi_k[model.space.dofs("w")]).max()
    state = initial_state(model, a * phi_k, 0 * phi_k)
    t, q = [], []
    for s in stream(get_scheme("newmark").prepare(model, dt), state, 4 * 2 * math.pi / w_k):
        t.append(s.t)
        q.append(phi_k @ M @ s.U)
    return decay_rate(np.array(t), np.array(q), dt)


def decay_rate(t, q, dt):
    """The rate σ [1/s] of the envelope e^{−σt} of q(t): a line through the logarithms of the
    successive maxima (each refined by a parabola through three samples)."""
    i = np.flatnonzero((q[1:-1] > q[:-2]) & (q[1:-1] >= q[2:])) + 1
    h = (q[i + 1] - q[i - 1]) / 2
    c = (q[i + 1] - 2 * q[i] + q[i - 1]) / 2
    peaks = q[i] - h * h / (4 * c)
    times = t[i] - dt * h / (2 * c)
    assert len(peaks) >= 3
    return -np.polyfit(times, np.log(peaks), 1)[0]


def test_the_steady_amplitude_under_a_modal_harmonic_load_is_the_resonance_formula(modes):
    """q_k(t) → Q/(m sqrt((ω² − Ω²)² + (2ζωΩ)²)) cos(Ωt − ψ) for the mode k of 𝕂₀, ζ = 5 %."""
    omega, phi, Md = modes
    plain = Model(BRIDGE, HermiteSpace(BRIDGE.L, N))
    k, w_k, phi_k = lowest_vertical(plain, omega, phi)
    zeta = 0.05
    damping = RayleighDamping(alpha=zeta * w_k, beta=zeta / w_k)  # ζ_k = ζ
    for ratio in (1.0, 0.8):
        Omega = ratio * w_k
        load = LineLoad(p=2.0, shape="mode", mode=2, frequency=Omega / (2 * math.pi))
        model = Model(BRIDGE, HermiteSpace(BRIDGE.L, N), extra_terms=(LiveLoads((load,)),), damping=damping)
        Q = phi_k @ (model.external_force(0.0) - model.dead_load)  # modal force amplitude [N m^½ kg^½ …]
        expected = Q / math.sqrt((w_k**2 - Omega**2) ** 2 + (2 * zeta * w_k * Omega) ** 2)
        dt, period = 0.02, 2 * math.pi / Omega
        settle = 7 / (zeta * w_k)  # transients below 1e-3
        state = initial_state(model, 0 * phi_k, 0 * phi_k)
        q = [phi_k @ Md @ s.U for s in stream(get_scheme("newmark").prepare(model, dt), state, settle + 2 * period)
             if s.t >= settle]
        amplitude = (max(q) - min(q)) / 2
        assert amplitude == pytest.approx(expected, rel=0.01), (ratio, amplitude, expected)
        assert np.abs(expected * np.abs(phi_k[model.space.dofs("w")]).max()) < 0.05  # small: a few cm


def driven_model():
    space = HermiteSpace(BRIDGE.L, N)
    loads = (LineLoad(p=2e4, x0=100.3, x1=400.7, e=2.0, frequency=0.3),
             LineLoad(p=1e4, e=-3.0, shape="mode", mode=3, frequency=0.7, phase=0.2),
             LineLoad(p=5e3, x0=0.0, x1=60.0, speed=40.0, e=1.0, t_on=1.0))
    return Model(BRIDGE, space, extra_terms=(LiveLoads(loads),), damping=RayleighDamping(0.05, 0.01))


def balance(model, scheme, dt, t_end=6.0):
    sp = model.space
    U0 = sp.interpolate(lambda x: 0.5 * np.sin(2 * np.pi * x / BRIDGE.L),
                        lambda x: 0.5 * 2 * np.pi / BRIDGE.L * np.cos(2 * np.pi * x / BRIDGE.L),
                        lambda x: 0.05 * np.sin(np.pi * x / BRIDGE.L))
    state = initial_state(model, U0, 0 * U0)
    E0 = model.energy(state.U, state.V)
    worst, scale = 0.0, abs(E0)
    for s in stream(get_scheme(scheme).prepare(model, dt), state, t_end):
        E = model.energy(s.U, s.V)
        worst = max(worst, abs(E + s.dissipated - s.work - E0))
        scale = max(scale, abs(E), s.dissipated, abs(s.work))
    assert s.dissipated > 0.01 * scale and s.work > 0.1 * scale  # both terms matter
    return worst / scale


@pytest.mark.parametrize("scheme", ["discrete-gradient", "triple-jump"])
def test_the_energy_balance_closes_to_round_off_for_the_energy_conserving_schemes(scheme):
    assert balance(driven_model(), scheme, 0.05) < 1e-8  # measured 5e-12 (DG), 1e-11 (triple jump)


@pytest.mark.parametrize("scheme", ["newmark", "generalized-alpha"])
def test_the_energy_balance_closes_to_second_order_for_newmark_and_generalized_alpha(scheme):
    model = driven_model()
    coarse, fine = balance(model, scheme, 0.05), balance(model, scheme, 0.025)
    assert coarse < 1e-2  # measured 2.9e-4 (Newmark), 1.3e-3 (generalized-α) at dt = 0.05 s
    assert 3.0 < coarse / fine < 5.0  # order 2


def test_damping_force_is_alpha_mass_plus_beta_rest_tangent():
    model = Model(BRIDGE, HermiteSpace(BRIDGE.L, 8), damping=RayleighDamping(0.3, 0.02))
    V = np.random.default_rng(4).standard_normal(model.space.n_dofs)
    K0 = model.tangent(np.zeros_like(V))
    M = band_to_sparse(model.mass_band)
    free = np.setdiff1d(np.arange(V.size), model.space.constrained)
    V[model.space.constrained] = 0.0
    expected = 0.3 * (M @ V) + 0.02 * K0.matvec(V)
    np.testing.assert_allclose(model.damping_force(V)[free], expected[free], rtol=1e-12,
                               atol=1e-12 * np.abs(expected).max())


# ---------------------------------------------------------------- elastic hangers (MODEL.md §8)

ELASTIC = HangerSettings(model="elastic")


def dense(K):
    """The full matrix of a band + low-rank tangent."""
    return band_to_sparse(K.band).toarray() + K.b.T @ np.diag(K.kc) @ K.b


def deck_positions(deck_space, space):
    """Where the deck space's DOFs sit among ``space``'s."""
    at = np.empty(deck_space.n_dofs, dtype=int)
    for name in ("w", "w_x", "theta", "theta_x"):
        at[deck_space.dofs(name)] = space.dofs(name)
    return at


def inextensible_damping_matrix(damping, n):
    """``α 𝕄 + β 𝕂₀`` of the inextensible model (dense), on the free DOFs (zero elsewhere)."""
    model = Model(BRIDGE, HermiteSpace(BRIDGE.L, n))
    C = damping.alpha * band_to_sparse(model.mass_band).toarray() + damping.beta * dense(model.tangent(
        np.zeros(model.space.n_dofs)))
    fixed = model.space.constrained
    C[fixed, :] = 0.0
    C[:, fixed] = 0.0
    return model.space, C


def test_elastic_hangers_damp_the_deck_as_the_inextensible_model_and_not_the_cables():
    damping = RayleighDamping(0.3, 0.02)
    model = Model(BRIDGE, elastic_space(BRIDGE.L, 8), hangers=ELASTIC, damping=damping)
    deck_space, C = inextensible_damping_matrix(damping, 8)
    at = deck_positions(deck_space, model.space)
    V = np.random.default_rng(5).standard_normal(model.space.n_dofs)
    V[model.space.constrained] = 0.0
    force = model.damping_force(V)
    free = np.setdiff1d(np.arange(deck_space.n_dofs), deck_space.constrained)  # the rows Newton solves
    expected = (C @ V[at])[free]
    np.testing.assert_allclose(force[at][free], expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    assert not force[model.cable_dofs].any()
    V[model.cable_dofs] += 1.0  # the cables' velocities do not enter
    np.testing.assert_array_equal(model.damping_force(V), force)


def condensed_modes(model):
    """Linear modes of the elastic model at rest with the massless cables condensed out
    (dense scipy): ``(K_dd − K_dc K_cc⁻¹ K_cd) φ_d = ω² 𝕄_dd φ_d``, ``φ_c = −K_cc⁻¹ K_cd φ_d``."""
    n = model.space.n_dofs
    K, M = dense(model.tangent(np.zeros(n))), band_to_sparse(model.mass_band).toarray()
    free = np.setdiff1d(np.arange(n), model.space.constrained)
    c = np.intersect1d(free, model.cable_dofs)
    d = np.setdiff1d(free, c)
    Kcd = np.linalg.solve(K[np.ix_(c, c)], K[np.ix_(c, d)])
    lam, X = sl.eigh(K[np.ix_(d, d)] - K[np.ix_(d, c)] @ Kcd, M[np.ix_(d, d)])
    phi = np.zeros((n, X.shape[1]))
    phi[d], phi[c] = X, -Kcd @ X
    return np.sqrt(lam), phi, M


@pytest.mark.parametrize("symmetric", [False, True])
def test_a_vertical_mode_with_elastic_hangers_decays_at_the_rate_of_its_deck_damping(symmetric):
    """Taut hangers, 1 mm: the condensed mode φ decays as e^{−σt}, σ = φᵀCφ / (2 φᵀ𝕄φ) (first
    order in C; C the inextensible model's on the deck).  At k_h = 2e6 N/m² σ is the Rayleigh
    ζ(ω)ω of the elastic mode's own frequency ω within 0.06 % (mode 2) and 0.11 % (mode 1):
    the hangers' stretch softens these modes that little."""
    n, share, zeta = 16, 0.5, 0.02
    plain = Model(BRIDGE, elastic_space(BRIDGE.L, n), hangers=ELASTIC)
    omega, phi, M = condensed_modes(plain)
    w, mid = plain.space.dofs("w"), plain.space.dofs("w")[n // 2]
    vertical = [k for k in range(phi.shape[1])
                if np.abs(phi[w, k]).max() > 10 * np.abs(phi[plain.space.dofs("theta"), k]).max()]
    k = next(k for k in vertical if (abs(phi[mid, k]) > 0.1 * np.abs(phi[w, k]).max()) == symmetric)
    w_k, phi_k = omega[k], phi[:, k]
    damping = RayleighDamping(alpha=2 * zeta * w_k * share, beta=2 * zeta * (1 - share) / w_k)
    deck_space, C = inextensible_damping_matrix(damping, n)
    at = deck_positions(deck_space, plain.space)
    sigma = phi_k[at] @ C @ phi_k[at] / (2 * phi_k @ M @ phi_k)
    model = Model(BRIDGE, elastic_space(BRIDGE.L, n), hangers=ELASTIC, damping=damping)
    assert free_decay_rate(model, phi_k, M, w_k) == pytest.approx(sigma, rel=0.01)


def elastic_balance(scheme, dt, t_end=10.0):
    """Mode 4 at 4.5 m (slack amplitude 3.58 m), ζ ≈ 2 %: the worst |E + D − E(0)| / E(0)."""
    model = Model(BRIDGE, elastic_space(BRIDGE.L, 12), hangers=ELASTIC, damping=RayleighDamping(0.02, 0.01))
    U0, V0 = ModalInitialData(mode=4, amplitude=4.5).dof_vectors(model.space)
    state = initial_state(model, U0, V0)
    E0 = model.energy(state.U, state.V)
    worst, slack = 0.0, 0.0
    for s in stream(get_scheme(scheme, newton=TIGHT).prepare(model, dt), state, t_end):
        worst = max(worst, abs(model.energy(s.U, s.V) + s.dissipated - E0))
        slack = max(slack, np.mean(ElasticHangers.tensions(model, s.U)[1] == 0))
    assert slack > 0.25 and s.dissipated > 0.05 * abs(E0)
    return worst / abs(E0)


def test_elastic_hangers_energy_balance_closes_to_round_off_with_the_discrete_gradient():
    assert elastic_balance("discrete-gradient", 0.04) < 1e-8  # measured 7.8e-12


def test_elastic_hangers_energy_balance_closes_to_second_order_with_newmark():
    coarse, fine = elastic_balance("newmark", 0.04), elastic_balance("newmark", 0.02)
    assert 3.0 < coarse / fine < 5.0  # measured 8.0e-4 / 2.0e-4 = 4.01
