"""Live loads as a term: line loads ``p(x, t)`` at lateral positions ``e`` (MODEL.md §9).

The potential of the loads is ``Π_L(U, t) = −Σ_loads ∫_patch p (w + e sin θ) dx``; its two parts:

* ``w``: linear in ``U``, the load vector ``f_w(t) = ∫ p N_w`` that
  :meth:`~femmelan.model.model.Model.external_force` returns (with the dead load);
* ``e sin θ``: nonlinear, in the kernel slot ``loads`` (:mod:`femmelan.model.assembly`):
  force ``−∫ p e cos θ N_θ`` (it is on the left of ``𝕄Ü + F(U) = f``), tangent
  ``+∫ p e sin θ N_θ N_θᵀ`` (banded), discrete gradient ``−∫ p e cos θ̄ sinc(Δθ/2) N_θ``
  (exact: ``sin θ₁ − sin θ₀ = cos θ̄ sinc(Δθ/2) Δθ``, ``θ̄ = (θ₀ + θ₁)/2``).

Patches need not end on nodes: every integral runs over ``[lo, hi] ∩ element`` with the
space's Gauss rule mapped onto that piece, so a uniform load's vector is exact for any
patch (cubic integrand) and a moving patch loads the mesh continuously.

Every integral is a sum over one list of *load points* (:func:`set_loads_time` fills it):
per point its weight ``W = ŵ_q |piece| · density(x) · p·factor(t)``, the load's ``e`` and the
four Hermite values ``N(x)`` of its element.  A fixed load's points are made once (only
their amplitude follows the time); a moving load's are made again at every time.  A
point of an element that the patch covers whole is a quadrature point of the cable
kernel too (``q ≥ 0``): there the cables' pass adds the torque and its tangent to its own
element sums (Newton's assembly), and Newmark's end-of-step torque takes ``cos θ`` from
that pass at the same state instead of evaluating it again.

Slot data ``(nodes, ŝ, ŵ, pos, live, L, points, point_ids, unit_w, count, torque, unit_vec)``: node
coordinates, the reference Gauss rule on [0, 1], ``pos = [d, w₀…w₃, θ₀…θ₃]`` (DOFs per node,
element-local positions of the w and θ coefficients), ``live`` (n_loads × 5) =
``[lo, hi, p·factor(t), e, j]`` per load at the time last set (``j = 0``: uniform density),
the load points ``points`` (K × 6: ``W, e, N₀…N₃``), ``point_ids`` (K × 3: element, ``q`` or
−1, load), ``unit_w`` (K: the weights without the amplitude), ``count`` = (points of the
fixed loads, all points) and ``torque`` (n_el × n_q, empty if no load is eccentric: ``Σ W e``
of the points at each element's quadrature point ``q ≥ 0``) and ``unit_vec`` (n_loads × n:
each fixed load's w vector at unit amplitude), which the cables' pass adds to its own element
sums (:func:`~femmelan.model.kernels.add_cable_terms`): where the cables are active the
load terms then skip those points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..actions import LineLoad
from ..linalg import dot
from .terms import Term

__all__ = ["LiveLoads", "load_data", "load_table", "set_loads_time", "TABLE_COLUMNS", "inactive_load_data",
           "add_load_terms", "add_load_discrete_gradient", "add_torque", "torque_potential", "make_fixed_points"]

LIVE_COLUMNS = 5  # lo, hi, amplitude, e, sine index
#: columns of a load table (:func:`load_table`)
TABLE_COLUMNS = ("p", "x0", "x1", "e", "frequency", "phase", "t_on", "t_off", "speed", "sine_index")


def _positions(space) -> np.ndarray:
    lw, lt = space.local_dofs("w"), space.local_dofs("theta")
    return np.array([space.dofs_per_node, *lw, *lt], dtype=np.int64)


def load_data(space, n_loads: int, eccentric: bool = True):
    """Slot data for ``n_loads`` loads on ``space`` (``live`` zero and no points: no load
    until a time is set).  Room for every load over the whole span: ``n_loads`` × (elements
    + 1) × n_q points; the ``torque`` table only if some load is ``eccentric``."""
    s, w = space.reference_quadrature()[:2]
    k = n_loads * (space.n_elements + 1) * len(s)
    return (np.ascontiguousarray(space.nodes, dtype=float), np.ascontiguousarray(s), np.ascontiguousarray(w),
            _positions(space), np.zeros((n_loads, LIVE_COLUMNS)), float(space.L), np.zeros((k, 6)),
            np.zeros((k, 3), dtype=np.int64), np.zeros(k), np.zeros(2, dtype=np.int64),
            np.zeros((space.n_elements if n_loads and eccentric else 0, len(s))), np.zeros((n_loads, space.n_dofs)))


def inactive_load_data(space):
    """The ``loads`` slot switched off: no loads."""
    return load_data(space, 0)


def load_table(loads, L: float) -> np.ndarray:
    """The loads as rows of :data:`TABLE_COLUMNS` (SI units; ``x1`` resolved on the span ``L`` [m])."""
    table = np.zeros((len(loads), len(TABLE_COLUMNS)))
    for i, load in enumerate(loads):
        table[i] = (load.p, load.x0, load.end(L), load.e, load.frequency, load.phase, load.t_on, load.t_off,
                    load.speed, load.sine_index)
    return table


@nb.njit(cache=True, inline="always")
def _hermite(s, h, N):
    """Physical values of the four cubic Hermite shape functions at local ``s`` ∈ [0, 1]."""
    s2 = s * s
    s3 = s2 * s
    N[0] = 1.0 - 3.0 * s2 + 2.0 * s3
    N[1] = h * (s - 2.0 * s2 + s3)
    N[2] = 3.0 * s2 - 2.0 * s3
    N[3] = h * (s3 - s2)


@nb.njit(cache=True)
def _patch_points(data, lo, hi, k_sine, ecc, amp, load, start):
    """The points of one patch ``[lo, hi]`` (density ``sin(k_sine π x/L)``, or 1 if
    ``k_sine`` = 0) from row ``start`` on; returns the next free row."""
    nodes, s_ref, w_ref, pos, live, L, points, ids, unit_w = (data[0], data[1], data[2], data[3], data[4], data[5],
                                                              data[6], data[7], data[8])
    k = start
    if not hi > lo:
        return k
    first = min(max(np.searchsorted(nodes, lo, side="right") - 1, 0), nodes.size - 2)
    for e in range(first, nodes.size - 1):
        xa, xb = nodes[e], nodes[e + 1]
        if xa >= hi:
            break
        a, b = max(lo, xa), min(hi, xb)
        if b <= a:
            continue
        h = xb - xa
        whole = a == xa and b == xb
        for q in range(s_ref.size):
            x = a + (b - a) * s_ref[q]
            wu = (b - a) * w_ref[q]
            if k_sine > 0:
                wu *= math.sin(k_sine * math.pi * x / L)
            unit_w[k] = wu
            points[k, 0] = wu * amp
            points[k, 1] = ecc
            _hermite((x - xa) / h, h, points[k, 2:6])
            ids[k, 0], ids[k, 1], ids[k, 2] = e, q if whole else -1, load
            k += 1
    return k


def make_fixed_points(data, table, moving) -> None:
    """The points of the fixed loads (rows ``0 … count[0]``; amplitudes set by
    :func:`set_loads_time`) and their w vectors at unit amplitude."""
    L, count = data[5], data[9]
    k = 0
    for i in range(table.shape[0]):
        if not moving[i]:
            k = _patch_points(data, max(table[i, 1], 0.0), min(table[i, 2], L), int(table[i, 9]), table[i, 3], 0.0,
                              i, k)
    count[0] = count[1] = k
    data[11][:] = 0.0
    _add_w_vector(data, 0, k, data[8], data[11], True)


@nb.njit(cache=True)
def _add_w_vector(data, start, stop, weights, vectors, per_load):
    """``Σ_j weights_j N_w(x_j)`` over the points ``start … stop`` added to ``vectors[load of j]``
    (``per_load``: one row per load) or to ``vectors[0]`` (all into one vector)."""
    pos, points, ids = data[3], data[6], data[7]
    d = pos[0]
    for j in range(start, stop):
        row = vectors[ids[j, 2] if per_load else 0]
        W = weights[j]
        base = d * ids[j, 0]
        for c in range(4):
            row[base + pos[1 + c]] += W * points[j, 2 + c]


@nb.njit(cache=True)
def set_loads_time(t, table, scale, moving, data, amps, vec):
    """The loads at time ``t`` [s] (:meth:`~femmelan.actions.LineLoad.factor` and ``patch``):
    the slot's ``live`` rows ``[lo, hi, p·cos(2πft + φ)·scale, e, j]`` (factor 0 outside
    ``t_on ≤ t < t_off``; the patch shifted by ``speed·(t − t_on)`` after ``t_on``, clipped to
    the span), the points' weights (the moving loads' points made anew), the ``torque``
    table and the w vector ``vec = Σ_points W N_w``, all in place; nothing but ``live`` if
    no load moves and no amplitude changed (a constant load: every time after the first)."""
    live, L, points, ids, unit_w, count, torque = data[4], data[5], data[6], data[7], data[8], data[9], data[10]
    k = count[0]
    same = True
    for i in range(table.shape[0]):
        p, x0, x1, ecc, freq, phase = table[i, 0], table[i, 1], table[i, 2], table[i, 3], table[i, 4], table[i, 5]
        t_on, t_off, speed = table[i, 6], table[i, 7], table[i, 8]
        factor = math.cos(2.0 * math.pi * freq * t + phase) if t_on <= t < t_off else 0.0
        shift = speed * (t - t_on) if speed != 0.0 and t > t_on else 0.0
        amp = p * factor * scale
        same = same and amp == amps[i] and not moving[i]
        amps[i] = amp
        lo, hi = max(x0 + shift, 0.0), min(x1 + shift, L)
        live[i, 0], live[i, 1], live[i, 2], live[i, 3], live[i, 4] = lo, hi, amp, ecc, table[i, 9]
        if moving[i]:
            k = _patch_points(data, lo, hi, int(table[i, 9]), ecc, amp, i, k)
    if same and count[1] == k:
        return
    count[1] = k
    for j in range(count[0]):
        points[j, 0] = unit_w[j] * amps[ids[j, 2]]
    vec[:] = 0.0
    for i in range(table.shape[0]):  # the fixed loads: their unit vectors (contiguous, no scatter)
        if not moving[i] and amps[i] != 0.0:
            unit = data[11][i]
            for r in range(vec.size):
                vec[r] += amps[i] * unit[r]
    _add_w_vector(data, count[0], k, points[:, 0], vec.reshape((1, vec.size)), False)  # the moving ones' points
    if torque.shape[0]:
        torque[:, :] = 0.0
        for j in range(k):
            if ids[j, 1] >= 0:
                torque[ids[j, 0], ids[j, 1]] += points[j, 0] * points[j, 1]


@nb.njit(cache=True, inline="always")
def _theta(U, base, pos, points, j):
    th = 0.0
    for c in range(4):
        th += U[base + pos[5 + c]] * points[j, 2 + c]
    return th


@nb.njit(cache=True)
def add_load_terms(U, data, res, band, with_band, cables_took_them):
    """Add the θ part of the loads at the time last set: ``res += −∫ p e cos θ N_θ`` and
    (if ``with_band``) ``band += ∫ p e sin θ N_θ N_θᵀ`` (upper band storage).  With
    ``cables_took_them`` the points on whole elements (``q ≥ 0``) are left out: the cables'
    pass has added them from the ``torque`` table.  Consecutive points of one element sum
    into a local 4 × 4 matrix, added to the band once."""
    pos, points, ids, count = data[3], data[6], data[7], data[9]
    kd = band.shape[1] - 1
    d = pos[0]
    Ke = np.zeros((4, 4))  # upper triangle of the current element's θ–θ block
    current = -1
    for j in range(count[1]):
        W = points[j, 0] * points[j, 1]
        e, q = ids[j, 0], ids[j, 1]
        if W == 0.0 or (cables_took_them and q >= 0):
            continue
        base = d * e
        th = _theta(U, base, pos, points, j)
        fc = W * math.cos(th)
        for a in range(4):
            res[base + pos[5 + a]] -= fc * points[j, 2 + a]
        if with_band:
            if e != current:
                _add_theta_block(Ke, d * current, pos, kd, band)
                current = e
            ks = W * math.sin(th)
            for cj in range(4):
                kn = ks * points[j, 2 + cj]
                for ci in range(cj + 1):
                    Ke[ci, cj] += kn * points[j, 2 + ci]
    _add_theta_block(Ke, d * current, pos, kd, band)


@nb.njit(cache=True, inline="always")
def _add_theta_block(Ke, base, pos, kd, band):
    """Add the upper 4 × 4 θ–θ block ``Ke`` of the element whose DOFs start at ``base`` (< 0:
    none) to ``band`` and zero it."""
    if base < 0:
        return
    for cj in range(4):
        jj = base + pos[5 + cj]
        for ci in range(cj + 1):
            ii = base + pos[5 + ci]
            if ii <= jj:
                band[jj, kd + ii - jj] += Ke[ci, cj]
            else:
                band[ii, kd + jj - ii] += Ke[ci, cj]
            Ke[ci, cj] = 0.0


@nb.njit(cache=True)
def add_torque(U, data, out, qp, reuse):
    """``out += ∫ p e cos θ N_θ`` [N m]: the θ part of the load force ``f_L`` at the time last
    set; with ``reuse`` the points on whole elements take ``cos θ`` from ``qp``, the cables'
    quadrature-point values at this ``U`` (row 0: ``cos θ``, n_q × n_el)."""
    pos, points, ids, count = data[3], data[6], data[7], data[9]
    for j in range(count[1]):
        W = points[j, 0] * points[j, 1]
        if W == 0.0:
            continue
        e, q = ids[j, 0], ids[j, 1]
        base = pos[0] * e
        fc = W * (qp[0, q, e] if reuse and q >= 0 else math.cos(_theta(U, base, pos, points, j)))
        for a in range(4):
            out[base + pos[5 + a]] += fc * points[j, 2 + a]


@nb.njit(cache=True)
def add_load_discrete_gradient(U0, U1, data, res, cables_took_them=False):
    """Add ``−∫ p e cos θ̄ sinc(Δθ/2) N_θ`` to ``res``: ``F̄·(U₁ − U₀) = Π_θ(U₁) − Π_θ(U₀)`` exactly,
    ``Π_θ = −∫ p e sin θ`` at the time last set (``cables_took_them``: as in :func:`add_load_terms`)."""
    pos, points, ids, count = data[3], data[6], data[7], data[9]
    for j in range(count[1]):
        W = points[j, 0] * points[j, 1]
        if W == 0.0 or (cables_took_them and ids[j, 1] >= 0):
            continue
        base = pos[0] * ids[j, 0]
        t0 = _theta(U0, base, pos, points, j)
        t1 = _theta(U1, base, pos, points, j)
        half = 0.5 * (t1 - t0)
        sinc = 1.0 - half * half / 6.0 if abs(half) < 1e-4 else math.sin(half) / half
        fc = W * math.cos(0.5 * (t0 + t1)) * sinc
        for a in range(4):
            res[base + pos[5 + a]] -= fc * points[j, 2 + a]


@nb.njit(cache=True)
def torque_potential(U, data):
    """``Π_θ(U) = −Σ ∫_patch p e sin θ`` [J] at the time last set (the loads' θ part)."""
    pos, points, ids, count = data[3], data[6], data[7], data[9]
    total = 0.0
    for j in range(count[1]):
        W = points[j, 0] * points[j, 1]
        if W != 0.0:
            total -= W * math.sin(_theta(U, pos[0] * ids[j, 0], pos, points, j))
    return total


@dataclass(frozen=True, eq=False)
class LiveLoads(Term):
    """The line loads of a case (:class:`~femmelan.actions.LineLoad`), time-dependent.

    The w part is the load vector :meth:`add_load_vector`, the θ part fills the ``loads``
    slot; both follow :meth:`set_time`, which
    :meth:`~femmelan.model.model.Model.external_force` calls, so that every integrator
    sets the loads' time at its own evaluation time before its Newton iteration.
    :meth:`set_scale` multiplies every load by a factor λ (the static problem's load
    increments).  The load potential is not an energy term of the model (MODEL.md §9:
    the energy balance counts the work of the loads instead).  The running state (time,
    scale, w vector) is the model's (:meth:`~femmelan.model.model.Model.term_state`), so
    one term may serve several models.
    """

    loads: tuple[LineLoad, ...]
    name = "loads"
    slot = "loads"
    time_dependent = True

    def slot_data(self, model):
        return load_data(model.space, len(self.loads), self.eccentric)

    def _state(self, model) -> dict:
        st = model.term_state(self.name)
        if not st:
            n, m = model.space.n_dofs, len(self.loads)
            data = model.slot("loads")
            moving = np.array([load.speed != 0.0 for load in self.loads], dtype=np.bool_)
            table = load_table(self.loads, data[5])
            make_fixed_points(data, table, moving)  # a fixed load's points are made once
            st.update(t=None, scale=1.0, vector=np.zeros(n), moving=moving, amps=np.zeros(m), table=table)
        return st

    def set_scale(self, model, scale: float) -> None:
        """Multiply every load by ``scale`` (the static load factor) from now on."""
        st = self._state(model)
        st["scale"], st["t"] = float(scale), None

    def set_time(self, model, t: float) -> None:
        """The loads at time ``t`` [s]: the slot's rows and points and the w vector, in place
        (:func:`set_loads_time`, the compiled time loop's own call)."""
        st = self._state(model)
        if st["t"] == t:
            return
        st["t"] = t
        set_loads_time(t, *self.time_data(model))

    def time_data(self, model) -> tuple:
        """``(table, scale, moving, slot data, amps, vector)``: the arguments of
        :func:`set_loads_time` after ``t``, the arrays this model's loads live in.  A compiled
        caller that sets the time itself must call :meth:`forget_time` afterwards."""
        st = self._state(model)
        return st["table"], float(st["scale"]), st["moving"], model.slot("loads"), st["amps"], st["vector"]

    def forget_time(self, model) -> None:
        """The time last set is unknown (a compiled loop has set others): the next
        :meth:`set_time` recomputes."""
        self._state(model)["t"] = None

    def add_load_vector(self, model, f: np.ndarray) -> None:
        """``f += f_w(t)``, the w part at the time last set (allocation-free)."""
        np.add(f, self._state(model)["vector"], out=f)

    @property
    def eccentric(self) -> bool:
        """Whether any load twists the deck (``e ≠ 0``)."""
        return any(load.e != 0.0 for load in self.loads)

    def potential(self, model, U: np.ndarray) -> float:
        """``Π_L(U) = −f_w·U − ∫ p e sin θ`` [J] at the time last set."""
        U = np.ascontiguousarray(U, dtype=float)
        value = -dot(self._state(model)["vector"], U)
        return float(value + torque_potential(U, model.slot("loads"))) if self.eccentric else float(value)

    def add_force(self, model, U: np.ndarray, out: np.ndarray) -> None:
        """``out += f_L(U) = ∫ p N_w + ∫ p e cos θ N_θ`` at the time last set (allocation-free)."""
        np.add(out, self._state(model)["vector"], out=out)
        if self.eccentric:
            add_torque(U, model.slot("loads"), out, model.slot("cables")[5], False)
