"""The energy record of one run: initial value, largest deviation, final drift and the balance [J].

The total is the sum of the model's energy terms (MODEL.md §2) that every output
:class:`~femmelan.monitors.base.Row` carries in ``row.energy["total"]``; with damping and
live loads the rows also carry ``dissipated`` (``D(t) = ∫ VᵀCV``) and ``external_work``
(``W(t) = ∫ Vᵀ f_L``), accumulated by the scheme (:mod:`femmelan.integrators.forcing`), and
the summary reports the balance ``E(t) + D(t) − W(t) − E(0)`` (MODEL.md §9), relative to
the largest of ``|E(0)|``, ``|E(t)|``, ``D`` and ``|W|`` seen (a driven run from rest has
``E(0) = 0``).
"""

from __future__ import annotations

import math

import numpy as np

from .base import Observer

__all__ = ["EnergyMonitor", "FLOW_TERMS"]

#: the energy-flow columns of a row, in J
FLOW_TERMS = ("dissipated", "external_work")


class EnergyMonitor(Observer):
    """Energy at output rows: initial value, largest deviation, final drift, balance [J]."""

    every_step = False

    def checkpoint(self) -> dict[str, np.ndarray]:
        """The running state [J]: (E0, largest deviation, last value) and (D, W, largest
        |balance|, largest scale) at the last row; NaN before the first row."""
        if not hasattr(self, "E0"):
            return {"energy": np.full(3, math.nan), "energy_flow": np.full(4, math.nan)}
        return {"energy": np.array([self.E0, self.max_dev, self.E_last], dtype=float),
                "energy_flow": np.array([self.D, self.W, self.max_balance, self.scale], dtype=float)}

    def restore(self, values: dict[str, np.ndarray]) -> None:
        E0, max_dev, E_last = (float(v) for v in values["energy"])
        if not math.isnan(E0):
            self.E0, self.max_dev, self.E_last = E0, max_dev, E_last
            flow = values.get("energy_flow")
            D, W, worst, scale = (float(v) for v in flow) if flow is not None else (0.0, 0.0, 0.0, abs(E0))
            self.D, self.W, self.max_balance, self.scale = D, W, worst, scale

    def update(self, state, row):
        if row is not None:
            E = row.energy["total"]
            D, W = row.energy.get("dissipated", 0.0), row.energy.get("external_work", 0.0)
            if not hasattr(self, "E0"):
                self.E0, self.max_dev, self.max_balance, self.scale = E, 0.0, 0.0, abs(E)
            self.max_dev = max(self.max_dev, abs(E - self.E0))
            self.E_last, self.D, self.W = E, D, W
            self.scale = max(self.scale, abs(E), abs(D), abs(W))
            self.max_balance = max(self.max_balance, abs(E + D - W - self.E0))
        return False

    def summary(self) -> dict:
        if not hasattr(self, "E0"):
            return {}
        scale = abs(self.E0) if self.E0 != 0 else 1.0
        out = {"initial": self.E0, "final": self.E_last, "drift": self.E_last - self.E0,
               "relative_drift": (self.E_last - self.E0) / scale, "max_relative_deviation": self.max_dev / scale}
        if self.D or self.W:
            balance_scale = self.scale if self.scale > 0 else 1.0
            balance = self.E_last + self.D - self.W - self.E0
            out.update({"dissipated": self.D, "external_work": self.W, "balance": balance,
                        "relative_balance": balance / balance_scale,
                        "max_relative_balance": self.max_balance / balance_scale, "balance_scale": balance_scale})
        return out
