"""Damping and live loads inside the compiled stages, with the energy they move (MODEL.md §9).

With Rayleigh damping ``C`` and live loads ``f_L(U, t)`` the semi-discrete balance is

    E(t) + D(t) − W(t) = E(0),   D = ∫₀ᵗ Vᵀ C V,   W = ∫₀ᵗ Vᵀ f_L(U, t) dt,

``E`` the model's energy (kinetic + potential with the dead load, without the live-load
potential); the states carry ``D`` and ``W``
(:attr:`~femmelan.integrators.base.State.dissipated`, ``work``).

A stage of every scheme evaluates the external force ``f(t) = f_dead + f_w(t)`` at its own
time (Newmark ``t₁``, generalized-α ``t₁ − α_f dt``, the discrete gradient ``t + dt/2``:
:func:`external_at`, which also sets the live loads' slot rows that Newton's torque term
reads), subtracts the known part of its damping force ``C v`` from the right-hand side
(:func:`subtract_known_damping`; the part proportional to the Newton unknown, ``c_v C``, is
in the Newton matrix) and, after Newton, adds the step's increments of the dissipated
energy ``D`` and the external work ``W`` (:func:`add_flow`) with the scheme's quadrature:

* **trapezoid** (Newmark, generalized-α): ``ΔD = ½ ΔUᵀ C (V₀ + V₁)``,
  ``ΔW = ½ ΔUᵀ (f_L(U₀, t₀) + f_L(U₁, t₁))``; the start values ``C V₀``, ``f_L(U₀, t₀)``
  are carried from step to step (:func:`prime` sets them at a chunk's start, and the
  loads' again where a step's start time ``k·dt`` differs in rounding from the last one's
  end ``t + dt``; the per-step path carries them the same way when it is handed the state
  it returned, and so gives the same numbers bit for bit);
* **midpoint** (the discrete gradient and its compositions): ``ΔD = ΔUᵀ C ΔU / dt`` and
  ``ΔW = Π_L(U₀; t_m) − Π_L(U₁; t_m)``, exactly the damping and load terms of the step's
  equation, so that ``E₁ − E₀ + ΔD − ΔW`` is the Newton residual's share only: the balance
  closes to round-off.  For Newmark's average acceleration ``ΔU = dt (V₀ + V₁)/2``, so
  that the trapezoid closes the balance of a linear problem exactly, and of a nonlinear
  one to the scheme's order (its energy error).

The data of one model is the tuple of :func:`forcing_data`; a model without damping or
live loads has empty arrays there and the stages skip every part of it.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..linalg import dot
from ..model.damping import add_damping_combination, add_damping_force
from ..model.loads import TABLE_COLUMNS, add_torque, set_loads_time, torque_potential

__all__ = ["forcing_data", "supported", "external_at", "subtract_known_damping", "prime", "add_flow",
           "forget_time", "NEWMARK", "GENERALIZED_ALPHA", "DISCRETE_GRADIENT"]

NEWMARK, GENERALIZED_ALPHA, DISCRETE_GRADIENT = 0, 1, 2
# rows of the work buffer: external force, f_L at the stage's start and end, C V likewise, scratch
_EXT, _F0, _F1, _C0, _C1, _SCRATCH = range(6)


def _loads_term(model):
    terms = model.time_terms
    return terms[0] if len(terms) == 1 and hasattr(terms[0], "time_data") else None


def supported(model) -> bool:
    """Whether the compiled stages carry every time-dependent term of ``model`` (the live loads)."""
    return not model.time_terms or _loads_term(model) is not None


def forcing_data(model) -> tuple:
    """``(C band, C rows, C weights, load table, scale, moving, loads slot data, amplitudes,
    w vector, dead load, work rows (6, n), flow (4,), the cables' quadrature-point values, whether
    they are active)`` of ``model``; ``flow`` holds ``(D, W)`` [J], accumulated in place by
    :func:`add_flow`, the time [s] of the trapezoid's start values ``f_L(U₀, t₀)`` in the
    work rows and the time the stages last set the loads to (NaN: unknown; every entry from
    Python resets it, since Python may set other times in between).  The cables' values (``cos θ`` per quadrature point, :mod:`~femmelan.model.kernels`)
    are those of Newton's last iterate after a stage: Newmark's end-of-step torque reads them."""
    n = model.space.n_dofs
    C = model.damping_operator
    if C is None:
        damping = (np.zeros((0, 1)), np.zeros((0, n)), np.zeros(0))
    else:
        damping = (C.band, C.rows, C.weights)
    term = _loads_term(model)
    if term is not None:
        loads = term.time_data(model)
    else:
        loads = (np.zeros((0, len(TABLE_COLUMNS))), 1.0, np.zeros(0, dtype=np.bool_), model.slot("loads"),
                 np.zeros(0), np.zeros(n))
    cables = model.slot("cables")
    return (*damping, *loads, np.ascontiguousarray(model.dead_load), np.zeros((6, n)), np.array([0.0, 0.0, np.nan, np.nan]),
            cables[5], bool(cables[1] != 0.0 or cables[3] != 0.0))


def forget_time(model) -> None:
    """After compiled stages have set the loads' time: the model's cached time is unknown."""
    term = _loads_term(model)
    if term is not None:
        term.forget_time(model)


@nb.njit(cache=True, inline="always")
def _set_time(fc, t):
    """The loads at time ``t`` (:func:`set_loads_time`), unless the stages set them to ``t`` last."""
    flow = fc[11]
    if not flow[3] == t:
        set_loads_time(t, fc[3], fc[4], fc[5], fc[6], fc[7], fc[8])
        flow[3] = t


@nb.njit(cache=True)
def external_at(fc, t):
    """``f(t) = f_dead + f_w(t)`` [N] (sets the loads' time: their slot rows follow); the dead
    load itself when there are no live loads."""
    table, dead, work = fc[3], fc[9], fc[10]
    if table.shape[0] == 0:
        return dead
    vec = fc[8]
    _set_time(fc, t)
    ext = work[_EXT]
    for i in range(ext.size):
        ext[i] = dead[i] + vec[i]
    return ext


@nb.njit(cache=True)
def _live_force(fc, U, t, out, reuse):
    """``out = f_L(U, t) = f_w(t) + ∫ p e cos θ N_θ`` (sets the loads' time); with ``reuse``
    the cables' ``cos θ`` at ``U`` on whole elements (Newton's last iterate is ``U``)."""
    data, vec = fc[6], fc[8]
    _set_time(fc, t)
    for i in range(out.size):
        out[i] = vec[i]
    add_torque(U, data, out, fc[12], reuse and fc[13])


@nb.njit(cache=True)
def _live_potential(fc, U, t):
    """``Π_L(U, t) = −f_w(t)·U − ∫ p e sin θ`` [J] (sets the loads' time)."""
    data, vec = fc[6], fc[8]
    _set_time(fc, t)
    return -dot(vec, U) + torque_potential(U, data)


@nb.njit(cache=True)
def subtract_known_damping(kind, p, dt, fc, U0, V0, A0, U_pred, rhs):
    """``rhs −= C v_known``: the part of the damping force at the scheme's evaluation point
    that does not depend on the Newton unknown (``c_v = p[5]`` multiplies the rest, which is
    in the Newton matrix).  Newmark ``v_known = V₀ + dt (1 − γ) A₀ − c_v Ũ``; generalized-α
    ``V₀ + (1 − α_f) dt (1 − γ) A₀ − c_v (α_f U₀ + (1 − α_f) Ũ)``; discrete gradient
    ``−U₀/dt`` (``C V̄ = C (U₁ − U₀)/dt``), added as ``C (−v_known)``."""
    band, rows, weights, work = fc[0], fc[1], fc[2], fc[10]
    if band.shape[0] == 0:
        return
    c_v, buf = p[5], work[_SCRATCH]
    if kind == NEWMARK:
        add_damping_combination(band, rows, weights, -1.0, V0, -dt * (1.0 - p[1]), A0, c_v, U_pred, buf, rhs)
    elif kind == GENERALIZED_ALPHA:
        af = p[1]
        x3 = work[_C1]  # scratch: C V at the end is computed after Newton
        for i in range(x3.size):
            x3[i] = af * U0[i] + (1 - af) * U_pred[i]
        add_damping_combination(band, rows, weights, -1.0, V0, -(1 - af) * dt * (1.0 - p[3]), A0, c_v, x3, buf, rhs)
    else:
        add_damping_combination(band, rows, weights, c_v, U0, 0.0, U0, 0.0, U0, buf, rhs)


@nb.njit(cache=True)
def prime(kind, fc, U, V, t, damping):
    """The trapezoid's start values ``f_L(U, t)`` of the state ``(U, V)`` at ``t`` [s] (unless
    they are those of that time already: the last step's end values) and, if ``damping``,
    ``C V``."""
    if kind == DISCRETE_GRADIENT:
        return
    band, rows, weights, table, work, flow = fc[0], fc[1], fc[2], fc[3], fc[10], fc[11]
    if damping and band.shape[0]:
        work[_C0][:] = 0.0
        add_damping_force(band, rows, weights, V, work[_C0])
    if table.shape[0] and not flow[2] == t:
        _live_force(fc, U, t, work[_F0], False)
        flow[2] = t


@nb.njit(cache=True)
def _half_dot_sum(U0, U1, g0, g1):
    """``½ (U₁ − U₀)·(g₀ + g₁)``."""
    acc = 0.0
    for i in range(U0.size):
        acc += (U1[i] - U0[i]) * (g0[i] + g1[i])
    return 0.5 * acc


@nb.njit(cache=True)
def add_flow(kind, fc, t0, dt, U0, U1, V1):
    """Add the stage's ``(ΔD, ΔW)`` [J] to ``fc``'s flow (see the module docstring); the
    trapezoid's end values become the next stage's start values."""
    band, rows, weights, table, work, flow = fc[0], fc[1], fc[2], fc[3], fc[10], fc[11]
    damped, loaded = band.shape[0] > 0, table.shape[0] > 0
    if not (damped or loaded):
        return
    if kind == DISCRETE_GRADIENT:
        if damped:
            dU, out = work[_SCRATCH], work[_C1]
            for i in range(U0.size):
                dU[i] = U1[i] - U0[i]
            out[:] = 0.0
            add_damping_force(band, rows, weights, dU, out)
            flow[0] += dot(dU, out) / dt
        if loaded:
            t_mid = t0 + 0.5 * dt
            flow[1] += _live_potential(fc, U0, t_mid) - _live_potential(fc, U1, t_mid)
        return
    if damped:
        c0, c1 = work[_C0], work[_C1]
        c1[:] = 0.0
        add_damping_force(band, rows, weights, V1, c1)
        flow[0] += _half_dot_sum(U0, U1, c0, c1)
        c0[:] = c1
    if loaded:
        f0, f1 = work[_F0], work[_F1]
        t1 = t0 + dt
        _live_force(fc, U1, t1, f1, kind == NEWMARK)  # Newmark's Newton unknown is U₁
        flow[1] += _half_dot_sum(U0, U1, f0, f1)
        f0[:] = f1
        flow[2] = t1
