"""``spline_values`` against ``scipy.interpolate.CubicSpline(t, f)(x)``, bit for bit.

Reference: scipy's own spline (not-a-knot) and evaluation, which the compiled path
claims to reproduce operation by operation (:mod:`carfuse.fusion.spline_integral`);
tolerance: none (``array_equal`` and the sign bits of the results), on seeded random
knots, values of magnitudes 1e-5 to 1e5, points on fine grids, at the knots and
outside the knots (extrapolation).
"""

import numpy as np
from scipy.interpolate import CubicSpline

from carfuse.fusion.navigation import _fine_grid, _spline_at
from carfuse.fusion.spline_integral import spline_values


def test_spline_values_equal_scipy_bit_for_bit():
    rng = np.random.default_rng(20261220)
    for trial in range(60):
        n = int(rng.integers(4, 40))
        t = np.cumsum(rng.uniform(1e-3, 1.0, n)) + 100.0 * rng.normal()
        f = rng.standard_normal((n, int(rng.integers(1, 4)))) * 10.0 ** rng.uniform(-5, 5)
        if trial % 3 == 0:
            f = f[:, 0]
        x = np.concatenate(
            [_fine_grid(t, int(rng.integers(1, 9))), rng.uniform(t[0] - 1, t[-1] + 1, 15), t]
        )
        ref = CubicSpline(t, f)(x)
        got = spline_values(t, f, x)
        assert got.shape == ref.shape
        assert np.array_equal(got, ref)
        assert np.array_equal(np.signbit(got), np.signbit(ref))


def test_spline_values_declines_what_it_does_not_cover():
    t = np.arange(6.0)
    f = np.sin(t)
    assert spline_values(t[:3], f[:3], t[:3]) is None  # N < 4
    g = f.copy()
    g[2] = np.nan
    assert spline_values(t, g, t) is None  # a non-finite sample
    assert spline_values(t, f, np.array([np.nan])) is None  # a non-finite point
    assert spline_values(t[::-1], f, t) is None  # knots not increasing
    # the navigation's helper then falls back to scipy itself (its 3-point parabola)
    x = np.linspace(0.0, 2.0, 7)
    assert np.array_equal(_spline_at(t[:3], f[:3], x), CubicSpline(t[:3], f[:3])(x))
