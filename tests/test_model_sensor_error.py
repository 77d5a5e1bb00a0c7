"""The one sensor-error model: conversions, exact discretisation, draws and Allan variance."""

import math

import allantools
import numpy as np
import pytest
from scipy.linalg import expm

from carfuse.errors import CarfuseError
from carfuse.model.sensor_error import (
    Component,
    SensorError,
    SensorErrorConfigError,
    ar1_to_gm,
    gm_to_ar1,
)


def _van_loan(F, Qc, T):
    """Independent discretisation (Van Loan 1978): expm of [[-F, Qc], [0, F^T]] T."""
    n = F.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -F, Qc, F.T
    E = expm(M * T)
    Phi = E[n:, n:].T
    return Phi, Phi @ E[:n, n:]


def _composite():
    return SensorError(
        (
            Component("gauss_markov", 2.0, 0.3),
            Component("random_walk", 0.0, 1e-4),
            Component("rate_ramp", 0.0, 1e-6),
        ),
        white_var=0.01,
        sample_time_s=0.01,
        quant_step=0.05,
    )


def test_ar1_round_trip_at_the_paper_values():
    # Reference: the paper's tachometer (43), a = 0.8, k2 = 0.0242 at T = 0.048 s.
    # gm_to_ar1(ar1_to_gm(.)) must give both back to rounding (1e-12 relative).
    beta, q = ar1_to_gm(0.8, 0.0242, 0.048)
    assert beta == pytest.approx(-math.log(0.8) / 0.048, rel=1e-14)
    a, k2 = gm_to_ar1(beta, q, 0.048)
    assert a == pytest.approx(0.8, rel=1e-12) and k2 == pytest.approx(0.0242, rel=1e-12)
    # The stationary variance is k2/(1 - a^2) at any sample time (same process).
    err = SensorError.from_ar1(0.8, 0.0242, 0.048)
    assert err.stationary_var == pytest.approx(0.0242 / (1 - 0.64), rel=1e-12)
    d = err.at(0.01)
    assert d.Qd[0, 0] / (1 - d.Phi[0, 0] ** 2) == pytest.approx(err.stationary_var, rel=1e-12)


def test_unit_root_and_zero_pole():
    rw = SensorError.from_ar1(1.0, 4e-6, 0.02)
    assert rw.components[0].kind == "random_walk"
    assert rw.components[0].q_continuous == pytest.approx(4e-6 / 0.02)
    assert math.isinf(rw.stationary_var)
    white = SensorError.from_ar1(0.0, 0.5, 0.02)
    assert white.components == () and white.white_var_at(0.02) == pytest.approx(0.5)


def test_exact_discretisation_matches_van_loan():
    # Reference: Van Loan's block matrix exponential on the continuous form.
    # Tolerance 1e-12 absolute: both are exact up to rounding of expm.
    err = _composite()
    F, Qc, h = err.continuous()
    for T in (0.001, 0.048, 0.7):
        d = err.at(T)
        Phi, Qd = _van_loan(F, Qc, T)
        np.testing.assert_allclose(d.Phi, Phi, atol=1e-12)
        np.testing.assert_allclose(d.Qd, Qd, atol=1e-12, rtol=1e-9)
        np.testing.assert_array_equal(d.h, h)


def test_white_part_scales_with_rate_and_quantiser_does_not():
    err = _composite()
    # white_var 0.01 at 0.01 s: density 1e-4 unit^2 s; at 0.04 s it is 0.0025 per sample.
    assert err.white_var_at(0.04) == pytest.approx(0.0025 + 0.05**2 / 12, rel=1e-12)


def test_draw_has_the_stationary_variance():
    # AR(1) with a = 0.8: the sample variance of N draws has relative standard error
    # sqrt(2 (1 + a^2) / ((1 - a^2) N)) (Bartlett); 4.5 of them bound a false failure
    # below 1e-5.
    a, k2, n = 0.8, 0.0242, 200_000
    err = SensorError.from_ar1(a, k2, 0.048)
    d = err.simulate(n, 0.048, np.random.default_rng(12))
    rel_se = math.sqrt(2 * (1 + a * a) / ((1 - a * a) * n))
    assert abs(d.var() / err.stationary_var - 1) < 4.5 * rel_se
    # Lag-one correlation a, standard error sqrt((1 - a^2) / N).
    r1 = np.corrcoef(d[:-1], d[1:])[0, 1]
    assert abs(r1 - a) < 4.5 * math.sqrt((1 - a * a) / n)


def test_draws_are_deterministic_and_streams_independent():
    err = _composite()
    g = [np.random.default_rng(s) for s in (1, 2, 3, 4)]
    d1 = err.simulate(500, 0.01, g)
    g = [np.random.default_rng(s) for s in (1, 2, 3, 4)]
    assert np.array_equal(d1, err.simulate(500, 0.01, g))
    # Changing the white part's generator leaves the correlated part's draws alone.
    g2 = [np.random.default_rng(s) for s in (1, 2, 3, 99)]
    nowhite = SensorError(err.components)
    corr = nowhite.simulate(500, 0.01, [np.random.default_rng(s) for s in (1, 2, 3, 4)])
    diff = err.simulate(500, 0.01, g2) - corr
    assert np.std(diff) == pytest.approx(math.sqrt(err.white_var_at(0.01)), rel=0.15)


