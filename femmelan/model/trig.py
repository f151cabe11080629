"""``cos θ`` and ``sin θ`` together, in a form the compiler vectorises (numba).

libm's ``cos`` and ``sin`` are calls that a loop over the elements cannot vectorise: in the
cables' point pass they cost about 19 ns per quadrature point (4 per element, every
iteration).  :func:`sincos` is the classical construction: Cody–Waite reduction by π/2 in
four parts (fdlibm's constants), fdlibm's minimax polynomials of degree 13 and 14 on
[−π/4, π/4], the quadrant chosen by selects instead of branches, which LLVM turns into
vector code: about 3 ns per point.

Accuracy against long-double evaluations (tests/test_trig.py, random angles and the
multiples of π/2): within 0.57 ulp for |θ| ≤ 0.3 rad (the same bits as libm's in 99 % of
the points), 1.5 ulp up to 100 rad, 2.3 ulp up to 1e5 rad (the test's range; 2.4 ulp up to
1e6 rad, measured the same way once).  Results therefore differ from libm's at round-off.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["sincos"]

# π/2 = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_3T (fdlibm's pio2_1, pio2_2, pio2_3, pio2_3t): the first three
# have 33 significant bits, so that their products with k are exact for |k| < 2^20 (|x| up to 1.6e6 rad)
_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
# fdlibm's __kernel_sin and __kernel_cos coefficients on [−π/4, π/4]
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@nb.njit(cache=True, inline="always")
def sincos(x):
    """``(cos x, sin x)`` [x in rad]: ``x = k π/2 + r`` with ``|r| ≤ π/4``, ``sin r`` and
    ``cos r`` by their minimax polynomials, then the quadrant ``k mod 4`` by selects
    (no branch, no integer conversion: vectorisable).  NaN and ±inf give NaN."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = (((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3) - k * _PIO2_3T
    z = r * r
    s_r = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c_r = 1.0 - (0.5 * z - z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6))))))
    half = 0.5 * k
    odd = half != np.floor(half)  # k odd: sin and cos swap
    quadrant = k - 4.0 * np.floor(0.25 * k)  # k mod 4 in {0, 1, 2, 3}
    s = c_r if odd else s_r
    c = s_r if odd else c_r
    s = -s if quadrant >= 2.0 else s
    c = -c if (quadrant == 1.0 or quadrant == 2.0) else c
    return c, s
