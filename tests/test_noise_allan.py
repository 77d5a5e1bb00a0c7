"""Tests of carfuse.noise.allan: overlapping ADEV, edf, analytic AVAR, IEEE 952 terms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from carfuse.noise import NoiseError
from carfuse.noise import allan as A
from carfuse.noise import models as M

T = 0.048


def _fixed_series(n=20000):
    # Fixed, seeded series: random-walk bias + white noise on top of gravity.
    rng = np.random.default_rng(12345)
    return 9.81 + np.cumsum(1e-3 * rng.standard_normal(n)) + 0.02 * rng.standard_normal(n)


def test_oadev_matches_allantools():
    # Same estimator (NIST SP 1065 eq. 11, phase from the mean-removed cumulative sum):
    # agreement to 1e-10 relative (issue 5), i.e. only rounding differs.
    allantools = pytest.importorskip("allantools")
    y = _fixed_series()
    ad = A.allan_deviation(y, T)
    taus, dev, _, ns = allantools.oadev(y, rate=1.0 / T, data_type="freq", taus=ad.tau)
    np.testing.assert_allclose(taus, ad.tau, rtol=1e-12)
    np.testing.assert_allclose(ad.adev, dev, rtol=1e-10, atol=0)
    np.testing.assert_array_equal(ad.n_terms, ns)
    # and on an explicit m list up to N/2 - 1 (3 second differences; allantools drops
    # averaging factors with a single one)
    m = np.array([1, 3, 7, 100, y.size // 2 - 1])
    avar, _ = A.overlapping_avar(y, T, m)
    _, dev2, _, _ = allantools.oadev(y, rate=1.0 / T, data_type="freq", taus=m * T)
    np.testing.assert_allclose(np.sqrt(avar), dev2, rtol=1e-10, atol=0)


def test_edf_and_interval_match_allantools():
    # SP 1065 Table 5 edf and the chi-square interval, same formulas as allantools:
    # equal to rounding (1e-12).
    allantools = pytest.importorskip("allantools")
    n_phase = 20001
    for alpha in (2, 1, 0, -1, -2):
        for m in (1, 2, 10, 1000):
            ref = allantools.edf_simple(n_phase, m, alpha)
            assert A.edf_overlapping(n_phase, [m], alpha)[0] == pytest.approx(ref, rel=1e-12)
    y = _fixed_series()
    ad = A.allan_deviation(y, T, ci=0.683)
    for j in (0, 10, 20):
        lo, hi = allantools.confidence_interval(ad.adev[j], ad.edf[j], ci=0.683)
        assert ad.lo[j] == pytest.approx(lo, rel=1e-12)
        assert ad.hi[j] == pytest.approx(hi, rel=1e-12)
    with pytest.raises(NoiseError, match="alpha must be"):
        A.edf_overlapping(n_phase, [1], 3)


def test_closed_form_ar1_equals_general_formula():
    # The AR(1) closed form and the autocovariance sum are two exact expressions of
    # the same expectation: equal to rounding (1e-12).
    m = np.array([1, 2, 3, 10, 100, 1000])
    for a in (0.8, math.exp(-T), -0.5):
        g = M.model_autocovariance(M.NoiseModel("gauss_markov", T, a=a, k2=0.0242), 2000)
        np.testing.assert_allclose(
            A.avar_ar1(a, 0.0242, m), A.avar_from_autocovariance(g, m), rtol=1e-12
        )
    # m = 1: AVAR = var (1 - a); white noise: sigma2 / m; random walk: q (2m^2+1)/(6m).
    assert A.avar_ar1(0.8, 0.36, [1])[0] == pytest.approx(1.0 * 0.2, rel=1e-12)
    g = np.zeros(400)
    g[0] = 2.0
    np.testing.assert_allclose(
        A.avar_from_autocovariance(g, [1, 7, 200]), 2.0 / np.array([1, 7, 200])
    )
    assert A.avar_random_walk(3.0, [1])[0] == pytest.approx(1.5)


def test_discrete_gauss_markov_tends_to_continuous_formula():
    # Sampling a continuous GM (tc = 1 s) at T = 1 ms: the discrete AVAR of averages of
    # samples differs from the continuous one by O(T/tau); at tau >= 0.1 s, < 2 %.
    Ts, tc, s2 = 1e-3, 1.0, 0.01**2
    a = math.exp(-Ts / tc)
    m = np.array([100, 300, 1000, 3000, 10000])
    disc = A.avar_ar1(a, s2 * (1 - a * a), m)
    cont = A.avar_gauss_markov_continuous(s2, tc, m * Ts)
    np.testing.assert_allclose(disc, cont, rtol=0.02)


@pytest.mark.parametrize(
    "model",
    [
        M.NoiseModel("white", T, k2=4e-4),
        M.NoiseModel("gauss_markov", T, a=0.8, k2=0.0242),
        M.NoiseModel("random_walk", T, a=1.0, k2=1e-6),
        M.NoiseModel("random_walk_plus_white", T, a=1.0, k2=1e-6, r=4e-4),
        M.NoiseModel("gauss_markov_plus_white", T, a=0.95, k2=1e-4, r=1e-3),
        M.NoiseModel("ar2", T, a=0.5, k2=1.0, ar=(0.5, 0.3)),
    ],
    ids=lambda m: m.name,
)
def test_predicted_adev_matches_long_simulations(model):
    # Empirical overlapping ADEV of long simulated series against the analytic
    # prediction. The estimator's relative standard error is ~1/sqrt(2 edf); we use
    # the averaging factors where edf >= 100 (m <= N/60 or so) and allow 5 of those
    # standard errors at each point (about 15 points: joint false-failure < 1e-4).
    # The mean over 4 seeds is compared, so each se shrinks by 2.
    n, seeds = 2**18, 4
    m = A.default_m(n, per_decade=5, max_fraction=0.25)
    pred = A.predicted_adev(model, m)
    emp = np.zeros(m.size)
    for ss in np.random.SeedSequence(99).spawn(seeds):
        y = M.simulate(model, n, np.random.default_rng(ss))
        emp += np.sqrt(A.overlapping_avar(y, T, m)[0]) / seeds
    slope = A._local_slope(m * T, pred, 1)
    edf = A.edf_overlapping(n + 1, m, A.noise_type_from_slope(slope))
    use = edf >= 100
    assert use.sum() >= 8
    rel_se = 1.0 / np.sqrt(2.0 * edf[use] * seeds)
    z = np.abs(emp[use] / pred[use] - 1.0) / rel_se
    assert z.max() < 5.0, (m[use], z)


def test_ieee952_terms_on_exact_curves():
    # On the exact AVAR of "random walk + white" the -1/2 region gives N = sqrt(r T)
    # (white noise PSD) and the +1/2 region K = sqrt(q / T). The curve only approaches
    # the asymptotes (mixture), so 10 % is allowed; the minimum is a V, not flat.
    r, q = 4e-4, 1e-6
    m = A.default_m(10**7, per_decade=10)
    adev = A.predicted_adev(M.NoiseModel("random_walk_plus_white", T, a=1, k2=q, r=r), m)
    t = A.ieee952_terms(m * T, adev)
    assert t["N"] == pytest.approx(math.sqrt(r * T), rel=0.10)
    assert t["K"] == pytest.approx(math.sqrt(q / T), rel=0.10)
    assert t["B_flat"] is False
    assert t["B"] == pytest.approx(adev.min() / A.BIAS_INSTABILITY_FACTOR)
    # A curve with a flat floor (white + flicker-like plateau + RW) is flagged flat.
    tau = np.logspace(-1, 4, 60)
    flat = np.sqrt(0.01**2 / tau + 1e-6 + 1e-12 * tau)
    assert A.ieee952_terms(tau, flat)["B_flat"] is True
    # Pure white: no +1/2 region.
    tw = A.ieee952_terms(m * T, A.predicted_adev(M.NoiseModel("white", T, k2=r), m))
    assert tw["K"] is None and tw["N"] == pytest.approx(math.sqrt(r * T), rel=1e-6)


def test_allan_input_checks():
    with pytest.raises(NoiseError, match="averaging factors"):
        A.overlapping_avar(np.arange(10.0), T, [6])
    with pytest.raises(NoiseError, match="1-D series"):
        A.overlapping_avar(np.zeros(2), T, [1])
