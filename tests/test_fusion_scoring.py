"""Trajectory scoring (carfuse.fusion.scoring) against hand-computed cases.

References: the SE(2) alignment is exact for a rigid copy (Horn/Umeyama closed form,
tolerance 1e-12 = rounding of sums of O(100) terms of O(10)); RPE of a known drift is
computed by hand (scale error, yaw-rate bias); TUM lines are parsed as evo parses
them (whitespace-separated floats, ``#`` comments).
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pandas as pd
import pytest

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.scoring import (
    align_se2,
    ate,
    floor_ratios,
    rpe,
    score_estimate,
    single_source_baselines,
    tum_text,
    write_tum,
)


def _rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _lissajous(n=400):
    s = np.linspace(0.0, 2 * np.pi, n)
    return np.c_[10 * np.sin(s), 5 * np.sin(2 * s)]


def test_rigid_copy_aligns_to_zero_ate():
    """A rotated + translated copy: φ, t recovered, ATE 0 (to rounding), raw error large."""
    p = _lissajous()
    phi, t = -2.2, np.array([3.0, -7.5])
    q = p @ _rot(phi).T + t
    phi_hat, t_hat = align_se2(p, q)
    assert phi_hat == pytest.approx(phi, abs=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)
    a = ate(p, q)
    assert a["rmse_m"] < 1e-12 and a["max_m"] < 1e-12
    assert a["align_translation_m"] == pytest.approx(np.hypot(*t), abs=1e-12)
    assert np.sqrt(np.mean(np.sum((p - q) ** 2, axis=1))) > 5.0  # unaligned: far off


def test_ate_of_noisy_copy_is_the_noise():
    """White 2-D noise of std σ per axis on a rigid copy: ATE RMSE → σ√2.

    The alignment removes 3 of 2N degrees of freedom: E[ATE²] = 2σ²(1 − 3/(2N)); over
    N = 4000 samples the relative standard deviation of the RMSE is ≈ 1/(2√(2N)) = 0.6 %,
    so 3 % is 5 standard deviations.
    """
    rng = np.random.default_rng(13)
    p = _lissajous(4000)
    sigma = 0.2
    q = p @ _rot(0.7).T + [1.0, 2.0] + rng.normal(0.0, sigma, p.shape)
    expected = sigma * math.sqrt(2.0 * (1 - 3 / (2 * p.shape[0])))
    assert ate(p, q)["rmse_m"] == pytest.approx(expected, rel=0.03)


def test_rpe_scale_error():
    """Odometry 5 % long on a circle (R = 10 m): each 10 m pair is off by 5 % of its chord.

    Chord of a 10 m arc: 2R sin(5/R). The pair's end is the first 1 cm sample at ≥ 10 m
    of (chord-summed) path, so the arc is 10 to 10.01 m: 1e-3 relative on the chord.
    The heading is exact, so the rotation error is 0.
    """
    R = 10.0
    s = np.arange(0.0, 2 * np.pi * R, 0.01)
    ref = np.c_[R * np.sin(s / R), R * (1 - np.cos(s / R)), s / R]
    est = np.c_[1.05 * ref[:, :2], ref[:, 2]]
    r = rpe(est, ref, 10.0)
    assert r["pairs"] == pytest.approx(s.size - 1000, abs=1)
    assert r["trans_rmse_m"] == pytest.approx(0.05 * 2 * R * np.sin(5 / R), rel=1e-3)
    assert r["trans_rmse_per_m"] == pytest.approx(r["trans_rmse_m"] / 10.0)
    assert r["rot_rmse_rad"] < 1e-12


def test_rpe_yaw_rate_bias():
    """Gyro bias b at speed v on a straight line, positions exact, heading b t.

    Rotation: over Δ m the heading drifts by b Δ / v. Translation: the displacement d
    (|d| = Δ) seen in the estimate's body frame is turned by b tᵢ, so
    |trans E| = 2 Δ sin(b tᵢ / 2) (what evo reports too: RPE mixes heading into
    position).
    """
    v, b, dt = 2.0, 0.01, 0.01
    t = np.arange(0.0, 100.0, dt)
    ref = np.c_[v * t, 0 * t, 0 * t]
    est = np.c_[v * t, 0 * t, b * t]
    for delta in (10.0, 100.0):
        r = rpe(est, ref, delta)
        n = int(round((t[-1] - delta / v) / dt)) + 1  # start samples with Δ m ahead
        assert r["pairs"] == n
        assert r["rot_rmse_rad"] == pytest.approx(b * delta / v, rel=1e-6)
        ti = t[:n]
        trans = np.sqrt(np.mean((2 * delta * np.sin(b * ti / 2)) ** 2))
        assert r["trans_rmse_m"] == pytest.approx(trans, rel=1e-6)


def test_rpe_short_run_has_no_pairs():
    x = np.linspace(0.0, 5.0, 51)
    r = rpe(np.c_[x, 0 * x, 0 * x], np.c_[x, 0 * x, 0 * x], 10.0)
    assert r == {"pairs": 0}


def _frame(n=200, **over):
    t = np.linspace(0.0, 20.0, n)
    d = {
        "t": t,
        "x": 2.0 * t,
        "y": 0 * t,
        "theta": 0 * t,
        "truth_x": 2.0 * t,
        "truth_y": 0 * t,
        "truth_theta": 0 * t,
    }
    d.update(over)
    return pd.DataFrame(d)


def test_score_estimate_two_d_error_and_heading():
    """Offsets (3, 4) cm: 2-D error 5 cm; a heading offset wraps across ±π."""
    f = _frame()
    f["x"] += 0.03
    f["y"] += 0.04
    f["theta"] = np.pi - 0.01
    f["truth_theta"] = -np.pi + 0.01
    m = score_estimate(f, "kf_full", "fusion.r")
    assert m["fusion.r.kf_full.pos_err_2d_rms_m"] == pytest.approx(0.05, abs=1e-12)
    assert m["fusion.r.kf_full.pos_err_2d_max_m"] == pytest.approx(0.05, abs=1e-12)
    assert m["fusion.r.kf_full.heading_err_rms_rad"] == pytest.approx(0.02, abs=1e-12)
    assert m["fusion.r.kf_full.ate_rmse_m"] < 1e-9
    assert m["fusion.r.kf_full.rpe_10m_pairs"] > 0
    assert m["fusion.r.kf_full.rpe_100m_pairs"] == 0  # 40 m run
    assert "fusion.r.kf_full.rpe_100m_trans_rmse_m" not in m
    assert m["fusion.r.kf_full.scored_samples"] == 200


def test_score_estimate_position_only_and_heading_only():
    nan = np.full(200, np.nan)
    m = score_estimate(_frame(theta=nan), "accelerometer", "p")
    assert "p.accelerometer.pos_err_2d_rms_m" in m
    assert not any("heading" in k or "rpe" in k for k in m)
    m = score_estimate(_frame(x=nan, y=nan), "compass", "p")
    assert "p.compass.heading_err_rms_rad" in m
    assert not any("pos_err" in k or "ate" in k for k in m)


def test_score_estimate_counts_unscored_samples():
    """Samples without a reference are left out and counted, not scored as zero."""
    f = _frame()
    f.loc[:49, "truth_x"] = np.nan
    f.loc[50:, "x"] += 1.0
    m = score_estimate(f, "odometry", "p")
    assert m["p.odometry.scored_samples"] == 150
    assert m["p.odometry.pos_err_2d_rms_m"] == pytest.approx(1.0, abs=1e-12)


def test_single_source_baselines_circle():
    """Constant v and ω: the circle x = (v/ω) sin ωt, y = (v/ω)(1 − cos ωt).

    Error bounds: trapezoidal (b − a) h² max|ẍ'| / 12 = 20 · 1e-4 · v ω² / 12 = 8e-6 m,
    plus the linear interpolation onto t, h² max|ẍ| / 8 = 1e-4 · v ω / 8 = 1.25e-5 m:
    2.1e-5 m in all (3e-5 allows rounding).
    """
    tg = np.arange(0.0, 20.0 + 1e-9, 0.01)
    v, w, r = 2.0, 0.5, 0.05
    sig = {
        "gyro_z": pd.DataFrame({"t": tg, "value": np.full_like(tg, w)}),
        "tachometer": pd.DataFrame({"t": tg, "value": np.full_like(tg, v / r)}),
    }
    t = np.linspace(0.0, 20.0, 97)
    b = single_source_baselines(sig, t, r, (1.0, -1.0, 0.0))
    np.testing.assert_allclose(b["gyro_yaw"]["theta"], w * t, atol=1e-9)
    np.testing.assert_allclose(b["speed_gyro"]["x"], 1.0 + v / w * np.sin(w * t), atol=3e-5)
    np.testing.assert_allclose(b["speed_gyro"]["y"], -1.0 + v / w * (1 - np.cos(w * t)), atol=3e-5)
    assert b["gyro_yaw"]["x"].isna().all()
    assert single_source_baselines({"tachometer": sig["tachometer"]}, t, r, (0, 0, 0)) == {}


def test_single_source_baselines_refuse_an_empty_gyro():
    t = np.linspace(0.0, 1.0, 11)
    sig = {"gyro_z": pd.DataFrame({"t": t + 5.0, "value": 0 * t})}
    with pytest.raises(FusionInputError, match="gyro_z"):
        single_source_baselines(sig, t, 0.05, (0, 0, 0))


def test_floor_ratios_pick_the_best_of_each_side():
    m = {
        "f.odometry.heading_err_rms_rad": 0.4,
        "f.compass.heading_err_rms_rad": 0.2,
        "f.gyro_yaw.heading_err_rms_rad": 0.3,
        "f.kf_full.heading_err_rms_rad": 0.25,
        "f.rts.heading_err_rms_rad": 0.1,
        "f.odometry.pos_err_2d_rms_m": 3.0,
        "f.kf_full.pos_err_2d_rms_m": 6.0,
    }
    out = floor_ratios(m, "f", ["odometry", "compass", "gyro_yaw", "kf_full", "rts"])
    assert out["f.floors.heading_best_fused"] == "rts"
    assert out["f.floors.heading_best_single"] == "compass"
    assert out["f.floors.heading_ratio"] == pytest.approx(0.5)
    assert out["f.floors.pos_2d_ratio"] == pytest.approx(2.0)
    assert floor_ratios({"f.kf_full.pos_err_2d_rms_m": 1.0}, "f", ["kf_full"]) == {}


def test_tum_round_trip(tmp_path):
    """Eight columns, unit quaternions about z, yaw and time recovered; NaN rows dropped."""
    t = 1.7e9 + np.arange(5) * 0.048
    th = np.array([0.0, 1.0, -3.0, 3.1, np.nan])
    x, y = np.arange(5.0), -np.arange(5.0)
    p = tmp_path / "kf_full.tum"
    write_tum(p, t, x, y, th, comment="estimator kf_full\nrun paper")
    lines = p.read_text().splitlines()
    assert lines[:2] == ["# estimator kf_full", "# run paper"]
    # parsed as evo's file_interface.read_tum_trajectory_file does: csv rows split on
    # single spaces after dropping '#' lines, 8 entries each, no trailing delimiter
    with open(p) as fh:
        rows = list(csv.reader((ln for ln in fh if not ln.startswith("#")), delimiter=" "))
    assert rows and all(len(r) == 8 for r in rows)
    a = np.array(rows).astype(float)
    assert a.shape == (4, 8)
    np.testing.assert_allclose(a[:, 0], t[:4], atol=1e-9 * 1.7e9 * 1e-6)
    np.testing.assert_allclose(np.linalg.norm(a[:, 4:], axis=1), 1.0, atol=1e-9)
    np.testing.assert_array_equal(a[:, 3:6], 0.0)
    yaw = 2 * np.arctan2(a[:, 6], a[:, 7])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - th[:4]))), 0.0, atol=1e-8)
    assert tum_text(t[:0], x[:0], y[:0], th[:0]) == "\n"
