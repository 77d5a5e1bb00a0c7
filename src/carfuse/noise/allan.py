"""Overlapping Allan deviation of a sensor log, its confidence intervals, the IEEE Std
952 noise terms read off it, and the Allan variance the fitted error models predict.

The sensor reading ``y`` (any unit ``u``) plays the role of the "frequency" of the
time-and-frequency literature: with the phase ``x(j) = T * sum_{i<j} (y(i) - mean y)``
(``x(0) = 0``, ``N + 1`` samples) the overlapping Allan variance at ``tau = m T`` is

    sigma^2(tau) = sum_j (x(j+2m) - 2 x(j+m) + x(j))^2 / (2 tau^2 (N + 1 - 2m))

(NIST SP 1065 eq. (11)), i.e. half the mean square difference of adjacent ``m``-sample
averages, in ``u^2``. :func:`allan_deviation` computes it with :func:`allantools.oadev`
(``data_type="freq"``; 0.5 s of CPU and ~25 B per sample for 8.6 M samples and 60 τ,
measured) and its equivalent degrees of freedom with Greenhall's algorithm
(:func:`allantools.edf_greenhall`, exact for power-law noise, where NIST Table 5's
simple forms of :func:`edf_overlapping` are approximations). :func:`overlapping_avar`
is the plain-numpy form, kept as the reference it is tested against.

The analytic Allan variances below are exact for the *discrete* models of
:mod:`carfuse.noise.models` (expectation of the estimator above).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from carfuse.model.sensor_error import stationary_var_ar1
from carfuse.noise.errors import NoiseError
from carfuse.noise.models import NoiseModel, model_autocovariance

__all__ = [
    "BIAS_INSTABILITY_FACTOR",
    "AllanDeviation",
    "allan_deviation",
    "avar_ar1",
    "avar_from_autocovariance",
    "avar_gauss_markov_continuous",
    "avar_random_walk",
    "avar_white",
    "default_m",
    "edf_greenhall",
    "edf_overlapping",
    "ieee952_terms",
    "noise_type_from_slope",
    "overlapping_avar",
    "predicted_adev",
]

#: ``sqrt(2 ln 2 / pi)``: the Allan deviation of flicker (bias-instability) noise of
#: coefficient ``B`` is ``B * 0.664`` (IEEE Std 952-1997, Annex C).
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)


@dataclass(frozen=True)
class AllanDeviation:
    """Overlapping Allan deviation of one log.

    Attributes
    ----------
    tau : ndarray, shape (K,)
        Averaging times ``m T``, s.
    m : ndarray of int, shape (K,)
        Averaging factors.
    adev : ndarray, shape (K,)
        Allan deviation, signal unit.
    lo, hi : ndarray, shape (K,)
        Confidence interval of ``adev`` at level ``ci`` (chi-square on ``edf``).
    edf : ndarray, shape (K,)
        Equivalent degrees of freedom (NIST SP 1065 Table 5).
    alpha : ndarray of int, shape (K,)
        Power-law noise type used for ``edf`` (``S_y(f) ~ f^alpha``: 0 white,
        -1 flicker, -2 random walk).
    n_terms : ndarray of int, shape (K,)
        Second differences averaged, ``N + 1 - 2m``.
    ci : float
        Confidence level of ``lo``/``hi``.
    """

    tau: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    n_terms: np.ndarray
    ci: float

    def to_dict(self) -> dict:
        """JSON-ready lists."""
        return {
            "tau_s": self.tau.tolist(),
            "m": self.m.astype(int).tolist(),
            "adev": self.adev.tolist(),
            "ci_lo": self.lo.tolist(),
            "ci_hi": self.hi.tolist(),
            "edf": self.edf.tolist(),
            "alpha": self.alpha.astype(int).tolist(),
            "n_terms": self.n_terms.astype(int).tolist(),
            "ci": self.ci,
        }


def default_m(n: int, per_decade: int = 10, max_fraction: float = 0.25) -> np.ndarray:
    """Log-spaced averaging factors ``1 .. max_fraction * n`` (unique integers).

    ``max_fraction = 0.25`` is Stable32's stop ratio for the overlapping ADEV.
    """
    m_max = max(1, int(max_fraction * n))
    k = int(math.floor(per_decade * math.log10(m_max))) + 1
    m = np.unique(np.round(np.logspace(0.0, math.log10(m_max), max(k, 1))).astype(int))
    return m[(m >= 1) & (m <= (n // 2))]


def overlapping_avar(y, T: float, m) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan variance of a rate-type series.

    Parameters
    ----------
    y : array_like, shape (N,)
        Sensor reading, unit ``u``.
    T : float
        Sample time, s.
    m : array_like of int, shape (K,)
        Averaging factors, ``1 <= m <= N/2``.

    Returns
    -------
    avar : ndarray, shape (K,)
        Allan variance, ``u^2``.
    n_terms : ndarray of int, shape (K,)
        Number of second differences, ``N + 1 - 2m``.
    """
    y = np.asarray(y, dtype=float)
    m = np.atleast_1d(np.asarray(m)).astype(int)
    if y.ndim != 1 or y.size < 3:
        raise NoiseError(f"overlapping_avar: need a 1-D series of >= 3 samples, got {y.shape}")
    if np.any(m < 1) or np.any(2 * m > y.size):
        raise NoiseError(f"overlapping_avar: averaging factors must be in [1, {y.size // 2}]")
    # Phase, as allantools.frequency2phase: mean removed first (precision), x(0) = 0.
    x = np.concatenate(([0.0], np.cumsum(y - np.mean(y)) * T))
    avar = np.empty(m.size)
    nt = np.empty(m.size, dtype=int)
    for j, mj in enumerate(m):
        v = x[2 * mj :] - 2.0 * x[mj:-mj] + x[: -2 * mj]
        nt[j] = v.size
        tau = mj * T
        avar[j] = float(v @ v) / (2.0 * v.size * tau * tau)
    return avar, nt


