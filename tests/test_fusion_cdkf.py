"""Tests of the continuous–discrete Kalman filter, its discretisation and the RTS smoother."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.linalg import solve_discrete_are

from carfuse.fusion import synthetic
from carfuse.fusion.cdkf import (
    discretize,
    discretize_error_model,
    discretize_van_loan,
    rts_smooth,
    run_cdkf,
)
from carfuse.fusion.error_model import A_PATTERN, dense_from_values
from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.estimators import FusionConfig, build_error_problem
from carfuse.fusion.navigation import navigate
from carfuse.fusion.noise_model import NoiseModel
from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
from carfuse.model.vehicle import VehicleParams

T = 0.048
VP = VehicleParams()
SENSORS = synthetic.SENSORS


@pytest.fixture(scope="module")
def problem():
    sig = kinematic_log(VP, KinematicProfile(), 10.0, T, SENSORS, seed=3)
    nav = navigate(sig, VP, pose0=(0.0, 0.0, 0.0), vel0=(0.0, 0.0))
    noise = NoiseModel.from_sim_sensors(SENSORS, T, accel_bias_init_std=0.01)
    return build_error_problem(nav, VP, noise, FusionConfig())


def test_series_discretisation_matches_van_loan_expm():
    # Reference: scipy expm of Van Loan's block matrix; both exact to rounding (~1e-15
    # relative); the case h = 3 s exercises scaling and squaring.
    rng = np.random.default_rng(0)
    A = rng.normal(size=(11, 11)) * (rng.random((11, 11)) < 0.25)
    B = rng.normal(size=(11, 11))
    S = B @ B.T
    for h in (0.01, 0.048, 3.0):
        F, Q = discretize(A, S, h)
        Fr, Qr = discretize_van_loan(A, S, h)
        assert np.max(np.abs(F - Fr)) <= 1e-12 * np.max(np.abs(Fr))
        assert np.max(np.abs(Q - Qr)) <= 1e-12 * np.max(np.abs(Qr))


@pytest.mark.parametrize("h", [0.01, 0.048, 0.2])
@pytest.mark.parametrize("beta_a", [0.0, 0.3])
def test_closed_form_discretisation_matches_van_loan(problem, h, beta_a):
    # The filter's closed-form F and 6-point Gauss–Legendre Q for the error model against
    # Van Loan (expm). F is exact (rounding, 1e-15); Q's quadrature error is ≤ 1e-12
    # relative for βh ≤ 1 (here βh ≤ 0.93): bound 1e-11.
    S = problem.S.copy()
    S[6, 6] = S[7, 7] = 1e-5  # white accelerometer noise on δV as well
    for k in (0, 57, 133):
        v = problem.a_values[k].copy()
        v[14] = v[15] = -beta_a
        F, Q = discretize_error_model(v, S, h)
        Fr, Qr = discretize_van_loan(dense_from_values(v), S, h)
        assert np.max(np.abs(F - Fr)) <= 1e-13 * np.max(np.abs(Fr))
        d = np.sqrt(np.outer(np.diag(Qr), np.diag(Qr))) + 1e-300
        assert np.max(np.abs(Q - Qr) / d) <= 1e-11


def _filterpy_run(problem, Fs, Qs):
    n, m = 11, 3
    kf = KalmanFilter(dim_x=n, dim_z=m)
    kf.x = problem.x0.reshape(n, 1).copy()
    kf.P = problem.P0.copy()
    xs, Ps = [], []
    for k in range(problem.t.size):
        if k > 0:
            kf.predict(F=Fs[k - 1], Q=Qs[k - 1])
        y = problem.Y[k]
        ok = np.isfinite(y)
        if ok.any():
            # column vector measurement (filterpy 2.0 does not reshape z given H)
            kf.update(y[ok].reshape(-1, 1), R=np.diag(problem.r_diag[ok]), H=problem.C[ok])
        xs.append(kf.x.ravel().copy())
        Ps.append(kf.P.copy())
    return np.array(xs), np.array(Ps)


def test_filter_matches_filterpy_step_by_step_with_gaps(problem):
    # Independent implementation: filterpy KalmanFilter (joint Joseph update) with the
    # same F_k, Q_k, C, R. Gaps: all of y at steps 50–59 and y₃ alone at 100–119.
    pb = copy.deepcopy(problem)
    pb.Y[50:60] = np.nan
    pb.Y[100:120, 2] = np.nan
    A = dense_from_values(pb.a_values)
    Fs, Qs = [], []
    for k in range(1, pb.t.size):
        F, Q = discretize_van_loan(0.5 * (A[k - 1] + A[k]), pb.S, pb.t[k] - pb.t[k - 1])
        Fs.append(F)
        Qs.append(Q + np.diag(pb.qd_add[k - 1]))
    res = run_cdkf(
        pb.t, pb.a_values, A_PATTERN, pb.S, pb.C, pb.r_diag, pb.Y, pb.x0, pb.P0, qd_add=pb.qd_add
    )
    xs, Ps = _filterpy_run(pb, Fs, Qs)
    # Sequential scalar updates equal the joint update for diagonal R in exact
    # arithmetic; over 200 steps rounding stays below 1e-9 of the state's scale.
    scale_x = np.max(np.abs(xs), axis=0) + 1e-12
    assert np.max(np.abs(res.x_filt - xs) / scale_x) < 1e-8
    for k in range(0, pb.t.size, 7):
        d = np.sqrt(np.outer(np.diag(Ps[k]), np.diag(Ps[k]))) + 1e-30
        assert np.max(np.abs(res.P_filt[k] - Ps[k]) / d) < 1e-8
    assert np.all(res.nis_dof[50:60] == 0) and np.all(np.isnan(res.nis[50:60]))
    assert np.all(res.nis_dof[100:120] == 2)
    # gaps: the filtered estimate equals the prediction
    np.testing.assert_array_equal(res.x_filt[55], res.x_pred[55])
    np.testing.assert_allclose(res.F[10], Fs[10], rtol=0, atol=1e-13)


def test_covariance_converges_to_the_discrete_riccati_solution():
    # Time-invariant observable model (position–velocity–bias chain, 3 states, position
    # measured): the a-priori P converges to the DARE solution; after 3000 steps the
    # transient (spectral radius of the closed loop < 0.99) is below 1e-12 relative.
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -0.5]])
    S = np.diag([0.0, 1e-3, 1e-2])
    H = np.array([[1.0, 0.0, 0.0]])
    r = np.array([1e-2])
    N, h = 3000, 0.05
    t = np.arange(N) * h
    pattern = [(0, 1), (1, 2), (2, 2)]
    vals = np.tile([1.0, 1.0, -0.5], (N, 1))
    Y = np.random.default_rng(1).normal(size=(N, 1))
    res = run_cdkf(t, vals, pattern, S, H, r, Y, np.zeros(3), np.eye(3))
    F, Q = discretize_van_loan(A, S, h)
    P_are = solve_discrete_are(F.T, H.T, Q, np.diag(r))
    np.testing.assert_allclose(res.P_pred[-1], P_are, rtol=1e-9, atol=1e-14)


def test_averaging_A_over_the_interval_error_is_small(problem):
    # Stated error of the propagation: F from the interval-averaged A against the
    # product of 64 sub-steps with A interpolated linearly, on the kinematic run.
    # Measured 1e-5 (averaged; the commutator term h²/12·[A_k, A_k+1], driven by the
    # tachometer noise in A) vs 1.2e-3 (frozen at the start), on F entries of order
    # 0.05–1; the effect on a 0.01 rad heading error is 1e-7 m per step.
    A = dense_from_values(problem.a_values)
    worst_avg, worst_frozen = 0.0, 0.0
    for k in range(1, problem.t.size, 10):
        h = problem.t[k] - problem.t[k - 1]
        Fref = np.eye(11)
        for j in range(64):
            s = (j + 0.5) / 64
            Fj, _ = discretize(A[k - 1] * (1 - s) + A[k] * s, np.zeros((11, 11)), h / 64)
            Fref = Fj @ Fref
        Fa, _ = discretize(0.5 * (A[k - 1] + A[k]), np.zeros((11, 11)), h)
        Ff, _ = discretize(A[k - 1], np.zeros((11, 11)), h)
        worst_avg = max(worst_avg, np.max(np.abs(Fa - Fref)))
        worst_frozen = max(worst_frozen, np.max(np.abs(Ff - Fref)))
    assert worst_avg < 3e-5
    assert worst_frozen > 30 * worst_avg  # averaging is what makes it small
    assert worst_frozen < 1e-2


def test_rts_matches_filterpy_smoother(problem):
    # filterpy inverts the predicted P: start from a regular P0 so that it is defined
    P0 = problem.P0 + 1e-8 * np.eye(11)
    res = run_cdkf(
        problem.t,
        problem.a_values,
        A_PATTERN,
        problem.S,
        problem.C,
        problem.r_diag,
        problem.Y,
        problem.x0,
        P0,
        qd_add=problem.qd_add,
    )
    Qs = []
    A = dense_from_values(problem.a_values)
    for k in range(1, problem.t.size):
        _, Q = discretize(0.5 * (A[k - 1] + A[k]), problem.S, problem.t[k] - problem.t[k - 1])
        Qs.append(Q + np.diag(problem.qd_add[k - 1]))
    xs, Ps = rts_smooth(res)
    kf = KalmanFilter(dim_x=11, dim_z=3)
    # KalmanFilter.rts_smoother takes Fs[k+1], Qs[k+1] from k to k+1 (length N)
    Fs = np.concatenate([res.F[:1], res.F])
    Qa = np.concatenate([np.array(Qs[:1]), np.array(Qs)])
    xr, Pr, _, _ = kf.rts_smoother(res.x_filt[:, :, None], res.P_filt, Fs=Fs, Qs=Qa)
    scale_x = np.max(np.abs(xr[:, :, 0]), axis=0) + 1e-12
    assert np.max(np.abs(xs - xr[:, :, 0]) / scale_x) < 1e-7
    # smoothing never increases the variance
    assert np.all(np.einsum("kii->ki", Ps) <= np.einsum("kii->ki", res.P_filt) * (1 + 1e-9) + 1e-18)


def test_bad_inputs_are_named(problem):
    args = dict(
        t=problem.t,
        a_values=problem.a_values,
        pattern=A_PATTERN,
        S=problem.S,
        H=problem.C,
        r_diag=problem.r_diag,
        Y=problem.Y,
        x0=problem.x0,
        P0=problem.P0,
    )
    with pytest.raises(FusionInputError, match="r_diag"):
        run_cdkf(**{**args, "r_diag": np.zeros(3)})
    with pytest.raises(FusionInputError, match="Y"):
        run_cdkf(**{**args, "Y": problem.Y[:-1]})
    with pytest.raises(FusionInputError, match="strictly increasing"):
        run_cdkf(**{**args, "t": problem.t[::-1].copy()})
    with pytest.raises(FusionInputError, match="a_values"):
        bad = problem.a_values.copy()
        bad[3, 2] = np.inf
        run_cdkf(**{**args, "a_values": bad})


def test_nis_gate_rejects_outliers_and_counts_them():
    # A scalar random walk measured with unit noise; 5 samples carry a 20σ outlier. The
    # χ²₁ gate at 0.9999 (15.1) rejects each of them (20² ≫ 15.1) and, on 2000 clean
    # samples, expects 0.2 false rejections (P(≥ 3) ≈ 1e-3): at most 2 allowed.
    rng = np.random.default_rng(4)
    n = 2000
    t = np.arange(n) * 0.1
    y = rng.standard_normal(n)[:, None]
    bad = [100, 500, 900, 1300, 1700]
    y[bad, 0] += 20.0
    args = (t, np.zeros((n, 0)), [], np.array([[1e-4]]), np.eye(1), [1.0], y, [0.0], [[1.0]])
    res = run_cdkf(*args, nis_gate=0.9999)
    rej = np.flatnonzero(res.rejected)
    assert set(bad) <= set(rej) and len(rej) <= len(bad) + 2
    assert np.all(res.nis_dof[bad] == 0)  # a rejected sample is not an update
    off = run_cdkf(*args)  # gate off (the default of the kernel)
    assert off.rejected.sum() == 0 and np.abs(off.x_filt[101, 0]) > np.abs(res.x_filt[101, 0])
