"""Statistical checks of the noise stage: whiteness of ``n`` in (32), unit roots,
stationarity of a log that should come from a sensor at rest.

Directions of the two unit-root tests (they are complementary):

* **ADF** (augmented Dickey-Fuller), H0: *unit root* (random walk, ``a = 1`` in (32)).
  Rejecting (small p) is evidence of stationarity.
* **KPSS**, H0: *level stationarity*. Rejecting (small p) is evidence of a unit root.

``ADF rejects and KPSS does not`` -> stationary; ``ADF does not and KPSS rejects`` ->
integrated (random walk, (34)-(35)); the other two outcomes are inconclusive and are
resolved by the caller with an information criterion.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy import stats

from carfuse.noise.errors import NoiseError

__all__ = [
    "acf",
    "model_change_checks",
    "quantisation",
    "adf_autolag",
    "adf_test",
    "kpss_test",
    "ljung_box",
    "stationarity_checks",
    "unit_root_tests",
    "whiteness_tests",
]

_Z975 = float(stats.norm.ppf(0.975))


def acf(x, nlags: int) -> np.ndarray:
    """Sample autocorrelation ``rho(0..nlags)`` (mean removed, biased ``1/N`` estimator):
    :func:`statsmodels.tsa.stattools.acf` by FFT.

    Parameters
    ----------
    x : array_like, shape (N,)
    nlags : int
        ``< N``.
    """
    from statsmodels.tsa.stattools import acf as sm_acf

    return np.asarray(sm_acf(np.asarray(x, dtype=float), nlags=int(nlags), fft=True))


def ljung_box(n, lags, model_df: int = 0) -> dict[int, tuple[float, float]]:
    """Ljung-Box portmanteau test of whiteness at several lags.

    ``Q(h) = M (M + 2) sum_{j<=h} rho_j^2 / (M - j)``, compared with a chi-square on
    ``h - model_df`` degrees of freedom: the numbers of
    :func:`statsmodels.stats.diagnostic.acorr_ljungbox` (tested against it), with the
    autocorrelation from :func:`acf` by FFT — ``acorr_ljungbox`` correlates directly,
    8 s for 65 536 samples against 5 ms here (measured), too slow for long still logs.

    Parameters
    ----------
    n : array_like, shape (M,)
        Residuals (e.g. ``n(i)`` of (32)).
    lags : iterable of int
        Lags ``h``; those ``<= model_df`` are skipped (no degrees of freedom left).
    model_df : int
        Number of fitted ARMA coefficients.

    Returns
    -------
    dict
        ``{h: (Q, p)}``.

    Examples
    --------
    >>> import numpy as np
    >>> out = ljung_box(np.random.default_rng(0).standard_normal(2000), [5, 10])
    >>> sorted(out), all(p > 0.01 for _, p in out.values())
    ([5, 10], True)
    """
    n = np.asarray(n, dtype=float)
    M = n.size
    lags = sorted({int(h) for h in lags if model_df < int(h) < M})
    if not lags:
        return {}
    rho = acf(n, max(lags))
    j = np.arange(1, max(lags) + 1)
    terms = np.cumsum(rho[1:] ** 2 / (M - j)) * M * (M + 2.0)
    return {
        h: (float(terms[h - 1]), float(stats.chi2.sf(terms[h - 1], h - model_df))) for h in lags
    }


def whiteness_tests(n, lags=(5, 10, 20, 50), model_df: int = 0, alpha: float = 0.01) -> dict:
    """Is ``n`` white, zero-mean, unit-variance and Gaussian?

    Parameters
    ----------
    n : array_like, shape (M,)
        Standardised residuals.
    lags : iterable of int
        Ljung-Box lags; the ACF band is checked on lags ``1..max(lags)``.
    model_df : int
        Fitted ARMA coefficients (Ljung-Box degrees of freedom).
    alpha : float
        Family-wise level of the whiteness decision: each of the ``L`` Ljung-Box lags and
        the ACF-band test is held to ``alpha / (L + 1)`` (Bonferroni), so a white ``n``
        is called non-white with probability at most ``alpha``. Normality: ``alpha``.

    Returns
    -------
    dict
        ``ljung_box_p`` (``{str(lag): p}``), ``ljung_box_min_p``, ``acf_band`` (the 95 %
        half-width ``1.96/sqrt(M)``), ``acf_lags``, ``acf_fraction_inside``,
        ``acf_band_p`` (binomial probability of at least as many lags outside if ``n``
        is white), ``mean_z`` and ``mean_p`` (zero mean), ``variance``,
        ``normality_test``, ``normality_p``, ``skewness``, ``excess_kurtosis``,
        ``white_alpha_each`` (the Bonferroni level), ``white`` (Ljung-Box min p and ACF
        band p both >= that level), ``gaussian`` (normality p >= alpha).
    """
    n = np.asarray(n, dtype=float)
    M = n.size
    lb = ljung_box(n, lags, model_df)
    L = int(min(max(lags), M - 1))
    rho = acf(n, L)[1:]
    band = _Z975 / math.sqrt(M)
    outside = int(np.sum(np.abs(rho) > band))
    acf_p = float(stats.binom.sf(outside - 1, L, 0.05))
    mean_z = float(n.mean() * math.sqrt(M) / n.std())
    norm = stats.normaltest(n)
    lb_min = min((p for _, p in lb.values()), default=float("nan"))
    alpha_each = alpha / (len(lb) + 1)
    return {
        "ljung_box_p": {str(h): p for h, (_, p) in lb.items()},
        "ljung_box_q": {str(h): q for h, (q, _) in lb.items()},
        "ljung_box_min_p": lb_min,
        "acf_band": band,
        "acf_lags": L,
        "acf_fraction_inside": 1.0 - outside / L,
        "acf_band_p": acf_p,
        "mean_z": mean_z,
        "mean_p": float(2 * stats.norm.sf(abs(mean_z))),
        "variance": float(n.var()),
        "normality_test": "D'Agostino-Pearson K2 (scipy.stats.normaltest)",
        "normality_p": float(norm.pvalue),
        "skewness": float(stats.skew(n)),
        "excess_kurtosis": float(stats.kurtosis(n)),
        "white_alpha_each": alpha_each,
        "white": bool(lb_min >= alpha_each and acf_p >= alpha_each),
        "gaussian": bool(norm.pvalue >= alpha),
    }


# ----------------------------------------------------------------------- unit roots


def _default_maxlag(nobs: int, ntrend: int) -> int:
    # Schwert's rule, as statsmodels.tsa.stattools.adfuller
    return min(nobs // 2 - ntrend - 1, int(math.ceil(12.0 * (nobs / 100.0) ** 0.25)))


def _adf_design(x: np.ndarray, ntrend: int, nlag: int):
    """Regression of ``diff x`` on [const, trend, x(t-1), diff x(t-1..t-nlag)], the
    layout of ``statsmodels.tsa.stattools.adfuller``."""
    xdiff = np.diff(x)
    n = xdiff.size - nlag
    cols = []
    if ntrend >= 1:
        cols.append(np.ones(n))
    if ntrend == 2:
        cols.append(np.arange(1.0, n + 1.0))
    cols.append(x[-n - 1 : -1])
    for j in range(1, nlag + 1):
        cols.append(xdiff[nlag - j : nlag - j + n])
    return np.column_stack(cols), xdiff[-n:]


def _nested_ols(X: np.ndarray, y: np.ndarray):
    """Cholesky factor and rotated response of a least-squares problem: the RSS of the
    regression on the first ``k`` columns is ``y'y - sum(z[:k]^2)``. Columns are scaled
    to unit norm first (conditioning)."""
    scale = np.sqrt(np.einsum("ij,ij->j", X, X))
    Xs = X / scale
    G = Xs.T @ Xs
    R = np.linalg.cholesky(G).T  # G = R'R, R upper triangular
    z = np.linalg.solve(R.T, Xs.T @ y)
    return R, z, scale


def adf_autolag(x, regression: str = "c", maxlag: int | None = None) -> int:
    """Lag order of the ADF regression that minimises the AIC.

    Same choice as ``statsmodels.tsa.stattools.adfuller(x, regression, maxlag,
    autolag="AIC")`` (same common sample, same AIC ``n log(2 pi RSS/n) + n + 2k``), but
    all nested regressions come from one Cholesky factorisation, which is ~100x faster
    on long logs.

    Parameters
    ----------
    x : array_like, shape (N,)
    regression : {"c", "ct", "n"}
    maxlag : int, optional
        Default ``ceil(12 (N/100)^(1/4))`` (Schwert).
    """
    x = np.asarray(x, dtype=float)
    ntrend = {"n": 0, "c": 1, "ct": 2}.get(regression)
    if ntrend is None:
        raise NoiseError(f"adf: regression must be 'n', 'c' or 'ct', got {regression!r}")
    if maxlag is None:
        maxlag = _default_maxlag(x.size, ntrend)
    X, y = _adf_design(x, ntrend, maxlag)
    n = y.size
    _, z, _ = _nested_ols(X, y)
    yy = float(y @ y)
    csum = np.cumsum(z * z)
    start = ntrend + 1
    best = None
    for k in range(start, start + maxlag + 1):
        rss = yy - float(csum[k - 1])
        aic = n * (math.log(2 * math.pi * rss / n) + 1.0) + 2.0 * k
        if best is None or aic < best[0]:
            best = (aic, k)
    return best[1] - start


def adf_test(x, regression: str = "c", maxlag: int | None = None) -> dict:
    """Augmented Dickey-Fuller test, H0: unit root.

    The lag order minimises the AIC (:func:`adf_autolag`); the statistic is the
    t-ratio of ``x(t-1)`` in the regression with that lag order on all available
    observations, and p and critical values are MacKinnon's (1994, 2010) -- the same
    numbers as ``statsmodels.tsa.stattools.adfuller(..., autolag="AIC")``.

    Parameters
    ----------
    x : array_like, shape (N,)
    regression : {"c", "ct", "n"}
        Deterministic terms of the test regression.
    maxlag : int, optional
        Upper bound of the AIC lag search (Schwert's rule by default).

    Returns
    -------
    dict
        ``statistic``, ``p``, ``lags``, ``nobs``, ``critical`` (1/5/10 %).
    """
    from statsmodels.tsa.adfvalues import mackinnoncrit, mackinnonp

    x = np.asarray(x, dtype=float)
    ntrend = {"n": 0, "c": 1, "ct": 2}[regression]
    lag = adf_autolag(x, regression, maxlag)
    X, y = _adf_design(x, ntrend, lag)
    n, k = X.shape
    R, z, scale = _nested_ols(X, y)
    beta = np.linalg.solve(R, z) / scale
    e = y - X @ beta
    s2 = float(e @ e) / (n - k)
    Rinv = np.linalg.solve(R, np.eye(k))
    var_level = s2 * float(Rinv[ntrend] @ Rinv[ntrend]) / scale[ntrend] ** 2
    stat = float(beta[ntrend] / math.sqrt(var_level))
    crit = mackinnoncrit(N=1, regression=regression, nobs=n)
    return {
        "statistic": stat,
        "p": float(mackinnonp(stat, regression=regression, N=1)),
        "lags": int(lag),
        "nobs": int(n),
        "critical": {"1%": float(crit[0]), "5%": float(crit[1]), "10%": float(crit[2])},
    }


def kpss_test(x, regression: str = "c") -> dict:
    """KPSS test, H0: level (``"c"``) or trend (``"ct"``) stationarity.

    statsmodels tabulates p only on [0.01, 0.10]; ``p_bound`` says when the true p is
    below (``"<="``) or above (``">="``) the reported value.

    Returns
    -------
    dict
        ``statistic``, ``p``, ``p_bound`` (``"="``, ``"<="`` or ``">="``), ``lags``.
    """
    from statsmodels.tools.sm_exceptions import InterpolationWarning
    from statsmodels.tsa.stattools import kpss

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InterpolationWarning)
        stat, p, lags, _ = kpss(np.asarray(x, float), regression=regression, nlags="auto")
    bound = "="
    if any(issubclass(w.category, InterpolationWarning) for w in caught):
        bound = "<=" if p <= 0.0100001 else ">="
    return {"statistic": float(stat), "p": float(p), "p_bound": bound, "lags": int(lags)}


def unit_root_tests(x, alpha: float = 0.05, regression: str = "c") -> dict:
    """ADF and KPSS on one series, and what they say together.

    Parameters
    ----------
    x : array_like, shape (N,)
    alpha : float
        Level of both tests.
    regression : {"c", "ct"}
        ``"c"``: stationary around a constant vs random walk; ``"ct"``: around a line.

    Returns
    -------
    dict
        ``adf`` and ``kpss`` results, ``decision`` in ``{"stationary", "integrated",
        "inconclusive"}``, ``reason`` (a sentence).
    """
    adf = adf_test(x, regression)
    kp = kpss_test(x, regression)
    adf_rej = adf["p"] < alpha
    kpss_rej = kp["p"] < alpha
    if adf_rej and not kpss_rej:
        decision = "stationary"
    elif kpss_rej and not adf_rej:
        decision = "integrated"
    else:
        decision = "inconclusive"
    what = "level" if regression == "c" else "trend"
    reason = (
        f"ADF (H0 unit root) p = {adf['p']:.3g} ({'rejected' if adf_rej else 'not rejected'}), "
        f"KPSS (H0 {what} stationary) p {kp['p_bound']} {kp['p']:.3g} "
        f"({'rejected' if kpss_rej else 'not rejected'}) at alpha = {alpha:g}"
    )
    return {
        "adf": adf,
        "kpss": kp,
        "alpha": alpha,
        "regression": regression,
        "decision": decision,
        "reason": reason,
    }


# --------------------------------------------------------------------- stationarity


def _p_sup_bridge(stat: float) -> float:
    # sup |Brownian bridge| has the Kolmogorov distribution
    return float(stats.kstwobign.sf(stat))


def stationarity_checks(
    d,
    innovations,
    T: float,
    *,
    integrated: bool,
    long_run_var: float | None = None,
    q: float = 0.0,
    r: float = 0.0,
    alpha: float = 1e-5,
    t0: float = 0.0,
) -> list[dict]:
    """Checks that a log of a sensor at rest has no step, trend, burst or drift.

    All tests use the fitted model, so a random-walk bias is not mistaken for a
    non-stationarity:

    * ``level_shift`` -- CUSUM of the standardised innovations (a step in the level
      of a stationary error shifts their mean); sup of a Brownian bridge.
    * ``variance_change`` -- CUSUM of squares of the innovations (Inclan-Tiao, with the
      kurtosis-robust scale of Sanso et al. 2004): bursts while the vehicle moves.
    * ``outlier`` -- the largest ``|n|`` against the Gaussian maximum of ``M`` samples:
      steps of a random walk, glitches.
    * stationary models: ``half_means`` (first vs second half of ``d``) and ``trend``
      (least-squares slope), both against standard errors from the model's long-run
      variance; random walks: ``drift`` (mean increment against
      ``sqrt((N-1) q + 2 r) / (N-1)``).

    Parameters
    ----------
    d : array_like, shape (N,)
        The log (mean removed).
    innovations : array_like, shape (M,)
        Standardised innovations of the fitted model; they belong to samples
        ``N - M .. N - 1``.
    T : float
        Sample time, s.
    integrated : bool
        The fitted model is a random walk.
    long_run_var : float, optional
        Long-run variance of a stationary model (needed unless ``integrated``).
    q, r : float
        Increment and white variances of a random-walk model.
    alpha : float
        Level of each check.
    t0 : float
        Time of ``d[0]``, s (for the reported locations).

    Returns
    -------
    list of dict
        One entry per check: ``test``, ``statistic``, ``p``, ``t_s`` (location or
        ``None``), ``index`` (sample index into ``d`` or ``None``), ``passed``,
        ``description``.
    """
    d = np.asarray(d, dtype=float)
    n = np.asarray(innovations, dtype=float)
    off = d.size - n.size
    checks = _innovation_checks(n, off, T, t0)
    if integrated:
        checks.append(_drift_check(d, q, r, T))
    else:
        if long_run_var is None or not long_run_var > 0:
            raise NoiseError(
                "stationarity_checks: long_run_var > 0 is needed for a stationary model"
            )
        checks += _mean_checks(d, long_run_var, T)
    return [
        {
            "test": test,
            "statistic": float(stat),
            "p": float(p),
            "index": None if idx is None else int(idx),
            "t_s": None if idx is None else float(t0 + idx * T),
            "passed": bool(p >= alpha),
            "description": text,
        }
        for test, stat, p, idx, text in checks
    ]


def _innovation_checks(n: np.ndarray, off: int, T: float, t0: float) -> list[tuple]:
    """``level_shift``, ``variance_change`` and ``outlier`` checks of the innovations ``n``.

    ``off``: index into the log of ``n[0]``; ``T`` [s] and ``t0`` [s] place the
    reported locations. Each check is ``(test, statistic, p, index, description)``.
    """
    M = n.size
    out = []
    s = n.std()
    S = np.cumsum(n - n.mean())
    k = int(np.argmax(np.abs(S)))
    stat = float(np.abs(S[k]) / (s * math.sqrt(M)))
    out.append((
        "level_shift", stat, _p_sup_bridge(stat), off + k,
        f"level shift near t = {t0 + (off + k) * T:.2f} s (CUSUM of innovations "
        f"{stat:.2f}, p = {_p_sup_bridge(stat):.2g})",
    ))  # fmt: skip
    c = n * n
    C = np.cumsum(c - c.mean())
    k = int(np.argmax(np.abs(C)))
    stat = float(np.abs(C[k]) / math.sqrt(M * c.var()))
    out.append((
        "variance_change", stat, _p_sup_bridge(stat), off + k,
        f"noise level changes near t = {t0 + (off + k) * T:.2f} s (CUSUM of squares "
        f"{stat:.2f}, p = {_p_sup_bridge(stat):.2g}): the sensor was disturbed or moved",
    ))  # fmt: skip
    k = int(np.argmax(np.abs(n)))
    x = float(abs(n[k]))
    p = float(-math.expm1(M * math.log1p(-min(2.0 * stats.norm.sf(x), 1.0 - 1e-16))))
    out.append((
        "outlier", x, p, off + k,
        f"jump/outlier of {x:.1f} standard deviations at t = {t0 + (off + k) * T:.2f} s "
        f"(p = {p:.2g} for the largest of {M} Gaussian innovations)",
    ))  # fmt: skip
    return out


def _drift_check(d: np.ndarray, q: float, r: float, T: float) -> tuple:
    """``drift`` of a random walk: the mean increment against ``sqrt((N-1) q + 2 r) / (N-1)``."""
    dd = np.diff(d)
    se = math.sqrt(dd.size * q + 2.0 * r) / dd.size
    z = float(dd.mean() / se) if se > 0 else 0.0
    p = float(2 * stats.norm.sf(abs(z)))
    text = (
        f"drift of {dd.mean() / T:.3g} per s ({z:.1f} standard errors of a driftless "
        f"random walk, p = {p:.2g})"
    )
    return ("drift", abs(z), p, None, text)


def _mean_checks(d: np.ndarray, long_run_var: float, T: float) -> list[tuple]:
    """``half_means`` and ``trend`` of a stationary log, against its long-run variance."""
    N = d.size
    h = N // 2
    diff = float(d[h:].mean() - d[:h].mean())
    se = math.sqrt(long_run_var / h + long_run_var / (N - h))
    z = diff / se
    p = float(2 * stats.norm.sf(abs(z)))
    half = (
        "half_means", abs(z), p, None,
        f"second-half mean differs from first-half mean by {diff:.3g} "
        f"({z:.1f} standard errors, p = {p:.2g})",
    )  # fmt: skip
    i = np.arange(N, dtype=float)
    i -= i.mean()
    sii = float(i @ i)
    slope = float(i @ d) / sii
    se = math.sqrt(long_run_var / sii)
    z = slope / se
    p = float(2 * stats.norm.sf(abs(z)))
    text = f"linear trend of {slope / T:.3g} per s ({z:.1f} standard errors, p = {p:.2g})"
    return [half, ("trend", abs(z), p, None, text)]


# ------------------------------------------------------- checks against a fitted model


def quantisation(y, max_levels: int = 65536) -> dict:
    """Is the reading quantised: how many distinct levels, and on what step?

    Quantised when the distinct values are at most ``max_levels`` and fewer than a
    tenth of the samples, and all of them sit on one grid: every difference of distinct
    levels is an integer multiple (within 1e-6 of a step) of the smallest. For long
    logs the first 2²⁰ samples are inspected (the levels of a still sensor are visited
    within seconds).

    Returns
    -------
    dict
        ``detected``, ``n_levels``, ``step`` [unit] (``None`` if not quantised),
        ``var`` (step²/12, [unit²]), ``samples_inspected``.

    Examples
    --------
    >>> import numpy as np
    >>> y = 0.5 * np.round(np.random.default_rng(0).standard_normal(5000) / 0.5)
    >>> q = quantisation(y)
    >>> q["detected"], q["step"]
    (True, 0.5)
    """
    y = np.asarray(y, dtype=float)[: 1 << 20]
    levels = np.unique(y)
    out = {"detected": False, "n_levels": int(levels.size), "step": None, "var": 0.0}
    out["samples_inspected"] = int(y.size)
    if levels.size < 2 or levels.size > max_levels or levels.size > y.size // 10:
        return out
    gaps = np.diff(levels)
    step = float(gaps.min())
    k = (levels - levels[0]) / step
    if np.max(np.abs(k - np.round(k))) > 1e-6 * max(1.0, float(k.max())):
        return out
    out.update(detected=True, step=step, var=step * step / 12.0)
    return out


def _step_check(y, T, avar_fn, alpha, t0):
    """Largest difference of adjacent window means against the model's ``2 σ²_A(τ)``."""
    N = y.size
    c = np.concatenate(([0.0], np.cumsum(y - y.mean())))
    ms = [m for m in (10 ** np.arange(1, 8)).astype(int) if 8 * m <= N]
    best = None
    n_tests = sum(N / m for m in ms)
    for m in ms:
        means = (c[m:] - c[:-m]) / m  # mean of y[j : j + m]
        D = means[m:] - means[:-m]
        sd = math.sqrt(2.0 * float(avar_fn(np.array([m * T]))[0]))
        j = int(np.argmax(np.abs(D)))
        z = float(abs(D[j]) / sd)
        if best is None or z > best[0]:
            best = (z, j + m, m)
    z, k, m = best
    p = float(min(1.0, n_tests * 2.0 * stats.norm.sf(z)))
    return {
        "test": "step",
        "statistic": z,
        "p": p,
        "index": k,
        "t_s": float(t0 + k * T),
        "passed": bool(p >= alpha),
        "description": f"level step at t = {t0 + k * T:.2f} s: adjacent {m * T:.3g} s means "
        f"differ by {z:.1f} times the fitted model's Allan deviation sqrt(2) (p = {p:.2g} "
        f"over {n_tests:.0f} windows)",
    }


def _burst_check(y, T, avar_fn, alpha, t0):
    """Windows whose short-τ noise power exceeds the model's ``σ²_A(T)`` (motion, bumps)."""
    N = y.size
    W = int(min(max(100, round(1.0 / T)), max(N // 20, 10)))
    nw = (N - 1) // W
    dy2 = np.diff(y[: nw * W + 1]) ** 2 / 2.0
    ratio = dy2.reshape(nw, W).mean(axis=1) / float(avar_fn(np.array([T]))[0])
    nu = W / 1.5  # squared differences of white noise: lag-1 correlation -1/2
    j = int(np.argmax(ratio))
    p = float(min(1.0, nw * stats.chi2.sf(nu * ratio[j], nu)))
    return {
        "test": "burst",
        "statistic": float(ratio[j]),
        "p": p,
        "index": j * W,
        "t_s": float(t0 + j * W * T),
        "passed": bool(p >= alpha),
        "description": f"noise burst at t = {t0 + j * W * T:.2f}..{t0 + (j + 1) * W * T:.2f} s: "
        f"{ratio[j]:.2f} times the fitted model's short-term Allan variance (p = {p:.2g} "
        f"over {nw} windows): the sensor was disturbed or moved",
    }


def model_change_checks(y, T: float, avar_fn, alpha: float = 1e-5, t0: float = 0.0) -> list:
    r"""Steps and bursts beyond what a fitted error model predicts (issue 15 item 2).

    The wander of a fitted bias instability or random walk is *in* the model: under it
    the difference of two adjacent ``m``-sample means has variance exactly
    :math:`2σ^2_A(mT)` (the definition of the Allan variance), and half a squared
    first difference has mean :math:`σ^2_A(T)`. So

    * ``step``: the largest ``|difference of adjacent means|`` over all positions and
      window lengths 10, 100, … samples, against :math:`\sqrt{2σ^2_A}`, Gaussian,
      Bonferroni over the ``Σ N/m`` nearly independent windows;
    * ``burst``: 1-s windows (≥ 100 samples) of half squared first differences against
      :math:`σ^2_A(T)`, χ² on ``W/1.5`` degrees of freedom, Bonferroni over windows.

    Parameters
    ----------
    y : array_like, shape (N,)
        The log [unit].
    T : float
        Sample time [s].
    avar_fn : callable
        ``tau -> Allan variance`` of the fitted model [unit²].
    alpha : float
        Level of each check.
    t0 : float
        Time of ``y[0]`` [s].

    Returns
    -------
    list of dict
        As :func:`stationarity_checks`.
    """
    y = np.asarray(y, dtype=float)
    return [_step_check(y, T, avar_fn, alpha, t0), _burst_check(y, T, avar_fn, alpha, t0)]
