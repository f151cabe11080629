"""Where the inextensible-hanger model stops holding: the validity monitor (MODEL.md §7).

A hanger can only pull and a cable can only be in tension: the model of MODEL.md §1–3
describes the bridge while the hanger tensions ``h± ≥ 0`` everywhere and the cable
tensions ``T± > 0`` (:mod:`femmelan.monitors.tensions`).  :class:`ValidityMonitor` watches
the states it is handed (every output row, and every 8th time step of a finite-element
run) and :func:`describe` says in one line what it saw.

With the elastic hangers of MODEL.md §8 the tensions are the model's own,
``h± = k_h [e±]⁺`` (:meth:`~femmelan.model.hangers.ElasticHangers.tensions`) and
``T± = H ξ + kc Γ±`` of the cables' own fields: a hanger is slack where ``h± = 0``, which
that model describes; it stops holding only where a cable goes slack (``T± ≤ 0``).
"""

from __future__ import annotations

import math

import numpy as np

from .base import Observer
from ..model.tension_kernels import elastic_extrema
from .tensions import HangerTensions, PointTables, _coefficients, _extrema, _workspace, hanger_tensions, point_tables

__all__ = ["hanger_tensions", "HangerTensions", "ValidityMonitor", "describe", "SIDES", "ROW_DATASETS",
           "GROUP", "point_tables", "PointTables"]

#: the sides as the summary names them: index 0 is the edge at y = +ℓ, 1 the one at y = −ℓ
SIDES = ("+", "-")


#: the group of the per-row datasets in a result file
GROUP = "/validity"
#: the per-row datasets of :meth:`ValidityMonitor.row_columns`: name -> (units, meaning)
ROW_DATASETS = {
    "min_hanger_ratio": ("-", "smallest h±/(M g/2) since the previous row"),
    "min_hanger_x": ("m", "where it was"),
    "min_hanger_side": ("-", "its side: +1 the edge at y = +ell, -1 the one at y = -ell"),
    "min_cable_tension": ("N", "smallest cable tension T± since the previous row"),
    "max_abs_theta": ("rad", "largest |theta| since the previous row"),
    "overturned": ("-", "1 if |theta| > pi/2 somewhere since the previous row"),
    "hanger_ratio": ("-", "per element: smallest h±/(M g/2) over its quadrature points, both sides and the "
                          "states since the previous row"),
}
#: the running summary in the checkpoint array ``/checkpoint/validity``, in order (NaN: none yet)
_CHECKPOINT = ("min_ratio", "min_time", "min_x", "min_side", "slack_time", "slack_x", "slack_side", "min_T",
               "min_T_time", "cable_slack_time", "max_theta", "overturn_time", "t_last")


