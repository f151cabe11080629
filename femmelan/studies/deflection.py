"""Classical linearized deflection theory of the two-cable bridge, as a sine series (docs/loads.md).

The textbook theory (Melan; Timoshenko's form) of a single hinged span under live loads,
written for this model's two cables (MODEL.md §1–3, §7, §9) with the classical
simplifications: constant horizontal tension ``H`` per cable, small cable slope
(``ξ = 1``), inextensible hangers, small rotation.  With ``u± = w ± ℓθ`` the edge
deflections [m] (downward), ``c₂ = −y'' = 8f/L²`` [1/m], ``kc = A Ec/Lc`` [N/m] per cable and
the cable tension increments ``h±`` [N],

    EI w'''' − 2H w''            + c₂ (h₊ + h₋)   = p(x)          (vertical, N/m)
    EJ θ'''' − (GK + 2Hℓ²) θ''   + ℓ c₂ (h₊ − h₋) = m(x) = Σ p e  (torsion, N m/m)
    h± = kc ∫ y' u±' dx = kc c₂ ∫₀ᴸ u± dx                           (cable compatibility)

with ``w = w'' = θ = θ'' = 0`` at ``x = 0, L``.  The sines ``sin(λ_k x)``, ``λ_k = kπ/L``,
diagonalize the local operators, and the compatibility term is rank one:

    (L/2)(EI λ_k⁴ + 2H λ_k²) w_k + 2 kc c₂² s_k Σ_m s_m w_m = P_k,   P_k = ∫ p sin(λ_k x) dx
    (L/2)(EJ λ_k⁴ + (GK + 2Hℓ²) λ_k²) θ_k + 2 kc c₂² ℓ² s_k Σ_m s_m θ_m = Q_k,  Q_k = ∫ m sin(λ_k x) dx

``s_k = ∫₀ᴸ sin(λ_k x) dx = (1 − (−1)^k)/λ_k``, solved exactly per truncation by
Sherman–Morrison.  FE's linearization ``𝕂₀ U = f`` (:func:`femmelan.static.linearized`)
differs by the slope of the cable: local stiffness ``H/ξ²`` instead of ``H`` and the
compatibility ``∫ (y'/ξ) u'`` instead of ``∫ y' u'``, i.e. by ``O(y'²) = O((4f/L)²)``.

The coefficients of a patch load decay like 1/k and the operator like k⁴ (like k² while
``2Hλ² > EIλ⁴``, k < L sqrt(2H/EI)/π ≈ 14 for Tacoma), so the deflection's series
converges like k⁻⁵ (tail after n terms ~ n⁻⁴).  SI units throughout.

:func:`melan_series` is Melan's own (nonlinear) deflection theory: the same with the cable
tensions ``H + h±`` acting on the deflection, ``EI w'''' − Σ± (H + h±) u±'' + c₂ (h₊ + h₋) = p``
(and the torsional twin), and, if ``stretch``, the second-order cable stretch in the
compatibility, ``h± = kc (c₂ ∫ u± + ½ ∫ u±'²)``; for given ``h±`` each sine is a 2×2 system
(``w_k``, ``θ_k``), and the two ``h±`` are found by Newton.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

__all__ = ["ClassicalBridge", "DeflectionSeries", "sine_integrals", "patch_coefficients", "solve_rank_one",
           "deflection_series", "melan_series", "series_values", "deflection_summary", "uniform_load_exact"]


@dataclass(frozen=True)
class ClassicalBridge:
    """The stiffnesses the classical theory needs: span ``L`` [m], ``EI`` [N m²], ``GK`` [N m²],
    ``EJ`` [N m⁴], half width ``ell`` [m], horizontal tension ``H`` of one cable [N], its stretching
    stiffness ``kc = A Ec/Lc`` [N/m] and the cable curvature ``c2 = 8f/L²`` [1/m]."""

    L: float
    EI: float
    GK: float
    EJ: float
    ell: float
    H: float
    kc: float
    c2: float

    @classmethod
    def from_bridge(cls, bridge) -> ClassicalBridge:
        """From a :class:`femmelan.bridge.Bridge` (H, Lc derived as in MODEL.md §1)."""
        b = bridge
        return cls(L=b.L, EI=b.E * b.I, GK=b.G * b.K, EJ=b.E * b.J, ell=b.ell, H=b.H, kc=b.cable_stiffness,
                   c2=8 * b.f / b.L**2)


@dataclass(frozen=True)
class DeflectionSeries:
    """Sine coefficients ``w_k`` [m], ``theta_k`` [rad] (k = 1..n) of ``w = Σ w_k sin(kπx/L)``,
    the tension increments ``h_plus``, ``h_minus`` [N] and the span ``L`` [m]."""

    w: np.ndarray
    theta: np.ndarray
    h_plus: float
    h_minus: float
    L: float


def sine_integrals(n: int, L: float) -> np.ndarray:
    """``s_k = ∫₀ᴸ sin(kπx/L) dx = (1 − (−1)^k) L/(kπ)`` [m], k = 1..n."""
    k = np.arange(1, n + 1)
    return (1 - (-1.0) ** k) * L / (k * math.pi)


def patch_coefficients(p: float, x0: float, x1: float, n: int, L: float) -> np.ndarray:
    """``∫_{x0}^{x1} p sin(kπx/L) dx = p L/(kπ) (cos(kπx0/L) − cos(kπx1/L))`` for a uniform
    density ``p`` on ``[x0, x1]``, k = 1..n (units of p times m)."""
    lam = np.arange(1, n + 1) * math.pi / L
    return p * (np.cos(lam * x0) - np.cos(lam * x1)) / lam


def solve_rank_one(d: np.ndarray, s: np.ndarray, beta: float, rhs: np.ndarray) -> np.ndarray:
    """``a`` with ``(diag(d) + β s sᵀ) a = rhs`` (Sherman–Morrison, exact):
    ``a = D⁻¹r − D⁻¹s · β sᵀD⁻¹r / (1 + β sᵀD⁻¹s)``."""
    a0, z = rhs / d, s / d
    return a0 - z * (beta * (s @ a0) / (1.0 + beta * (s @ z)))


def deflection_series(bridge: ClassicalBridge, loads: Iterable[tuple[float, float, float, float]],
                      n: int = 2000) -> DeflectionSeries:
    """The classical solution (module docstring) truncated at ``n`` sines, for uniform patch
    loads ``(p [N/m], x0 [m], x1 [m], e [m])`` (downward p, lateral position e)."""
    b = bridge
    lam = np.arange(1, n + 1) * math.pi / b.L
    P, Q = _load_coefficients(loads, n, b.L)
    s = sine_integrals(n, b.L)
    beta = 2 * b.kc * b.c2**2
    w = solve_rank_one(0.5 * b.L * (b.EI * lam**4 + 2 * b.H * lam**2), s, beta, P)
    th = solve_rank_one(0.5 * b.L * (b.EJ * lam**4 + (b.GK + 2 * b.H * b.ell**2) * lam**2), s,
                        beta * b.ell**2, Q)
    iw, ith = float(s @ w), float(s @ th)  # ∫ w dx [m²], ∫ θ dx [m rad]
    return DeflectionSeries(w, th, b.kc * b.c2 * (iw + b.ell * ith), b.kc * b.c2 * (iw - b.ell * ith), b.L)


def _load_coefficients(loads, n: int, L: float) -> tuple[np.ndarray, np.ndarray]:
    """``P_k = ∫ p sin λ_k x`` [N] and ``Q_k = ∫ p e sin λ_k x`` [N m] of the patches ``(p, x0, x1, e)``."""
    P, Q = np.zeros(n), np.zeros(n)
    for p, x0, x1, e in loads:
        c = patch_coefficients(p, x0, x1, n, L)
        P += c
        Q += e * c
    return P, Q


def _melan_coefficients(b: ClassicalBridge, P, Q, hp: float, hm: float):
    """``w_k, θ_k`` for given tension increments ``h±`` [N]: per sine the 2×2 system
    ``[EIλ⁴ + Sλ², ℓDλ²; ℓDλ², EJλ⁴ + (GK + ℓ²S)λ²] (w_k, θ_k) = (2/L)(P_k − c₂(h₊+h₋)s_k, Q_k − ℓc₂D s_k)``
    with ``S = 2H + h₊ + h₋``, ``D = h₊ − h₋``."""
    n = P.size
    lam2 = (np.arange(1, n + 1) * math.pi / b.L) ** 2
    s = sine_integrals(n, b.L)
    S, D = 2 * b.H + hp + hm, hp - hm
    a11 = b.EI * lam2**2 + S * lam2
    a12 = b.ell * D * lam2
    a22 = b.EJ * lam2**2 + (b.GK + b.ell**2 * S) * lam2
    r1 = (2 / b.L) * (P - b.c2 * (hp + hm) * s)
    r2 = (2 / b.L) * (Q - b.ell * b.c2 * D * s)
    det = a11 * a22 - a12 * a12
    return (a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det


def melan_series(bridge: ClassicalBridge, loads: Iterable[tuple[float, float, float, float]], n: int = 2000,
                 stretch: bool = True, tol: float = 1e-12, max_iter: int = 50) -> DeflectionSeries:
    """Melan's deflection theory (module docstring) with ``n`` sines: Newton on the residuals
    ``r± = h± − kc (c₂ ∫u± + ½ ∫u±'²)`` [N] (the ``½∫u'²`` only if ``stretch``; Jacobian by
    central differences), from the linear theory's ``h±``.  Raises ``RuntimeError`` if Newton
    does not reach ``|r| ≤ tol (|h| + H)`` in ``max_iter`` iterations."""
    b = bridge
    P, Q = _load_coefficients(loads, n, b.L)
    s = sine_integrals(n, b.L)
    lam2 = (np.arange(1, n + 1) * math.pi / b.L) ** 2

    def residual(h):
        w, th = _melan_coefficients(b, P, Q, h[0], h[1])
        out = np.empty(2)
        for i, sign in enumerate((1.0, -1.0)):
            u = w + sign * b.ell * th
            second = 0.25 * b.L * (lam2 @ (u * u)) if stretch else 0.0  # ½∫u'² = ½ (L/2) Σ λ_k² u_k²
            out[i] = h[i] - b.kc * (b.c2 * (s @ u) + second)
        return out

    lin = deflection_series(b, loads, n)
    h = np.array([lin.h_plus, lin.h_minus])
    for _ in range(max_iter):
        r = residual(h)
        if np.abs(r).max() <= tol * (np.abs(h).max() + b.H):
            w, th = _melan_coefficients(b, P, Q, h[0], h[1])
            return DeflectionSeries(w, th, float(h[0]), float(h[1]), b.L)
        step = 1e-6 * (np.abs(h).max() + b.H)
        J = np.column_stack([(residual(h + step * e) - residual(h - step * e)) / (2 * step) for e in np.eye(2)])
        h = h - np.linalg.solve(J, r)
    raise RuntimeError(f"Melan deflection theory: Newton did not converge in {max_iter} iterations (h = {h} N)")


def series_values(coefficients: np.ndarray, x: np.ndarray, L: float, chunk: int = 1024) -> np.ndarray:
    """``Σ_k a_k sin(kπx/L)`` at the points ``x`` [m] (in chunks of points)."""
    x = np.asarray(x, dtype=float)
    lam = np.arange(1, coefficients.size + 1) * math.pi / L
    out = np.empty(x.size)
    for i in range(0, x.size, chunk):
        out[i:i + chunk] = np.sin(np.outer(x[i:i + chunk], lam)) @ coefficients
    return out


def deflection_summary(series: DeflectionSeries, points: int = 8193) -> dict[str, float]:
    """``w_mid``, ``w_max``/``x_w_max``, ``w_min``/``x_w_min`` [m], ``theta_maxabs`` [rad]/
    ``x_theta_maxabs`` [m] on ``points`` equidistant points, and the tension increments ``h±`` [N]
    (the keys of :func:`femmelan.static.static_summary`)."""
    L = series.L
    x = np.linspace(0.0, L, points)
    w, th = series_values(series.w, x, L), series_values(series.theta, x, L)
    i_max, i_min, i_th = int(np.argmax(w)), int(np.argmin(w)), int(np.argmax(np.abs(th)))
    mid = series_values(series.w, np.array([L / 2]), L)[0]
    return {"w_mid": float(mid), "w_max": float(w[i_max]), "x_w_max": float(x[i_max]),
            "w_min": float(w[i_min]), "x_w_min": float(x[i_min]),
            "theta_maxabs": float(abs(th[i_th])), "x_theta_maxabs": float(x[i_th]),
            "tension_increment_plus": series.h_plus, "tension_increment_minus": series.h_minus}


def uniform_load_exact(bridge: ClassicalBridge, p: float, x: np.ndarray) -> tuple[np.ndarray, float]:
    """Closed form of the vertical problem under a uniform full-span load ``p`` [N/m] (no torsion):
    with ``N = 2H``, ``κ² = N/EI`` and the unit solution of ``EI w'''' − N w'' = 1``,

        w₁(x) = [x(L − x)/2 + (cosh(κ(x − L/2))/cosh(κL/2) − 1)/κ²] / N,
        ∫ w₁ = [L³/12 + (2 tanh(κL/2)/κ − L)/κ²] / N,

    the compatibility ``q = p − 2 kc c₂² ∫w``, ``w = q w₁`` gives ``q = p/(1 + 2 kc c₂² ∫w₁)``.
    For ``H = 0`` (a beam, ``w₁ = x(L³ − 2Lx² + x³)/(24 EI)``, ``∫ w₁ = L⁵/(120 EI)``).
    Returns ``w(x)`` [m] and the tension increment of one cable ``h = kc c₂ ∫w`` [N]."""
    b = bridge
    x = np.asarray(x, dtype=float)
    L = b.L
    if b.H == 0:
        w1 = x * (L**3 - 2 * L * x**2 + x**3) / (24 * b.EI)
        i1 = L**5 / (120 * b.EI)
    else:
        N = 2 * b.H
        kappa = math.sqrt(N / b.EI)
        # cosh(κ(x − L/2))/cosh(κL/2) without overflow
        ratio = np.exp(kappa * (np.abs(x - L / 2) - L / 2)) * (1 + np.exp(-2 * kappa * np.abs(x - L / 2))) \
            / (1 + math.exp(-kappa * L))
        w1 = (x * (L - x) / 2 + (ratio - 1) / kappa**2) / N
        i1 = (L**3 / 12 + (2 * math.tanh(kappa * L / 2) / kappa - L) / kappa**2) / N
    q = p / (1 + 2 * b.kc * b.c2**2 * i1)
    return q * w1, b.kc * b.c2 * q * i1
