"""Case files: a TOML description of one run, validated before any work starts.

A case has the sections ``[bridge]`` (MODEL.md §1, SI units), ``[hangers]`` (inextensible,
MODEL.md §3, or elastic and one-sided, §8), ``[mesh]``, ``[time]``,
``[initial]`` (MODEL.md §5), ``[stability]`` (the instability criterion), ``[output]``,
``[solver]`` (finite elements or the modal Galerkin check of MODEL.md §4), ``[damping]``
and the array of tables ``[[load]]`` (MODEL.md §9, :mod:`femmelan.case_arrays`).  Every
key has a default; :data:`REFERENCE` and ``ARRAYS`` document them all (meaning, unit,
default) and the README's reference is generated from them (``scripts/readme_reference.py``).
``--set section.key=value`` overrides are parsed with the type of the default.
It is one module because every key, in sections and in arrays of tables alike, goes through
the same type and range checks and one-line errors (``_check_type``, ``_check_range``).
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .actions import DAMPING_KEYS, DampingSettings, LineLoad
from .bridge import HANGER_KEYS, PARAMETERS, Bridge, BridgeError, HangerSettings, check_hanger_settings
from .case_arrays import ARRAYS, check_modal_actions, flat_keys, parse_array, set_array_key
from .case_mesh import MeshSettings, apply_mesh_overrides, check_mesh, check_mesh_keys, check_window, short
from .initial import ModalInitialData

__all__ = ["Case", "CaseError", "load_case", "parse_case", "REFERENCE", "ARRAYS", "MeshSettings", "TimeSettings",
           "StabilitySettings", "OutputSettings", "SolverSettings", "DampingSettings", "SOLVERS", "MODAL_METHODS"]


class CaseError(ValueError):
    """Bad input in a case: names the key, the value and what is allowed."""


@dataclass(frozen=True)
class TimeSettings:
    t_end: float = 120.0
    dt: float = 0.005
    scheme: str = "newmark"
    beta: float = 0.25
    gamma: float = 0.5
    rho_inf: float = 0.9
    tol_residual: float = 1e-9
    tol_increment: float = 1e-8
    max_iterations: int = 25
    reuse_factor: bool = True
    keep_factor: bool = True
    min_dt: float = 0.0

    @property
    def min_step(self) -> float:
        """The smallest step of the failure recovery [s]: ``min_dt``, or ``dt/64`` when it is 0."""
        return self.min_dt if self.min_dt > 0 else self.dt / 64


@dataclass(frozen=True)
class StabilitySettings:
    factor: float = 10.0
    horizon: float = 120.0
    modes: int | str = 4
    stop_when_unstable: bool = False


@dataclass(frozen=True)
class OutputSettings:
    interval: float = 0.1
    modes_w: int = 20
    modes_theta: int = 8
    fields: bool = True
    xdmf: bool = True
    flush_interval: float = 1.0


#: the solvers of ``solver.kind``
SOLVERS = ("fe", "modal")
#: modal integrators (``solver.method``): solve_ivp's, and its DOP853 compiled (femmelan.modal.dop853)
MODAL_METHODS = ("DOP853", "RK45", "Radau", "LSODA", "dop853-compiled")


@dataclass(frozen=True)
class SolverSettings:
    kind: str = "fe"
    modes_w: int = 10
    modes_theta: int = 4
    rtol: float = 1e-10
    atol: float = 1e-12
    method: str = "dop853-compiled"


#: section -> (dataclass, {key: (unit, meaning)})
REFERENCE: dict[str, tuple[type, dict[str, tuple[str, str]]]] = {
    "bridge": (Bridge, PARAMETERS),
    "hangers": (HangerSettings, HANGER_KEYS),
    "mesh": (MeshSettings, {
        "elements": ("-", "number N of cubic Hermite elements on the span"),
        "quadrature": ("-", "Gauss points per element (>= 2 keeps the rest state exact)"),
        "nodes": ("m", ("explicit node coordinates, increasing from 0 to bridge.L, no repeats (then elements = "
                        "len(nodes) - 1 and is not given; [] = none)")),
        "grading": ("-", ("grading g toward the towers, 0 (uniform) to 1: x_i = L [(1-g) s + g (1 - cos(pi s))/2], "
                          "s = i/elements; the end elements shrink to about L [(1-g)/N + g pi^2/(4 N^2)] (N = 64, "
                          "g = 1: 0.51 m against 13.3 m) and the middle ones grow to L [(1-g) + g pi/2]/N")),
    }),
    "time": (TimeSettings, {
        "t_end": ("s", "end of the simulated interval"),
        "dt": ("s", "time step"),
        "scheme": ("-", "time integrator (see `femmelan schemes`)"),
        "beta": ("-", "Newmark beta (1/4: average acceleration)"),
        "gamma": ("-", "Newmark gamma (1/2: no numerical dissipation)"),
        "rho_inf": ("-", "generalized-alpha: spectral radius at infinite frequency, in [0, 1] (1: no dissipation)"),
        "tol_residual": ("-", "Newton tolerance on ||R||_2 relative to max(||dead load||, ||step right-hand side||)"),
        "tol_increment": ("m, rad", "Newton tolerance on the increment's max norm"),
        "max_iterations": ("-", "Newton iteration limit per step (1 to 1000)"),
        "reuse_factor": ("-", ("Newton: an iteration in the quadratic end game (last increment shrunk tenfold, "
                               "residual passing the test or fallen a thousandfold) solves with the band "
                               "factorization of the iteration before, one reuse per factorization; false: a new "
                               "tangent every iteration (results differ at round-off)")),
        "keep_factor": ("-", ("Newton: the band factorization is kept across steps: chord steps on the tangent of "
                              "an earlier iterate while each residual falls a thousandfold, a new tangent where it "
                              "does not (then full Newton for 8 steps), after a step that needed 3 solves and at "
                              "every output row; Newmark and generalized-alpha with inextensible hangers; false: a "
                              "new tangent every step (results differ within the Newton tolerances)")),
        "min_dt": ("s", ("smallest step of the failure recovery: a step Newton cannot complete is retried as two "
                         "half steps, recursively, down to min_dt (0: dt/64; >= dt: no retry)")),
    }),
    "initial": (ModalInitialData, {
        "mode": ("-", "excited longitudinal mode j (1 to 1000)"),
        "amplitude": ("m", "its amplitude a = w̄_j(0)"),
        "perturbation": ("-", "relative size ε of all other initial modal data (MODEL.md §5)"),
        "modes_w": ("-", "perturbed longitudinal modes k <= n_w (0 to 1000)"),
        "modes_theta": ("-", "perturbed torsional modes k <= n_θ (0 to 1000)"),
        "window": ("m", ("[x0, x1] with 0 <= x0 < x1 <= L: the excited mode becomes the wave packet "
                         "a sin^6(π(x-x0)/(x1-x0)) sin(jπx/L) on [x0, x1] (finite elements only; [] = whole span)")),
        "from_static": ("-", "start from the static equilibrium under the time-independent loads, these data added"),
    }),
    "stability": (StabilitySettings, {
        "factor": ("-", "growth factor of the criterion: max |θ̄_k| >= factor · ε a"),
        "horizon": ("s", "the criterion looks at t <= horizon"),
        "modes": ("-", "torsional modes k <= this are watched (1 to 1000), or \"all\" (FE: k <= N; modal: n_θ)"),
        "stop_when_unstable": ("-", "stop the run as soon as the criterion fires"),
    }),
    "output": (OutputSettings, {
        "interval": ("s", "time between output rows (rounded to a multiple of dt)"),
        "modes_w": ("-", "longitudinal sine amplitudes stored per row (0 to 1000)"),
        "modes_theta": ("-", "torsional sine amplitudes stored per row (0 to 1000)"),
        "fields": ("-", "store nodal fields (w, w_x, θ, θ_x, velocities)"),
        "xdmf": ("-", "write the XDMF index for ParaView beside the HDF5 file"),
        "flush_interval": ("s", ("wall-clock time between writes of the buffered rows to the file (flush and XDMF "
                                 "index included, a slow index less often; 0: every row); a killed run loses at most "
                                 "this much")),
    }),
    "solver": (SolverSettings, {
        "kind": ("-", ("'fe' (finite elements) or 'modal' (Galerkin ODE on sine modes, MODEL.md §4; then [mesh] "
                       "sets only the output mesh and time.dt only the output grid)")),
        "modes_w": ("-", "modal solver: longitudinal sine modes n_w (1 to 256)"),
        "modes_theta": ("-", "modal solver: torsional sine modes n_θ (0 to 256)"),
        "rtol": ("-", "modal solver: relative tolerance of the ODE integrator"),
        "atol": ("m^(3/2), rad m^(1/2)", ("modal solver: absolute tolerance on the ODE state sqrt(L/2) w̄_k, "
                                           "sqrt(L/2) θ̄_k (per s for their rates)")),
        "method": ("-", ("modal solver: ODE integrator, 'dop853-compiled' (DOP853 with solve_ivp's error control, "
                         "compiled) or a scipy.integrate.solve_ivp method (DOP853, RK45, Radau or LSODA)")),
    }),
    "damping": (DampingSettings, DAMPING_KEYS),
}

_CHOICES = {("time", "scheme"): None, ("solver", "kind"): SOLVERS, ("solver", "method"): MODAL_METHODS}
_WORDS = {("stability", "modes"): "all"}  # integer keys that also take one word (criterion.watched_modes)
_POSITIVE = {("mesh", "elements"), ("time", "t_end"), ("time", "dt"), ("time", "tol_residual"),
             ("time", "tol_increment"), ("time", "max_iterations"), ("stability", "factor"),
             ("stability", "horizon"), ("output", "interval"), ("solver", "rtol"), ("solver", "atol")}
_NON_NEGATIVE = {("output", "modes_w"), ("output", "modes_theta"), ("stability", "modes"), ("time", "min_dt"),
                 ("output", "flush_interval"), ("damping", "alpha"), ("damping", "beta"), ("damping", "ratio")}


@dataclass(frozen=True)
class Case:
    """One fully resolved run: every section with every key."""

    bridge: Bridge = field(default_factory=Bridge)
    hangers: HangerSettings = field(default_factory=HangerSettings)
    mesh: MeshSettings = field(default_factory=MeshSettings)
    time: TimeSettings = field(default_factory=TimeSettings)
    initial: ModalInitialData = field(default_factory=ModalInitialData)
    stability: StabilitySettings = field(default_factory=StabilitySettings)
    output: OutputSettings = field(default_factory=OutputSettings)
    solver: SolverSettings = field(default_factory=SolverSettings)
    damping: DampingSettings = field(default_factory=DampingSettings)
    load: tuple[LineLoad, ...] = ()  # [[load]]
    name: str = "case"

    @property
    def loads(self) -> tuple[LineLoad, ...]:
        return self.load

    def as_dict(self) -> dict[str, Any]:
        """Every key of every section; lists for list-valued keys and arrays of tables (as TOML and JSON have them)."""
        out: dict[str, Any] = {s: {k: list(v) if isinstance(v, tuple) else v
                                   for k, v in dataclasses.asdict(getattr(self, s)).items()} for s in REFERENCE}
        return {**out, **{a: [dataclasses.asdict(v) for v in getattr(self, a)] for a in ARRAYS}}

    def flat_dict(self) -> dict[str, Any]:
        """``{"section.key": value}``, loads as ``load.<i>.<key>``."""
        return flat_keys(self.as_dict())

    def to_json(self) -> str:
        return json.dumps({"name": self.name, **self.as_dict()}, sort_keys=True)

    def with_values(self, **sections: dict[str, Any]) -> Case:
        """A copy with keys changed, e.g. ``case.with_values(initial={"amplitude": 2.0})``; validated."""
        raw = self.as_dict()
        for section, values in sections.items():
            if section in ARRAYS:  # a whole array (a list of tables) or "<i>.<key>" entries
                for key, value in ({} if isinstance(values, list) else values).items():
                    _as_case_error(set_array_key, raw, section, key, value)
                raw[section] = list(values) if isinstance(values, list) else raw[section]
                continue
            if section not in REFERENCE:
                raise CaseError(_unknown("section", section, REFERENCE))
            raw[section].update(values)
        mesh = sections.get("mesh", {})
        if len(mesh.get("nodes", ())) and "elements" not in mesh:  # new nodes: the element count follows
            raw["mesh"]["elements"] = len(mesh["nodes"]) - 1
        return parse_case(raw, name=self.name)

    @classmethod
    def from_json(cls, text: str) -> Case:
        raw = json.loads(text)
        name = raw.pop("name", "case")
        return parse_case(raw, name=name)


def _unknown(kind: str, name: str, allowed) -> str:
    close = difflib.get_close_matches(name, list(allowed), n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"unknown {kind} {name!r}{hint} (allowed: {', '.join(allowed)})"


def _check_type(section: str, key: str, value: Any, default: Any) -> Any:
    where = f"{section}.{key}"
    if _WORDS.get((section, key)) == value:
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise CaseError(f"{where} = {value!r} is not allowed: must be true or false")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{where} = {value!r} is not allowed: must be an integer")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(f"{where} = {value!r} is not allowed: must be a number")
        if not math.isfinite(value):
            raise CaseError(f"{where} = {value!r} is not allowed: must be finite")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise CaseError(f"{where} = {value!r} is not allowed: must be a string")
        return value
    if isinstance(default, tuple):
        ok = isinstance(value, (list, tuple)) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise CaseError(f"{where} = {short(value)} is not allowed: must be a list of numbers")
        return tuple(float(v) for v in value)
    raise CaseError(f"{where}: unsupported type")  # pragma: no cover


#: the most modes any key may name: beyond it the arrays of sine tables outgrow memory
MAX_MODES = 1000
#: the most time steps a run may take (t_end / dt)
MAX_STEPS = 10**9

_INTEGER_RANGES = {("mesh", "elements"): (2, 1_000_000), ("mesh", "quadrature"): (2, 20),
                   ("solver", "modes_w"): (1, 256), ("solver", "modes_theta"): (0, 256),
                   ("time", "max_iterations"): (1, 1000), ("initial", "mode"): (1, MAX_MODES),
                   ("initial", "modes_w"): (0, MAX_MODES), ("initial", "modes_theta"): (0, MAX_MODES),
                   ("output", "modes_w"): (0, MAX_MODES), ("output", "modes_theta"): (0, MAX_MODES),
                   ("stability", "modes"): (1, MAX_MODES)}


def _check_range(section: str, key: str, value: Any) -> None:
    where = f"{section}.{key}"
    if _WORDS.get((section, key)) == value:
        return
    if (section, key) in _INTEGER_RANGES:
        lo, hi = _INTEGER_RANGES[(section, key)]
        if not lo <= value <= hi:
            raise CaseError(f"{where} = {value!r} is not allowed: must be an integer in [{lo}, {hi}]")
    if (section, key) in _POSITIVE and not value > 0:
        raise CaseError(f"{where} = {value!r} is not allowed: must be > 0")
    if (section, key) in _NON_NEGATIVE and not value >= 0:
        raise CaseError(f"{where} = {value!r} is not allowed: must be >= 0")
    if (section, key) in _CHOICES:
        choices = _CHOICES[(section, key)]
        if choices is None:
            from .integrators import SCHEMES

            choices = tuple(sorted(SCHEMES))
        if value not in choices:
            raise CaseError(f"{where} = {value!r} is not allowed: must be one of {', '.join(map(repr, choices))}")


def parse_case(raw: dict[str, Any], name: str = "case") -> Case:
    """Validate a nested dict (as read from TOML) into a :class:`Case`; raises :class:`CaseError`."""
    if not isinstance(raw, dict):
        raise CaseError(f"a case must be a table of sections, not {type(raw).__name__}")
    sections = {}
    for section, values in raw.items():
        if section not in REFERENCE and section not in ARRAYS:
            raise CaseError(_unknown("section", section, {**REFERENCE, **ARRAYS}))
        if section in ARRAYS:
            continue
        if not isinstance(values, dict):
            raise CaseError(f"[{section}] must be a table of keys, not {values!r}")
    for section, (cls, _) in REFERENCE.items():
        defaults = {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
                    for f in dataclasses.fields(cls)}
        values = dict(raw.get(section, {}))
        for key in values:
            if key not in defaults:
                raise CaseError(_unknown(f"key in [{section}]", key, defaults))
        for key, value in values.items():
            values[key] = _check_type(section, key, value, defaults[key])
            _check_range(section, key, values[key])
        try:
            sections[section] = cls(**values)
        except BridgeError as err:
            raise CaseError(f"bridge.{err.name} = {err.value!r} is not allowed: must be {err.allowed}") from None
        except ValueError as err:
            text = str(err)
            raise CaseError(text if text.startswith(f"{section}.") else f"[{section}] {text}") from None
    try:
        sections["mesh"] = check_mesh(sections["mesh"], sections["bridge"].L, raw.get("mesh", {}))
        check_window(sections["initial"].window, sections["bridge"].L)
        arrays = {a: parse_array(a, raw.get(a, []), sections["bridge"], _check_type, _unknown) for a in ARRAYS}
    except ValueError as err:
        raise CaseError(str(err)) from None
    _check_range("mesh", "elements", sections["mesh"].elements)
    case = Case(**sections, **arrays, name=name)
    if case.time.dt > case.time.t_end:
        raise CaseError(f"time.dt = {case.time.dt!r} is not allowed: must be <= time.t_end = {case.time.t_end!r}")
    if case.time.t_end / case.time.dt > MAX_STEPS:
        raise CaseError(f"time.t_end / time.dt = {case.time.t_end / case.time.dt:.3g} steps is not allowed: "
                        f"at most {MAX_STEPS:.0e}")
    try:
        check_hanger_settings(case.hangers, case.solver.kind)
    except ValueError as err:
        raise CaseError(str(err)) from None
    if case.solver.kind == "modal":
        _check_modal(case)
    _check_scheme(case.time)
    return case


def _check_scheme(time: TimeSettings) -> None:
    """The scheme's own checks (e.g. Newmark's gamma >= 1/2) as case errors, before any work."""
    from .integrators import scheme_from_settings

    try:
        scheme_from_settings(dataclasses.asdict(time))
    except ValueError as err:  # the schemes name their parameter: "Newmark 'gamma' = 0.3 is not allowed…"
        raise CaseError(f"[time] {err}") from None


def _check_modal(case: Case) -> None:
    """The modal solver must keep every mode the initial data excite (it would drop them)."""
    if case.initial.window:
        raise CaseError("initial.window is not allowed with solver.kind = 'modal': a wave packet is no finite sum "
                        "of sine modes (use the finite elements)")
    _as_case_error(check_modal_actions, case)
    amp = case.initial.amplitudes()
    for key, fields, source in (("modes_w", ("w", "w_t"), "initial.mode and initial.modes_w"),
                                ("modes_theta", ("theta", "theta_t"), "initial.modes_theta")):
        have = getattr(case.solver, key)
        need = max((int(np.flatnonzero(amp[f])[-1]) + 1 if np.any(amp[f]) else 0) for f in fields)
        if have < need:
            raise CaseError(f"solver.{key} = {have!r} is not allowed: must be >= {need}, the highest mode of the "
                            f"initial data ({source}) when solver.kind = 'modal'")
    if case.stability.stop_when_unstable and case.solver.modes_theta == 0:
        raise CaseError("solver.modes_theta = 0 is not allowed with stability.stop_when_unstable = true: "
                        "the criterion needs at least one torsional mode")


def parse_override(text: str) -> tuple[str, str, Any]:
    """``'section.key=value'`` -> (section, key, value); the value is parsed as TOML."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise CaseError(f"--set {text!r} is not allowed: must look like section.key=value")
    lhs, rhs = text.split("=", 1)
    section, key = (s.strip() for s in lhs.split(".", 1))
    rhs = rhs.strip()
    try:
        value = tomllib.loads(f"v = {rhs}")["v"]
    except tomllib.TOMLDecodeError:
        value = rhs  # a bare word: a string
    return section, key, value


