"""The static problem (deflection theory, MODEL.md §9): equilibrium under the live loads.

    result = solve_static(case)               # F(U) = f_loads by Newton with load increments
    result.summary["w_mid"], result.U

The loads are the case's time-independent ``[[load]]`` tables (``frequency = 0``,
``speed = 0``; ``t_on``/``t_off`` do not apply, the value is ``p cos φ``); the dead load is
carried by the rest state, which stays the reference (``U = 0``).  The nonlinear
equilibrium is found by :func:`~femmelan.integrators.equilibrium.solve_equilibrium`; at
small loads it tends to the linearized deflection theory ``𝕂₀ U = f_L`` (:func:`linearized`,
``𝕂₀`` the tangent at rest with the local cable stiffness ``H/ξ²`` and the rank-two term).

Reported (:func:`static_summary`): ``w_mid``, ``w_max``/``x_w_max``, ``w_min``/``x_w_min``
[m] (downward positive), ``theta_maxabs`` [rad]/``x_theta_maxabs`` [m], the cable tension
increments ``tension_increment_plus/minus = (A Ec/Lc) Γ±`` [N], and the hanger validity of
MODEL.md §7: ``T±`` and the hanger forces ``h±`` [N/m] at their smallest, ``valid`` when
``T± > 0`` and ``h± ≥ 0`` everywhere.  :func:`influence_line` moves a short patch load
across the span and tabulates one of :data:`QUANTITIES`.
"""

from __future__ import annotations

import logging
import math
import time as _time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .actions import LineLoad
from .case import Case
from .defaults import INFLUENCE_QUANTITIES
from .integrators.equilibrium import EquilibriumError, Increment, solve_equilibrium
from .integrators.newton import apply_constraints
from .linalg import BandedLowRank
from .model import Model
from .runners.base import build_model

logger = logging.getLogger(__name__)

__all__ = ["StaticResult", "solve_static", "static_summary", "static_loads", "linearized", "hanger_check",
           "InfluenceLine", "influence_line", "save_static", "QUANTITIES", "EquilibriumError", "SAMPLES_PER_ELEMENT"]

#: points per element at which the extremes of w and θ are searched (ends included)
SAMPLES_PER_ELEMENT = 16

#: quantities an influence line can tabulate: name -> (summary key, unit) (:mod:`femmelan.defaults`)
QUANTITIES = INFLUENCE_QUANTITIES


def static_loads(case: Case) -> tuple[LineLoad, ...]:
    """The case's time-independent loads, as the static problem carries them."""
    return tuple(load.as_static() for load in case.loads if load.static)


def _samples(model: Model) -> np.ndarray:
    x = model.space.nodes
    s = np.linspace(0.0, 1.0, SAMPLES_PER_ELEMENT + 1)[:-1]
    return np.concatenate([(x[:-1, None] + np.diff(x)[:, None] * s[None, :]).ravel(), x[-1:]])


def hanger_check(model: Model, U: np.ndarray) -> dict[str, Any]:
    """Cable tensions ``T± = H ξ + kc Γ±`` [N] and hanger forces per unit length [N/m]
    ``h± = T± (c₂ − u±_xx)/r±³ + c₂ H y' p±/(ξ r±)`` (MODEL.md §7) at the quadrature points."""
    b, space = model.bridge, model.space
    x, _, N, Nx, Nxx = space.quadrature()
    idx = (space.dofs_per_node * np.arange(space.n_elements))[:, None]

    def field_(name, table):
        return np.einsum("ea,eqa->eq", U[idx + space.local_dofs(name)[None, :]], table)

    w_x, w_xx = field_("w", Nx), field_("w", Nxx)
    th, th_x, th_xx = field_("theta", N), field_("theta", Nx), field_("theta", Nxx)
    yp, xi = b.cable_slope(x), b.xi(x)
    c2 = 8 * b.f / b.L**2
    out: dict[str, Any] = {}
    gammas = model.cable_lengths(U)
    valid = True
    for sign, name, gamma in ((1.0, "plus", gammas[0]), (-1.0, "minus", gammas[1])):
        T = model.H * xi + model.kc * gamma
        p = yp + w_x + sign * b.ell * np.cos(th) * th_x
        u_xx = w_xx + sign * b.ell * (np.cos(th) * th_xx - np.sin(th) * th_x**2)
        r = np.sqrt(1 + p * p)
        h = T * (c2 - u_xx) / r**3 + c2 * model.H * yp * p / (xi * r)
        k = np.unravel_index(np.argmin(h), h.shape)
        out.update({f"T_{name}_min": float(T.min()), f"h_{name}_min": float(h[k]), f"x_h_{name}_min": float(x[k])})
        valid = valid and bool(T.min() > 0 and h.min() >= 0)
    out["h_min"] = min(out["h_plus_min"], out["h_minus_min"])
    out["valid"] = valid
    return out


def static_summary(model: Model, U: np.ndarray) -> dict[str, Any]:
    """The engineer's numbers of an equilibrium ``U`` (see the module docstring)."""
    space, L = model.space, model.bridge.L
    x = _samples(model)
    w, th = space.evaluate(U, "w", x), space.evaluate(U, "theta", x)
    mid = space.evaluate(U, "w", np.array([L / 2]))[0], space.evaluate(U, "theta", np.array([L / 2]))[0]
    i_max, i_min, i_th = int(np.argmax(w)), int(np.argmin(w)), int(np.argmax(np.abs(th)))
    gp, gm = model.cable_lengths(U)
    return {"w_mid": float(mid[0]), "w_max": float(w[i_max]), "x_w_max": float(x[i_max]),
            "w_min": float(w[i_min]), "x_w_min": float(x[i_min]),
            "theta_mid": float(mid[1]), "theta_max": float(th.max()), "theta_min": float(th.min()),
            "theta_maxabs": float(abs(th[i_th])), "x_theta_maxabs": float(x[i_th]),
            "tension_increment_plus": float(model.kc * gp), "tension_increment_minus": float(model.kc * gm),
            **hanger_check(model, U)}


