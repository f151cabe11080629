"""The classical deflection theory as a sine series (femmelan/studies/deflection.py).

Truths: closed forms derived by hand (the simply supported beam and its torsional twin, the
beam on the cable's rank-one spring, the beam-string under a uniform load), the series'
order of convergence, and the limit of a flat cable, where femmelan's linearization
𝕂₀ U = f (local cable stiffness H/ξ², compatibility ∫ (y'/ξ) u') must approach the classical
theory (H, ∫ y' u') at the rate O(y'²) = O((f/L)²).
"""
import math

import numpy as np
import pytest

from femmelan.case import load_case
from femmelan.runners.base import build_model
from femmelan.static import linearized, static_loads
from femmelan.studies.deflection import (ClassicalBridge, deflection_series, deflection_summary, melan_series,
                                         series_values, uniform_load_exact)

L, EI, EJ, P = 853.44, 3.234e10, 1.1424e12, 18680.0  # m, N m², N m⁴, N/m


def bridge(**changes) -> ClassicalBridge:
    base = dict(L=L, EI=EI, GK=0.0, EJ=EJ, ell=6.0, H=0.0, kc=0.0, c2=7.766e-4)
    return ClassicalBridge(**{**base, **changes})


def test_beam_alone_is_the_simply_supported_beam():
    """H = 0, kc = 0, GK = 0: w_mid = 5pL⁴/(384 EI), θ_mid = 5 (p e) L⁴/(384 EJ) under a uniform load."""
    e = 2.0
    s = deflection_series(bridge(), [(P, 0.0, L, e)], 2000)
    mid = np.array([L / 2])
    assert series_values(s.w, mid, L)[0] == pytest.approx(5 * P * L**4 / (384 * EI), rel=1e-10)
    assert series_values(s.theta, mid, L)[0] == pytest.approx(5 * P * e * L**4 / (384 * EJ), rel=1e-10)
    assert s.h_plus == s.h_minus == 0.0


def test_rank_one_cable_term_on_a_beam():
    """H = 0, kc > 0: EI w'''' + 2 kc c₂² ∫w = p gives w = q w_beam with q = p/(1 + 2 kc c₂² L⁵/(120 EI))
    (∫ of the beam deflection under unit load is L⁵/(120 EI)); h± = kc c₂ ∫w."""
    kc, c2 = 2.6e7, 7.766e-4
    s = deflection_series(bridge(kc=kc, c2=c2), [(P, 0.0, L, 0.0)], 2000)
    q = P / (1 + 2 * kc * c2**2 * L**5 / (120 * EI))
    assert series_values(s.w, np.array([L / 2]), L)[0] == pytest.approx(5 * q * L**4 / (384 * EI), rel=1e-10)
    assert s.h_plus == pytest.approx(kc * c2 * q * L**5 / (120 * EI), rel=1e-10)
    assert q < 0.2 * P  # the cable term matters here: it carries most of the load


@pytest.mark.parametrize("H", [4.54e7, 1e5])
def test_beam_string_under_uniform_load(H):
    """EI w'''' − 2H w'' = p − 2 kc c₂² ∫w, hinged: w = q [x(L−x)/2 + (cosh κ(x−L/2)/cosh(κL/2) − 1)/κ²]/(2H),
    κ² = 2H/EI (written out here, independently of uniform_load_exact); and the series' error
    falls at least like n⁻⁴ (coefficients ~ k⁻⁵)."""
    kc, c2 = 2.6e7, 7.766e-4
    b = bridge(H=H, kc=kc, c2=c2)
    x = np.linspace(0, L, 97)
    kappa = math.sqrt(2 * H / EI)
    shape = (x * (L - x) / 2 + (np.cosh(kappa * (x - L / 2)) / math.cosh(kappa * L / 2) - 1) / kappa**2) / (2 * H)
    integral = (L**3 / 12 + (2 * math.tanh(kappa * L / 2) / kappa - L) / kappa**2) / (2 * H)
    q = P / (1 + 2 * kc * c2**2 * integral)
    exact = q * shape
    np.testing.assert_allclose(uniform_load_exact(b, P, x)[0], exact, rtol=1e-12, atol=1e-12 * exact.max())
    errors = [np.abs(series_values(deflection_series(b, [(P, 0.0, L, 0.0)], n).w, x, L) - exact).max()
              for n in (40, 80, 160)]
    assert errors[-1] < 1e-6 * exact.max()
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.8), orders
    s = deflection_series(b, [(P, 0.0, L, 0.0)], 2000)
    assert s.h_plus == pytest.approx(kc * c2 * q * integral, rel=1e-9)