def edf_overlapping(n_phase: int, m, alpha) -> np.ndarray:
    """Equivalent degrees of freedom of the overlapping Allan variance.

    NIST SP 1065 Table 5 (Howe, Allan & Barnes 1981), as ``allantools.edf_simple``.

    Parameters
    ----------
    n_phase : int
        Number of phase samples (``N + 1`` for ``N`` rate samples).
    m : array_like of int
        Averaging factors.
    alpha : int or array_like of int
        Noise type ``S_y ~ f^alpha``, in ``{2, 1, 0, -1, -2}``.
    """
    N = float(n_phase)
    m = np.atleast_1d(np.asarray(m, dtype=float))
    al = np.broadcast_to(np.asarray(alpha), m.shape)
    out = np.empty(m.shape)
    for j, (mj, a) in enumerate(zip(m, al, strict=True)):
        if a == 2:
            e = (N + 1) * (N - 2 * mj) / (2 * (N - mj))
        elif a == 1:
            e = math.exp(
                math.sqrt(math.log((N - 1) / (2 * mj)) * math.log((2 * mj + 1) * (N - 1) / 4))
            )
        elif a == 0:
            e = (3 * (N - 1) / (2 * mj) - 2 * (N - 2) / N) * (4 * mj * mj / (4 * mj * mj + 5))
        elif a == -1:
            e = 2 * (N - 2) / (2.3 * N - 4.9) if mj == 1 else 5 * N * N / (4 * mj * (N + 3 * mj))
        elif a == -2:
            e = (N - 2) / (mj * (N - 3) ** 2) * ((N - 1) ** 2 - 3 * mj * (N - 1) + 4 * mj * mj)
        else:
            raise NoiseError(f"edf_overlapping: alpha must be in {{2, 1, 0, -1, -2}}, got {a}")
        out[j] = e
    return out


def edf_greenhall(n_phase: int, m, alpha) -> np.ndarray:
    """Greenhall's equivalent degrees of freedom of the overlapping Allan variance.

    :func:`allantools.edf_greenhall` (``d = 2``, overlapping), per averaging factor;
    arguments as :func:`edf_overlapping` (``alpha`` one noise type per ``m``).
    """
    import allantools

    m = np.atleast_1d(np.asarray(m)).astype(int)
    al = np.broadcast_to(np.asarray(alpha, dtype=int), m.shape)
    return np.array(
        [
            float(allantools.edf_greenhall(int(a), 2, int(mj), int(n_phase), overlapping=True))
            for mj, a in zip(m, al, strict=True)
        ]
    )