def test_allan_variance_matches_allantools_on_draws():
    # Reference: allantools.oadev of simulated series. The mean over S seeds of the
    # overlapping Allan variance has relative standard deviation sqrt(2 / (S edf));
    # edf from Greenhall's algorithm for random-walk FM (alpha = -2), the smallest edf
    # of the noise types present, so the bound is conservative; 4.5 sigma.
    err = SensorError((Component("gauss_markov", 1.0, 0.02),), 0.004, 0.01)
    T, n, seeds = 0.01, 2**16, 12
    m = np.array([1, 4, 16, 64, 256, 1024])
    tau = m * T
    est = np.zeros(len(m))
    for s in range(seeds):
        d = err.simulate(n, T, np.random.default_rng(100 + s))
        t, ad, _, _ = allantools.oadev(d, rate=1 / T, data_type="freq", taus=tau)
        np.testing.assert_allclose(t, tau)
        est += ad**2 / seeds
    model = err.allan_var(tau, T)
    for k, mk in enumerate(m):
        edf = allantools.edf_greenhall(alpha=-2, d=2, m=int(mk), N=n, overlapping=True)
        assert abs(est[k] / model[k] - 1) < 4.5 * math.sqrt(2 / (seeds * edf)), (mk, est, model)


def test_dict_round_trip_and_flat_form():
    err = _composite()
    assert SensorError.from_dict(err.to_dict()) == err
    flat = SensorError.from_dict(
        {"kind": "gm", "a": 0.8, "k2": 0.0242, "sample_time_s": 0.048, "r_white": 1e-4}
    )
    assert flat == SensorError.from_ar1(0.8, 0.0242, 0.048, white_var=1e-4)
    cont = SensorError.from_dict({"model": "random_walk", "beta_per_s": 0, "q_continuous": 1e-3})
    assert cont.components[0].kind == "random_walk"


@pytest.mark.parametrize(
    "bad, key",
    [
        ({"kind": "gm", "a": 0.8, "k2": float("nan"), "sample_time_s": 0.048}, "k2"),
        ({"kind": "gm", "a": 1.2, "k2": 0.1, "sample_time_s": 0.048}, "a"),
        ({"kind": "gm", "a": 0.8, "k2": 0.1}, "sample_time_s"),
        ({"kind": "pink", "a": 0.8}, "kind"),
        ({"kind": "gm", "beta_per_s": -1.0, "q_continuous": 1.0}, "beta_per_s"),
        ({"components": [{"kind": "gauss_markov", "beta_per_s": 0.0}]}, "beta_per_s"),
    ],
)
def test_bad_descriptions_are_refused_naming_the_key(bad, key):
    with pytest.raises(SensorErrorConfigError, match=key) as info:
        SensorError.from_dict(bad, where="sensors.tachometer")
    assert isinstance(info.value, CarfuseError)
    assert str(info.value).startswith("sensors.tachometer")


def test_sampled_allan_variance_tends_to_the_continuous_ieee_forms():
    # Reference: IEEE Std 952 continuous forms, valid for tau >> T. At m = 4096 samples
    # the sampled forms differ from them by O(1/m) relative: 1e-3 is a safe tolerance.
    T, tau = 0.01, np.array([40.96])
    gm = Component("gauss_markov", 0.5, 0.02)
    tc = 2.0
    x = tau / tc
    ieee = 0.02 * tc**2 / tau * (1 - (3 - 4 * np.exp(-x) + np.exp(-2 * x)) / (2 * x))
    np.testing.assert_allclose(gm.allan_var(tau, T), ieee, rtol=1e-3)
    rw = Component("random_walk", 0.0, 1e-4)
    np.testing.assert_allclose(rw.allan_var(tau, T), 1e-4 * tau / 3, rtol=1e-3)


def test_first_order_keeps_variance_and_zero_frequency_density():
    # Reference: hand-computed moments. Two GMs of variance 1 (beta 1 and 0.1 1/s):
    # total variance 2, correlation integral 1/1 + 1/0.1 = 11 s, so beta = 2/11.
    two = SensorError((Component("gauss_markov", 1.0, 2.0), Component("gauss_markov", 0.1, 0.2)))
    one, note = two.first_order(100.0)
    (c,) = one.components
    assert c.kind == "gauss_markov" and "approximated" in note
    assert one.stationary_var == pytest.approx(2.0, rel=1e-12)
    assert c.stationary_var / c.beta_per_s == pytest.approx(11.0, rel=1e-12)
    # A ramp of slope spread 1e-3 /s over 50 s dominates a GM of variance 1e-4:
    # a random walk of the ramp's variance at the horizon, q H = (1e-3 H)^2.
    mixed = SensorError(
        (Component("gauss_markov", 1.0, 2e-4), Component("ramp", slope_std_per_s=1e-3))
    )
    rw, note = mixed.first_order(50.0)
    assert rw.components[0].kind == "random_walk" and "dropped" in note
    assert rw.components[0].q_continuous * 50.0 == pytest.approx((1e-3 * 50.0) ** 2, rel=1e-12)
    # Already first order: unchanged, nothing said.
    tach = SensorError.from_ar1(0.8, 0.0242, 0.048)
    assert tach.first_order(20.0) == (tach, "")


def test_ar1_recursion_is_bitwise_lfilter():
    """The compiled AR(1) recursion of (32) against scipy.signal.lfilter (reference),
    tolerance 0: the same operations in the same order (see its docstring)."""
    from scipy.signal import lfilter

    from carfuse.model._recursions import ar1_filter

    rng = np.random.default_rng(32)
    for a in (0.0, 0.5, -0.7, 0.8, 1.0 - 1e-9):
        for n in (0, 1, 2, 417, 20000):
            u = rng.standard_normal(n) * rng.uniform(1e-6, 10.0)
            assert np.array_equal(ar1_filter(a, u), lfilter([1.0], [1.0, -a], u))
