"""The sampled accelerometer noise (carfuse.fusion.sampled_accel, accel_noise: sampled)."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.fusion import sampled_accel as sa
from carfuse.fusion.cdkf import discretize_error_model_sequence
from carfuse.fusion.error_model import IVX, IVY, IX_A, IY_A, build_model
from carfuse.fusion.errors import FusionConfigError, FusionInputError
from carfuse.fusion.estimators import FusionConfig
from carfuse.fusion.navigation import mechanise_accelerometer

IP, IV = (IX_A, IY_A), (IVX, IVY)


def _accel_only(t):
    """F, Q of the 13-state model on an accelerometer-only trajectory (X_a ← V only, no
    continuous noise), before the block: the identity plus h on (X_a, V)."""
    m = build_model(("accel_sampled",))
    vals = np.zeros((t.size, len(m.pattern)))
    for j, rc in enumerate(m.pattern):
        if rc in ((IX_A, IVX), (IY_A, IVY)):
            vals[:, j] = 1.0
    S = np.zeros((m.n, m.n))
    F, Q = discretize_error_model_sequence(t, vals, S, None, True, "continuous", m.pattern)
    return m, F, Q, ((m.index["dw_xa"],), (m.index["dw_ya"],))


#: The paper's sample time [s] and sensor noise (§9), for the kinematic logs below.
PAPER_T = 0.048
PAPER_SENSORS = {
    "accelerometer": {"white_std": 0.003, "bias_rw_density": 5e-5,
                      "bias_init": {"x": 0.0, "y": 0.0}},
    "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": PAPER_T},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.0065},
    "potentiometer": {"white_std": 0.0},
}  # fmt: skip


def test_block_by_hand_one_interval():
    """Reference: (S2) written out by hand for h = 0.1 s, heading 0, r = (4, 1):
    F[V, w] = h/2 = 0.05, F[X_a, w] = h²/4 = 0.0025, F[w, ·] = 0; Q = g gᵀ ⊗ diag(4, 1)
    with g = (0.0025, 0.05, 1), e.g. Q[X_a, V] = 4·0.0025·0.05 = 5e-4, Q[w_y, w_y] = 1.
    Exact arithmetic up to rounding (1e-15)."""
    t = np.array([0.0, 0.1])
    _, F, Q, iw = _accel_only(t)
    sa.sampled_accel_block(F, Q, t, np.zeros(2), (4.0, 1.0), IP, IV, iw)
    F, Q = F[0], Q[0]
    (wx,), (wy,) = iw
    assert F[IVX, wx] == pytest.approx(0.05, abs=1e-15)
    assert F[IY_A, wy] == pytest.approx(0.0025, abs=1e-15)
    assert F[IX_A, IVX] == pytest.approx(0.1, abs=1e-15)  # the closed form's h
    assert np.all(F[[wx, wy], :] == 0.0)
    assert Q[IX_A, IVX] == pytest.approx(4 * 0.0025 * 0.05, rel=1e-14)
    assert Q[IY_A, IY_A] == pytest.approx(0.0025**2, rel=1e-14)
    assert Q[IVX, wx] == pytest.approx(4 * 0.05, rel=1e-14)
    assert Q[wy, wy] == pytest.approx(1.0, rel=1e-14)
    assert Q[IX_A, IY_A] == 0.0 and Q[IVX, wy] == 0.0  # diag(4, 1): the axes apart


def test_block_matches_brute_force_sampled_integration():
    """Reference: a brute-force Monte-Carlo of the trapezoid on white samples (the
    mechanisation (21) with accel_method: trapezoid), R = 20000 seeded draws,
    jittered steps, a turning heading and r_x ≠ r_y. After K = 30 steps the sample
    covariance of (X_a, Y_a, V, w) must equal P_K of (S2) entrywise within
    5·sqrt((P_aa P_bb + P_ab²)/R) (5 standard errors of a sample covariance)."""
    rng = np.random.default_rng(17)
    K, R = 30, 20_000
    t = np.concatenate([[0.0], np.cumsum(0.048 * rng.uniform(0.8, 1.2, K))])
    th = np.linspace(0.2, 1.7, K + 1)
    rxy = (2.0e-5, 0.5e-5)
    m, F, Q, iw = _accel_only(t)
    sa.sampled_accel_block(F, Q, t, th, rxy, IP, IV, iw)
    P = sa.sampled_prior(np.zeros((m.n, m.n)), th[0], rxy, iw)
    for k in range(K):
        P = F[k] @ P @ F[k].T + Q[k]
    n = rng.standard_normal((R, K + 1, 2)) * np.sqrt(rxy)
    c, s = np.cos(th)[None, :], np.sin(th)[None, :]
    w = np.stack([c * n[..., 0] - s * n[..., 1], s * n[..., 0] + c * n[..., 1]], axis=-1)
    h = np.diff(t)[None, :, None]
    V = np.concatenate([np.zeros((R, 1, 2)), np.cumsum(0.5 * h * (w[:, 1:] + w[:, :-1]), 1)], 1)
    X = np.concatenate([np.zeros((R, 1, 2)), np.cumsum(0.5 * h * (V[:, 1:] + V[:, :-1]), 1)], 1)
    z = np.concatenate([X[:, -1], V[:, -1], w[:, -1]], axis=1)
    idx = [IX_A, IY_A, IVX, IVY, iw[0][0], iw[1][0]]
    Pm = P[np.ix_(idx, idx)]
    C = np.cov(z.T)
    d = np.sqrt(np.diag(Pm))
    tol = 5 * np.sqrt((np.outer(d, d) ** 2 + Pm**2) / R)
    assert np.all(np.abs(C - Pm) <= tol)
    # the continuous model's velocity variance r·T·t_K is twice the sampled one: the
    # test can tell them apart
    assert C[2, 2] < 0.75 * rxy[0] * np.mean(np.diff(t)) * t[-1]


def test_spline_noise_weights_are_the_documented_filter():
    """Reference: the cubic-spline quadrature on white samples, whose one-step velocity
    response is the trapezoid's times (5 + cos ω)/(4 + 2 cos ω) (module docstring's
    Scope). The navigation's spline (8 substeps) on a unit impulse at mid-log gives
    interior weights whose DTFT matches it within 1e-3 relative (the substep spline's
    own approximation of the cubic); the documented taps 0.567 and −0.085 to 1e-3."""
    N, T = 201, 0.048
    t = np.arange(N) * T
    e = np.zeros(N)
    e[100] = 1.0
    _, _, vx, _ = mechanise_accelerometer(t, e, np.zeros(N), np.zeros(N), method="spline")
    dv = np.diff(vx) / T  # weight of n_100 in the step k -> k+1, k = 0..N-2
    assert dv[99] == pytest.approx(0.567, abs=1e-3) and dv[100] == pytest.approx(0.567, abs=1e-3)
    assert dv[98] == pytest.approx(-0.085, abs=1e-3)
    k = np.arange(dv.size) - 99.5  # symmetric about the impulse
    for om in (0.3, 1.0, 2.0, 2.8):
        dtft = np.sum(dv * np.cos(om * k))
        ref = np.cos(om / 2) * (5 + np.cos(om)) / (4 + 2 * np.cos(om))
        assert dtft == pytest.approx(ref, rel=1e-3)


def _spline_responses(T, N=201, j0=100):
    """The navigation's spline on a unit impulse at j0: one-step δV and δX − T δV_k
    responses, shape (N−1,) each (the kernel's weights)."""
    t = np.arange(N) * T
    e = np.zeros(N)
    e[j0] = 1.0
    x, _, vx, _ = mechanise_accelerometer(t, e, np.zeros(N), np.zeros(N), method="spline")
    return np.diff(vx), np.diff(x) - T * vx[:-1]


def _model_responses(kind, T, L=60):
    """The kernel's causal responses to one ε: δV and δX − TδV_k of steps −1 … L−2."""
    Fw, va, vb, xa, xb = sa.kernel(kind, T)
    om = [np.zeros(Fw.shape[0])]
    om.append(np.eye(Fw.shape[0])[0])  # ε enters ω at its own instant
    for _ in range(L):
        om.append(Fw @ om[-1])
    dv = np.array([va @ a + vb @ b for a, b in zip(om[:-1], om[1:], strict=True)])
    dx = np.array([xa @ a + xb @ b for a, b in zip(om[:-1], om[1:], strict=True)])
    return dv, dx


def _autocov(u, v, lag):
    return float(np.sum(u[: u.size - lag] * v[lag:])) if lag >= 0 else _autocov(v, u, -lag)


def test_spline_kernel_has_the_splines_second_order_statistics():
    """Reference: the navigation's spline itself (8 substeps). The joint autocovariances
    (lags −3…3) of the one-step δV and δX − TδV_k increments of white unit samples,
    from the spline's impulse response, equal those of the causal kernel (S3) within
    1e-3 relative to the lag-0 variance (the substep spline's approximation of the
    cubic); the trapezoid's kernel differs by 25 % (the test can fail)."""
    T = 0.048
    sv, sx = _spline_responses(T)
    for kind, ok in (("spline", True), ("trapezoid", False)):
        mv, mx = _model_responses(kind, T)
        worst = 0.0
        for u_s, v_s, u_m, v_m in ((sv, sv, mv, mv), (sx, sx, mx, mx), (sv, sx, mv, mx)):
            scale = np.sqrt(_autocov(u_s, u_s, 0) * _autocov(v_s, v_s, 0))
            for lag in range(-3, 4):
                d = abs(_autocov(u_s, v_s, lag) - _autocov(u_m, v_m, lag)) / scale
                worst = max(worst, d)
        assert (worst < 1e-3) == ok, (kind, worst)


def test_spline_prior_is_stationary():
    """Reference: Π = Fw Π Fwᵀ + e₁e₁ᵀ (1e-12), and n_k = aᵀω_k has unit variance (the
    all-pass keeps the sample's variance), so W₀ on n."""
    Fw = sa.kernel("spline", 0.048)[0]
    Pi = sa.stationary_cov(Fw)
    e = np.zeros((3, 3))
    e[0, 0] = 1.0
    assert np.allclose(Pi, Fw @ Pi @ Fw.T + e, atol=1e-12)
    r = np.sqrt(3.0) - 2.0
    a = np.array([-r, 1 + r * r, -r])
    assert a @ Pi @ a == pytest.approx(1.0, rel=1e-12)


def test_prior_and_bad_input():
    """W₀ on the w states, nothing else; bad variances and shapes are refused."""
    P = sa.sampled_prior(np.eye(13), np.pi / 2, (4.0, 1.0), ((11,), (12,)))
    assert np.allclose(P[11:, 11:], np.diag([1.0, 4.0]))  # rotated by 90°
    assert np.all(P[:11, 11:] == 0.0) and P[0, 0] == 1.0
    with pytest.raises(FusionInputError, match="r_xy"):
        sa.rotated_white([0.0], (-1.0, 1.0))
    F = np.zeros((2, 13, 13))
    with pytest.raises(FusionInputError, match="intervals"):
        sa.sampled_accel_block(F, F.copy(), [0.0, 0.1], [0.0, 0.0], (1.0, 1.0))


def test_config_choices():
    """accel_noise takes continuous | sampled, not with the leapfrog, not via error_states."""
    assert FusionConfig(accel_noise="sampled").accel_noise == "sampled"
    with pytest.raises(FusionConfigError, match="accel_noise"):
        FusionConfig(accel_noise="white")
    with pytest.raises(FusionConfigError, match="leapfrog"):
        FusionConfig(accel_noise="sampled", accel_method="leapfrog")
    with pytest.raises(FusionConfigError, match="euler"):
        FusionConfig(accel_noise="sampled", nav_method="euler")
    with pytest.raises(FusionConfigError, match="accel_sampled"):
        FusionConfig(error_states=("accel_sampled",))
    with pytest.raises(FusionInputError, match="kernel"):
        sa.kernel("euler", 0.1)
    assert FusionConfig(accel_noise="sampled", tach_model="sampled").tach_model == "sampled"
    with pytest.raises(FusionConfigError, match="needs accel_noise"):
        FusionConfig(tach_model="sampled")


@pytest.mark.parametrize("method", ["spline", "trapezoid"])
def test_problem_carries_the_kernel_and_its_innovations_are_consistent(method):
    """Reference: the χ² distribution of the NIS. On a 12 s kinematic log (its own
    sensor model as the noise model, position regulariser 1e-7 m, the navigations
    started at the truth), accel_noise: sampled
    builds the model with the mechanisation's kernel (6 states for the spline, 2 for
    the trapezoid), no continuous white acceleration and R₂ of y₁, y₂ the regulariser
    alone; the full filter's mean NIS over the run lies within 4 standard errors
    (sqrt(2·3/K)) of its 3 degrees of freedom. The trapezoid's kernel on the spline's
    navigation gives 4.1 on this log, 18.7 on the paper scenario (the test can fail)."""
    from carfuse.fusion import estimators as E
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
    from carfuse.model.vehicle import VehicleParams

    T, sensors = PAPER_T, PAPER_SENSORS
    vp = VehicleParams()
    log = kinematic_log(vp, KinematicProfile(), 12.0, T, sensors, seed=5)
    noise = NoiseModel.from_sim_sensors(sensors, T, r_position_m=1e-7)
    cfg = E.FusionConfig(
        estimators=("kf_full",), accel_noise="sampled", accel_method=method, initial_state="truth"
    )
    model = E._model_for(log, noise, cfg)
    assert model.n == (17 if method == "spline" else 13)
    nav = E._navigate(log, vp, cfg, model)
    prob = E.build_error_problem(nav, vp, noise, cfg, None, model)
    assert prob.S[IVX, IVX] == 0.0 and np.allclose(prob.r_diag[:2], 1e-14)
    kf = E.run_full_filter(prob, cfg)
    nis = kf.nis[1:][kf.nis_dof[1:] == 3]
    assert abs(nis.mean() - 3.0) < 4 * np.sqrt(6.0 / nis.size), nis.mean()


def test_tach_block_matches_brute_force_spline_of_ar1_samples():
    """Reference: a brute-force Monte-Carlo of the odometry's integration: R = 6000
    seeded AR(1) tachometer errors (a = 0.8 at T = 0.048 s, the paper's), stationary,
    the not-a-knot spline through them integrated exactly (scipy's antiderivatives),
    K = 10 steps from the 100th sample (the interior), with constant (40)–(42)
    coefficients A₃₄ = 2, A₁₄ = 0.5, A₁₃ = 1.5. The sample covariance of (δX_o, δθ_o,
    δω₁) must equal the block's P_K within 5·sqrt((P_aa P_bb + P_ab²)/R)."""
    from scipy.interpolate import CubicSpline

    from carfuse.model.sensor_error import ar1_to_gm

    h, K, R, N, j0 = 0.048, 10, 6000, 160, 100
    beta, q = ar1_to_gm(0.8, 0.0242, h)
    a, k2 = 0.8, 0.0242
    c, b, p = 2.0, 0.5, 1.5
    F = np.tile(np.eye(6), (K, 1, 1))
    Q = np.zeros((K, 6, 6))
    F[:, 0, 2] = p * h  # the closed form's δX_o ← δθ_o
    coeffs = np.tile([c, b, p, 0.0, 0.0], (K, 1))
    sa.sampled_tach_block(F, Q, np.arange(K + 1) * h, coeffs, beta, q, 3, (4, 5), (0, 1, 2))
    P = sa.sampled_tach_prior(np.zeros((6, 6)), beta, q, h, 3, (4, 5))
    for k in range(K):
        P = F[k] @ P @ F[k].T + Q[k]
    rng = np.random.default_rng(23)
    d = np.empty((N, R))
    d[0] = rng.standard_normal(R) * np.sqrt(k2 / (1 - a * a))
    e = rng.standard_normal((N, R)) * np.sqrt(k2)
    for i in range(1, N):
        d[i] = a * d[i - 1] + e[i]
    t = np.arange(N) * h
    cs = CubicSpline(t, d)
    D1, D2 = cs.antiderivative(), cs.antiderivative(2)
    t0, tK = t[j0], t[j0 + K]
    th = c * (D1(tK) - D1(t0))
    X = b * (D1(tK) - D1(t0)) + p * c * (D2(tK) - D2(t0) - D1(t0) * (tK - t0))
    C = np.cov(np.stack([X, th, d[j0 + K]]))
    Pm = P[np.ix_([0, 2, 3], [0, 2, 3])]
    s = np.sqrt(np.diag(Pm))
    assert np.all(np.abs(C - Pm) <= 5 * np.sqrt((np.outer(s, s) ** 2 + Pm**2) / R))
    assert P[3, 3] == pytest.approx(k2 / (1 - a * a), rel=1e-12)  # δω₁ stays stationary


def test_tach_kernel_covariance_has_no_singular_direction():
    """The basis z = (δω₁, v_k, v_{k−1}) of :func:`sampled_tach_block` carries δω₁ as a
    coordinate, not as an output beside three kernel states (which makes the covariance
    exactly singular: δω₁ − k aᵀv ≡ 0, measured min-eigenvalue/max ~1e-17, so the
    smoother's P_{k+1|k}⁻¹ fell back to a pseudo-inverse at every step). Reference: the
    stationary z-block and the one-step prediction from it; bound: the smallest
    eigenvalue of their correlation matrices ≥ 1e-3 (an algebraic property of the
    basis: with the redundant fourth state it is 0 to rounding, ≤ 1e-15)."""
    from carfuse.model.sensor_error import ar1_to_gm

    h = 0.048
    beta, q = ar1_to_gm(0.8, 0.0242, h)
    P = sa.sampled_tach_prior(np.zeros((6, 6)), beta, q, h, 3, (4, 5))
    F, Q = np.tile(np.eye(6), (1, 1, 1)), np.zeros((1, 6, 6))
    sa.sampled_tach_block(F, Q, [0.0, h], np.array([[2.0, 0.5, 1.5, 0.0, 0.0]]), beta, q, 3,
                          (4, 5), (0, 1, 2))  # fmt: skip
    for M in (P, F[0] @ P @ F[0].T + Q[0]):
        z = M[3:, 3:]
        d = np.sqrt(np.diag(z))
        assert np.linalg.eigvalsh(z / np.outer(d, d))[0] >= 1e-3


def _odometry_step_residuals(dev_on: bool, heading_on: bool = False):
    """Per-step residuals of the navigation's exact linear response to a tachometer error
    (finite difference at 1e-3 of the paper's AR(1): second-order terms 1e-3 smaller)
    against the block's averaged-coefficient forms (plus ``tach_step_deviation``)."""
    from scipy.interpolate import CubicSpline

    from carfuse.fusion.navigation import dead_reckon_odometry
    from carfuse.model.vehicle import VehicleParams, pose_rates

    vp, h, N, R = VehicleParams(), 0.048, 200, 20
    t = np.arange(N) * h
    w, dl = 20.0 + 5.0 * np.sin(0.9 * t), 0.3 * np.sin(0.7 * t)  # turning, speeding up
    rng = np.random.default_rng(11)
    d = np.empty((N, R))
    d[0] = rng.standard_normal(R) * np.sqrt(0.0242 / 0.36)
    for i in range(1, N):
        d[i] = 0.8 * d[i - 1] + rng.standard_normal(R) * np.sqrt(0.0242)
    d *= 1e-3
    x0, y0, th0 = dead_reckon_odometry(t, w, dl, vp, (0.0, 0.0, 0.3))
    x1, y1, th1 = dead_reckon_odometry(
        t, w[:, None] + d, np.repeat(dl[:, None], R, 1), vp, (0.0, 0.0, 0.3)
    )
    ex, ey, et = x1 - x0[:, None], y1 - y0[:, None], th1 - th0[:, None]
    xd, yd, thd = pose_rates(vp, th0, dl, 1.0)
    a14, a24, a34, a13, a23 = xd, yd, thd * np.ones(N), -w * yd, w * xd
    av = lambda v: (0.5 * (v[1:] + v[:-1]))[:, None]  # noqa: E731
    cs = CubicSpline(t, d)
    D1, D2 = cs.antiderivative(), cs.antiderivative(2)
    i1 = D1(t[1:]) - D1(t[:-1])
    i2 = D2(t[1:]) - D2(t[:-1]) - D1(t[:-1]) * h
    res = [
        et[1:] - et[:-1] - av(a34) * i1,
        ex[1:] - ex[:-1] - av(a13) * h * et[:-1] - av(a14) * i1 - av(a13) * av(a34) * i2,
        ey[1:] - ey[:-1] - av(a23) * h * et[:-1] - av(a24) * i1 - av(a23) * av(a34) * i2,
    ]
    if dev_on:
        dev = sa.tach_step_deviation(t, w, dl, th0, vp)
        M = cs(t, 2)
        basis = np.stack([d[:-1], d[1:], M[:-1], M[1:]], -1)
        res = [r - np.einsum("kj,krj->kr", dev[:, i], basis) for i, r in enumerate(res)]
    if heading_on:
        dfh = sa.heading_column_deviation(t, w, dl, th0, vp)
        res[1:] = [r - dfh[:, j, None] * et[:-1] for j, r in enumerate(res[1:])]
    return [float(np.sqrt(np.mean(r[5:-5] ** 2))) for r in res]  # the interior


def test_tach_step_deviation_captures_the_coefficients_variation_within_a_step():
    """Reference: the navigation's own linear response (``dead_reckon_odometry`` with and
    without a seeded AR(1) tachometer error). The heading is linear in ω and free of
    θ, so with the deviation weights its residual is quadrature only (Simpson on 32
    sub-intervals against the navigation's 8-sub-step spline rule): bound 1e-3 of the
    averaged forms' residual. X, Y keep the closed form's Ā₁₃h on the prior heading error
    (not the tachometer's): bound half the averaged forms' residual (measured ~1/5)."""
    before, after = _odometry_step_residuals(False), _odometry_step_residuals(True)
    assert after[0] <= 1e-3 * before[0], (before, after)
    assert after[1] <= 0.5 * before[1] and after[2] <= 0.5 * before[2], (before, after)


def test_heading_column_deviation_removes_the_closed_forms_trapezoid_error():
    """Reference as above. With the heading column's exact ∫A₁₃ (``heading_column_
    deviation``) too, what is left of X, Y is quadrature and the O(1e-3) second-order
    terms of the finite difference: bound 0.05 of the averaged forms' residual
    (measured 0.009)."""
    before, after = _odometry_step_residuals(False), _odometry_step_residuals(True, True)
    assert after[1] <= 0.05 * before[1] and after[2] <= 0.05 * before[2], (before, after)


def test_tach_step_deviation_rejects_bad_grids():
    from carfuse.model.vehicle import VehicleParams

    with pytest.raises(FusionInputError, match="even m"):
        sa.heading_column_deviation(np.arange(3.0), np.ones(3), np.zeros(3), np.zeros(3),
                                    VehicleParams())  # fmt: skip
    with pytest.raises(FusionInputError, match="even m"):
        sa.tach_step_deviation(np.arange(10.0), np.ones(10), np.zeros(10), np.zeros(10),
                               VehicleParams(), m=3)  # fmt: skip


def _secant_step_residuals(at: str):
    """Per-step residuals (δθ_o, δX_o, δY_o) of the navigation's full, nonlinear
    response to the paper's AR(1) tachometer error (a turning, speeding-up path), against
    the block's forms with tach_step_deviation and heading_column_deviation, every
    coefficient along the path ``at``: "measured" (the navigation's) or "midpoint"
    (measured minus half the error: the secant of :func:`build_error_problem`)."""
    from scipy.interpolate import CubicSpline

    from carfuse.fusion.navigation import dead_reckon_odometry
    from carfuse.model.vehicle import VehicleParams, pose_rates

    vp, h, N, R = VehicleParams(), 0.048, 200, 20
    t = np.arange(N) * h
    w, dl = 20.0 + 5.0 * np.sin(0.9 * t), 0.3 * np.sin(0.7 * t)
    rng = np.random.default_rng(11)
    d = np.empty((N, R))
    d[0] = rng.standard_normal(R) * np.sqrt(0.0242 / 0.36)
    for i in range(1, N):
        d[i] = 0.8 * d[i - 1] + rng.standard_normal(R) * np.sqrt(0.0242)
    x0, y0, th0 = dead_reckon_odometry(t, w, dl, vp, (0.0, 0.0, 0.3))
    x1, y1, th1 = dead_reckon_odometry(
        t, w[:, None] + d, np.repeat(dl[:, None], R, 1), vp, (0.0, 0.0, 0.3)
    )
    ex, ey, et = x1 - x0[:, None], y1 - y0[:, None], th1 - th0[:, None]
    cs = CubicSpline(t, d)
    D1, D2, M = cs.antiderivative(), cs.antiderivative(2), cs(t, 2)
    i1 = D1(t[1:]) - D1(t[:-1])
    i2 = D2(t[1:]) - D2(t[:-1]) - D1(t[:-1]) * h
    basis = np.stack([d[:-1], d[1:], M[:-1], M[1:]], -1)
    half = 1.0 if at == "measured" else 0.5
    res = [[], [], []]
    for j in range(R):
        wj, thj = w + half * d[:, j], th1[:, j] - half * et[:, j]
        xd, yd, thd = pose_rates(vp, thj, dl, 1.0)
        a = (thd * np.ones(N), xd, -wj * yd, yd, wj * xd)  # A34, A14, A13, A24, A23
        av = [0.5 * (v[1:] + v[:-1]) for v in a]
        dev = sa.tach_step_deviation(t, wj, dl, thj, vp)
        dfh = sa.heading_column_deviation(t, wj, dl, thj, vp)
        lin = np.einsum("krj,kj->kr", dev, basis[:, j])
        step = np.diff(np.column_stack([et[:, j], ex[:, j], ey[:, j]]), axis=0)
        res[0].append(step[:, 0] - av[0] * i1[:, j] - lin[:, 0])
        for r, (c_w, c_th) in ((1, (av[1], av[2])), (2, (av[3], av[4]))):
            col = (c_th * h + dfh[:, r - 1]) * et[:-1, j]
            res[r].append(step[:, r] - col - c_w * i1[:, j] - c_th * av[0] * i2[:, j] - lin[:, r])
    return [float(np.sqrt(np.mean(np.asarray(r)[:, 5:-5] ** 2))) for r in res]


def test_within_step_forms_along_the_secant_path_leave_third_order_only():
    """Reference: the navigation's own nonlinear response to the full-size AR(1)
        tachometer error (``dead_reckon_odometry`` with and without it). Along the
        measured path the forms leave the product δω₁·δθ_o at twice the secant's weight
        (the measured rate's spline carries the noise's curvature): measured X/Y residual
    X
        (``heading_column: exact``) what is left is third order: bound 0.05 of it (measured
        ~0.01); the heading is linear in ω either way (its residual is quadrature)."""
    meas, mid = _secant_step_residuals("measured"), _secant_step_residuals("midpoint")
    assert meas[1] > 1e-6 and meas[2] > 1e-6, meas
    assert mid[1] <= 0.05 * meas[1] and mid[2] <= 0.05 * meas[2], (meas, mid)
    assert mid[0] <= 1e-9, mid


def test_heading_column_option_and_errors():
    """``heading_column`` choices and its precondition (the sampled model's discrete F)."""
    assert FusionConfig(accel_noise="sampled", heading_column="exact").heading_column == "exact"
    assert FusionConfig().heading_column == "averaged"
    with pytest.raises(FusionConfigError, match="heading_column"):
        FusionConfig(heading_column="exact")
    with pytest.raises(FusionConfigError, match="heading_column"):
        FusionConfig(accel_noise="sampled", heading_column="trapezoid")


@pytest.mark.parametrize("tach", ["sampled", "continuous"])
def test_heading_column_exact_is_written_along_the_linearisation_path(tach):
    """Reference: :func:`sa.heading_column_deviation` of the linearisation point's path
    (θ_o − δθ̂/2, ω₁ − δω̂/2, δ) itself. With ``heading_column: exact`` the discrete
    F[δX_o, δθ_o], F[δY_o, δθ_o] exceed the averaged model's by exactly it (to rounding,
    1e-12 of the column), and along the navigation's path instead the difference
    would be off by more than 10 % (the test can fail: the midpoint removes half the
    tachometer noise, whose spline curvature dominates the deviation)."""
    from carfuse.fusion import estimators as E
    from carfuse.fusion.error_model import ITH_O, IX_O, IY_O
    from carfuse.fusion.noise_model import NoiseModel
    from carfuse.fusion.synthetic import KinematicProfile, kinematic_log
    from carfuse.model.vehicle import VehicleParams

    T, sensors = PAPER_T, PAPER_SENSORS
    vp = VehicleParams()
    log = kinematic_log(vp, KinematicProfile(), 6.0, T, sensors, seed=2)
    noise = NoiseModel.from_sim_sensors(sensors, T, r_position_m=1e-7)
    F = {}
    for hc in ("averaged", "exact"):
        cfg = E.FusionConfig(estimators=("kf_full",), accel_noise="sampled", tach_model=tach,
                             initial_state="truth", heading_column=hc)  # fmt: skip
        model = E._model_for(log, noise, cfg)
        nav = E._navigate(log, vp, cfg, model)
        dx = np.nan_to_num(E.true_error_states(nav, log, model))  # the log's own errors
        F[hc] = E.build_error_problem(nav, vp, noise, cfg, dx, model).discrete(True)[0]
    pt = E._linearisation_point(nav, model, dx)
    ref = sa.heading_column_deviation(nav.t, pt["omega_m"], pt["delta_m"], pt["theta_o"], vp)
    along_nav = sa.heading_column_deviation(nav.t, nav.omega_m, nav.delta_m, nav.theta_o, vp)
    for j, row in enumerate((IX_O, IY_O)):
        got = F["exact"][:, row, ITH_O] - F["averaged"][:, row, ITH_O]
        scale = np.max(np.abs(F["averaged"][:, row, ITH_O]))
        assert np.max(np.abs(got - ref[:, j])) <= 1e-12 * scale
        assert np.max(np.abs(along_nav[:, j] - ref[:, j])) > 0.1 * np.max(np.abs(ref[:, j]))