def _local_slope(tau: np.ndarray, dev: np.ndarray, half: int = 1) -> np.ndarray:
    """d log(dev) / d log(tau) by a least-squares line over ``2 half + 1`` points."""
    lt, ld = np.log(tau), np.log(dev)
    s = np.empty(tau.size)
    for i in range(tau.size):
        lo, hi = max(0, i - half), min(tau.size, i + half + 1)
        if hi - lo < 2:
            s[i] = 0.0
            continue
        x = lt[lo:hi] - lt[lo:hi].mean()
        s[i] = float(x @ (ld[lo:hi] - ld[lo:hi].mean()) / (x @ x))
    return s


def noise_type_from_slope(slope) -> np.ndarray:
    """Power-law noise type ``alpha`` from the log-log slope of an Allan deviation.

    ``sigma ~ tau^(mu/2)`` with ``mu = -alpha - 1`` for ``-2 <= alpha <= 1``; rounded and
    clipped to ``{-2, -1, 0, 1}``.
    """
    mu = 2.0 * np.asarray(slope, dtype=float)
    return np.clip(np.round(-mu - 1.0), -2, 1).astype(int)


def allan_deviation(
    y,
    T: float,
    m=None,
    *,
    ci: float = 0.95,
    alpha=None,
    per_decade: int = 10,
    max_fraction: float = 0.25,
    edf_method: str = "greenhall",
) -> AllanDeviation:
    """Overlapping Allan deviation (:func:`allantools.oadev`) with chi-square intervals.

    Parameters
    ----------
    y : array_like, shape (N,)
        Sensor reading, unit ``u``.
    T : float
        Sample time, s.
    m : array_like of int, optional
        Averaging factors; default :func:`default_m` ``(N, per_decade, max_fraction)``.
    ci : float
        Confidence level of the intervals.
    alpha : int or array_like of int, optional
        Noise type per ``m`` for the degrees of freedom; by default read from the local
        slope of the curve itself (:func:`noise_type_from_slope`). Pass the slope of a
        fitted model's prediction for steadier intervals.
    per_decade, max_fraction
        Passed to :func:`default_m`.
    edf_method : {"greenhall", "simple"}
        Greenhall's degrees of freedom (:func:`edf_greenhall`) or NIST Table 5
        (:func:`edf_overlapping`).

    Returns
    -------
    AllanDeviation

    Examples
    --------
    >>> import numpy as np
    >>> y = np.random.default_rng(0).standard_normal(10_000)
    >>> ad = allan_deviation(y, 0.01, [1, 10])
    >>> np.round(ad.adev * np.sqrt(ad.m), 1)            # white: sigma / sqrt(m)
    array([1., 1.])
    """
    import allantools

    y = np.asarray(y, dtype=float)
    if m is None:
        m = default_m(y.size, per_decade, max_fraction)
    m = np.atleast_1d(np.asarray(m)).astype(int)
    if y.ndim != 1 or y.size < 3 or np.any(m < 1) or np.any(2 * m > y.size):
        raise NoiseError(
            f"allan_deviation: need a 1-D series of >= 3 samples and averaging factors in "
            f"[1, {y.size // 2}], got shape {y.shape} and m = {m.min()}..{m.max()}"
        )
    # Mean removed first: allantools' phase is a cumulative sum, exact only when small.
    taus, adev, _, _ = allantools.oadev(y - y.mean(), rate=1.0 / T, data_type="freq", taus=m * T)
    if taus.size != m.size:
        raise NoiseError(f"allan_deviation: allantools dropped averaging times ({m} -> {taus})")
    nt = y.size + 1 - 2 * m
    tau = m * T
    if alpha is None:
        alpha = noise_type_from_slope(_local_slope(tau, np.maximum(adev, 1e-300), 2))
    alpha = np.broadcast_to(np.asarray(alpha, dtype=int), m.shape).copy()
    if edf_method == "greenhall":
        edf = edf_greenhall(y.size + 1, m, alpha)
    elif edf_method == "simple":
        edf = edf_overlapping(y.size + 1, m, alpha)
    else:
        raise NoiseError(
            f"allan_deviation: edf_method must be 'greenhall' or 'simple', got {edf_method!r}"
        )
    edf = np.maximum(edf, 1.0)
    lo_q, hi_q = (1.0 - ci) / 2.0, (1.0 + ci) / 2.0
    lo = adev * np.sqrt(edf / stats.chi2.ppf(hi_q, edf))  # NIST SP 1065 eq. (45)
    hi = adev * np.sqrt(edf / stats.chi2.ppf(lo_q, edf))
    return AllanDeviation(tau, m, adev, lo, hi, edf, alpha, nt, ci)


