"""Tests of the accelerometer pre-filters (SPEC §5), :mod:`carfuse.fusion.prefilter`."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from scipy import stats

from carfuse.fusion.prefilter import (
    PrefilterConfig,
    PrefilterError,
    local_level_filter,
    local_level_smoother,
    prefilter_accel,
    prefilter_axis,
    steady_state_local_level,
)

T = 0.048  # s, the sensors' sample time (SPEC §6)
SIGMA = 0.02  # m/s², accelerometer white-noise std (simulator default)


def _times(n: int) -> np.ndarray:
    return np.arange(n) * T


# ---------------------------------------------------------------- (i) bias removal


def test_constant_bias_removed_within_standard_error():
    """Still window of 5 s (N = 105 samples): the bias estimate is the window mean.

    Reference: the bias b = 0.137 m/s² added to zero specific force plus white noise.
    Tolerance 4 σ/√N: the estimate's error is N(0, σ²/N) (diffuse prior), so a seeded
    draw outside 4 standard errors has probability 6e-5.
    """
    rng = np.random.default_rng(11)
    t = _times(420)
    cfg = PrefilterConfig(white_var=SIGMA**2, still_s=5.0)
    b_true = 0.137
    a = b_true + SIGMA * rng.standard_normal(t.size)
    res = prefilter_axis(t, a, cfg)
    n = res.n_still
    assert n == int(np.sum(t < 5.0)) == 105
    se = SIGMA / math.sqrt(n)
    assert abs(res.bias[-1] - b_true) < 4 * se
    # With the diffuse prior the estimate is the window mean to r/(N P0) relative
    # (2e-6 here); 1e-5 leaves room for nothing else.
    assert res.bias[-1] == pytest.approx(a[:n].mean(), rel=1e-5)
    # Reported variance: exact recursive-least-squares value 1/(1/P0 + N/r) (to round-off).
    assert res.bias_var[-1] == pytest.approx(1 / (1 / cfg.bias0_var + n / SIGMA**2), rel=1e-12)
    # Constant bias model (Q = 0): the estimate is held after the still window.
    assert np.all(res.bias[n:] == res.bias[n - 1])


def test_bias_error_spread_matches_standard_error_over_seeds():
    """Over 400 independent windows the bias errors have std σ/√N.

    The sample std of 400 normal draws has relative standard error 1/√(2·400) = 3.5 %;
    the bound 4 × that = 14 % cannot be met by a wrong N or a wrong σ by a factor √2.
    """
    rng = np.random.default_rng(12)
    t = _times(60)
    cfg = PrefilterConfig(white_var=SIGMA**2, still_s=2.0)  # N = 42
    errs = []
    for _ in range(400):
        b = rng.uniform(-0.3, 0.3)
        res = prefilter_axis(t, b + SIGMA * rng.standard_normal(t.size), cfg)
        errs.append(res.bias[-1] - b)
    se = SIGMA / math.sqrt(res.n_still)
    assert res.n_still == 42
    assert np.std(errs, ddof=1) == pytest.approx(se, rel=4 / math.sqrt(2 * 400))
    assert abs(np.mean(errs)) < 4 * se / math.sqrt(400)


def test_causal_and_offline_bias_and_no_still_window():
    rng = np.random.default_rng(13)
    t = _times(200)
    a = 0.05 + SIGMA * rng.standard_normal(t.size)
    causal = prefilter_axis(t, a, PrefilterConfig(still_s=2.0))
    offline = prefilter_axis(t, a, PrefilterConfig(still_s=2.0, mode="offline"))
    n = causal.n_still
    # Causal: recursive least squares over the still samples seen so far, with the prior
    # b0 = 0 of weight 1/P0: b̂_k = Σz / (k + r/P0) exactly (to round-off).
    r_over_p0 = PrefilterConfig().white_var / PrefilterConfig().bias0_var
    running = np.cumsum(a[:n]) / (np.arange(1, n + 1) + r_over_p0)
    np.testing.assert_allclose(causal.bias[:n], running, rtol=1e-12)
    # Offline (RTS, constant model): the final estimate everywhere, to round-off.
    np.testing.assert_allclose(offline.bias, causal.bias[-1], rtol=1e-12)
    np.testing.assert_allclose(offline.bias_var, causal.bias_var[-1], rtol=1e-9)
    # Without a still window the bias stays at its prior: no correction is made.
    none = prefilter_axis(t, a, PrefilterConfig(still_s=0.0, bias0=0.0, bias0_var=0.5))
    assert none.n_still == 0
    assert np.all(none.bias == 0.0) and np.all(none.bias_var == 0.5)


def test_still_mask_later_in_the_log():
    """A standstill in the middle (e.g. detected from zero wheel speed) measures the bias."""
    rng = np.random.default_rng(14)
    t = _times(400)
    still = (t > 8.0) & (t < 12.0)
    a = 0.2 + SIGMA * rng.standard_normal(t.size) + np.where(still, 0.0, 0.5 * np.sin(t))
    res = prefilter_axis(t, a, PrefilterConfig(mode="offline"), still=still)
    n = int(still.sum())
    assert res.n_still == n
    assert abs(res.bias[0] - 0.2) < 4 * SIGMA / math.sqrt(n)  # same argument as above


# ---------------------------------------------------------------- (ii) steady state


@pytest.mark.parametrize("q_over_r", [1e-3, 1.2, 100.0])
def test_direct_filter_steady_state_gain(q_over_r):
    """The gain converges to the root of K²/(1−K) = q/r (to 1e-9).

    The gain error contracts by about (1−K)² per step; 3000 steps take it below 1e-40
    even for q/r = 1e-3 (K ≈ 0.031), so 1e-9 tests the algebra, not the convergence.
    The closed form is cross-checked against scipy's discrete Riccati solver.
    """
    r = SIGMA**2
    q = q_over_r * r
    t = _times(3000)
    z = np.zeros(t.size)  # the gains do not depend on the data
    _, P, K, Pp = local_level_filter(t, z, q / T, r)
    Kss, Pp_ss, P_ss, Ps_ss = steady_state_local_level(q, r)
    assert K[-1] == pytest.approx(Kss, rel=1e-9, abs=1e-12)
    assert K[-1] ** 2 / (1 - K[-1]) == pytest.approx(q / r, rel=1e-9)
    assert P[-1] == pytest.approx(Kss * r, rel=1e-9)
    assert Pp[-1] == pytest.approx(Pp_ss, rel=1e-9)
    dare = scipy.linalg.solve_discrete_are(np.eye(1), np.eye(1), np.eye(1) * q, np.eye(1) * r)
    assert Pp_ss == pytest.approx(dare[0, 0], rel=1e-9)
    # RTS smoother, middle of the run (steady state on both sides): K r / (2 − K).
    _, Psm = local_level_smoother(np.zeros(t.size), P, Pp)
    assert Psm[t.size // 2] == pytest.approx(Ps_ss, rel=1e-9)


# ---------------------------------------------------------------- (iii) noise reduction


@pytest.mark.parametrize("psd", [0.01, 1e-3])
def test_noise_variance_drops_by_predicted_factor(psd):
    """Random-walk signal + white noise: filtered error variance K r, smoothed K r/(2−K).

    Filter: the steady-state error is an AR(1) process with pole φ = 1 − K, whose
    sample variance over N samples has relative std √(2(1+φ²)/(N(1−φ²))); bound 4×.
    Smoother: error autocorrelation not of a simple form, so its standard error comes
    from 20 batch means (blocks of 990 samples ≫ the ~1/K-sample correlation), bound
    t₁₉(1 − 1e-4) ≈ 4.9 standard errors.
    """
    rng = np.random.default_rng(21)
    n = 20_000
    t = _times(n)
    r = SIGMA**2
    q = psd * T
    truth = np.cumsum(np.sqrt(q) * rng.standard_normal(n))
    z = truth + SIGMA * rng.standard_normal(n)
    K, _, P_post, P_smooth = steady_state_local_level(q, r)
    x, P, _, Pp = local_level_filter(t, z, psd, r)
    xs, _ = local_level_smoother(x, P, Pp)
    skip = 200  # transient: (1−K)^(2·200) < 1e-50 for both psd
    e = (x - truth)[skip:]
    m = e.size
    phi = 1 - K
    rel_se = math.sqrt(2 * (1 + phi**2) / (m * (1 - phi**2)))
    ratio = np.mean(e**2) / r
    assert ratio == pytest.approx(P_post / r, rel=4 * rel_se)
    assert P_post / r == pytest.approx(K)
    es = (xs - truth)[skip:]
    blocks = np.mean((es**2).reshape(20, -1), axis=1)
    se = np.std(blocks, ddof=1) / math.sqrt(20)
    assert abs(np.mean(blocks) - P_smooth) < stats.t.ppf(1 - 1e-4, 19) * se
    # the raw noise, for scale: the drop is real (K ≤ 0.65 here)
    assert np.mean(e**2) < 0.7 * np.mean((z - truth)[skip:] ** 2)


def test_prefilter_accel_end_to_end():
    """Bias + random-walk specific force + noise on both axes: bias removed, noise reduced.

    After the 3 s still window (N = 63) the output error has mean −(b̂ − b), bounded by
    4 σ/√N, plus the filter's error; its variance is the filter's K r plus the bias
    error's (at most (4σ/√N)²), checked against K r + 16 σ²/N with the AR(1) bound above.
    """
    rng = np.random.default_rng(31)
    n = 2000
    t = _times(n)
    cfg = PrefilterConfig(white_var=SIGMA**2, accel_rw_psd=0.01, still_s=3.0)
    still = t < 3.0
    truth = {}
    meas = {}
    for ax, b in (("x", 0.08), ("y", -0.05)):
        s = np.cumsum(np.sqrt(cfg.accel_rw_psd * T) * rng.standard_normal(n))
        s = np.where(still, 0.0, s - s[np.flatnonzero(~still)[0]])
        truth[ax] = s
        meas[ax] = s + b + SIGMA * rng.standard_normal(n)
    ax_f, ay_f = prefilter_accel(t, meas["x"], meas["y"], cfg)
    nst = int(still.sum())
    K, _, P_post, _ = steady_state_local_level(cfg.accel_rw_psd * T, cfg.white_var)
    for est, ax in ((ax_f, "x"), (ay_f, "y")):
        e = (est - truth[ax])[nst + 100 :]
        rel_se = math.sqrt(2 * (1 + (1 - K) ** 2) / (e.size * (1 - (1 - K) ** 2)))
        # sample mean of the AR(1) error: variance P (1 + φ)/((1 − φ) m) = P (2 − K)/(K m)
        mean_se = math.sqrt(P_post * (2 - K) / (K * e.size))
        assert abs(np.mean(e)) < 4 * SIGMA / math.sqrt(nst) + 4 * mean_se
        assert np.mean(e**2) < (P_post + 16 * SIGMA**2 / nst) * (1 + 4 * rel_se)


# ---------------------------------------------------------------- (iv) bad input


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"ax": [0.0, np.nan, 0.0]}, "ax"),
        ({"ay": [0.0, 0.0, np.inf]}, "ay"),
        ({"t": [0.0, 0.1, 0.05]}, "t"),
        ({"t": [0.0, 0.1, 0.1]}, "t"),
        ({"t": [0.0, np.nan, 0.2]}, "t"),
        ({"ay": [0.0, 0.0]}, "ay"),
        ({"ax": [[0.0, 0.0, 0.0]]}, "ax"),
        ({"ax": ["a", "b", "c"]}, "ax"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    args = {"t": [0.0, 0.048, 0.096], "ax": [0.0, 0.0, 0.0], "ay": [0.0, 0.0, 0.0]}
    args.update(kwargs)
    with pytest.raises(PrefilterError, match=rf"^{field}\b"):
        prefilter_accel(args["t"], args["ax"], args["ay"], PrefilterConfig())


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"white_var": 0.0}, "white_var"),
        ({"accel_rw_psd": -1.0}, "accel_rw_psd"),
        ({"still_s": -0.1}, "still_s"),
        ({"bias0_var": float("nan")}, "bias0_var"),
        ({"bias_rw_psd": -1e-9}, "bias_rw_psd"),
        ({"mode": "smooth"}, "mode"),
        ({"white_var": "1e-4"}, "white_var"),
    ],
)
def test_bad_config_names_the_field(kwargs, field):
    with pytest.raises(PrefilterError, match=rf"PrefilterConfig\.{field}"):
        PrefilterConfig(**kwargs)


def test_config_from_dict_and_bad_mask():
    assert PrefilterConfig.from_dict({"still_s": 2}).still_s == 2
    with pytest.raises(PrefilterError, match="still_sec"):
        PrefilterConfig.from_dict({"still_sec": 2})
    t = _times(5)
    with pytest.raises(PrefilterError, match="still must be a boolean"):
        prefilter_accel(t, t, t, PrefilterConfig(), still=np.ones(5))
    with pytest.raises(PrefilterError, match="cfg must be a PrefilterConfig"):
        prefilter_axis(t, t, {"still_s": 1.0})
