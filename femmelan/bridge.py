"""Bridge parameters of the two-cable Melan model (MODEL.md §1).

A :class:`Bridge` is a frozen set of physical parameters in SI units, with the
Tacoma Narrows values as defaults.  Derived quantities (dead load per cable ``q``,
horizontal cable tension ``H``, rest cable length ``Lc``, the cable slope ``y'`` and
``ξ = sqrt(1 + y'^2)``) are computed from the parameters and never entered.

:class:`HangerSettings` chooses the hanger model (MODEL.md §3 inextensible, or §8
extensible and one-sided) and the hanger stiffness ``k_h(x)`` of the elastic one.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Bridge", "BridgeError", "PARAMETERS", "HangerSettings", "HANGER_MODELS", "HANGER_PROFILES", "HANGER_KEYS",
           "check_hanger_settings"]


class BridgeError(ValueError):
    """A bridge parameter outside its physical range."""

    def __init__(self, name: str, value: object, allowed: str):
        self.name, self.value, self.allowed = name, value, allowed
        super().__init__(f"bridge parameter {name!r} = {value!r} is not allowed: must be {allowed}")


#: name -> (unit, meaning); the order is the order of MODEL.md §1.
PARAMETERS: dict[str, tuple[str, str]] = {
    "E": ("Pa", "Young modulus of the deck"),
    "Ec": ("Pa", "Young modulus of the cables"),
    "G": ("Pa", "shear modulus of the deck"),
    "L": ("m", "main span"),
    "ell": ("m", "half width of the deck"),
    "f": ("m", "sag of the cables"),
    "I": ("m^4", "moment of inertia of the deck section"),
    "K": ("m^4", "torsional (Saint-Venant) constant"),
    "J": ("m^6", "warping (Vlasov) constant"),
    "A": ("m^2", "cross-section area of one cable"),
    "M": ("kg/m", "linear mass density of the deck"),
    "g": ("m/s^2", "gravitational acceleration"),
}

_POSITIVE = ("E", "Ec", "G", "L", "ell", "I", "A", "M", "g")
_NON_NEGATIVE = ("K", "J")


@dataclass(frozen=True)
class Bridge:
    """Physical parameters of the bridge, SI units; defaults are Tacoma Narrows (1940).

    Attributes are named after the symbols of MODEL.md §1 (``ell`` is ℓ).
    """

    E: float = 2.1e11
    Ec: float = 1.85e11
    G: float = 8.1e10
    L: float = 853.44
    ell: float = 6.0
    f: float = 70.71
    I: float = 0.154  # noqa: E741 (the symbol of the model)
    K: float = 6.07e-6
    J: float = 5.44
    A: float = 0.1228
    M: float = 7198.0
    g: float = 9.8

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise BridgeError(field.name, value, f"a real number in {PARAMETERS[field.name][0]}")
            if not math.isfinite(value):
                raise BridgeError(field.name, value, "a finite number")
            object.__setattr__(self, field.name, float(value))
        for name in _POSITIVE:
            if getattr(self, name) <= 0.0:
                raise BridgeError(name, getattr(self, name), f"> 0 {PARAMETERS[name][0]}")
        for name in _NON_NEGATIVE:
            if getattr(self, name) < 0.0:
                raise BridgeError(name, getattr(self, name), f">= 0 {PARAMETERS[name][0]}")
        if not 0.0 < self.f < self.L / 2:
            raise BridgeError("f", self.f, f"in (0, L/2) = (0, {self.L / 2:g}) m")

    def replace(self, **changes) -> Bridge:
        """A copy with some parameters changed (derived quantities follow)."""
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)

    # ----- derived quantities (MODEL.md §1) -----
    @property
    def q(self) -> float:
        """Dead load carried by one cable, ``q = M g / 2`` [N/m]."""
        return self.M * self.g / 2

    @property
    def H(self) -> float:
        """Horizontal cable tension at rest, ``H = q L^2 / (8 f)`` [N]."""
        return self.q * self.L**2 / (8 * self.f)

    @property
    def Lc(self) -> float:
        """Cable length at rest, ``(L/2)[sqrt(1+c^2) + asinh(c)/c]``, ``c = 4f/L`` [m]."""
        c = 4 * self.f / self.L
        return self.L / 2 * (math.sqrt(1 + c * c) + math.asinh(c) / c)

    @property
    def cable_stiffness(self) -> float:
        """Stretching stiffness of one cable, ``A Ec / Lc`` [N/m]."""
        return self.A * self.Ec / self.Lc

    @property
    def torsional_inertia(self) -> float:
        """Rotational inertia per unit length, ``M ℓ^2 / 3`` [kg m]."""
        return self.M * self.ell**2 / 3

    def cable_slope(self, x):
        """Cable slope at rest, ``y'(x) = (4f/L)(1 - 2x/L)`` [-], x in m."""
        return (4 * self.f / self.L) * (1 - 2 * np.asarray(x, dtype=float) / self.L)

    def xi(self, x):
        """``ξ(x) = sqrt(1 + y'(x)^2)`` [-]."""
        return np.sqrt(1 + self.cable_slope(x) ** 2)

    def beam_frequency(self, k: int) -> float:
        """Angular frequency of the k-th bending mode of the deck alone, ``(kπ/L)^2 sqrt(EI/M)`` [rad/s]."""
        return (k * math.pi / self.L) ** 2 * math.sqrt(self.E * self.I / self.M)

    def torsion_frequency(self, k: int) -> float:
        """Angular frequency of the k-th torsional mode of the deck alone [rad/s]:
        ``ω² = (EJ (kπ/L)^4 + GK (kπ/L)^2) / (M ℓ^2 / 3)``."""
        kk = k * math.pi / self.L
        return math.sqrt((self.E * self.J * kk**4 + self.G * self.K * kk**2) / self.torsional_inertia)

    def derived(self) -> dict[str, tuple[float, str]]:
        """Derived quantities with their units, for output files and reports."""
        return {
            "q": (self.q, "N/m"),
            "H": (self.H, "N"),
            "Lc": (self.Lc, "m"),
            "cable_stiffness": (self.cable_stiffness, "N/m"),
        }