class ValidityMonitor(Observer):
    """Watches ``h±/(M g/2)``, ``T±`` and ``|θ|`` in the states it is handed.

    Per output row it keeps the extrema over the states checked since the previous row
    (:meth:`row_values`, the ``/validity`` datasets); over the run, the summary of
    :meth:`summary`.  A hanger is *slack* where ``h± < 0``, a cable where ``T± ≤ 0``, the
    deck *overturned* where ``|θ| > π/2``.

    Sampling: every output row, and in a finite-element run also every time step whose
    index is a multiple of ``every = max(1, ⌊sample_interval / dt⌋)`` (the same steps
    after a restart): the monitor asks the runner for them (``step_interval``).  The
    compiled time loop makes those checks itself, for either hanger model
    (:meth:`loop_sampling`, :meth:`take_records`: the same reduction on the same states);
    where other observers ask for steps too, the runner advances in compiled calls of
    ``every`` steps and hands each state over.  A check is a compiled min-reduction over
    the quadrature points, 11-15 µs at 128 elements; a return to Python for it costs about 20 µs more.  Measured
    (``scripts/bench_validity.py``, A/B against no monitor): within noise at the default
    N = 128, dt = 2.5 ms (every 8th step); with dt = 10 ms (every 2nd step) +5–7 % at
    N = 64 and +3 % at N = 512 inside the loop, against +18 % and +11 % with a return to
    Python per check (later, ``scripts/bench.py --bare-parts``, CPU time over the same loop
    without checks: +5.6 % and +8.5 % on a quiet hour, 8 and 64 µs a check, +19–21 % and
    +9–11 % on a noisy one).  A vertical mode of period P sampled every Δ has its extreme
    curvature missed by at most ``1 − cos(π Δ/P)``: 1.2e-3 of the amplitude for mode 10
    (P = 1.26 s) at Δ = 20 ms, where output rows alone (0.1 s) could miss 3 %.
    ``sample_interval = 0`` checks every step (compiled calls of one step).  A modal run hands out
    its output rows only: those are checked.
    """

    every_step = False  # it asks for its steps through step_interval (set by start)

    def __init__(self, sample_interval: float = 0.02):
        if not (math.isfinite(sample_interval) and sample_interval >= 0):
            raise ValueError(f"sample_interval = {sample_interval!r} is not allowed: must be a number >= 0 s")
        self.sample_interval = float(sample_interval)

    def start(self, run) -> None:
        model = run.model
        self.model = model
        self.applicable = bool(model.cables)
        self.elastic = bool(getattr(model, "elastic", False))
        if self.elastic:  # (hanger geometry, ℓ [m], free-cable geometry, H min ξ [N], kc [N/m]) of its own tensions
            (cables, H, kc), (hangers, ell) = model.slot("free_cables"), model.slot("hangers")
            self._elastic_tables = (hangers, float(ell), cables, float(H * cables.xi.min()), float(kc))
        self._hx = np.empty(4)
        self.geo = point_tables(model)
        self._ws = _workspace(self.geo)
        self.coefficients = _coefficients(model)
        self.inv_q = 1.0 / (0.5 * model.bridge.M * model.bridge.g)
        self.x = np.ascontiguousarray(model.space.quadrature()[0].ravel())
        self.every = max(1, int(math.floor(self.sample_interval / run.dt * (1 + 1e-12))))
        self.step_interval = self.every  # the runner hands out (at least) every such step
        if run.extra.get("solver") == "modal":
            self.sampled = "output rows"
        elif self.every == 1:
            self.sampled = "every time step"
        else:
            self.sampled = f"every {self.every} time steps ({self.every * run.dt:g} s) and every output row"
        self._out = np.empty(5)
        self._element_min = np.full(model.space.n_elements, math.inf)
        self._state = dict.fromkeys(_CHECKPOINT, math.nan)
        self._state.update(min_ratio=math.inf, min_T=math.inf, max_theta=0.0)
        self._reset_interval()
        self._row: dict[str, np.ndarray] = {}
        self._checked_t = math.nan  # the time of the last check the compiled loop made

    def _reset_interval(self) -> None:
        self._iv = [math.inf, math.nan, 0.0, math.inf, 0.0]  # min ratio, x, side, min T, max |θ|
        self._element_min.fill(math.inf)

    # ----- the stream -----
    def loop_sampling(self, capacity: int) -> tuple | None:
        """The compiled time loop's ``vd`` (:func:`~femmelan.integrators.loop.validity_sampling`)
        with room for ``capacity`` samples (for either hanger model: the checks between
        output rows run inside the loop), None for a model without cables.  The runner then
        hands its records to :meth:`take_records` before each state it hands out."""
        if not self.applicable:
            return None
        from ..integrators.loop import validity_sampling

        return validity_sampling(self.geo, self.coefficients, self.inv_q, self._ws, self._element_min, self.every,
                                 capacity, self._elastic_tables if self.elastic else None)

    def take_records(self, records: np.ndarray) -> None:
        """The checks the compiled loop made (rows ``t, min h±/q, point, side, min T±, max |θ|``;
        the per-element minima it lowered in place), in order, as :meth:`update` would have."""
        for r in records:
            self._ingest(r[1:], float(r[0]))
        if len(records):
            self._checked_t = float(records[-1, 0])

    def update(self, state, row) -> bool:
        if not self.applicable or (row is None and state.step % self.every):
            return False
        if float(state.t) != self._checked_t:  # else the loop checked this very state (a row's)
            out = self._out
            if self.elastic:
                self._elastic_extrema(state.U, out)
            else:
                _extrema(state.U, *self.geo, *self.coefficients, self.inv_q, self._ws, self._element_min, out)
            self._ingest(out, float(state.t))
        if row is not None:
            iv = self._iv
            values = {"min_hanger_ratio": iv[0], "min_hanger_x": iv[1], "min_hanger_side": np.int8(iv[2]),
                      "min_cable_tension": iv[3], "max_abs_theta": iv[4],
                      "overturned": np.int8(iv[4] > 0.5 * math.pi), "hanger_ratio": self._element_min.copy()}
            self._row = {f"{GROUP}/{name}": value for name, value in values.items()}
            self._reset_interval()
        return False

    def _ingest(self, out, t: float) -> None:
        """One check's reduction ``out`` (:func:`~femmelan.model.tension_kernels._extrema`) at ``t`` [s]
        into the interval's extrema and the run's summary."""
        s, iv = self._state, self._iv
        low, x, side, t_low, th = out[0], self.x[int(out[1])], 1.0 - 2.0 * out[2], out[3], out[4]
        if low < iv[0]:
            iv[0], iv[1], iv[2] = low, x, side
        iv[3] = min(iv[3], t_low)
        iv[4] = max(iv[4], th)
        if low < s["min_ratio"]:
            s["min_ratio"], s["min_time"], s["min_x"], s["min_side"] = low, t, x, side
        if (low <= 0.0 if self.elastic else low < 0.0) and math.isnan(s["slack_time"]):
            s["slack_time"], s["slack_x"], s["slack_side"] = t, x, side
        if t_low < s["min_T"]:
            s["min_T"], s["min_T_time"] = t_low, t
        if t_low <= 0.0 and math.isnan(s["cable_slack_time"]):
            s["cable_slack_time"] = t
        s["max_theta"] = max(s["max_theta"], th)
        if th > 0.5 * math.pi and math.isnan(s["overturn_time"]):
            s["overturn_time"] = t
        s["t_last"] = t

    def _elastic_extrema(self, U, out) -> None:
        """``out = (min h±/(Mg/2), its flat point index, its side 0/1, min T±, max |θ|)`` of the
        elastic-hanger model, and the per-element minima into ``_element_min`` (the compiled
        reduction :func:`~femmelan.model.tension_kernels.elastic_extrema`, as in the loop)."""
        hangers, ell, cables, h_min_xi, kc = self._elastic_tables
        elastic_extrema(np.ascontiguousarray(U, dtype=float), hangers, ell, self.inv_q, self._element_min, cables,
                        h_min_xi, kc, self._hx, out)

    # ----- per-row output -----
    def row_columns(self) -> dict[str, tuple[tuple[int, ...], type, str]]:
        """``{path: (shape of one row, dtype, units)}`` of the per-row datasets
        ``/validity/<name>`` (:data:`ROW_DATASETS`; none for a model without cables)."""
        if not self.applicable:
            return {}
        shapes = {"hanger_ratio": (self._element_min.size,)}
        types = {"min_hanger_side": np.int8, "overturned": np.int8}
        return {f"{GROUP}/{name}": (shapes.get(name, ()), types.get(name, np.float64), units)
                for name, (units, _) in ROW_DATASETS.items()}

    def row_values(self) -> dict[str, np.ndarray]:
        """The values of the last output row handed to :meth:`update`."""
        return self._row

    # ----- restarts -----
    def checkpoint(self) -> dict[str, np.ndarray]:
        """The running summary as one float array (after a row the interval extrema are reset)."""
        return {"validity": np.array([self._state[k] for k in _CHECKPOINT], dtype=float)}

    def restore(self, values: dict[str, np.ndarray]) -> None:
        if "validity" in values:
            self._state = dict(zip(_CHECKPOINT, (float(v) for v in values["validity"])))

    # ----- summary -----
    def summary(self) -> dict:
        """The run's validity (None for times and places that did not occur)."""
        if not self.applicable:
            return {"applicable": False}
        s = self._state
        if math.isnan(s["t_last"]):
            return {}

        def opt(v):
            return None if math.isnan(v) else float(v)

        def side(v):
            return None if math.isnan(v) else SIDES[0 if v > 0 else 1]

        slack, cable = not math.isnan(s["slack_time"]), not math.isnan(s["cable_slack_time"])
        return {
            "applicable": True, "sampled": self.sampled, "observed_until": s["t_last"],
            "hanger_model": "elastic" if self.elastic else "inextensible",
            "holds": not cable if self.elastic else not (slack or cable),
            "hangers_slack": slack, "first_slack_time": opt(s["slack_time"]), "first_slack_x": opt(s["slack_x"]),
            "side": side(s["slack_side"]),
            "min_hanger_ratio": s["min_ratio"], "min_hanger_time": opt(s["min_time"]),
            "min_hanger_x": opt(s["min_x"]), "min_hanger_side": side(s["min_side"]),
            "cables_slack": cable, "first_cable_slack_time": opt(s["cable_slack_time"]),
            "min_cable_tension": s["min_T"], "min_cable_tension_time": opt(s["min_T_time"]),
            "max_abs_theta": s["max_theta"], "overturned": not math.isnan(s["overturn_time"]),
            "first_overturn_time": opt(s["overturn_time"]),
        }