# ------------------------------------------------------------------ analytic AVAR


def avar_white(sigma2: float, m) -> np.ndarray:
    """Allan variance of white noise of variance ``sigma2`` per sample: ``sigma2 / m``."""
    return sigma2 / np.asarray(m, dtype=float)


def avar_random_walk(q: float, m) -> np.ndarray:
    """Allan variance of a discrete random walk with increment variance ``q``.

    ``q (2 m^2 + 1) / (6 m)``, exact; ``-> (q/T) tau / 3 = K^2 tau / 3`` for large ``m``.
    """
    m = np.asarray(m, dtype=float)
    return q * (2.0 * m * m + 1.0) / (6.0 * m)


def avar_ar1(a: float, k2: float, m) -> np.ndarray:
    """Allan variance of the stationary AR(1) ``d(i) = a d(i-1) + k n(i)`` (32).

    With ``s2 = k2 / (1 - a^2)``: ``var(mean of m) - cov(adjacent means)``,
    ``var = s2/m^2 [m + 2a (m(1-a) - 1 + a^m)/(1-a)^2]``,
    ``cov = s2/m^2 a ((1 - a^m)/(1 - a))^2``; exact. ``m = 1`` gives ``s2 (1 - a)``.
    """
    m = np.asarray(m, dtype=float)
    s2 = stationary_var_ar1(a, k2)
    am = a**m
    var = s2 / m**2 * (m + 2.0 * a * (m * (1.0 - a) - 1.0 + am) / (1.0 - a) ** 2)
    cov = s2 / m**2 * a * ((1.0 - am) / (1.0 - a)) ** 2
    return var - cov


def avar_gauss_markov_continuous(sigma2: float, tc: float, tau) -> np.ndarray:
    """Allan variance of a continuous first-order Gauss-Markov process.

    ``sigma2 (tc/tau)^2 (2u - 3 + 4 e^{-u} - e^{-2u})``, ``u = tau / tc`` (IEEE Std 952
    Annex C); ``sigma2`` its variance (unit^2), ``tc = 1/beta`` its correlation time (s).
    """
    tau = np.asarray(tau, dtype=float)
    u = tau / tc
    return sigma2 * (tc / tau) ** 2 * (2 * u - 3 + 4 * np.exp(-u) - np.exp(-2 * u))


def avar_from_autocovariance(gamma, m) -> np.ndarray:
    """Allan variance of any stationary sequence from its autocovariance.

    ``AVAR(m) = [m gamma(0) + sum_{h=1}^{2m-1} w(h) gamma(h)] / m^2`` with
    ``w(h) = 2m - 3h`` (``h <= m``) and ``-(2m - h)`` (``h > m``): the autocorrelation of
    the difference-of-adjacent-means filter.

    Parameters
    ----------
    gamma : array_like, shape (>= 2 max(m),)
        ``gamma(0), gamma(1), ...``
    m : array_like of int
    """
    g = np.asarray(gamma, dtype=float)
    m = np.atleast_1d(np.asarray(m)).astype(int)
    out = np.empty(m.size)
    for j, mj in enumerate(m):
        if g.size < 2 * mj:
            raise NoiseError(f"avar_from_autocovariance: need gamma up to lag {2 * mj - 1}")
        h = np.arange(1, 2 * mj)
        w = np.where(h <= mj, 2 * mj - 3 * h, -(2 * mj - h)).astype(float)
        out[j] = (mj * g[0] + w @ g[1 : 2 * mj]) / (mj * mj)
    return out


def predicted_adev(model: NoiseModel, m) -> np.ndarray:
    """Allan deviation that a fitted error model predicts at ``tau = m T``.

    Parameters
    ----------
    model : NoiseModel
    m : array_like of int

    Returns
    -------
    ndarray
        Signal unit.
    """
    m = np.atleast_1d(np.asarray(m)).astype(int)
    if model.name == "white":
        av = avar_white(model.k2, m)
    elif model.integrated:
        av = avar_random_walk(model.k2, m) + avar_white(model.r, m)
    elif model.name in ("gauss_markov", "gauss_markov_plus_white"):
        av = avar_ar1(model.a, model.k2, m) + avar_white(model.r, m)
    else:
        av = avar_from_autocovariance(model_autocovariance(model, 2 * int(m.max())), m)
    return np.sqrt(av)