#: hanger models (MODEL.md §3 and §8)
HANGER_MODELS = ("inextensible", "elastic")
#: how the elastic hangers' stiffness varies along the span
HANGER_PROFILES = ("uniform", "hanger-length")
#: the keys of a case's [hangers] section: name -> (unit, meaning)
HANGER_KEYS: dict[str, tuple[str, str]] = {
    "model": ("-", ("'inextensible' (MODEL.md §3, the paper's) or 'elastic' (§8: one-sided hangers "
                    "k_h [e]+ that go slack, the cables on their own fields; finite elements only)")),
    "profile": ("-", ("elastic: 'uniform' (k_h = stiffness) or 'hanger-length' (k_h(x) = modulus area / "
                      "(spacing l_h(x)), l_h = length_mid + f (1 - 2x/L)^2)")),
    "stiffness": ("N/m^2", "elastic, uniform: hanger stiffness per unit length of span and side (ESTIMATE)"),
    "modulus": ("Pa", "elastic, hanger-length: Young modulus of the suspender ropes (ESTIMATE)"),
    "area": ("m^2", "elastic, hanger-length: metallic rope area per cable band and side (ESTIMATE)"),
    "spacing": ("m", "elastic, hanger-length: suspender spacing along the span (ESTIMATE)"),
    "length_mid": ("m", "elastic, hanger-length: hanger length at midspan (ESTIMATE)"),
    "cable_mass": ("kg/m", "elastic: mass per length of one cable, inertia only (0: massless cables)"),
}
#: the keys each elastic profile uses (the others must keep their defaults)
PROFILE_KEYS = {"uniform": ("stiffness",), "hanger-length": ("modulus", "area", "spacing", "length_mid")}


