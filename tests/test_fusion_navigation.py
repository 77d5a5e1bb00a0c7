"""Tests of the single-sensor navigations: odometry (1)–(3), accelerometer (21), compass."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.navigation import align_signals, navigate, wrap_angle
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
NOISE_FREE = {
    "accelerometer": {"white_std": 0.0, "bias_rw_density": 0.0, "bias_init": {"x": 0.0, "y": 0.0}},
    "tachometer": {"a": 0.8, "k2": 0.0, "reference_dt_s": 0.048},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.0},
    "potentiometer": {"white_std": 0.0},
}


@pytest.fixture(scope="module")
def clean():
    return kinematic_log(VP, KinematicProfile(), 20.0, T, NOISE_FREE, seed=0, fine_dt=5e-4)


def _errors(sig, method):
    nav = navigate(sig, VP, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0), method=method)
    tx, ty, tt = (sig[k]["value"].to_numpy() for k in ("truth_x", "truth_y", "truth_theta"))
    return (
        max(np.max(np.abs(nav.x_o - tx)), np.max(np.abs(nav.y_o - ty))),
        np.max(np.abs(nav.theta_o - tt)),
        max(np.max(np.abs(nav.x_a - tx)), np.max(np.abs(nav.y_a - ty))),
    )


def test_spline_integration_error_is_negligible(clean):
    # Noise-free sensors on a smooth 20 s run (~25 m travelled): what is left is pure
    # integration error. Measured: spline 1e-8 m / 3e-9 rad (O(T⁴)), trapezoid 5e-4 m /
    # 1e-4 rad odometry and 1.2e-3 m accelerometer, Euler 5e-2 m / 1.7e-2 rad (the
    # notes' "0.01 rad / 0.16 m"). Bounds: 1e-6 m, 1e-7 rad for the spline (100×
    # margin, still 100× below the fused errors' 1e-2 m scale) and the ordering.
    pos_s, th_s, acc_s = _errors(clean, "spline")
    pos_t, th_t, acc_t = _errors(clean, "trapezoid")
    pos_e, th_e, _ = _errors(clean, "euler")
    assert pos_s < 1e-6 and th_s < 1e-7 and acc_s < 1e-6
    assert pos_t > 100 * pos_s and acc_t > 100 * acc_s
    assert th_e > 10 * th_t and pos_e > 10 * pos_t


def test_compass_heading_and_wrapping():
    t = np.arange(200) * T
    th = 0.05 * t * 40  # turns through +π several times
    wrapped = wrap_angle(th)
    sig = {
        "compass": pd.DataFrame({"t": t, "value": wrapped}),
        "tachometer": pd.DataFrame({"t": t, "value": np.zeros_like(t)}),
    }
    _, v, gaps = align_signals(sig, ("compass",), "tachometer")
    np.testing.assert_allclose(v["compass"], th - th[0] + wrapped[0], atol=1e-12)
    assert not gaps["compass"].any()
    assert np.all(wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi])) == -np.pi)


def test_alignment_interpolates_and_flags_gaps():
    t = np.arange(100) * T
    tach = pd.DataFrame({"t": t, "value": np.sin(t)})
    ts = t[:80:2] + 0.01  # every other grid instant, 10 ms late, ending at 3.754 s
    shifted = pd.DataFrame({"t": ts, "value": np.cos(ts)})
    holes = pd.DataFrame({"t": t, "value": np.where((t > 1.0) & (t < 1.5), np.nan, t)})
    grid, v, gaps = align_signals({"tachometer": tach, "a": shifted, "b": holes}, ("a", "b"))
    np.testing.assert_array_equal(grid, t)
    # linear interpolation of cos at 96 ms spacing: error ≤ h²/8 ≈ 1.2e-3
    inside = (grid > shifted["t"].iloc[0]) & (grid < shifted["t"].iloc[-1])
    assert np.max(np.abs(v["a"][inside] - np.cos(grid[inside]))) < 1.5e-3
    # a grid point is a gap when the nearest sample is > half its period (48 ms) away:
    # inside the signal's span never (≤ 48 ms by construction), after its end yes
    assert not gaps["a"][grid < ts[-1]].any()
    np.testing.assert_array_equal(gaps["a"], grid > ts[-1] + 0.048)
    np.testing.assert_array_equal(gaps["b"], (t > 1.0) & (t < 1.5))
    np.testing.assert_allclose(v["b"], t)  # filled by interpolation across the hole


def test_measurement_gaps_follow_the_sensors(clean):
    sig = dict(clean)
    tach = sig["tachometer"].copy()
    tach.loc[50:59, "value"] = np.nan
    sig["tachometer"] = tach
    nav = navigate(sig, VP, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0))
    y = nav.measurements()
    assert np.all(np.isnan(y[50:60])) and np.all(np.isfinite(y[:50]))
    assert np.all(np.isfinite(nav.x_o))


def test_bad_signals_are_named(clean):
    sig = {k: v for k, v in clean.items() if k != "compass"}
    with pytest.raises(FusionInputError, match="compass"):
        navigate(sig, VP)
    sig = dict(clean)
    sig["accel_x"] = sig["accel_x"].iloc[::-1].reset_index(drop=True)
    with pytest.raises(FusionInputError, match="accel_x.*increasing"):
        navigate(sig, VP)
    with pytest.raises(FusionInputError, match="method"):
        navigate(clean, VP, method="rk45")
    with pytest.raises(FusionInputError, match="prefilter returned"):
        navigate(clean, VP, prefilter=lambda t, ax, ay: (ax[:-1], ay))


def test_cumulative_integral_equals_the_splines_evaluation_to_the_last_bit():
    """:func:`cumulative_integral` (the compiled spline arithmetic of
    :mod:`carfuse.fusion.spline_integral`, and the coefficient read-out of its scipy
    fallback); reference: ``CubicSpline(t, f).antiderivative()(t)`` (the former code),
    equal to the last bit (sign of zeros included) on 1-D and (N, R) samples, N from 4
    (the smallest not-a-knot system) to 3,000, even and uneven steps, magnitudes
    1e-8–1e4, all-zero and negative-zero inputs."""
    from scipy.interpolate import CubicSpline

    from carfuse.fusion import navigation
    from carfuse.fusion.spline_integral import cumulative_spline_integral

    rng = np.random.default_rng(11)
    for trial in range(16):
        n = 4 if trial == 0 else int(rng.integers(4, 3000))
        t = np.cumsum(rng.uniform(1e-3, 0.1, n)) if trial % 3 else np.linspace(0.0, 20.0, n)
        f = rng.normal(size=(n, 3)) if trial % 2 else rng.normal(size=n)
        f = f * 10.0 ** rng.uniform(-8, 4)
        if trial == 4:
            f[:] = -0.0
        ref = CubicSpline(t, f).antiderivative()(t) - 0.0
        assert cumulative_spline_integral(t, f) is not None  # the compiled path
        for got in (navigation.cumulative_integral(t, f), _scipy_fallback(t, f)):
            np.testing.assert_array_equal(got, ref)
            np.testing.assert_array_equal(np.signbit(got), np.signbit(ref))


def _scipy_fallback(t, f):
    """:func:`cumulative_integral` with the compiled path switched off."""
    from carfuse.fusion import navigation

    keep = navigation.cumulative_spline_integral
    navigation.cumulative_spline_integral = lambda t, f: None
    try:
        return navigation.cumulative_integral(t, f)
    finally:
        navigation.cumulative_spline_integral = keep


def test_cumulative_integral_leaves_non_finite_samples_to_scipy():
    """A NaN sample: the compiled path declines and scipy's own error comes through,
    as before."""
    from carfuse.fusion.navigation import cumulative_integral
    from carfuse.fusion.spline_integral import cumulative_spline_integral

    t = np.arange(6.0)
    f = np.arange(6.0)
    f[2] = np.nan
    assert cumulative_spline_integral(t, f) is None
    with pytest.raises(ValueError, match="finite"):
        cumulative_integral(t, f)
