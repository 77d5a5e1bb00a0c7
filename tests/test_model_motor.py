"""DC motor (10): the exact bench simulation against scipy's LTI simulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from carfuse.model.motor import MotorParams, simulate_bench_zoh, tf_coefficients
from carfuse.sim import build_profile, sample_times

M = MotorParams(R=1.0, L=1e-3, K_m=0.01, K_b=0.01, J=1e-5, K_f=1e-5, gear_ratio=10)


def test_bench_current_matches_transfer_function_10():
    """The simulated current equals the response of (10) computed by ``scipy.signal.lsim``.

    Reference: lsim of the transfer function (10) with a zero-order-held input
    (``interp=False``). Tolerance 1e-9 A (current scale ~1 A): both are exact ZOH
    discretisations; only the matrix-exponential rounding differs.
    """
    dt = 1e-4
    t = sample_times(0.5, dt)
    rng = np.random.default_rng(7)
    v = build_profile(
        [{"kind": "random_steps", "low": -2, "high": 2, "min_hold_s": 0.002, "max_hold_s": 0.05}],
        0.5,
        rng,
    )(t)
    i_sim, _ = simulate_bench_zoh(M, v, dt)
    c = tf_coefficients(M)
    _, i_ref, _ = signal.lsim((c["num"], c["den"]), v, t, interp=False)
    assert np.abs(i_sim).max() > 0.1
    np.testing.assert_allclose(i_sim, i_ref, atol=1e-9, rtol=0)


def test_monic_coefficients():
    """b1 = 1/L, a0 = (K_m K_b + R K_f)/(L J): hand-computed for the default drive motor."""
    c = tf_coefficients(M)
    assert c["b1"] == pytest.approx(1000.0, rel=1e-12)
    assert c["b0"] == pytest.approx(1e-5 / (1e-3 * 1e-5), rel=1e-12)  # 1000
    assert c["a1"] == pytest.approx(1.0 / 1e-3 + 1e-5 / 1e-5, rel=1e-12)  # 1001
    assert c["a0"] == pytest.approx((1e-4 + 1e-5) / 1e-8, rel=1e-12)  # 11000


def test_bad_motor_parameter_is_named():
    with pytest.raises(ValueError, match="MotorParams.L"):
        MotorParams(R=1.0, L=0.0, K_m=0.01, K_b=0.01, J=1e-5, K_f=0.0)