# ------------------------------------------------------------------ IEEE 952 terms


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    runs, start = [], None
    for i, v in enumerate(mask):
        if v and start is None:
            start = i
        if not v and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, mask.size))
    return runs


def ieee952_terms(
    tau,
    adev,
    edf=None,
    *,
    slope_tol: float = 0.1,
    min_edf: float = 10.0,
    min_points: int = 3,
    flat_span: float = 3.0,
) -> dict:
    """Read the IEEE Std 952 noise coefficients off an Allan deviation curve.

    * ``N`` (white noise / angle or velocity random walk): on the run of at least
      ``min_points`` consecutive points whose local slope is ``-1/2 +- slope_tol`` and
      whose degrees of freedom sum highest, the line ``N / sqrt(tau)`` fitted in log-log
      (weighted by ``edf``); ``N`` is its value at ``tau = 1 s``. Unit ``u s^(1/2)``.
    * ``B`` (bias instability): minimum of the curve divided by 0.664. ``B_flat`` tells
      whether the minimum is a flat region (slope within ``+-slope_tol`` over a span of
      ``flat_span`` in ``tau``), where ``B`` is a bias instability; otherwise it is only
      an upper bound (the bottom of a white/random-walk "V" or the end of the curve).
      Unit ``u``.
    * ``K`` (rate random walk): as ``N`` on the ``+1/2`` slope, ``K sqrt(tau/3)``, value
      at ``tau = 3 s``. Unit ``u / s^(1/2)``.

    Parameters
    ----------
    tau, adev : array_like, shape (K,)
    edf : array_like, shape (K,), optional
        Points with fewer equivalent degrees of freedom than ``min_edf`` are not used
        (their slopes are noise).
    slope_tol, min_edf, min_points, flat_span
        See above.

    Returns
    -------
    dict
        ``N``, ``N_tau_range_s``, ``B``, ``B_tau_s``, ``B_flat``, ``K``,
        ``K_tau_range_s`` (``None`` where the curve has no such region).
    """
    tau = np.asarray(tau, dtype=float)
    adev = np.asarray(adev, dtype=float)
    w = np.ones(tau.size) if edf is None else np.asarray(edf, dtype=float)
    ok = np.isfinite(adev) & (adev > 0) & (w >= (min_edf if edf is not None else 0.0))
    tau, adev, w = tau[ok], adev[ok], w[ok]
    out = {
        "N": None,
        "N_tau_range_s": None,
        "B": None,
        "B_tau_s": None,
        "B_flat": False,
        "K": None,
        "K_tau_range_s": None,
    }
    if tau.size < 3:
        return out
    s = _local_slope(tau, adev, 1)
    lt, ld = np.log(tau), np.log(adev)

    def fixed_slope_line(target):
        runs = [r for r in _runs(np.abs(s - target) <= slope_tol) if r[1] - r[0] >= min_points]
        if not runs:
            return None, None
        # The best-determined run: largest total degrees of freedom.
        a, b = max(runs, key=lambda r: (float(w[r[0] : r[1]].sum()), -r[0]))
        # log dev = c + target log tau, weighted by the degrees of freedom
        c = float(np.average(ld[a:b] - target * lt[a:b], weights=w[a:b]))
        return c, [float(tau[a]), float(tau[b - 1])]

    c, rng = fixed_slope_line(-0.5)
    if c is not None:
        out["N"], out["N_tau_range_s"] = math.exp(c), rng  # value of the line at 1 s
    c, rng = fixed_slope_line(0.5)
    if c is not None:
        out["K"], out["K_tau_range_s"] = math.exp(c + 0.5 * math.log(3.0)), rng  # at 3 s
    i = int(np.argmin(adev))
    out["B"] = float(adev[i] / BIAS_INSTABILITY_FACTOR)
    out["B_tau_s"] = float(tau[i])
    flat = np.abs(s) <= slope_tol
    for a, b in _runs(flat):
        if a <= i < b and tau[b - 1] / tau[a] >= flat_span:
            out["B_flat"] = True
    return out
