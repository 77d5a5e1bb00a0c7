"""Tests of the zero-phase differentiators of :mod:`carfuse.ident.differentiate`."""

from __future__ import annotations

import numpy as np
import pytest

from carfuse.ident.differentiate import (
    DifferentiatorError,
    filter_same,
    gaussian_frequency_response,
    gaussian_kernels,
    interior,
    savgol_derivatives,
    savgol_frequency_response,
    savgol_kernel,
    savgol_noise_gain,
    select_savgol_window,
    white_noise_std,
    window_samples,
)

DT = 0.01


@pytest.mark.parametrize("polyorder", [2, 3, 4])
@pytest.mark.parametrize("window", [5, 11, 21])
def test_savgol_exact_on_polynomials(window, polyorder):
    """A polynomial of degree ≤ p is reproduced with its exact derivatives (interior).

    Reference: analytic derivatives of a degree-p polynomial. Tolerance 1e-9 relative
    to the derivative's scale: only round-off of the least-squares kernel remains.
    """
    if window <= polyorder:
        pytest.skip("window too short for this order")
    t = np.arange(400) * DT
    c = np.array([0.3, -1.2, 0.7, 0.25, -0.05])[: polyorder + 1]
    x = np.polynomial.polynomial.polyval(t, c)
    dx = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(c, 1))
    ddx = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(c, 2))
    s0, s1, s2 = savgol_derivatives(x, DT, window, polyorder, (0, 1, 2))
    sl = interior(t.size, window // 2)
    for est, ref in ((s0, x), (s1, dx), (s2, ddx)):
        scale = max(np.max(np.abs(ref)), 1.0)
        np.testing.assert_allclose(est[sl], ref[sl], rtol=0, atol=1e-9 * scale)


@pytest.mark.parametrize("deriv", [0, 1, 2])
def test_savgol_sinusoid_matches_analytic_response_zero_phase(deriv):
    """On a sinusoid the SG estimate is exactly ``H_d(ω) e^{iωt}`` with zero phase error.

    Reference: :func:`savgol_frequency_response` (a closed form of the kernel).
    Tolerance 1e-10 absolute on unit-amplitude signals (round-off). Zero phase: the
    response of an even (odd) derivative is real (imaginary) to 1e-12. The bias is
    checked against the analytic order ``(ωΔM)^{p+1-d}``: at 2 Hz, window 11, p = 3,
    the relative amplitude error is below 1 % (d = 0, 1) and 5 % (d = 2).
    """
    w, p, om = 11, 3, 2 * np.pi * 2.0
    t = np.arange(600) * DT
    x = np.exp(1j * om * t)
    est = (
        savgol_derivatives(x.real, DT, w, p, (deriv,))[0]
        + 1j * savgol_derivatives(x.imag, DT, w, p, (deriv,))[0]
    )
    H = savgol_frequency_response(om, w, p, deriv, DT)[0]
    sl = interior(t.size, w // 2)
    np.testing.assert_allclose(est[sl], H * x[sl], rtol=0, atol=1e-10 * om**deriv)
    if deriv % 2 == 0:
        assert abs(H.imag) < 1e-12 * om**deriv
    else:
        assert abs(H.real) < 1e-12 * om**deriv
    rel_bias = abs(H / (1j * om) ** deriv - 1)
    assert rel_bias < (0.01 if deriv < 2 else 0.05)
    assert rel_bias > 0  # a smoother, not an exact differentiator: the bias is real


def test_savgol_noise_gain_matches_monte_carlo():
    """Std of the SG derivative of white and AR(1) noise equals the kernel norm formula.

    Reference: ``σ sqrt(cᵀ R c)``. Tolerance: 5 standard errors of a sample std from
    n effective samples (relative SE 1/sqrt(2 n_eff)); 200 000 samples, n_eff
    conservatively taken as n / window for the correlated outputs.
    """
    rng = np.random.default_rng(12)
    n, w, p = 200_000, 15, 3
    for a in (0.0, 0.9):
        z = rng.standard_normal(n)
        e = np.empty(n)
        e[0] = z[0]
        for k in range(1, n):
            e[k] = a * e[k - 1] + np.sqrt(1 - a * a) * z[k]
        est = savgol_derivatives(e, DT, w, p, (1,))[0][w:-w]
        gain = savgol_noise_gain(w, p, 1, DT, ar1=a)
        n_eff = n / w
        assert abs(est.std() / gain - 1) < 5 / np.sqrt(2 * n_eff)


def test_savgol_kernel_and_window_arguments():
    assert window_samples(0.15, DT, 3) == 15
    assert window_samples(0.14, DT, 3) == 15  # even → next odd
    assert window_samples(0.001, DT, 3) == 5  # at least polyorder + 2, odd
    with pytest.raises(DifferentiatorError, match="window_s"):
        window_samples(-1.0, DT, 3)
    with pytest.raises(DifferentiatorError, match="odd"):
        savgol_kernel(6, 3, 0, DT)
    with pytest.raises(DifferentiatorError, match="deriv"):
        savgol_kernel(7, 2, 3, DT)
    with pytest.raises(DifferentiatorError, match="fewer than the window"):
        savgol_derivatives(np.zeros(4), DT, 7, 3)
    with pytest.raises(DifferentiatorError, match="interior"):
        interior(10, 5)


@pytest.mark.parametrize("truncate", [8.0, 5.0])
def test_gaussian_kernel_derivatives_are_consistent_and_zero_phase(truncate):
    """``f' * x = f * ẋ`` and ``f'' * x = f * ẍ`` on a band-limited signal; response e^{-ω²σ²/2}.

    Reference: the same filter applied to the analytic derivatives, and the Gaussian
    transfer function. Sampling is exact to ``O(exp(−2π²σ²/Δ²))`` (≈ e^{-178} here);
    what is left is the truncation at ``±c σ``: integration by parts leaves the
    boundary terms ``f(cσ) x`` (first identity) and ``f'(cσ) x + f(cσ) ẋ`` (second), at
    both ends, so the tolerance is twice their bound (plus 1e-10 for round-off):
    round-off only for c = 8, ~1e-5 relative for the default c = 5.
    """
    sigma = 0.03
    half, k0, k1, k2 = gaussian_kernels(sigma, DT, truncate=truncate)
    assert abs(k0.sum() - 1.0) < 1e-14
    t = np.arange(2000) * DT
    om = np.array([0.7, 3.1, 9.0])
    amp = np.array([1.0, 0.4, 0.2])
    x = (amp * np.sin(om * t[:, None])).sum(1)
    dx = (amp * om * np.cos(om * t[:, None])).sum(1)
    ddx = -(amp * om**2 * np.sin(om * t[:, None])).sum(1)
    sl = interior(t.size, half)
    f_c, f1_c = k0[0] / DT, abs(k1[0]) / DT  # f(cσ), |f'(cσ)|
    xm, dxm = np.abs(x).max(), np.abs(dx).max()
    tol1 = 2 * 2 * f_c * xm + 1e-10
    tol2 = 2 * 2 * (f1_c * xm + f_c * dxm) + 1e-10
    np.testing.assert_allclose(filter_same(x, k1)[sl], filter_same(dx, k0)[sl], atol=tol1)
    np.testing.assert_allclose(filter_same(x, k2)[sl], filter_same(ddx, k0)[sl], atol=tol2)
    if truncate >= 8:
        assert tol2 < 1e-9  # the bound really is round-off there
    # response on each sine: amplitude e^{-ω²σ²/2}, no phase shift (truncation: f(cσ) x)
    ref = (amp * gaussian_frequency_response(om, sigma) * np.sin(om * t[:, None])).sum(1)
    np.testing.assert_allclose(filter_same(x, k0)[sl], ref[sl], atol=tol1)
    with pytest.raises(DifferentiatorError, match="sigma"):
        gaussian_kernels(0.015, DT)


def test_white_noise_std_recovers_sensor_noise():
    """The local-polynomial residual estimator finds the std of white noise on a smooth signal.

    Reference: the std used to draw the noise. Tolerance: 5 standard errors of a
    MAD-based scale estimate from n = 20 000 samples, ≈ 1.17 σ / sqrt(n) (the MAD's
    37 % efficiency). The 6th differences are correlated, so the true standard error
    is somewhat larger; the factor 5 leaves room for that.
    """
    rng = np.random.default_rng(3)
    t = np.arange(20_000) * DT
    signal = 0.3 * np.sin(0.9 * t) + 0.1 * np.sin(3.7 * t)
    for sd in (1e-3, 1e-2):
        est = white_noise_std(signal + sd * rng.standard_normal(t.size))
        assert abs(est / sd - 1) < 5 * 1.17 / np.sqrt(t.size)


@pytest.mark.parametrize("fast_amp, noise", [(0.0, 1e-3), (0.02, 1e-3), (0.02, 0.0), (0.0, 3e-3)])
def test_select_savgol_window_is_near_the_oracle(fast_amp, noise):
    """The automatic SG window has a true MSE of δ̇ close to the best candidate's.

    Reference: the oracle, i.e. the candidate whose derivative is closest (in mean
    square) to the analytic derivative of the noise-free signal. The plug-in rule only
    estimates bias and variance, so it may miss the oracle's window; it must not be
    worse than 3x in MSE (a factor of 3 in MSE is ≈ 1.7x in rms), which rules out the
    failure modes (always shortest, always longest) whenever they are far from the
    optimum.
    """
    rng = np.random.default_rng(4)
    t = np.arange(6000) * DT
    om1, om2 = 2 * np.pi * 0.5, 2 * np.pi * 8.0
    x = 0.4 * np.sin(om1 * t) + fast_amp * np.sin(om2 * t)
    dx = 0.4 * om1 * np.cos(om1 * t) + fast_amp * om2 * np.cos(om2 * t)
    y = x + noise * rng.standard_normal(t.size)
    cands = (0.05, 0.09, 0.15, 0.21, 0.31, 0.41)
    w_sel, info = select_savgol_window(y, DT, 3, 1, cands)
    sl = interior(t.size, 41 // 2)
    true_mse = {}
    for row in info["candidates"]:
        est = savgol_derivatives(y, DT, row["window"], 3, (1,))[0]
        true_mse[row["window"]] = float(np.mean((est[sl] - dx[sl]) ** 2))
    assert true_mse[w_sel] <= 3.0 * min(true_mse.values()) + 1e-12
    if noise > 0:
        # the noise estimate behind it: within 5 standard errors (≈ 1.17 σ/sqrt(n))
        assert abs(info["noise_std"] / noise - 1) < 5 * 1.17 / np.sqrt(t.size)
