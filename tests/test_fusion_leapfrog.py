"""The leapfrog mechanisation and its exact discrete error block (carfuse.fusion.leapfrog)."""

from __future__ import annotations

import doctest

import numpy as np
import pytest

from carfuse.fusion import leapfrog as lf
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.navigation import mechanise_accelerometer

T = 0.048
IP, IV = (4, 5), (6, 7)


def _jittered_times(rng, n):
    """Sample times with +-20 % jitter around T (a real log's timestamps)."""
    return np.concatenate([[0.0], np.cumsum(T * rng.uniform(0.8, 1.2, n - 1))])


def test_sample_noise_enters_the_velocity_once_with_the_block_covariance():
    """Reference: the block of accel_block, Q_VV = tau^2 W. A log of pure white noise
    (r_x != r_y, heading 0.7 rad) through the leapfrog: the velocity steps
    dV_k = V_{k+1/2} - V_{k-1/2} normalised by tau_k have the covariance W within
    4 sqrt(2/n) relative (the sampling std of a variance estimate over n = 40000 steps)
    and lag-1 correlation within 4/sqrt(n) of 0. The trapezoid, whose MA(1) noise the
    continuous model misreads, shows 0.5 (the test can fail)."""
    rng = np.random.default_rng(11)
    n = 40_001
    t = _jittered_times(rng, n)
    rx, ry, th = 0.003**2, 0.005**2, 0.7
    ax, ay = np.sqrt(rx) * rng.standard_normal(n), np.sqrt(ry) * rng.standard_normal(n)
    _, _, vx, vy = mechanise_accelerometer(t, ax, ay, np.full(n, th), method="leapfrog")
    tau = lf.leapfrog_weights(t)[:-1]
    dv = np.column_stack([np.diff(vx), np.diff(vy)]) / tau[:, None]
    c, s = np.cos(th), np.sin(th)
    W = np.array(
        [[c * c * rx + s * s * ry, c * s * (rx - ry)], [c * s * (rx - ry), s * s * rx + c * c * ry]]
    )
    C = np.cov(dv.T)
    tol = 4 * np.sqrt(2 / dv.shape[0])
    assert np.allclose(np.diag(C), np.diag(W), rtol=tol)
    assert abs(C[0, 1] - W[0, 1]) <= tol * np.sqrt(W[0, 0] * W[1, 1])
    for a in dv.T:
        assert abs(np.corrcoef(a[1:], a[:-1])[0, 1]) < 4 / np.sqrt(a.size)
    _, _, vxt, _ = mechanise_accelerometer(t, ax, ay, np.full(n, th), method="trapezoid")
    d = np.diff(vxt)
    assert np.corrcoef(d[1:], d[:-1])[0, 1] == pytest.approx(0.5, abs=0.02)


def test_block_propagates_bias_and_heading_errors_exactly():
    """Reference: the mechanisation itself. A constant body bias b and a small heading
    error e (1e-7 rad: the rotation's second-order term is then ~1e-14 of it) perturb the
    leapfrog's X_a, V; the perturbation must follow delta_{k+1} = F_k delta_k of
    accel_block with J_k = [R(theta_k), R'(theta_k) a_k] to 1e-9 relative."""
    rng = np.random.default_rng(5)
    n = 400
    t = _jittered_times(rng, n)
    th = 0.3 + 0.5 * np.sin(0.4 * t)
    ax, ay = np.cos(0.7 * t), 0.5 * np.sin(1.1 * t)
    b, e = np.array([0.02, -0.01]), 1e-7
    nav0 = mechanise_accelerometer(t, ax, ay, th, method="leapfrog")
    nav1 = mechanise_accelerometer(t, ax + b[0], ay + b[1], th + e, method="leapfrog")
    d = np.column_stack([a1 - a0 for a0, a1 in zip(nav0, nav1, strict=True)])  # X, Y, Vx, Vy
    # state: 4 Xa, 5 Ya, 6 Vx, 7 Vy, 8 bx, 9 by, 10 theta_c (the paper's indices)
    n_s = 11
    x = np.zeros((n, n_s))
    x[:, 4:8] = d
    x[:, 8], x[:, 9], x[:, 10] = b[0], b[1], e
    A = np.zeros((n, n_s, n_s))
    c, s = np.cos(th), np.sin(th)
    A[:, 6, 8], A[:, 6, 9], A[:, 7, 8], A[:, 7, 9] = c, -s, s, c
    A[:, 6, 10], A[:, 7, 10] = -s * ax - c * ay, c * ax - s * ay
    F = np.tile(np.eye(n_s), (n - 1, 1, 1))
    Q = np.zeros_like(F)
    lf.accel_block(F, Q, t, A, th, (1e-6, 2e-6), IP, IV)
    pred = np.einsum("kij,kj->ki", F, x[:-1])[:, 4:8]
    scale = np.max(np.abs(d))
    assert np.max(np.abs(pred - x[1:, 4:8])) < 1e-9 * scale
    # no cross-covariance between the accelerometer block and the other states
    assert np.all(Q[:, 4:8, 8:] == 0) and np.all(Q[:, 8:, 4:8] == 0)
    h, tau = np.diff(t), lf.leapfrog_weights(t)[:-1]
    assert np.allclose(Q[:, 6, 4], h * tau**2 * Q[:, 6, 6] / tau**2)


def test_bad_input_and_doctests():
    with pytest.raises(FusionInputError, match="at least 2"):
        lf.leapfrog_weights([0.0])
    assert doctest.testmod(lf).failed == 0


def test_problem_discrete_changes_only_the_accelerometer_block():
    """Reference: the continuous model's own discretisation. On an 8 s kinematic log,
    the leapfrog problem's F, Q equal discretize_error_model_sequence outside the rows
    and columns of X_a, Y_a, V_xa, V_ya (bit for bit), and both filters run on it (the
    observable filter through O^T F O, exact since F keeps the position sums)."""
    from carfuse.fusion import estimators as E
    from carfuse.fusion.cdkf import discretize_error_model_sequence
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
    from carfuse.model.vehicle import VehicleParams

    sensors = {
        "accelerometer": {
            "white_std": 0.003,
            "bias_rw_density": 5e-5,
            "bias_init": {"x": 0.0, "y": 0.0},
        },
        "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": T},
        "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
        "potentiometer": {"white_std": 0.0},
    }
    vp = VehicleParams()
    log = kinematic_log(vp, KinematicProfile(), 8.0, T, sensors, seed=3)
    noise = NoiseModel.from_sim_sensors(sensors, T)
    cfg = E.FusionConfig(estimators=("kf_full", "kf_observable"), accel_method="leapfrog")
    nav = E._navigate(log, vp, cfg)
    prob = E.build_error_problem(nav, vp, noise, cfg)
    F, Q = prob.discrete(cfg.average_A)
    F0, Q0 = discretize_error_model_sequence(
        prob.t, prob.a_values, prob.S, prob.qd_add, cfg.average_A, prob.odometry_model
    )
    rest = [i for i in range(11) if i not in (*IP, *IV)]
    assert np.array_equal(F[:, rest][:, :, rest], F0[:, rest][:, :, rest])
    assert np.array_equal(Q[:, rest][:, :, rest], Q0[:, rest][:, :, rest])
    assert not np.allclose(Q[:, 4:8, 4:8], Q0[:, 4:8, 4:8])
    _, metrics, _ = E.run_estimators(log, vp, noise, cfg)
    for name in ("kf_full", "kf_observable"):
        assert np.isfinite(metrics[f"fusion.{name}.pos_err_x_max_m"])
