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
    return m, F, Q, (m.index["dw_xa"], m.index["dw_ya"])


def test_block_by_hand_one_interval():
    """Reference: (S2) written out by hand for h = 0.1 s, heading 0, r = (4, 1):
    F[V, w] = h/2 = 0.05, F[X_a, w] = h²/4 = 0.0025, F[w, ·] = 0; Q = g gᵀ ⊗ diag(4, 1)
    with g = (0.0025, 0.05, 1), e.g. Q[X_a, V] = 4·0.0025·0.05 = 5e-4, Q[w_y, w_y] = 1.
    Exact arithmetic up to rounding (1e-15)."""
    t = np.array([0.0, 0.1])
    _, F, Q, iw = _accel_only(t)
    sa.sampled_accel_block(F, Q, t, np.zeros(2), (4.0, 1.0), IP, IV, iw)
    F, Q = F[0], Q[0]
    assert F[IVX, iw[0]] == pytest.approx(0.05, abs=1e-15)
    assert F[IY_A, iw[1]] == pytest.approx(0.0025, abs=1e-15)
    assert F[IX_A, IVX] == pytest.approx(0.1, abs=1e-15)  # the closed form's h
    assert np.all(F[list(iw), :] == 0.0)
    assert Q[IX_A, IVX] == pytest.approx(4 * 0.0025 * 0.05, rel=1e-14)
    assert Q[IY_A, IY_A] == pytest.approx(0.0025**2, rel=1e-14)
    assert Q[IVX, iw[0]] == pytest.approx(4 * 0.05, rel=1e-14)
    assert Q[iw[1], iw[1]] == pytest.approx(1.0, rel=1e-14)
    assert Q[IX_A, IY_A] == 0.0 and Q[IVX, iw[1]] == 0.0  # diag(4, 1): the axes apart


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
    idx = [IX_A, IY_A, IVX, IVY, *iw]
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


def test_prior_and_bad_input():
    """W₀ on the w states, nothing else; bad variances and shapes are refused."""
    P = sa.sampled_prior(np.eye(13), np.pi / 2, (4.0, 1.0), (11, 12))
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
    with pytest.raises(FusionConfigError, match="accel_sampled"):
        FusionConfig(error_states=("accel_sampled",))
