"""The kernels' vectorisable ``sincos`` against independent evaluations of cos and sin."""

import math

import numba as nb
import numpy as np
import pytest

from femmelan.model.trig import sincos

#: x87 extended precision (64-bit significand) where numpy has it: a reference 11 bits finer
EXTENDED = np.finfo(np.longdouble).nmant >= 63


@nb.njit(cache=True)
def _table(x, c, s):
    for i in range(x.size):  # the loop form of the kernels (vectorised)
        c[i], s[i] = sincos(x[i])


def _ulps(value, exact):
    """|value − exact| in units of the last place of ``exact`` rounded to double."""
    return np.abs((value - exact) / np.spacing(np.abs(exact.astype(float)))).astype(float)


@pytest.mark.parametrize("bound, ulps", [(1e-6, 0.5), (0.3, 0.75), (math.pi, 2.0), (100.0, 2.0), (1e5, 3.0)])
def test_sincos_is_within_ulps_of_the_exact_values(bound, ulps):
    """Random angles and the multiples of π/2 (where cos or sin vanish: the range reduction's
    hard case) up to ``bound`` rad: within ``ulps`` of long-double evaluations (libm's own,
    0.5 ulp more, where numpy has no extended type)."""
    rng = np.random.default_rng(7)
    k = np.arange(-min(int(bound / (math.pi / 2)), 1000), min(int(bound / (math.pi / 2)), 1000) + 1)
    x = np.concatenate([rng.uniform(-bound, bound, 200_000), k * (math.pi / 2)])
    c, s = np.empty_like(x), np.empty_like(x)
    _table(x, c, s)
    if EXTENDED:
        c_exact, s_exact = np.cos(x.astype(np.longdouble)), np.sin(x.astype(np.longdouble))
    else:
        c_exact, s_exact = np.cos(x), np.sin(x)
        ulps += 0.5
    assert _ulps(c, c_exact).max() <= ulps
    assert _ulps(s, s_exact).max() <= ulps


def test_sincos_of_special_values():
    """cos 0 = 1 and sin x = x below 1e-8 exactly (as libm); NaN and ±inf give NaN, not a
    number that a failing Newton step would carry on with."""
    x = np.array([0.0, -0.0, 5e-324, 1e-300, -1e-9, np.nan, np.inf, -np.inf])
    c, s = np.empty_like(x), np.empty_like(x)
    _table(x, c, s)
    np.testing.assert_array_equal(c[:5], 1.0)
    np.testing.assert_array_equal(s[:5], x[:5])
    assert np.all(np.isnan(c[5:])) and np.all(np.isnan(s[5:]))
