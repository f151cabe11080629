"""What acts on the bridge besides its own weight: line loads and Rayleigh damping (MODEL.md §9), as data.

A :class:`LineLoad` is a line load of density ``p(x, t)`` [N/m, downward positive] at
lateral position ``e`` [m] (``|e| ≤ ℓ``; the potential is ``−∫ p (w + e sin θ) dx``)::

    p(x, t) = p · cos(2π f t + φ) · s(x) · 1[t_on ≤ t < t_off] · 1[x in the patch at t]

with ``s(x) = 1`` (``shape = "uniform"``) or ``sin(jπx/L)`` (``shape = "mode"``, ``mode = j``);
``f = frequency`` [Hz] (0: constant in time, ``cos φ``), ``φ = phase`` [rad].  The patch is
``[x0, x1]`` (m, ``x1 = None``: the span's end), clipped to ``[0, L]``; with ``speed = v``
[m/s] it moves as ``[x0 + v (t − t_on), x1 + v (t − t_on)]`` (a column of vehicles).
:class:`RayleighDamping` is ``C = α 𝕄 + β 𝕂₀`` with the damping ratio
``ζ(ω) = α/(2ω) + βω/2`` of a linear mode of angular frequency ω.

Layer 0: plain data with its checks; the model (:mod:`femmelan.model.loads`) assembles them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

__all__ = ["LineLoad", "RayleighDamping", "DampingSettings", "LOAD_SHAPES", "LOAD_KEYS", "DAMPING_KEYS", "check_load"]

#: the spatial shapes of a line load
LOAD_SHAPES = ("uniform", "mode")

#: key -> (unit, meaning) of a [[load]] table, in order
LOAD_KEYS: dict[str, tuple[str, str]] = {
    "p": ("N/m", "line load density, downward positive (negative: upward)"),
    "x0": ("m", "start of the loaded patch (at t_on for a moving load)"),
    "x1": ("m", "end of the loaded patch (default: the span's end L)"),
    "e": ("m", "lateral position of the line load, -ell <= e <= ell (torque p e cos θ per unit length)"),
    "frequency": ("Hz", "p(t) = p cos(2π frequency t + phase); 0: constant (p cos phase)"),
    "phase": ("rad", "phase φ of the time dependence"),
    "t_on": ("s", "the load acts from t_on on"),
    "t_off": ("s", "and until t_off (inf: for ever)"),
    "speed": ("m/s", "the patch moves along the span at this speed from t_on on (0: fixed)"),
    "shape": ("-", "'uniform' or 'mode' (density p sin(mode π x / L) on the patch)"),
    "mode": ("-", "sine index j of shape = 'mode' (1 to 1000)"),
}


@dataclass(frozen=True)
class LineLoad:
    """One line load (see the module docstring); SI units."""

    p: float = 0.0
    x0: float = 0.0
    x1: float | None = None
    e: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0
    t_on: float = 0.0
    t_off: float = math.inf
    speed: float = 0.0
    shape: str = "uniform"
    mode: int = 1

    @property
    def static(self) -> bool:
        """Constant in time and place (what the static problem carries)."""
        return self.frequency == 0.0 and self.speed == 0.0

    @property
    def sine_index(self) -> int:
        """``j`` of the shape ``sin(jπx/L)``; 0 for a uniform density."""
        return self.mode if self.shape == "mode" else 0

    def end(self, L: float) -> float:
        return L if self.x1 is None else self.x1

    def factor(self, t: float) -> float:
        """``cos(2π f t + φ)`` while the load acts (``t_on ≤ t < t_off``), else 0."""
        if not self.t_on <= t < self.t_off:
            return 0.0
        return math.cos(2.0 * math.pi * self.frequency * t + self.phase)

    def patch(self, t: float, L: float) -> tuple[float, float]:
        """The loaded interval ``(lo, hi)`` [m] at ``t``, clipped to ``[0, L]`` (empty: lo >= hi)."""
        shift = self.speed * (t - self.t_on) if self.speed != 0.0 and t > self.t_on else 0.0
        return max(self.x0 + shift, 0.0), min(self.end(L) + shift, L)

    def replace(self, **changes) -> LineLoad:
        return dataclasses.replace(self, **changes)

    def as_static(self) -> LineLoad:
        """The load as the static problem carries it: on from t = 0 for ever (``p cos φ``)."""
        return dataclasses.replace(self, t_on=0.0, t_off=math.inf)


def check_load(load: LineLoad, where: str, L: float, ell: float) -> None:
    """Raise ValueError (one line naming ``where.key``, the value and what is allowed) for a
    load that the span ``L`` [m] and the half width ``ell`` [m] cannot carry."""

    def bad(key, allowed):
        raise ValueError(f"{where}.{key} = {getattr(load, key)!r} is not allowed: must be {allowed}")

    for key in ("p", "x0", "e", "frequency", "phase", "t_on", "speed"):
        if not math.isfinite(getattr(load, key)):
            bad(key, "a finite number")
    x1 = load.end(L)
    if not math.isfinite(x1):
        bad("x1", "a finite number")
    if load.frequency < 0:
        bad("frequency", ">= 0 Hz")
    if load.t_on < 0:
        bad("t_on", ">= 0 s")
    if not load.t_off > load.t_on:
        bad("t_off", f"> t_on = {load.t_on!r} s")
    if abs(load.e) > ell:
        bad("e", f"in [-ell, ell] = [{-ell:g}, {ell:g}] m")
    if load.shape not in LOAD_SHAPES:
        bad("shape", f"one of {', '.join(map(repr, LOAD_SHAPES))}")
    if not 1 <= load.mode <= 1000:
        bad("mode", "an integer in [1, 1000]")
    if not x1 > load.x0:
        raise ValueError(f"{where}.x1 = {x1!r} is not allowed: must be > {where}.x0 = {load.x0!r} m")
    if load.speed == 0.0:
        if load.x0 < 0:
            bad("x0", f"in [0, L) = [0, {L:g}) m (a fixed load lies on the span)")
        if x1 > L * (1 + 1e-12):
            raise ValueError(f"{where}.x1 = {x1!r} is not allowed: must be <= L = {L:g} m (a fixed load lies on "
                             "the span)")
        return
    if load.shape == "mode":
        bad("speed", "0 for shape = 'mode' (a modal load does not move)")
    if x1 - load.x0 >= L:
        bad("speed", f"0 for a patch as long as the span ([{load.x0:g}, {x1:g}] m): a moving load needs a "
                     "shorter patch (x0, x1) to move on")
    if (load.speed > 0 and load.x0 >= L) or (load.speed < 0 and x1 <= 0):
        bad("speed", f"{'< 0' if load.speed > 0 else '> 0'} for a patch [{load.x0:g}, {x1:g}] m that moves away "
                     "from the span, or x0, x1 on its way")


@dataclass(frozen=True)
class RayleighDamping:
    """``C = α 𝕄 + β 𝕂₀``: ``alpha`` [1/s] (mass-proportional), ``beta`` [s] (proportional to
    the tangent at rest, rank-two part included)."""

    alpha: float = 0.0
    beta: float = 0.0

    def __post_init__(self):
        for name in ("alpha", "beta"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"damping {name!r} = {v!r} is not allowed: must be a finite number >= 0")

    @property
    def active(self) -> bool:
        return self.alpha > 0 or self.beta > 0

    def ratio(self, omega: float) -> float:
        """Damping ratio ``ζ = α/(2ω) + βω/2`` of a linear mode of angular frequency ``omega`` [rad/s]."""
        return self.alpha / (2 * omega) + self.beta * omega / 2

    @classmethod
    def from_ratio(cls, ratio: float, f1: float, f2: float) -> RayleighDamping:
        """The Rayleigh fit with ``ζ = ratio`` at the frequencies ``f1 ≠ f2`` [Hz]:
        ``α = 2ζ ω₁ω₂/(ω₁+ω₂)``, ``β = 2ζ/(ω₁+ω₂)``."""
        w1, w2 = 2 * math.pi * f1, 2 * math.pi * f2
        return cls(2 * ratio * w1 * w2 / (w1 + w2), 2 * ratio / (w1 + w2))


#: key -> (unit, meaning) of the [damping] section, in order
DAMPING_KEYS: dict[str, tuple[str, str]] = {
    "alpha": ("1/s", "mass-proportional Rayleigh coefficient: C = alpha M + beta K0 (with elastic hangers on "
                     "the deck only, the C of the inextensible model: docs/hangers.md)"),
    "beta": ("s", "coefficient of the tangent at rest K0 (rank-two part included); ζ_k = α/(2ω_k) + βω_k/2"),
    "ratio": ("-", "damping ratio ζ0 of a Rayleigh fit at the two frequencies (instead of alpha, beta)"),
    "frequencies": ("Hz", "the two frequencies [f1, f2] at which the fit has ζ = ratio"),
}


@dataclass(frozen=True)
class DampingSettings:
    """The ``[damping]`` keys of a case: ``alpha``, ``beta`` directly, or ``ratio`` ζ₀ at two
    ``frequencies`` [Hz] (a Rayleigh fit)."""

    alpha: float = 0.0
    beta: float = 0.0
    ratio: float = 0.0
    frequencies: tuple[float, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "frequencies", tuple(float(v) for v in self.frequencies))
        if self.ratio > 0:
            if self.alpha or self.beta:
                raise ValueError(f"damping.ratio = {self.ratio!r} is not allowed together with damping.alpha or "
                                 "damping.beta: give either alpha, beta or ratio with frequencies")
            f = self.frequencies
            if len(f) != 2 or not (f[0] > 0 and f[1] > 0 and f[0] != f[1] and all(map(math.isfinite, f))):
                raise ValueError(f"damping.frequencies = {list(f)!r} is not allowed: the Rayleigh fit of "
                                 "damping.ratio needs two different frequencies > 0 Hz")
        elif self.frequencies:
            raise ValueError(f"damping.frequencies = {list(self.frequencies)!r} is not allowed without "
                             "damping.ratio > 0")

    @property
    def rayleigh(self) -> RayleighDamping:
        """The damping ``C = α 𝕄 + β 𝕂₀`` these keys give."""
        if self.ratio > 0:
            return RayleighDamping.from_ratio(self.ratio, *self.frequencies)
        return RayleighDamping(self.alpha, self.beta)