def describe(validity: dict) -> str:
    """One line about a run's ``validity`` summary (for the printed run summary)."""
    if not validity:
        return "validity: not observed"
    if not validity.get("applicable", True):
        return "validity: no cables in this model, no hanger check"
    elastic = validity.get("hanger_model") == "elastic"
    parts = []
    if validity["hangers_slack"]:
        parts.append(f"hangers slack from t = {validity['first_slack_time']:.4g} s at x = "
                     f"{validity['first_slack_x']:.1f} m (side {validity['side']})")
    if validity["cables_slack"]:
        parts.append(f"a cable slack (T <= 0) from t = {validity['first_cable_slack_time']:.4g} s")
    if validity["overturned"]:
        parts.append(f"deck overturned (|theta| > 90 deg) from t = {validity['first_overturn_time']:.4g} s")
    if elastic:
        if not validity["holds"]:
            return "validity: " + "; ".join(parts) + "; beyond it the elastic-hanger model does not hold"
        if parts:
            return "validity (elastic hangers, slack ones modelled): " + "; ".join(parts) + "; cables in tension"
        return (f"validity: hangers taut (min h/(Mg/2) = {validity['min_hanger_ratio']:.3g}), cables in tension "
                f"(min T = {validity['min_cable_tension']:.4g} N)")
    if parts and not validity["holds"]:
        return "validity: " + "; ".join(parts) + "; beyond it the inextensible-hanger model does not hold"
    if parts:
        return "validity: hangers taut, cables in tension; " + "; ".join(parts)
    return (f"validity: hangers taut (min h/(Mg/2) = {validity['min_hanger_ratio']:.3g}), cables in tension "
            f"(min T = {validity['min_cable_tension']:.4g} N): the inextensible-hanger model holds")