def test_summary_finds_the_extremes_of_a_half_span_load():
    """Half span: the largest deflection under the load, an upward one on the other half
    (the antisymmetric response), mirrored by the mirrored load."""
    b = ClassicalBridge.from_bridge(load_case(None).bridge)
    left = deflection_summary(deflection_series(b, [(P, 0.0, L / 2, 0.0)], 1000))
    right = deflection_summary(deflection_series(b, [(P, L / 2, L, 0.0)], 1000))
    assert left["x_w_max"] < L / 2 < left["x_w_min"] and left["w_min"] < 0 < left["w_max"]
    assert right["w_max"] == pytest.approx(left["w_max"], rel=1e-9)
    assert right["x_w_max"] == pytest.approx(L - left["x_w_max"], abs=L / 8192 * 1.01)


def _flat_gap(divisor: int) -> tuple[float, float]:
    """max |U_FE − U_classical| / max |U_classical| of w and θ, for the Tacoma bridge with the sag
    f/divisor and the mass M/divisor (H unchanged), under an eccentric half-span lane load; N = 64."""
    case = load_case(None, [f"bridge.f={70.71 / divisor}", f"bridge.M={7198.0 / divisor}", "mesh.elements=64",
                            "load.0.p=18680.0", "load.0.x1=426.72", "load.0.e=2.0"])
    model = build_model(case, static_loads(case))
    U = linearized(model)
    series = deflection_series(ClassicalBridge.from_bridge(case.bridge), [(18680.0, 0.0, 426.72, 2.0)], 3000)
    x = np.linspace(0, case.bridge.L, 257)
    gaps = []
    for name, coeffs in (("w", series.w), ("theta", series.theta)):
        ref = series_values(coeffs, x, case.bridge.L)
        gaps.append(np.abs(model.space.evaluate(U, name, x) - ref).max() / np.abs(ref).max())
    return gaps[0], gaps[1]


def test_flat_cable_linearization_tends_to_the_classical_theory_as_f_squared():
    """Halving f/L (at fixed H) divides the gap between 𝕂₀⁻¹f and the series by 4: the gap is
    the slope effect ξ² − 1 = y'² = O((f/L)²); at f/L = 1/193 it is below 1e-3."""
    gaps = np.array([_flat_gap(d) for d in (4, 8, 16)])
    ratios = gaps[:-1] / gaps[1:]
    assert np.all((ratios > 3.6) & (ratios < 4.4)), ratios
    assert gaps[-1].max() < 1e-3, gaps


def test_melan_theory_tends_to_the_linear_theory_at_small_loads():
    """Melan's deflection theory (tensions H + h± on the deflection, second-order stretch)
    differs from the linear series by O(p): the gap falls 10 times with the load."""
    b = ClassicalBridge.from_bridge(load_case(None).bridge)
    loads = [(1.0, 0.0, L / 2, 2.0)]
    gaps = []
    for scale in (100.0, 10.0):
        p_loads = [(scale * p, x0, x1, e) for p, x0, x1, e in loads]
        lin, mel = deflection_series(b, p_loads, 500), melan_series(b, p_loads, 500)
        gaps.append(max(np.abs(mel.w - lin.w).max() / np.abs(lin.w).max(),
                        np.abs(mel.theta - lin.theta).max() / np.abs(lin.theta).max()))
    assert gaps[1] < 3e-4  # 1.3e-4 at 10 N/m on half the span
    assert 9 < gaps[0] / gaps[1] < 11, gaps


def test_melan_theory_under_uniform_load_is_the_beam_string_with_tension_2H_plus_2h():
    """Without the second-order stretch, a uniform load p gives EI w'''' − (2H + 2h) w'' = p − 2c₂h,
    so w = (p − 2c₂h) w₁(N = 2H + 2h) and h = kc c₂ (p − 2c₂h) ∫w₁(N): one scalar equation in h,
    solved here by bisection (independently of the series' Newton)."""
    from scipy.optimize import brentq

    b = ClassicalBridge.from_bridge(load_case(None).bridge)
    p = 34500.0

    def unit_integral(N):
        kappa = math.sqrt(N / b.EI)
        return (L**3 / 12 + (2 * math.tanh(kappa * L / 2) / kappa - L) / kappa**2) / N

    h = brentq(lambda h: h - b.kc * b.c2 * (p - 2 * b.c2 * h) * unit_integral(2 * b.H + 2 * h), 0.0, 1e8, xtol=1e-6)
    N = 2 * b.H + 2 * h
    kappa = math.sqrt(N / b.EI)
    w_mid = (p - 2 * b.c2 * h) * (L**2 / 8 + (1 / math.cosh(kappa * L / 2) - 1) / kappa**2) / N
    mel = melan_series(b, [(p, 0.0, L, 0.0)], 2000, stretch=False)
    assert mel.h_plus == pytest.approx(h, rel=1e-9) and mel.h_minus == pytest.approx(h, rel=1e-9)
    assert series_values(mel.w, np.array([L / 2]), L)[0] == pytest.approx(w_mid, rel=1e-8)
    lin = deflection_series(b, [(p, 0.0, L, 0.0)], 2000)
    assert mel.h_plus < lin.h_plus  # the extra string tension 2h takes a part of the load
