"""Defaults and choices that the command line shows in its help, in a module that imports nothing.

The modules that own them (:mod:`femmelan.studies.threshold`, :mod:`femmelan.stability.chart`,
:mod:`femmelan.stability.growth`, :mod:`femmelan.static`) take them from here and export them
under the same names; ``femmelan``'s parsers read them here, so that building the parser of
every command does not import the studies and analyses (about 60 ms of every process's start,
``femmelan run`` included; tests/test_architecture.py checks that a run leaves them unimported).
"""

from __future__ import annotations

__all__ = ["THRESHOLD_RANGE", "THRESHOLD_SCAN", "CHART", "WORST_MODES", "INFLUENCE_QUANTITIES"]

#: default amplitude range [m] and scan points of a threshold search (spacing 0.25 m)
THRESHOLD_RANGE = (0.25, 10.0)
THRESHOLD_SCAN = 40

#: defaults of the Floquet chart's parameters (amplitudes lo, hi, xtol in m; steps per period)
CHART = {"lo": 0.0, "hi": 10.0, "points": 41, "tol": 1e-6, "xtol": 1e-3, "steps": 128}

#: torsional modes spanning the initial data of the linear criterion's worst case (b)
WORST_MODES = 16

#: quantities an influence line can tabulate: name -> (key of the static summary, unit)
INFLUENCE_QUANTITIES = {
    "w_mid": ("w_mid", "m"), "w_max": ("w_max", "m"), "w_min": ("w_min", "m"),
    "theta_mid": ("theta_mid", "rad"), "theta_max": ("theta_max", "rad"), "theta_min": ("theta_min", "rad"),
    "theta_maxabs": ("theta_maxabs", "rad"),
    "tension_plus": ("tension_increment_plus", "N"), "tension_minus": ("tension_increment_minus", "N"),
    "h_min": ("h_min", "N/m"),
}
