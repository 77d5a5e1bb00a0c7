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


class _StopGoProfile:
    """Wheel rate 0 for the first and last 2 s (the car at rest), a smooth start and
    stop over 1 s, laps of a circuit in between: a steady steering angle D0 with a weave
    D (KinematicProfile's interface)."""

    def __init__(self, duration, W=20.0, D0=0.15, D=0.1, P_d=8.0):
        self.T, self.W, self.D0, self.D, self.P_d = duration, W, D0, D, P_d

    def _window(self, t):
        up = np.clip(t - 2.0, 0.0, 1.0)
        down = np.clip(self.T - 2.0 - t, 0.0, 1.0)
        s = 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))
        ds = 0.5 * np.pi * np.sin(np.pi * np.minimum(up, down))
        ds = np.where(
            (up > 0) & (up < 1) & (up <= down), ds, np.where((down > 0) & (down < 1), -ds, 0)
        )
        return s, ds

    def omega(self, t):
        t = np.asarray(t, float)
        s, ds = self._window(t)
        return self.W * s, self.W * ds

    def delta(self, t):
        t = np.asarray(t, float)
        k = 2 * np.pi / self.P_d
        return self.D0 + self.D * np.sin(k * t), self.D * k * np.cos(k * t)


def _shared_gyro_log(seed, duration=40.0, dt=0.04, compass_scale=0.05):
    """A log whose compass is the IMU's own yaw: the same biased gyro integrated with a
    5 % scale error (the F1TENTH's IMU yaw runs 6-7 % fast against its gyro), a
    tachometer that reads exactly 0 at rest (a VESC), the steering exact."""
    from scipy.integrate import cumulative_trapezoid

    from carfuse.fusion.synthetic import kinematic_truth
    from carfuse.model.vehicle import VehicleParams

    rng = np.random.default_rng(seed)
    vp = VehicleParams()
    tr = kinematic_truth(vp, _StopGoProfile(duration), duration, dt)
    t, n = tr["t"], tr["t"].size
    gyro = tr["yaw_rate"] + BIAS + WHITE_STD * rng.standard_normal(n)
    moving = tr["omega1"] > 0
    tach = np.where(moving, tr["omega1"] + 0.1 * rng.standard_normal(n), 0.0)
    compass = tr["theta"][0] + (1 + compass_scale) * cumulative_trapezoid(gyro, t, initial=0.0)
    vals = {
        "accel_x": tr["accel_x"] + 0.05 * rng.standard_normal(n),
        "accel_y": tr["accel_y"] + 0.05 * rng.standard_normal(n),
        "tachometer": tach,
        "potentiometer": tr["delta"],
        "compass": compass,
        "gyro_z": gyro,
        **{f"truth_{k}": tr[k] for k in ("x", "y", "theta")},
    }
    return vp, {k: pd.DataFrame({"t": t, "value": v}) for k, v in vals.items()}


def test_a_compass_that_shares_the_gyro_no_longer_drags_the_fused_heading():
    # Reference: the odometry with the gyro's heading and the gyro yaw (the same gyro,
    # integrated as is) and the gyro bias BIAS drawn into the log; 17.4 rad turned in
    # 40 s, so the compass's 5 % scale drifts 0.87 rad. With the still parts (2 s at
    # each end) the bias is pinned (its std 1.6e-4 rad/s against the declared 0.05) and
    # the fused heading must be no worse than the same gyro alone. Measured, seeds 3/4/5:
    # kf_full heading RMS 0.104/0.093/0.117 rad without the still parts, 0.077/0.065/
    # 0.090 with them, the odometry and the gyro yaw 0.160-0.162 (the bias's drift).
    from carfuse.fusion.estimators import run_estimators
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.scoring import score_run

    vp, sig = _shared_gyro_log(seed=3)
    sensors = {
        "accelerometer": {
            "white_std": 0.05,
            "bias_rw_density": 1e-4,
            "bias_init": {"x": 0.0, "y": 0.0},
        },
        "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
        "compass": {"beta_per_s": 0.05, "stationary_std": 0.05},
        "potentiometer": {"white_std": 0.0},
        "gyro": {"white_std": WHITE_STD, "bias_rw_density": 0.0, "bias_init": 0.05},
    }
    noise = NoiseModel.from_sim_sensors(sensors, 0.04)
    base = {
        "observability": False,
        "estimators": ("odometry", "compass", "kf_full", "rts"),
        "initial_state": "log",
        "start_position": "reference",
    }
    out = {}
    for name, extra in (("off", {}), ("on", {"still_wheel_rate_rad_s": 0.01})):
        est, m, rep = run_estimators(sig, vp, noise, {**base, **extra})
        m.update(score_run(est, sig, vp.r, "fusion"))
        out[name] = (m, rep)
    m_on, rep_on = out["on"]
    b = rep_on["gyro_bias"]
    assert b.used == 2 and abs(b.mean - BIAS) < 4.0 * np.sqrt(b.var), b
    odo = m_on["fusion.odometry.heading_err_rms_rad"]
    gyro_yaw = m_on["fusion.gyro_yaw.heading_err_rms_rad"]
    kf_on = m_on["fusion.kf_full.heading_err_rms_rad"]
    kf_off = out["off"][0]["fusion.kf_full.heading_err_rms_rad"]
    assert kf_on <= min(odo, gyro_yaw), (kf_on, odo, gyro_yaw)
    assert kf_on < kf_off, (kf_on, kf_off)
    assert m_on["fusion.floors.heading_ratio"] <= 1.0
