"""The stability monitor: the criterion of :mod:`femmelan.criterion` watched at every time step."""

from __future__ import annotations

import math

import numpy as np

from ..criterion import Criterion, fastest_mode, verdict_from_history
from ..integrators.watch import watch_rows, watch_table
from .base import Observer

__all__ = ["Criterion", "StabilityMonitor", "verdict_from_history"]


class StabilityMonitor(Observer):
    """Watches ``|θ̄_k|`` and ``|w̄_k|`` at every time step; can stop the run once unstable."""

    def __init__(self, criterion: Criterion, stop_when_unstable: bool = False):
        self.criterion = criterion
        self.stop_when_unstable = stop_when_unstable

    def start(self, run) -> None:
        proj = run.projector
        self.P_theta = np.ascontiguousarray(proj.P_theta)
        self.P_w = np.ascontiguousarray(proj.P_w)
        self.table = watch_table(self.P_theta, self.P_w)  # also the compiled loop's
        self.max_theta = np.zeros(self.P_theta.shape[0])
        self.max_w = np.zeros(self.P_w.shape[0])
        self.onset = np.full(min(self.criterion.modes, self.P_theta.shape[0]), math.nan)
        self.t_last = 0.0

    def update(self, state, row) -> bool:
        """Watch one state (the same compiled watch as the compiled time loop's)."""
        watch_rows(np.ascontiguousarray(state.U), float(state.t), *self.table, self.max_theta, self.max_w, self.onset,
                   self.criterion.level, self.criterion.horizon)
        self.t_last = state.t
        return self.stop_when_unstable and self.unstable

    @property
    def unstable(self) -> bool:
        return bool(np.any(~np.isnan(self.onset)))

    def summary(self) -> dict:
        n = self.onset.size
        return {
            "unstable": self.unstable,
            "theta0_nominal": self.criterion.theta0,
            "level": self.criterion.level,
            "max_abs_w_modal": self.max_w.tolist(),
            "max_abs_theta_modal": self.max_theta.tolist(),
            "growth": (self.max_theta[:n] / self.criterion.theta0).tolist() if self.criterion.theta0 > 0 else None,
            "onset": [None if math.isnan(v) else float(v) for v in self.onset],
            "observed_until": self.t_last,
            **fastest_mode(self.max_theta, self.onset, self.criterion.theta0),
        }