@dataclass(frozen=True)
class HangerSettings:
    """The hangers: ``model`` ``"inextensible"`` (MODEL.md §3, the paper's) or ``"elastic"``
    (MODEL.md §8: ``h± = k_h [e±]⁺``, the cables on their own fields ``v±``).

    Stiffness per unit length of span and side, ``k_h`` [N/m²]: with ``profile = "uniform"``
    the constant ``stiffness``; with ``profile = "hanger-length"`` the suspenders'
    ``k_h(x) = E_h A_h / (s ℓ_h(x))`` (``modulus`` E_h [Pa], metallic ``area`` A_h [m²] per
    cable band and side, ``spacing`` s [m]) with the hanger length from the cable parabola
    of MODEL.md §1, ``ℓ_h(x) = ℓ_h,mid + f (1 − 2x/L)²`` (``length_mid`` ℓ_h,mid [m] at
    midspan, ``ℓ_h,mid + f`` at the towers).  ``cable_mass`` m_c [kg/m] per cable adds the
    inertia ``m_c v±_tt`` (0: massless cables, MODEL.md §8); the cables' weight stays in
    the rest tension H of MODEL.md §1 (as there, only the deck's weight sets H).

    The defaults are ESTIMATES (no primary source for the 1940 suspenders was found, see
    docs/hangers.md): ``stiffness`` 2e6 N/m² is the span average of the length profile
    with E_h = 140 GPa, A_h = 2.43e-3 m² (two 2-in ropes), s = 15.24 m (50 ft, Golden
    Gate practice), ℓ_h,mid = 3 m.
    """

    model: str = "inextensible"
    profile: str = "uniform"
    stiffness: float = 2.0e6
    modulus: float = 1.4e11
    area: float = 2.43e-3
    spacing: float = 15.24
    length_mid: float = 3.0
    cable_mass: float = 0.0

    def __post_init__(self):
        for name, choices in (("model", HANGER_MODELS), ("profile", HANGER_PROFILES)):
            if getattr(self, name) not in choices:
                raise ValueError(f"hangers.{name} = {getattr(self, name)!r} is not allowed: must be one of "
                                 f"{', '.join(map(repr, choices))}")
        units = {"stiffness": "N/m^2", "modulus": "Pa", "area": "m^2", "spacing": "m", "length_mid": "m",
                 "cable_mass": "kg/m"}
        for name, unit in units.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v):
                raise ValueError(f"hangers.{name} = {v!r} is not allowed: must be a finite number in {unit}")
            if (v < 0.0) if name == "cable_mass" else (v <= 0.0):
                raise ValueError(f"hangers.{name} = {v!r} is not allowed: must be "
                                 f"{'>= 0' if name == 'cable_mass' else '> 0'} {unit}")
            object.__setattr__(self, name, float(v))

    @property
    def elastic(self) -> bool:
        return self.model == "elastic"

    def hanger_length(self, x, bridge: Bridge):
        """``ℓ_h(x) = ℓ_h,mid + f (1 − 2x/L)²`` [m]: the cable's height above its midspan level, plus ℓ_h,mid."""
        s = 1.0 - 2.0 * np.asarray(x, dtype=float) / bridge.L
        return self.length_mid + bridge.f * s * s

    def stiffness_at(self, x, bridge: Bridge) -> np.ndarray:
        """``k_h(x)`` [N/m²] at the points ``x`` [m]."""
        x = np.asarray(x, dtype=float)
        if self.profile == "uniform":
            return np.full(x.shape, self.stiffness)
        return self.modulus * self.area / (self.spacing * self.hanger_length(x, bridge))


def check_hanger_settings(h: HangerSettings, solver: str = "fe") -> None:
    """Hanger options only where they act: none with the inextensible model, a profile's own
    keys only, the elastic model only with the finite elements (``solver``); raises
    ValueError with a one-line message naming the key."""
    default = HangerSettings()
    changed = [f.name for f in dataclasses.fields(h) if f.name != "model" and getattr(h, f.name) != getattr(default, f.name)]
    if not h.elastic:
        if changed:
            key = changed[0]
            raise ValueError(f"hangers.{key} = {getattr(h, key)!r} is not allowed with hangers.model = 'inextensible': "
                             "the hanger options apply to hangers.model = 'elastic' only")
        return
    unused = [k for keys in PROFILE_KEYS.values() for k in keys if k in changed and k not in PROFILE_KEYS[h.profile]]
    if unused:
        raise ValueError(f"hangers.{unused[0]} = {getattr(h, unused[0])!r} is not allowed with hangers.profile = "
                         f"{h.profile!r}: it uses {', '.join('hangers.' + k for k in PROFILE_KEYS[h.profile])}")
    if solver == "modal":
        raise ValueError("hangers.model = 'elastic' is not allowed with solver.kind = 'modal': the modal solver has "
                         "inextensible hangers only (use solver.kind = 'fe')")
