"""The gyro bias from the still segments (carfuse.fusion.gyro_bias) and the gap noise's
spread over a gap's intervals (carfuse.fusion.estimators._spread_over_gaps)."""

import numpy as np
import pandas as pd
import pytest

from carfuse.errors import CarfuseError
from carfuse.fusion.estimators import FusionConfig, _spread_over_gaps
from carfuse.fusion.gyro_bias import still_gyro_bias

DT = 0.02  # [s] 50 Hz, the order of the F1TENTH IMU's rate
BIAS = -0.007  # [rad/s] the F1TENTH gyro's bias at rest (DS2's end)
WHITE_STD = 1.5e-3  # [rad/s] its white noise per sample (noise/gyro_z.json: 2.1e-6 rad²/s²)


def _log(rng, still, turn=None):
    """Tachometer 0 where ``still``, else 30 rad/s; gyro = BIAS + white + a yaw rate
    (0.5 rad/s driving, ``turn`` where the wheels stand still but the car turns)."""
    t = np.arange(0.0, 30.0, DT)
    st = still(t)
    rate = np.where(st, 0.0, 0.5)
    if turn is not None:
        rate = np.where(turn(t), 0.3, rate)
    gyro = BIAS + rate + WHITE_STD * rng.standard_normal(t.size)
    return {
        "tachometer": pd.DataFrame({"t": t, "value": np.where(st, 0.0, 30.0)}),
        "gyro_z": pd.DataFrame({"t": t, "value": gyro}),
    }


def test_still_bias_recovers_the_bias_and_rejects_a_turning_segment():
    # three still segments of 1 s (50 samples each) and one of 1 s where the car turns
    # at 0.3 rad/s with its wheels stopped (a slide): that one is 0.3 / (1.5e-3/sqrt(50))
    # = 1400 sigma off, far beyond the gate's chi2_1(0.9999) = 15.1
    rng = np.random.default_rng(7)

    def still(t):
        return (t < 1) | ((t > 10) & (t < 11)) | ((t > 20) & (t < 21)) | ((t > 25) & (t < 26))

    b = still_gyro_bias(
        _log(rng, still, lambda t: (t > 25) & (t < 26)), 0.01, WHITE_STD**2, 0.05**2, 0.9999
    )
    assert (b.used, b.rejected) == (3, 1)
    # the pooled mean of 150 white samples: std 1.5e-3 / sqrt(150) = 1.2e-4 rad/s; the
    # returned std includes the estimated tau, so a 4-sigma bound on it fails 6e-5 of
    # the time for a correct estimator
    assert abs(b.mean - BIAS) < 4.0 * np.sqrt(b.var)
    assert np.sqrt(b.var) < 1e-3  # 50x tighter than the declared 0.05 rad/s prior


def test_without_a_gate_the_slide_pulls_the_estimate_but_its_scatter_weights_it_down():
    rng = np.random.default_rng(8)

    def still(t):
        return (t < 1) | ((t > 25) & (t < 26))

    b = still_gyro_bias(
        _log(rng, still, lambda t: (t > 25) & (t < 26)), 0.01, WHITE_STD**2, 0.05**2, 1.0
    )
    assert (b.used, b.rejected) == (2, 0)
    # tau^2 takes up the disagreement: the prior std grows to the segments' spread
    assert b.tau2 > 0.1**2


def test_no_still_segment_keeps_the_declared_prior():
    rng = np.random.default_rng(9)
    b = still_gyro_bias(_log(rng, lambda t: t < 0), 0.01, WHITE_STD**2, 0.05**2, 0.9999)
    assert (b.mean, b.var, b.used) == (0.0, 0.05**2, 0)


def test_bad_settings_name_the_key():
    with pytest.raises(CarfuseError, match="still_wheel_rate_rad_s"):
        FusionConfig(still_wheel_rate_rad_s=-1.0)
    with pytest.raises(CarfuseError, match="still_wheel_rate_rad_s"):
        still_gyro_bias({}, float("nan"), 1e-6, 1e-4)


def test_gap_noise_is_the_gaps_total_whatever_its_intervals():
    # two gaps of 1.0 s and 0.3 s split into 10 and 3 intervals of 0.1 s: each gap's
    # intervals add up to total(H) exactly (float sums), spread in proportion to h
    h = np.full(20, 0.1)
    mask = np.zeros(20, bool)
    mask[2:12] = True
    mask[15:18] = True
    q = _spread_over_gaps(mask, h, lambda H: H**2)
    assert q.shape == (13,)
    assert np.isclose(q[:10].sum(), 1.0**2) and np.isclose(q[10:].sum(), 0.3**2)
    assert np.allclose(q[:10], 0.1)
