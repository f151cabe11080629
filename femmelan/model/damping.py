"""Rayleigh damping ``C = α 𝕄 + β 𝕂₀`` of a model, applied matrix-free (MODEL.md §9).

``𝕂₀ = band₀ + Σᵢ kcᵢ b₀ᵢ b₀ᵢᵀ`` is the tangent at rest (:meth:`Model.tangent` at ``U = 0``),
so ``C = (α 𝕄 + β band₀) + Σᵢ β kcᵢ b₀ᵢ b₀ᵢᵀ``: a constant band plus constant low-rank rows
(the cables' rank-two part at rest).  A linear mode ``(ω_k, φ_k)`` of ``𝕂₀ φ = ω² 𝕄 φ`` then
has ``φ_kᵀ C φ_k = (α + β ω_k²) φ_kᵀ 𝕄 φ_k``: the damping ratio ``ζ_k = α/(2ω_k) + β ω_k/2``.
The integrators add ``c_v C`` to their Newton system (band and rows, never densified) and
``C v`` to the right-hand side (:func:`add_damping_force`).

The extensible hangers of MODEL.md §8 (massless cables on their own fields ``v±``): their
``𝕂₀`` is no measure of the deck's modes (its deck block holds the hanger stiffness
``2 k_h``, a mode of the deck on fixed cables, so ``β 𝕂₀`` there would damp the bridge's
modes many times over), and ``C`` on the cable rows would turn their algebraic equilibrium
into a viscous law (dashpots in hangers that push while slack).  So the deck is damped as
in the inextensible model, ``C = α 𝕄_d + β 𝕂₀ⁱⁿ`` on ``w, θ`` (:attr:`Model.damping_operator`:
the inextensible model's ``C`` on the same mesh, placed on the deck fields by
:func:`on_deck_fields`), and
the cables and hangers carry none.  With taut hangers the model's linear modes are those of
the inextensible one to ``O(1/k_h)`` (MODEL.md §8), and so are their damping ratios.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from ..actions import RayleighDamping
from ..linalg import band_matvec_add, dot

__all__ = ["DampingOperator", "damping_operator", "on_deck_fields", "add_damping_force", "add_damping_combination"]


@nb.njit(cache=True)
def add_damping_force(band, rows, weights, v, out):
    """``out += C v`` with ``C = band + Σᵢ weightsᵢ rowsᵢ rowsᵢᵀ`` (allocation-free)."""
    band_matvec_add(band, v, out)
    for i in range(rows.shape[0]):
        c = weights[i] * dot(rows[i], v)
        if c != 0.0:
            for j in range(v.size):
                out[j] += c * rows[i, j]


@nb.njit(cache=True)
def add_damping_combination(band, rows, weights, a1, x1, a2, x2, a3, x3, buffer, out):
    """``out += C v`` for ``v = a1 x1 + a2 x2 + a3 x3`` (``buffer`` receives v): the known part
    of a scheme's damping force in one call, without temporaries."""
    for i in range(buffer.size):
        buffer[i] = a1 * x1[i] + a2 * x2[i] + a3 * x3[i]
    add_damping_force(band, rows, weights, buffer, out)


@dataclass(frozen=True, eq=False)
class DampingOperator:
    """``C = band + Σᵢ weightsᵢ rowsᵢ rowsᵢᵀ`` [N s/m, N m s]: ``band`` (n, kd+1) upper storage,
    ``rows`` (m, n), ``weights`` (m,)."""

    damping: RayleighDamping
    band: np.ndarray
    rows: np.ndarray
    weights: np.ndarray

    def add_force(self, v: np.ndarray, out: np.ndarray) -> None:
        """``out += C v`` in place."""
        add_damping_force(self.band, self.rows, self.weights, v, out)

    def force(self, v: np.ndarray) -> np.ndarray:
        """``C v`` (a new array)."""
        out = np.zeros(v.size)
        self.add_force(np.ascontiguousarray(v, dtype=float), out)
        return out

    def power(self, v: np.ndarray, buffer: np.ndarray | None = None) -> float:
        """``vᵀ C v`` [W] (``buffer``: a work array of v's size, for the hot path)."""
        out = np.zeros(v.size) if buffer is None else buffer
        out[:] = 0.0
        self.add_force(v, out)
        return float(dot(v, out))


def damping_operator(model, damping: RayleighDamping) -> DampingOperator:
    """``C = α 𝕄 + β 𝕂₀`` of ``model`` (``𝕂₀`` its tangent at rest, rank-two part included)."""
    K0 = model.tangent(np.zeros(model.space.n_dofs))
    band = damping.alpha * model.mass_band + damping.beta * K0.band
    keep = damping.beta * K0.kc != 0.0
    rows = np.ascontiguousarray(K0.b[keep])
    weights = np.ascontiguousarray(damping.beta * K0.kc[keep])
    # hinged ends: V is zero there, so only the rows of the free DOFs matter; zero the
    # constrained entries of the rows so that the Newton system's constraints hold
    rows[:, model.space.constrained] = 0.0
    return DampingOperator(damping, np.ascontiguousarray(band), rows, weights)


def on_deck_fields(deck: DampingOperator, deck_space, space) -> DampingOperator:
    """The operator ``deck`` of a deck space (fields ``w, θ``) placed on the deck fields of
    ``space`` (same mesh), zero on its other fields (the cables of the elastic hangers)."""
    # the deck's DOFs among the space's, in the deck's order (increasing: the band stays upper)
    at = np.empty(deck_space.n_dofs, dtype=np.int64)
    for name in ("w", "w_x", "theta", "theta_x"):
        at[deck_space.dofs(name)] = space.dofs(name)
    band = np.zeros((space.n_dofs, space.kd + 1))
    kd = deck.band.shape[1] - 1
    for d in range(kd + 1):  # deck entry (i, i + d) is deck.band[i + d, kd − d]
        i = np.flatnonzero(deck.band[d:, kd - d])  # the band's storage holds zeros of DOFs that never couple
        gap = at[i + d] - at[i]
        if np.any(gap > space.kd):
            raise ValueError(f"deck damping does not fit the band of {space.fields}: DOF distance {gap.max()} > "
                             f"{space.kd}")
        band[at[i + d], space.kd - gap] = deck.band[i + d, kd - d]
    rows = np.zeros((deck.rows.shape[0], space.n_dofs))
    rows[:, at] = deck.rows
    return DampingOperator(deck.damping, band, rows, deck.weights)