def load_case(path: str | Path | None, overrides: list[str] = ()) -> Case:
    """Read a TOML case file (or start from the defaults if ``path`` is None), apply
    ``section.key=value`` overrides and validate.  Every problem raises :class:`CaseError`."""
    raw: dict[str, Any] = {}
    name = "case"
    if path is not None:
        path = Path(path)
        name = path.stem
        try:
            with open(path, "rb") as fh:
                raw = tomllib.load(fh)
        except FileNotFoundError:
            raise CaseError(f"case file {str(path)!r} does not exist") from None
        except IsADirectoryError:
            raise CaseError(f"case file {str(path)!r} is a directory") from None
        except PermissionError:
            raise CaseError(f"case file {str(path)!r} cannot be read (permission denied)") from None
        except UnicodeDecodeError as err:
            raise CaseError(f"case file {str(path)!r} is not UTF-8 text: {err.reason}") from None
        except tomllib.TOMLDecodeError as err:
            raise CaseError(f"case file {str(path)!r} is not valid TOML: {err}") from None
    _as_case_error(check_mesh_keys, raw.get("mesh"), "the case file")
    given: dict[str, Any] = {}
    for text in overrides:
        section, key, value = parse_override(text)
        if section in ARRAYS:
            _as_case_error(set_array_key, raw, section, key, value)
            continue
        if section not in REFERENCE:
            raise CaseError(_unknown("section", section, {**REFERENCE, **ARRAYS}))
        raw.setdefault(section, {})
        if not isinstance(raw[section], dict):
            raise CaseError(f"[{section}] must be a table of keys")
        raw[section][key] = value
        if section == "mesh":
            given[key] = value
    _as_case_error(check_mesh_keys, given, "--set")
    apply_mesh_overrides(raw.get("mesh"), given)
    return parse_case(raw, name=name)


def _as_case_error(check, *args) -> None:
    try:
        check(*args)
    except ValueError as err:
        raise CaseError(str(err)) from None
