"""Tests of carfuse.noise.diagnostics: Ljung-Box, ACF, ADF/KPSS, stationarity checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from carfuse.noise import NoiseError
from carfuse.noise import diagnostics as D
from carfuse.noise import models as M

T = 0.048


def test_acf_and_ljung_box_match_statsmodels():
    # Same formulas as statsmodels (biased ACF, Q = n(n+2) sum rho^2/(n-k), chi2 on
    # lags - model_df): equal to rounding (1e-10).
    from statsmodels.stats.diagnostic import acorr_ljungbox
    from statsmodels.tsa.stattools import acf

    rng = np.random.default_rng(0)
    x = rng.standard_normal(3000) + 0.1 * np.sin(np.arange(3000) / 5.0)
    np.testing.assert_allclose(D.acf(x, 60), acf(x, nlags=60, fft=True), rtol=0, atol=1e-12)
    for model_df in (0, 2):
        ref = acorr_ljungbox(x, lags=[5, 10, 20, 50], model_df=model_df)
        mine = D.ljung_box(x, [5, 10, 20, 50], model_df)
        for h in (5, 10, 20, 50):
            assert mine[h][0] == pytest.approx(ref.loc[h, "lb_stat"], rel=1e-10)
            assert mine[h][1] == pytest.approx(ref.loc[h, "lb_pvalue"], rel=1e-8, abs=1e-300)
    assert 2 not in D.ljung_box(x, [2, 5], model_df=2)  # no degrees of freedom left


def test_whiteness_tests_are_calibrated_and_powerful():
    # Under H0 (white Gaussian n) the Ljung-Box p-values are uniform: a KS test of 200
    # of them against U(0,1) must not reject at 1e-3. The family-wise "white" decision
    # at alpha = 0.01 is wrong at most 1 % of the time: the count of false rejections
    # in 200 series stays below Binomial(200, 0.01)'s 0.999 quantile.
    # An AR(1) with a = 0.2 (N = 2000) is rejected in every case (power ~ 1).
    p10, false_rej, ar_rej = [], 0, 0
    for ss in np.random.SeedSequence(3).spawn(200):
        rng = np.random.default_rng(ss)
        n = rng.standard_normal(2000)
        w = D.whiteness_tests(n, (5, 10, 20, 50), 0, alpha=0.01)
        p10.append(w["ljung_box_p"]["10"])
        false_rej += not w["white"]
        ar = M.simulate(M.NoiseModel("gauss_markov", T, a=0.2, k2=1.0), 2000, rng)
        ar_rej += not D.whiteness_tests(ar, (5, 10, 20, 50), 0, alpha=0.01)["white"]
    assert stats.kstest(p10, "uniform").pvalue > 1e-3
    assert false_rej <= stats.binom.ppf(0.999, 200, 0.01)
    assert ar_rej == 200


def test_whiteness_fields():
    rng = np.random.default_rng(1)
    w = D.whiteness_tests(rng.standard_normal(5000), (5, 10), 1)
    assert w["acf_band"] == pytest.approx(1.959964 / math.sqrt(5000), rel=1e-6)
    assert set(w["ljung_box_p"]) == {"5", "10"}
    assert 0 <= w["acf_fraction_inside"] <= 1
    assert w["normality_test"].startswith("D'Agostino")
    assert w["white_alpha_each"] == pytest.approx(0.01 / 3)


@pytest.mark.parametrize("regression", ["c", "ct", "n"])
def test_adf_matches_statsmodels(regression):
    # Our fast AIC lag search + t-ratio must reproduce statsmodels' adfuller(autolag=
    # "AIC") exactly: same lag, statistic and p to 1e-9 (different linear algebra).
    from statsmodels.tsa.stattools import adfuller

    for seed, model in enumerate(
        [
            M.NoiseModel("random_walk_plus_white", T, a=1, k2=1e-6, r=4e-4),
            M.NoiseModel("gauss_markov", T, a=0.95, k2=1e-4),
            M.NoiseModel("ar2", T, a=0.5, k2=1.0, ar=(0.5, 0.3)),
        ]
    ):
        x = M.simulate(model, 3000, np.random.default_rng(seed))
        ref = adfuller(x, regression=regression, autolag="AIC", result_object=False)
        mine = D.adf_test(x, regression)
        assert mine["lags"] == ref[2]
        assert mine["nobs"] == ref[3]
        assert mine["statistic"] == pytest.approx(ref[0], rel=1e-9)
        assert mine["p"] == pytest.approx(ref[1], rel=1e-9, abs=1e-12)
        assert mine["critical"]["5%"] == pytest.approx(ref[4]["5%"], rel=1e-12)
    with pytest.raises(NoiseError, match="regression must be"):
        D.adf_autolag(x, "q")


def test_unit_root_decisions():
    # 37500-sample logs like the project's: a random-walk bias with white noise is
    # integrated; a Gauss-Markov error with a = 0.8 (and with beta = 1/s) stationary.
    n = 37500
    rw = M.simulate(
        M.NoiseModel("random_walk_plus_white", T, a=1, k2=1e-6, r=4e-4), n, np.random.default_rng(5)
    )
    r = D.unit_root_tests(rw)
    assert r["decision"] == "integrated", r["reason"]
    assert r["kpss"]["p_bound"] == "<="  # KPSS p below statsmodels' table
    for a in (0.8, math.exp(-T)):
        gm = M.simulate(M.NoiseModel("gauss_markov", T, a=a, k2=0.01), n, np.random.default_rng(6))
        assert D.unit_root_tests(gm)["decision"] == "stationary"


def _gm(n=37500, seed=0):
    model = M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242)
    d = M.simulate(model, n, np.random.default_rng(seed))
    return d - d.mean(), model


def _checks(d, model, **kw):
    n = M.standardized_innovations(model, d)
    return {
        c["test"]: c
        for c in D.stationarity_checks(
            d, n, T, integrated=False, long_run_var=M.long_run_variance(model), **kw
        )
    }


def test_stationarity_checks_pass_on_clean_log():
    # Each check at the default alpha = 1e-5: 5 checks on a clean log, false failure
    # < 5e-5.
    d, model = _gm()
    for name, c in _checks(d, model).items():
        assert c["passed"], (name, c)


def test_stationarity_checks_find_step_burst_trend():
    d, model = _gm(seed=1)
    step = d.copy()
    step[20000:] += 0.5  # a 0.5 rad/s step: 1.9 stationary standard deviations
    c = _checks(step - step.mean(), model)
    assert not c["level_shift"]["passed"]
    assert abs(c["level_shift"]["t_s"] - 20000 * T) < 5.0  # located within 5 s
    burst = d.copy()
    burst[10000:11000] *= 4.0  # vibration while moving
    c = _checks(burst, model)
    assert not c["variance_change"]["passed"]
    trend = d + 0.4 * np.linspace(-0.5, 0.5, d.size)
    c = _checks(trend, model)
    assert not c["trend"]["passed"] and "trend" in c["trend"]["description"]
    assert not c["half_means"]["passed"]


def test_drift_check_of_random_walk():
    q, r, n = 1e-6, 4e-4, 37500
    model = M.NoiseModel("random_walk_plus_white", T, a=1.0, k2=q, r=r)
    d = M.simulate(model, n, np.random.default_rng(2))
    drift = d + 2.0 * np.linspace(0, 1, n)  # 2 m/s^2 over the log: ~10 se of the drift
    for y, ok in ((d, True), (drift, False)):
        innov = M.standardized_innovations(model, y)
        c = {x["test"]: x for x in D.stationarity_checks(y, innov, T, integrated=True, q=q, r=r)}
        assert c["drift"]["passed"] is ok
    with pytest.raises(NoiseError, match="long_run_var"):
        D.stationarity_checks(d, innov, T, integrated=False)
