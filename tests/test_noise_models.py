"""Tests of carfuse.noise.models: inverse shaping filter (32), fits, likelihoods, (33)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import signal, stats

from carfuse.noise import NoiseError
from carfuse.noise import models as M

T = 0.048
N = 37500  # the project's default stationary log: 1800 s at T = 0.048 s


def _naive_kf(y, a, q, r, diffuse):
    """Textbook scalar Kalman filter, one step at a time (the reference)."""
    if diffuse:
        x, P, start, e, F = y[0], r, 1, [], []
    else:
        P0 = q / (1 - a * a)
        e, F = [y[0]], [P0 + r]
        x, P, start = P0 / (P0 + r) * y[0], P0 * r / (P0 + r), 1
    for i in range(start, len(y)):
        Pp = a * a * P + q
        Fi = Pp + r
        ei = y[i] - a * x
        K = Pp / Fi
        x = a * x + K * ei
        P = (1 - K) * Pp
        e.append(ei)
        F.append(Fi)
    return np.array(e), np.array(F)


def test_inverse_shaping_filter_recovers_driving_noise():
    # d = a d(-1) + k n built by lfilter; (32) must give n back to rounding (1e-12).
    rng = np.random.default_rng(1)
    n = rng.standard_normal(2000)
    a, k = 0.8, 0.155
    d = signal.lfilter([k], [1.0, -a], n)
    np.testing.assert_allclose(M.inverse_shaping_filter(d, a, k), n[1:], rtol=0, atol=1e-12)
    with pytest.raises(NoiseError, match="k must be > 0"):
        M.inverse_shaping_filter(d, a, 0.0)


def test_required_samples_formula():
    # N = (1 - a^2) / se^2, rounded up: a = 0.8, se = 1e-3 -> 0.36 / 1e-6 = 360000.
    assert M.required_samples(0.8, 1e-3) == 360000
    with pytest.raises(NoiseError, match="a_se must be > 0"):
        M.required_samples(0.8, 0.0)
    with pytest.raises(NoiseError, match=r"\|a\| < 1"):
        M.required_samples(1.0, 1e-3)


@pytest.mark.parametrize(
    ("a", "q", "r", "diffuse"),
    [
        (0.8, 0.0242, 0.0, False),
        (0.95, 1e-4, 1e-3, False),
        (1.0, 1e-6, 4e-4, True),
        (1.0, 1e-6, 0.0, True),
        (-0.3, 1.0, 0.5, False),
    ],
)
def test_scalar_kalman_matches_naive_filter(a, q, r, diffuse):
    # The steady-state shortcut (lfilter after the Riccati transient) must equal the
    # step-by-step filter; both are double-precision recursions of the same numbers,
    # so 1e-9 relative on the innovations covers rounding accumulated over 5000 steps.
    rng = np.random.default_rng(7)
    y = np.cumsum(rng.standard_normal(5000)) * 1e-3 + 0.02 * rng.standard_normal(5000)
    e, F = M.scalar_kalman_innovations(y, a, q, r, diffuse)
    e_ref, F_ref = _naive_kf(y, a, q, r, diffuse)
    np.testing.assert_allclose(F, F_ref, rtol=1e-12)
    np.testing.assert_allclose(e, e_ref, rtol=1e-9, atol=1e-12 * np.abs(e_ref).max())


def test_ar1_exact_loglik_matches_statsmodels():
    # Exact Gaussian AR(1) likelihood: statsmodels' SARIMAX Kalman filter computes the
    # same number; 1e-9 relative is far above double rounding of a sum of 37500 terms.
    from statsmodels.tsa.statespace.sarimax import SARIMAX

    rng = np.random.default_rng(2)
    d = M.simulate(M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242), N, rng)
    d -= d.mean()
    fit = M.fit_ar1(d, T, "mle")
    e, F = M.scalar_kalman_innovations(d, fit.model.a, fit.model.k2, 0.0, False)
    mine = M._gauss_loglik(e, F)
    ref = SARIMAX(d, order=(1, 0, 0), trend="n").loglike([fit.model.a, fit.model.k2])
    assert mine == pytest.approx(ref, rel=1e-9)
    # The conditional likelihood reported by the fit is the full one minus the first
    # observation's marginal term.
    assert fit.loglik == pytest.approx(mine - M._gauss_loglik(e[:1], F[:1]), rel=1e-12)


def test_local_level_loglik_and_fit_match_statsmodels():
    # UnobservedComponents(level='llevel') is the reference local-level model (diffuse
    # initial level). Log-likelihood at the same parameters: 1e-8 relative (statsmodels
    # switches to a steady-state gain at its own tolerance); MLE parameters: 2 %
    # (statsmodels' optimiser stops earlier; both are far inside one standard error,
    # which is ~15 % for q here).
    from statsmodels.tsa.statespace.structural import UnobservedComponents

    # 8000 samples keep statsmodels' fit fast; the comparison does not need more.
    rng = np.random.default_rng(3)
    d = M.simulate(M.NoiseModel("random_walk_plus_white", T, a=1, k2=1e-6, r=4e-4), 8000, rng)
    fit = M.fit_random_walk_plus_white(d, T)
    uc = UnobservedComponents(d, level="llevel")
    assert fit.loglik == pytest.approx(uc.loglike([fit.model.r, fit.model.k2]), rel=1e-8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = uc.fit(disp=False)
    assert fit.model.r == pytest.approx(res.params[0], rel=0.02)
    assert fit.model.k2 == pytest.approx(res.params[1], rel=0.02)
    # Our maximum is at least as high as statsmodels' (it is the MLE).
    assert fit.loglik >= res.llf - 1e-6


def test_ar1_methods_agree_and_fit_truth():
    rng = np.random.default_rng(4)
    a, k2 = 0.8, 0.0242
    d = M.simulate(M.NoiseModel("gauss_markov", T, a=a, k2=k2), N, rng)
    d -= d.mean()
    fits = {m: M.fit_ar1(d, T, m) for m in ("mle", "ols", "yule_walker")}
    se = math.sqrt((1 - a * a) / N)
    for m, f in fits.items():
        assert f.model.name == "gauss_markov"
        # The three estimators differ by O(1/N) (end effects), far below se = 3e-3.
        assert abs(f.model.a - fits["mle"].model.a) < 5.0 / N, m
        # Reported se within 5 % of the asymptotic sqrt((1 - a^2)/N) (its own sampling
        # error is O(1/sqrt(N)), ~1 %).
        assert f.se["a"] == pytest.approx(se, rel=0.05), m
        # One seed: 4 standard errors (false-failure probability 6e-5).
        assert abs(f.model.a - a) < 4 * se, m
    with pytest.raises(NoiseError, match="method must be"):
        M.fit_ar1(d, T, "magic")


def test_ar1_coverage_over_50_seeds():
    # Floors of issue 5 at 50 seeds. If the standard errors and intervals are right:
    # * |a_hat - a| <= 3 sqrt((1-a^2)/N) has probability 0.9973 per seed; the count over
    #   50 seeds is Binomial(50, 0.9973) and its 0.1 % quantile is the bound below
    #   (so a correct estimator fails this test with probability < 0.1 %);
    # * k2 inside its 95 % interval: Binomial(50, 0.95), same 0.1 % quantile rule.
    # A 2x too small standard error (coverage 0.866) or a 1-sigma interval mistaken for
    # 95 % (coverage 0.68) would fail with probability > 99 %.
    seeds = 50
    bound_a = stats.binom.ppf(0.001, seeds, 2 * stats.norm.cdf(3) - 1)
    bound_k = stats.binom.ppf(0.001, seeds, 0.95)
    for a, k2 in [(0.8, 0.0242), (math.exp(-T), 1e-4 * (1 - math.exp(-2 * T)))]:
        model = M.NoiseModel("gauss_markov", T, a=a, k2=k2)
        se = math.sqrt((1 - a * a) / N)
        in_a = in_k = 0
        for ss in np.random.SeedSequence(11).spawn(seeds):
            d = M.simulate(model, N, np.random.default_rng(ss))
            f = M.fit_ar1(d - d.mean(), T)
            in_a += abs(f.model.a - a) <= 3 * se
            in_k += f.k2_ci95[0] <= k2 <= f.k2_ci95[1]
        assert in_a >= bound_a, (a, in_a, bound_a)
        assert in_k >= bound_k, (a, in_k, bound_k)


def test_gauss_markov_plus_white_fit():
    # Exact MLE of AR(1) + white noise against the truth: one seed, 4 standard errors
    # per parameter (joint false-failure probability < 2e-4).
    rng = np.random.default_rng(5)
    true = M.NoiseModel("gauss_markov_plus_white", T, a=0.95, k2=1e-4, r=1e-3)
    d = M.simulate(true, N, rng)
    f = M.fit_gauss_markov_plus_white(d - d.mean(), T)
    assert f.model.name == "gauss_markov_plus_white"
    assert abs(f.model.a - true.a) < 4 * f.se["a"]
    assert abs(f.model.k2 - true.k2) < 4 * f.se["k2"]
    assert abs(f.model.r - true.r) < 4 * f.se["r"]
    assert f.k2_ci95[0] < f.model.k2 < f.k2_ci95[1]


def test_ar_fit_and_autocovariance():
    from statsmodels.tsa.arima_process import arma_acovf

    phi = np.array([0.5, 0.3])
    true = M.NoiseModel("ar2", T, a=0.5, k2=1.0, ar=tuple(phi))
    # Autocovariance against statsmodels' ARMA acovf (exact, 1e-12).
    np.testing.assert_allclose(
        M.model_autocovariance(true, 30),
        arma_acovf(np.r_[1.0, -phi], [1.0], nobs=31, sigma2=1.0),
        rtol=1e-12,
    )
    rng = np.random.default_rng(6)
    d = M.simulate(true, N, rng)
    f = M.fit_ar(d - d.mean(), T, 2)
    assert f.model.name == "ar2"
    for j in range(2):  # 4 standard errors, one seed
        assert abs(f.model.ar[j] - phi[j]) < 4 * f.se["ar"][j]
    # Standardised innovations reproduce from the model alone.
    np.testing.assert_allclose(
        M.standardized_innovations(f.model, d - d.mean()), f.innovations, rtol=1e-10
    )


def test_random_walk_fit():
    rng = np.random.default_rng(8)
    d = M.simulate(M.NoiseModel("random_walk", T, a=1.0, k2=1e-6), N, rng)
    f = M.fit_random_walk(d, T)
    assert f.model.a == 1.0 and f.model.name == "random_walk"
    # Increment variance: relative se sqrt(2/N) = 0.7 %; 4 se.
    assert abs(f.model.k2 / 1e-6 - 1) < 4 * math.sqrt(2 / N)


def test_continuous_time_conversion():
    a, k2 = 0.8, 0.0242
    ct = M.continuous_time(M.NoiseModel("gauss_markov", T, a=a, k2=k2), "rad/s")
    # Paper (33)/(43): beta = (1 - a)/T = 0.2/T, q_c = k2/T.
    assert ct["beta_paper_per_s"] == pytest.approx(0.2 / T, rel=1e-12)
    assert ct["q_continuous_paper"] == pytest.approx(k2 / T, rel=1e-12)
    # The exact pair, discretised over T, gives back (a, k2) of (32) to rounding.
    b, qc = ct["beta_per_s"], ct["q_continuous"]
    assert math.exp(-b * T) == pytest.approx(a, rel=1e-12)
    assert qc * (1 - math.exp(-2 * b * T)) / (2 * b) == pytest.approx(k2, rel=1e-12)
    assert ct["correlation_time_s"] == pytest.approx(1 / b)
    assert ct["q_discrete"] == k2
    assert ct["units"]["q_continuous"] == "(rad/s)^2/s"
    rw = M.continuous_time(M.NoiseModel("random_walk_plus_white", T, a=1, k2=1e-6, r=4e-4))
    assert rw["beta_per_s"] == 0.0 == rw["beta_paper_per_s"]
    assert rw["q_continuous"] == pytest.approx(1e-6 / T)
    assert rw["r_white"] == 4e-4
    wh = M.continuous_time(M.NoiseModel("white", T, k2=0.01))
    assert wh["state"] is False and wh["r_white"] == 0.01 and wh["q_discrete"] == 0.0
    neg = M.continuous_time(M.NoiseModel("gauss_markov", T, a=-0.3, k2=1.0))
    assert neg["beta_per_s"] is None and neg["beta_paper_per_s"] == pytest.approx(1.3 / T)


def test_results_load_into_the_fusion_noise_model():
    # The fusion stage's loader reads beta_per_s/q_continuous as given: they must be
    # the exact pair, equal to what its own exact AR(1) rule computes from (a, k2, T).
    fnm = pytest.importorskip("carfuse.fusion.noise_model")
    model = M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242)
    d = {
        "model": "gauss_markov",
        "a": 0.8,
        "k2": 0.0242,
        "sample_time_s": T,
        **{k: v for k, v in M.continuous_time(model).items() if k != "units"},
    }
    from carfuse.model.sensor_error import SensorError

    got = fnm.sensor_error_from(d, "tachometer").components[0]
    ref = SensorError.from_ar1(0.8, 0.0242, T).components[0]
    assert got.beta_per_s == pytest.approx(ref.beta_per_s, rel=1e-12)
    assert got.q_continuous == pytest.approx(ref.q_continuous, rel=1e-12)


def test_bad_series_are_refused():
    with pytest.raises(NoiseError, match="constant"):
        M.fit_ar1(np.ones(100), T)
    x = np.arange(100.0)
    x[17] = np.nan
    with pytest.raises(NoiseError, match="non-finite value at index 17"):
        M.fit_white(x, T)
    with pytest.raises(NoiseError, match="1-D"):
        M.fit_ar1(np.zeros((10, 2)), T)