def linearized(model: Model) -> np.ndarray:
    """The linearized deflection theory: ``𝕂₀ U = f_L(0)`` (tangent at rest, band + rank two)."""
    n = model.space.n_dofs
    K0 = model.tangent(np.zeros(n))
    f = model.live_load_force(np.zeros(n), 0.0)
    band, b = K0.band.copy(), K0.b.copy()
    apply_constraints(model.space.constrained.astype(np.int64), f, band, b)
    return BandedLowRank(band, b, K0.kc).solve(f)


@dataclass
class StaticResult:
    """An equilibrium: the state ``U``, the load increments, the summary and the loads."""

    case: Case
    model: Model
    U: np.ndarray
    loads: tuple[LineLoad, ...]
    increments: list[Increment]
    summary: dict[str, Any]
    wall_time: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"case": self.case.name, "elements": self.model.space.n_elements, "loads": len(self.loads),
                **self.summary, "increments": [vars(i) for i in self.increments],
                "newton_iterations": sum(i.iterations for i in self.increments), "wall_time": self.wall_time,
                **self.extra}


def solve_static(case: Case, loads: tuple[LineLoad, ...] | None = None, *, increments: int = 4,
                 model: Model | None = None) -> StaticResult:
    """The equilibrium under ``loads`` (default :func:`static_loads` of the case).

    Raises :class:`~femmelan.integrators.equilibrium.EquilibriumError` at a limit point.
    """
    t0 = _time.perf_counter()
    loads = static_loads(case) if loads is None else tuple(loads)
    model = model or build_model(case, loads)
    U, history = solve_equilibrium(model, increments=increments)
    wall = _time.perf_counter() - t0
    logger.info("static %s: %d loads, %d increments, %.3f s", case.name, len(loads), len(history), wall)
    return StaticResult(case, model, U, loads, history, static_summary(model, U), wall)


@dataclass
class InfluenceLine:
    """``values[i]``: the quantity with the moving load centred at ``positions[i]`` [m];
    ``base``: its value under the case's own static loads alone."""

    quantity: str
    unit: str
    load: float  # N (the patch carries load / width per metre)
    width: float  # m
    positions: np.ndarray
    values: np.ndarray
    base: float

    def as_dict(self) -> dict[str, Any]:
        return {"quantity": self.quantity, "unit": self.unit, "load_N": self.load, "width_m": self.width,
                "base": self.base, "positions_m": self.positions.tolist(), "values": self.values.tolist()}


def influence_line(case: Case, quantity: str, load: float, *, points: int = 41, width: float | None = None,
                   e: float = 0.0) -> InfluenceLine:
    """Move a patch of total load ``load`` [N] and ``width`` [m] (default L/100) at lateral
    position ``e`` [m] across the span, on top of the case's static loads, and tabulate
    ``quantity`` (a key of :data:`QUANTITIES`) at ``points`` centre positions."""
    if quantity not in QUANTITIES:
        raise ValueError(f"influence quantity {quantity!r} is not allowed: must be one of {', '.join(QUANTITIES)}")
    L = case.bridge.L
    width = L / 100 if width is None else float(width)
    if not (0 < width < L) or not points >= 2 or not math.isfinite(load):
        raise ValueError(f"influence line: width = {width!r} m must be in (0, L), points = {points!r} >= 2, "
                         f"load = {load!r} N finite")
    key, unit = QUANTITIES[quantity]
    base_loads = static_loads(case)
    base = solve_static(case, base_loads)
    centres = np.linspace(width / 2, L - width / 2, points)
    values = np.empty(points)
    moving = LineLoad(p=load / width, e=e)
    for i, c in enumerate(centres):
        patch = moving.replace(x0=c - width / 2, x1=c + width / 2)
        values[i] = solve_static(case, (*base_loads, patch), increments=2).summary[key]
    return InfluenceLine(quantity, unit, float(load), width, centres, values, float(base.summary[key]))


def save_static(path, result: StaticResult, influence: InfluenceLine | None = None, *, overwrite: bool = False):
    """Write ``result`` (and an influence line) as ``/static/...`` (:mod:`femmelan.io.static`)."""
    from .io.static import STATIC_FIELDS, write_static

    space = result.model.space
    fields = {name: result.U[space.dofs(name)] for name in STATIC_FIELDS}
    U_lin = linearized(result.model) if result.loads else np.zeros_like(result.U)
    dof_names = sorted(STATIC_FIELDS, key=lambda name: int(space.dofs(name)[0]))
    loads = [{"p": ld.p * math.cos(ld.phase), "x0": ld.x0, "x1": ld.end(space.L), "e": ld.e, "shape": ld.shape,
              "mode": ld.mode} for ld in result.loads]
    return write_static(path, x=space.nodes, fields=fields, U=result.U, dof_names=dof_names,
                        linear={name: U_lin[space.dofs(name)] for name in ("w", "theta")}, loads=loads,
                        increments=[vars(i) for i in result.increments], summary=result.summary,
                        case_json=result.case.to_json(), influence=influence.as_dict() if influence else None,
                        overwrite=overwrite)
