"""Error models of a sensor at rest: the inverse shaping filter (32) and its relatives.

A stationary log ``d(i)`` (the sensor's reading minus its mean, sample time ``T``) is
described by one of these discrete-time models (``n``, ``m`` unit white Gaussian):

=========================== ==========================================================
``white``                   ``d(i) = k n(i)``                       (32) with ``a = 0``
``gauss_markov``            ``d(i) = a d(i-1) + k n(i)``            (32), AR(1)
``gauss_markov_plus_white`` ``x(i) = a x(i-1) + k n(i)``, ``d = x + sqrt(r) m``  (ARMA(1,1))
``ar<p>``                   ``d(i) = sum_j phi_j d(i-j) + k n(i)``  AR(p), p >= 2
``random_walk``             ``d(i) = d(i-1) + k n(i)``              (34)-(35), ``a = 1``
``random_walk_plus_white``  ``x(i) = x(i-1) + k n(i)``, ``d = x + sqrt(r) m``  (ARIMA(0,1,1))
=========================== ==========================================================

``k2 = k**2`` is always the variance of the *driving* noise per sample and ``r`` the
variance of white noise added on top (measurement noise), both in the squared unit of
the signal. All fits return the log-likelihood of ``d(1..N-1)`` given ``d(0)``, so that
stationary and integrated models can be ranked by one information criterion.

The likelihoods of the models with a scalar state are exact: a scalar Kalman filter
whose Riccati transient is stepped in Python until the gain has converged, then the
constant-gain recursion is run with :func:`scipy.signal.lfilter`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal, stats

from carfuse.model.sensor_error import ar1_k2, ar1_to_gm, stationary_var_ar1
from carfuse.noise.errors import NoiseError

__all__ = [
    "MODEL_NAMES",
    "ModelFit",
    "NoiseModel",
    "continuous_time",
    "fit_ar",
    "fit_ar1",
    "fit_gauss_markov_plus_white",
    "fit_random_walk",
    "fit_random_walk_plus_white",
    "fit_white",
    "inverse_shaping_filter",
    "long_run_variance",
    "model_autocovariance",
    "required_samples",
    "scalar_kalman_innovations",
    "simulate",
    "standardized_innovations",
]

#: Model names produced by the fits (``ar<p>`` stands for ``ar2``, ``ar3``, ...).
MODEL_NAMES = (
    "white",
    "gauss_markov",
    "gauss_markov_plus_white",
    "ar<p>",
    "random_walk",
    "random_walk_plus_white",
)

_Z975 = float(stats.norm.ppf(0.975))


@dataclass(frozen=True)
class NoiseModel:
    """A fitted (or assumed) error model of one sensor channel.

    Parameters
    ----------
    name : str
        One of :data:`MODEL_NAMES` (``"ar3"`` etc. for AR(p)).
    T : float
        Sample time, s.
    a : float
        Lag-one coefficient of (32): 0 for ``white``, 1 for the random walks,
        ``phi_1`` for ``ar<p>``. Dimensionless.
    k2 : float
        Driving-noise variance per sample ``k**2`` of (32), signal unit squared.
    r : float
        Variance of the white noise added on top (``*_plus_white``), unit squared.
    ar : tuple of float
        AR coefficients ``phi_1..phi_p`` (``ar<p>``; ``(a,)`` for ``gauss_markov``).
    """

    name: str
    T: float
    a: float = 0.0
    k2: float = 0.0
    r: float = 0.0
    ar: tuple[float, ...] = ()

    @property
    def integrated(self) -> bool:
        """True for the random-walk models (a unit root, (34)-(35))."""
        return self.name.startswith("random_walk")

    @property
    def phi(self) -> tuple[float, ...]:
        """AR coefficients of the state (empty for ``white``)."""
        if self.name == "white":
            return ()
        if self.name.startswith("ar") and self.ar:
            return tuple(self.ar)
        return (self.a,)


@dataclass
class ModelFit:
    """Result of fitting one candidate model to a zero-mean log.

    Attributes
    ----------
    model : NoiseModel
        The fitted model.
    loglik : float
        Log-likelihood of ``d(1..N-1)`` given ``d(0)`` at the fitted parameters.
    n_params : int
        Number of estimated parameters (not counting the removed mean).
    n_obs : int
        Number of observations in ``loglik`` (``N - 1``).
    se : dict
        Standard errors of ``"a"``, ``"k2"``, ``"r"`` (``None`` where not estimated or
        where the observed information was not positive definite).
    k2_ci95 : tuple of float
        95 % confidence interval of ``k2``.
    innovations : ndarray, shape (M,)
        Standardised one-step prediction errors ``n(i)`` (unit variance if the model
        holds), ``M = N - 1`` (``N - p`` for ``ar<p>``).
    arma_df : int
        Number of ARMA coefficients, the ``model_df`` of the Ljung-Box test.
    method : str
        Estimator used.
    notes : list of str
        Anything worth telling the user about the fit.
    """

    model: NoiseModel
    loglik: float
    n_params: int
    n_obs: int
    se: dict
    k2_ci95: tuple[float, float]
    innovations: np.ndarray
    arma_df: int
    method: str
    notes: list[str] = field(default_factory=list)

    def information_criterion(self, criterion: str = "bic", extra_params: int = 0) -> float:
        """Akaike or Bayes information criterion of the fit (smaller is better).

        Parameters
        ----------
        criterion : {"bic", "aic"}
        extra_params : int
            Parameters estimated outside the fit (1 for the mean of a stationary model).
        """
        k = self.n_params + extra_params
        if criterion == "bic":
            return -2.0 * self.loglik + k * math.log(self.n_obs)
        if criterion == "aic":
            return -2.0 * self.loglik + 2.0 * k
        raise NoiseError(f"criterion must be 'bic' or 'aic', got {criterion!r}")


# --------------------------------------------------------------------------- basics


def inverse_shaping_filter(d, a: float, k: float) -> np.ndarray:
    """Whiten a log with the inverse shaping filter (32).

    Parameters
    ----------
    d : array_like, shape (N,)
        Zero-mean residual of a sensor at rest, signal unit.
    a : float
        AR(1) coefficient, dimensionless.
    k : float
        Driving-noise standard deviation per sample, signal unit (``k > 0``).

    Returns
    -------
    ndarray, shape (N - 1,)
        ``n(i) = (d(i) - a d(i-1)) / k`` for ``i = 1..N-1``, dimensionless.
    """
    d = np.asarray(d, dtype=float)
    if not k > 0:
        raise NoiseError(f"inverse_shaping_filter: k must be > 0, got {k!r}")
    return (d[1:] - a * d[:-1]) / k  # (32)


def required_samples(a: float, a_se: float) -> int:
    """Samples an AR(1) log needs so that the standard error of ``a`` is ``a_se``.

    Uses the asymptotic variance ``var(a_hat) = (1 - a**2) / N``, i.e.
    ``N = (1 - a**2) / a_se**2`` (rounded up).

    Parameters
    ----------
    a : float
        AR(1) coefficient, ``|a| < 1``.
    a_se : float
        Wanted standard error, ``> 0``.
    """
    if not a_se > 0:
        raise NoiseError(f"required_samples: a_se must be > 0, got {a_se!r}")
    if not abs(a) < 1:
        raise NoiseError(f"required_samples: needs |a| < 1, got a = {a!r}")
    return int(math.ceil((1.0 - a * a) / (a_se * a_se)))


def _kurtosis(e: np.ndarray) -> float:
    m2 = float(np.mean(e * e))
    return float(np.mean(e**4)) / (m2 * m2) if m2 > 0 else 3.0


def _variance_ci(k2: float, dof: float, kurtosis: float) -> tuple[float, float]:
    """95 % interval of a variance estimate ``k2`` on ``dof`` degrees of freedom.

    A chi-square interval whose degrees of freedom are scaled by ``2 / (kurtosis - 1)``
    (Satterthwaite): exact for Gaussian residuals (kurtosis 3) and not overconfident
    for heavier-tailed ones.
    """
    nu = dof * 2.0 / max(kurtosis - 1.0, 1e-6)
    lo = nu * k2 / stats.chi2.ppf(0.975, nu)
    hi = nu * k2 / stats.chi2.ppf(0.025, nu)
    return float(lo), float(hi)


def _check_series(d, name: str = "d", min_len: int = 3) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    if d.ndim != 1:
        raise NoiseError(f"{name}: expected a 1-D array, got shape {d.shape}")
    if d.size < min_len:
        raise NoiseError(f"{name}: needs at least {min_len} samples, got {d.size}")
    if not np.all(np.isfinite(d)):
        i = int(np.flatnonzero(~np.isfinite(d))[0])
        raise NoiseError(f"{name}: non-finite value at index {i}")
    if not np.any(d != d[0]):
        raise NoiseError(f"{name}: the series is constant ({d[0]!r}); nothing to fit")
    return d


def _numerical_hessian(f, x: np.ndarray, h: float = 1e-4) -> np.ndarray:
    """Central-difference Hessian of a scalar function at ``x`` (well-scaled coordinates)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    H = np.empty((n, n))
    f0 = f(x)
    for i in range(n):
        ei = np.zeros(n)
        ei[i] = h
        H[i, i] = (f(x + ei) - 2.0 * f0 + f(x - ei)) / (h * h)
        for j in range(i):
            ej = np.zeros(n)
            ej[j] = h
            H[i, j] = H[j, i] = (
                f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) + f(x - ei - ej)
            ) / (4.0 * h * h)
    return H


def _covariance_from_hessian(H: np.ndarray) -> np.ndarray | None:
    """Inverse of the observed information ``-H``; ``None`` if it is not positive definite."""
    info = -H
    try:
        np.linalg.cholesky(info)
    except np.linalg.LinAlgError:
        return None
    return np.linalg.inv(info)


# ------------------------------------------------------------- scalar Kalman filter


_TRANSIENT = None


def _transient():
    """The Riccati transient of :func:`scalar_kalman_innovations`, compiled with numba.

    The same arithmetic as a Python loop (which took 22 s for a random walk plus white
    noise on 2.6·10⁵ samples, where the gain converges slowly), step by step until the
    predicted variance reaches its steady state.
    """
    global _TRANSIENT
    if _TRANSIENT is None:
        import numba

        @numba.njit(cache=True)
        def run(y, a, q, r, x, P, i, Pss, e, F, off):  # pragma: no cover - compiled
            N = y.size
            while i < N:
                Pp = a * a * P + q
                Fi = Pp + r
                s = a * x
                ei = y[i] - s
                K = Pp / Fi
                x = s + K * ei
                P = Pp * r / Fi
                e[i - off] = ei
                F[i - off] = Fi
                i += 1
                if abs(Pp - Pss) <= 1e-14 * Pss:
                    break
            return i, x, P

        _TRANSIENT = run
    return _TRANSIENT


def scalar_kalman_innovations(
    y, a: float, q: float, r: float, diffuse: bool
) -> tuple[np.ndarray, np.ndarray]:
    """One-step prediction errors of ``x(i) = a x(i-1) + w``, ``y = x + v``.

    Parameters
    ----------
    y : array_like, shape (N,)
        Observations.
    a : float
        State transition; ``|a| < 1`` unless ``diffuse``.
    q, r : float
        Variances of ``w`` (process) and ``v`` (measurement), ``>= 0``, not both 0.
    diffuse : bool
        ``True``: unknown initial state (exact diffuse prior, the random-walk models);
        the first observation then carries no likelihood and the outputs start at
        ``i = 1``. ``False``: stationary prior ``x(0) ~ N(0, q / (1 - a**2))``; outputs
        start at ``i = 0``.

    Returns
    -------
    e : ndarray, shape (N,) or (N - 1,)
        Innovations ``y(i) - E[y(i) | y(0..i-1)]``.
    F : ndarray, same shape
        Their variances.
    """
    y = np.asarray(y, dtype=float)
    N = y.size
    if diffuse:
        # With a flat prior the first update leaves x = y(0) with variance r.
        x, P = float(y[0]), r
        e = np.empty(N - 1)
        F = np.empty(N - 1)
        start, off = 1, 1
    else:
        P0 = stationary_var_ar1(a, q)
        F0 = P0 + r
        e = np.empty(N)
        F = np.empty(N)
        e[0], F[0] = y[0], F0
        K0 = P0 / F0
        x, P = K0 * float(y[0]), P0 * r / F0
        start, off = 1, 0
    # Steady-state predicted variance: root of P^2 + P (r (1 - a^2) - q) - q r = 0,
    # in the cancellation-free form.
    b = r * (1.0 - a * a) - q
    disc = math.sqrt(b * b + 4.0 * q * r)
    Pss = 0.5 * (disc - b) if b <= 0 else 2.0 * q * r / (b + disc)
    i, x, P = _transient()(
        y, float(a), float(q), float(r), float(x), float(P), start, Pss, e, F, off
    )
    if i < N:
        Pp = a * a * P + q
        Fi = Pp + r
        K = Pp / Fi
        c = a * (1.0 - K)
        s_i = a * x
        u = y[i:]
        s = np.empty(u.size)
        s[0] = s_i
        if u.size > 1:
            # s(j+1) = a (1 - K) s(j) + a K y(j): the constant-gain predictor.
            s[1:] = signal.lfilter([a * K], [1.0, -c], u[:-1], zi=[c * s_i])[0]
        e[i - off :] = u - s
        F[i - off :] = Fi
    return e, F


def _gauss_loglik(e: np.ndarray, F: np.ndarray) -> float:
    return float(-0.5 * np.sum(np.log(2.0 * np.pi * F) + e * e / F))


def _concentrated(e: np.ndarray, F: np.ndarray) -> tuple[float, float]:
    """Log-likelihood with the common scale of ``F`` maximised out, and that scale."""
    n = e.size
    s2 = float(np.mean(e * e / F))
    return float(-0.5 * n * (math.log(2.0 * math.pi * s2) + 1.0) - 0.5 * np.sum(np.log(F))), s2


# ----------------------------------------------------------------------------- fits


def fit_white(d, T: float) -> ModelFit:
    """Fit ``d(i) = k n(i)`` (white noise) to a zero-mean log.

    Parameters
    ----------
    d : array_like, shape (N,)
        Zero-mean log, signal unit.
    T : float
        Sample time, s.
    """
    d = _check_series(d)
    y = d[1:]
    n = y.size
    k2 = float(np.mean(d * d))
    e = y / math.sqrt(k2)
    kurt = _kurtosis(d)
    loglik = _gauss_loglik(y, np.full(n, k2))
    return ModelFit(
        model=NoiseModel("white", T, a=0.0, k2=k2),
        loglik=loglik,
        n_params=1,
        n_obs=n,
        se={"a": None, "k2": k2 * math.sqrt((kurt - 1.0) / d.size), "r": None},
        k2_ci95=_variance_ci(k2, d.size - 1, kurt),
        innovations=e,
        arma_df=0,
        method="sample variance",
    )


def fit_ar1(d, T: float, method: str = "mle") -> ModelFit:
    """Fit the inverse shaping filter (32): ``d(i) = a d(i-1) + k n(i)``.

    Parameters
    ----------
    d : array_like, shape (N,)
        Zero-mean log, signal unit.
    T : float
        Sample time, s.
    method : {"mle", "ols", "yule_walker"}
        ``mle``: exact Gaussian maximum likelihood (stationary start), standard
        errors from the observed information; ``ols``: conditional least squares
        ``a = sum d(i) d(i-1) / sum d(i-1)^2``, ``k2 = RSS / (N - 2)``, OLS standard
        error; ``yule_walker``: ``a = c(1) / c(0)``, ``k2 = c(0) (1 - a^2)``,
        standard error ``sqrt((1 - a^2) / N)``. All three agree to ``O(1/N)``.

    Returns
    -------
    ModelFit
        ``model.name == "gauss_markov"``; ``se["a"]``, ``k2_ci95``; the innovations are
        ``n(i)`` of (32), ``i = 1..N-1``.

    Examples
    --------
    The paper's tachometer error (43), a = 0.8, k² = 0.0242, drawn for 20 000 samples
    (standard error of â ≈ sqrt((1 - a²)/N) = 0.004) and fitted back:

    >>> import numpy as np
    >>> from carfuse.model.sensor_error import SensorError
    >>> d = SensorError.from_ar1(0.8, 0.0242, 0.048).simulate(
    ...     20000, 0.048, np.random.default_rng(0))
    >>> fit = fit_ar1(d - d.mean(), 0.048)
    >>> fit.model.name, round(fit.model.a, 2), round(fit.model.k2, 3)
    ('gauss_markov', 0.8, 0.024)
    """
    d = _check_series(d)
    N = d.size
    x, y = d[:-1], d[1:]
    Sxx = float(x @ x)
    Sxy = float(x @ y)
    notes: list[str] = []
    if method == "ols":
        a = Sxy / Sxx
        e = y - a * x
        k2 = float(e @ e) / (N - 2)
        a_se = math.sqrt(k2 / Sxx)
        dof = N - 2
    elif method == "yule_walker":
        c0 = float(d @ d) / N
        a = Sxy / N / c0
        k2 = ar1_k2(a, c0)
        a_se = math.sqrt(max(1.0 - a * a, 0.0) / N)
        e = y - a * x
        dof = N - 1
    elif method == "mle":
        y0sq = float(d[0] ** 2)
        Syy = float(d @ d)

        def S(a):  # sum of squares of the exact AR(1) likelihood
            return ar1_k2(a, y0sq) + (Syy - y0sq) - 2.0 * a * Sxy + a * a * Sxx

        def negll(a):  # concentrated over k2: N/2 log S(a) - 1/2 log(1 - a^2)
            return 0.5 * N * math.log(S(a)) - 0.5 * math.log(ar1_k2(a, 1.0))

        lim = 1.0 - 1e-12
        res = optimize.minimize_scalar(
            negll, bounds=(-lim, lim), method="bounded", options={"xatol": 1e-13}
        )
        a = float(res.x)
        k2 = S(a) / N
        # Analytic observed information of the exact log-likelihood in (a, k2).
        dS = -2.0 * a * y0sq - 2.0 * Sxy + 2.0 * a * Sxx
        H = np.array(
            [
                [-(1 + a * a) / (1 - a * a) ** 2 - (Sxx - y0sq) / k2, dS / (2 * k2 * k2)],
                [dS / (2 * k2 * k2), N / (2 * k2 * k2) - S(a) / k2**3],
            ]
        )
        cov = _covariance_from_hessian(H)
        a_se = math.sqrt(cov[0, 0]) if cov is not None else math.sqrt((1 - a * a) / N)
        e = y - a * x
        dof = N - 1
    else:
        raise NoiseError(f"fit_ar1: method must be 'mle', 'ols' or 'yule_walker', got {method!r}")
    if not abs(a) < 1:
        notes.append(f"AR(1) estimate a = {a:.6g} is on or beyond the unit circle")
    k = math.sqrt(k2)
    kurt = _kurtosis(e)
    loglik = _gauss_loglik(e, np.full(e.size, k2))
    return ModelFit(
        model=NoiseModel("gauss_markov", T, a=float(a), k2=float(k2), ar=(float(a),)),
        loglik=loglik,
        n_params=2,
        n_obs=N - 1,
        se={"a": float(a_se), "k2": k2 * math.sqrt((kurt - 1.0) / dof), "r": None},
        k2_ci95=_variance_ci(k2, dof, kurt),
        innovations=e / k,  # (32)
        arma_df=1,
        method=method,
        notes=notes,
    )


def _ar_acov(phi: np.ndarray, sigma2: float, nlags: int) -> np.ndarray:
    """Autocovariances ``gamma(0..nlags)`` of a stationary AR(p) with innovation variance
    ``sigma2`` (Yule-Walker equations solved for ``gamma(0..p)``, then the recursion)."""
    p = phi.size
    if p == 0:
        g = np.zeros(nlags + 1)
        g[0] = sigma2
        return g
    # gamma(k) - sum_j phi_j gamma(|k - j|) = sigma2 delta_k, k = 0..p
    A = np.zeros((p + 1, p + 1))
    for k in range(p + 1):
        A[k, k] += 1.0
        for j in range(1, p + 1):
            A[k, abs(k - j)] -= phi[j - 1]
    rhs = np.zeros(p + 1)
    rhs[0] = sigma2
    g0 = np.linalg.solve(A, rhs)
    g = np.empty(max(nlags + 1, p + 1))
    g[: p + 1] = g0
    for h in range(p + 1, g.size):
        g[h] = phi @ g[h - p : h][::-1]
    return g[: nlags + 1]


def _ar_is_stationary(phi: np.ndarray) -> bool:
    if phi.size == 0:
        return True
    roots = np.roots(np.r_[1.0, -phi])
    return bool(np.all(np.abs(roots) < 1.0))


def fit_ar(d, T: float, p: int) -> ModelFit:
    """Fit an AR(p) model by conditional least squares.

    Parameters
    ----------
    d : array_like, shape (N,)
        Zero-mean log.
    T : float
        Sample time, s.
    p : int
        Order, ``>= 1`` (``p = 1`` is the ``gauss_markov`` model, estimated by OLS).

    Returns
    -------
    ModelFit
        ``model.name == f"ar{p}"`` (``"gauss_markov"`` for ``p = 1``), ``model.a`` the
        lag-1 coefficient; the log-likelihood given ``d(0)`` is exact (the joint density
        of ``d(1..p-1)`` given ``d(0)`` comes from the AR(p) autocovariances).
    """
    d = _check_series(d, min_len=3 * p + 3)
    if p < 1:
        raise NoiseError(f"fit_ar: p must be >= 1, got {p}")
    if p == 1:
        return fit_ar1(d, T, method="ols")
    N = d.size
    X = np.column_stack([d[p - j : N - j] for j in range(1, p + 1)])
    y = d[p:]
    phi, *_ = np.linalg.lstsq(X, y, rcond=None)
    e = y - X @ phi
    n = y.size
    rss = float(e @ e)
    s2_ml = rss / n
    k2 = rss / (n - p)
    cov = k2 * np.linalg.inv(X.T @ X)
    notes: list[str] = []
    if _ar_is_stationary(phi):
        g = _ar_acov(phi, s2_ml, p - 1)
        G = g[np.abs(np.subtract.outer(np.arange(p), np.arange(p)))]
        z = d[:p]
        sign, logdet = np.linalg.slogdet(G)
        ll_init = -0.5 * (p * math.log(2 * math.pi) + logdet + z @ np.linalg.solve(G, z))
        ll_y0 = -0.5 * (math.log(2 * math.pi * g[0]) + d[0] ** 2 / g[0])
        loglik = _gauss_loglik(e, np.full(n, s2_ml)) + ll_init - ll_y0
    else:
        loglik = -math.inf
        notes.append(f"AR({p}) estimate is not stationary (a root on or outside the unit circle)")
    kurt = _kurtosis(e)
    return ModelFit(
        model=NoiseModel(f"ar{p}", T, a=float(phi[0]), k2=float(k2), ar=tuple(map(float, phi))),
        loglik=float(loglik),
        n_params=p + 1,
        n_obs=N - 1,
        se={
            "a": float(math.sqrt(cov[0, 0])),
            "k2": k2 * math.sqrt((kurt - 1) / (n - p)),
            "r": None,
            "ar": [float(math.sqrt(c)) for c in np.diag(cov)],
        },
        k2_ci95=_variance_ci(k2, n - p, kurt),
        innovations=e / math.sqrt(k2),
        arma_df=p,
        method="conditional least squares",
        notes=notes,
    )


def _state_space_fit(d, T, kind: str, starts: list[np.ndarray]) -> ModelFit:
    """Maximum likelihood of ``gauss_markov_plus_white`` / ``random_walk_plus_white``.

    Optimised over ``(atanh a, log(r/q))`` (only ``log(r/q)`` for the random walk) with
    ``q`` concentrated out; standard errors from a numerical Hessian of the full
    log-likelihood in ``(atanh a, log q, log r)``, mapped back by the delta method.
    """
    diffuse = kind == "random_walk_plus_white"

    def conc(theta):
        if diffuse:
            a, lam = 1.0, math.exp(theta[0])
        else:
            a, lam = math.tanh(theta[0]), math.exp(theta[1])
        e, F = scalar_kalman_innovations(d, a, 1.0, lam, diffuse)
        return _concentrated(e, F)

    def negc(theta):
        try:
            ll, _ = conc(theta)
        except (FloatingPointError, ZeroDivisionError, ValueError):
            return 1e300
        return -ll if math.isfinite(ll) else 1e300

    lim_a = 12.0  # tanh(12) = 1 - 7.6e-11: the stationary model stays stationary
    bounds = [(-25.0, 25.0)] if diffuse else [(-lim_a, lim_a), (-25.0, 25.0)]
    best = None
    for x0 in starts:
        x0 = np.clip(np.asarray(x0, float), [b[0] for b in bounds], [b[1] for b in bounds])
        res = optimize.minimize(
            negc,
            x0,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-13, "gtol": 1e-8, "maxiter": 500},
        )
        if best is None or res.fun < best.fun:
            best = res
    theta = best.x
    _, s2 = conc(theta)
    if diffuse:
        a, q, r = 1.0, s2, math.exp(theta[0]) * s2
    else:
        a, q, r = math.tanh(theta[0]), s2, math.exp(theta[1]) * s2
    e_all, F_all = scalar_kalman_innovations(d, a, q, r, diffuse)
    e, F = (e_all, F_all) if diffuse else (e_all[1:], F_all[1:])
    loglik = _gauss_loglik(e, F)

    def full(phi):
        if diffuse:
            aa, qq, rr = 1.0, math.exp(phi[0]), math.exp(phi[1])
        else:
            aa, qq, rr = math.tanh(phi[0]), math.exp(phi[1]), math.exp(phi[2])
        ee, FF = scalar_kalman_innovations(d, aa, qq, rr, diffuse)
        return _gauss_loglik(ee, FF)

    phi_hat = (
        np.array([math.log(q), math.log(r)])
        if diffuse
        else np.array([math.atanh(a), math.log(q), math.log(r)])
    )
    notes: list[str] = []
    cov = _covariance_from_hessian(_numerical_hessian(full, phi_hat))
    se: dict = {"a": None, "k2": None, "r": None}
    if cov is None:
        notes.append("observed information not positive definite: no standard errors")
        k2_ci = (float("nan"), float("nan"))
    else:
        sd = np.sqrt(np.diag(cov))
        if diffuse:
            se_logq, se_logr = sd
        else:
            se["a"] = float((1.0 - a * a) * sd[0])
            se_logq, se_logr = sd[1], sd[2]
        se["k2"] = float(q * se_logq)
        se["r"] = float(r * se_logr)
        k2_ci = (float(q * math.exp(-_Z975 * se_logq)), float(q * math.exp(_Z975 * se_logq)))
    if r < 1e-9 * q:
        notes.append("white-noise variance r is at its lower bound (r/q < 1e-9)")
    return ModelFit(
        model=NoiseModel(kind, T, a=float(a), k2=float(q), r=float(r), ar=(float(a),)),
        loglik=loglik,
        n_params=2 if diffuse else 3,
        n_obs=d.size - 1,
        se=se,
        k2_ci95=k2_ci,
        innovations=e / np.sqrt(F),
        arma_df=1 if diffuse else 2,
        method="exact maximum likelihood (scalar Kalman filter)",
        notes=notes,
    )


def fit_gauss_markov_plus_white(d, T: float) -> ModelFit:
    """Fit a first-order Gauss-Markov error observed with white noise (ARMA(1,1)).

    ``x(i) = a x(i-1) + k n(i)``, ``d(i) = x(i) + sqrt(r) m(i)``; exact maximum
    likelihood with a stationary initial state.

    Parameters
    ----------
    d : array_like, shape (N,)
        Zero-mean log.
    T : float
        Sample time, s.
    """
    d = _check_series(d, min_len=10)
    g = np.array([d[: d.size - h] @ d[h:] for h in range(3)]) / d.size
    starts = []
    if g[1] > 0 and 0 < g[2] / g[1] < 1:  # moments: gamma(h) = var_x a^h (h >= 1)
        a_m = g[2] / g[1]
        var_x = g[1] / a_m
        r_m = g[0] - var_x
        q_m = ar1_k2(a_m, var_x)
        if r_m > 0 and q_m > 0:
            starts.append(np.array([math.atanh(min(a_m, 0.999999)), math.log(r_m / q_m)]))
    a1 = float(np.clip(g[1] / g[0], -0.999, 0.999))
    starts.append(np.array([math.atanh(a1), math.log(1e-3)]))
    starts.append(np.array([math.atanh(min(0.5 * (1 + abs(a1)), 0.999)), 0.0]))
    return _state_space_fit(d, T, "gauss_markov_plus_white", starts)


def fit_random_walk(d, T: float) -> ModelFit:
    """Fit a random walk (34)-(35): ``d(i) = d(i-1) + k n(i)``, no drift.

    Parameters
    ----------
    d : array_like, shape (N,)
        Log (its mean is irrelevant).
    T : float
        Sample time, s.
    """
    d = _check_series(d)
    dd = np.diff(d)
    n = dd.size
    k2 = float(np.mean(dd * dd))
    kurt = _kurtosis(dd)
    return ModelFit(
        model=NoiseModel("random_walk", T, a=1.0, k2=k2, ar=(1.0,)),
        loglik=_gauss_loglik(dd, np.full(n, k2)),
        n_params=1,
        n_obs=n,
        se={"a": None, "k2": k2 * math.sqrt((kurt - 1.0) / n), "r": None},
        k2_ci95=_variance_ci(k2, n, kurt),
        innovations=dd / math.sqrt(k2),
        arma_df=0,
        method="sample variance of the increments",
    )


def fit_random_walk_plus_white(d, T: float) -> ModelFit:
    """Fit a random walk observed with white noise (local level, ARIMA(0,1,1)).

    ``x(i) = x(i-1) + k n(i)``, ``d(i) = x(i) + sqrt(r) m(i)`` -- the accelerometer at
    rest: random-walk bias (34)-(35) plus white measurement noise. Exact maximum
    likelihood with a diffuse initial level.

    Parameters
    ----------
    d : array_like, shape (N,)
        Log.
    T : float
        Sample time, s.
    """
    d = _check_series(d, min_len=10)
    dd = np.diff(d)
    g0 = float(dd @ dd) / dd.size
    g1 = float(dd[:-1] @ dd[1:]) / dd.size
    # Moments of the differences: gamma(0) = q + 2 r, gamma(1) = -r.
    r_m = max(-g1, 1e-6 * g0)
    q_m = max(g0 - 2 * r_m, 1e-6 * g0)
    lam0 = math.log(r_m / q_m)
    grid = np.arange(lam0 - 6.0, lam0 + 6.01, 1.0)
    starts = [np.array([x]) for x in grid]
    # Evaluate the grid cheaply first, then polish the best two points.
    vals = []
    for x in grid:
        e, F = scalar_kalman_innovations(d, 1.0, 1.0, math.exp(float(np.clip(x, -25, 25))), True)
        vals.append(_concentrated(e, F)[0])
    order = np.argsort(vals)[::-1][:2]
    return _state_space_fit(d, T, "random_walk_plus_white", [starts[i] for i in order])


# ------------------------------------------------------------ model-derived values


def model_autocovariance(model: NoiseModel, nlags: int) -> np.ndarray:
    """Autocovariance ``gamma(0..nlags)`` of a stationary model, signal unit squared.

    Raises
    ------
    NoiseError
        For the random-walk models, which have none.
    """
    if model.integrated:
        raise NoiseError(f"model {model.name!r} is not stationary: it has no autocovariance")
    if model.name == "white":
        g = np.zeros(nlags + 1)
        g[0] = model.k2
        return g
    if model.name in ("gauss_markov", "gauss_markov_plus_white"):
        a = model.a
        g = stationary_var_ar1(a, model.k2) * a ** np.arange(nlags + 1.0)
        g[0] += model.r
        return g
    return _ar_acov(np.asarray(model.ar, float), model.k2, nlags)


def long_run_variance(model: NoiseModel) -> float:
    """Sum of all autocovariances (``2 pi`` times the spectral density at 0).

    ``var(mean of m samples) ~ long_run_variance / m``. Signal unit squared.
    """
    if model.integrated:
        return math.inf
    if model.name == "white":
        return model.k2
    phi = np.asarray(model.phi, float)
    return model.k2 / (1.0 - float(phi.sum())) ** 2 + model.r


def continuous_time(model: NoiseModel, unit: str = "u") -> dict:
    """The continuous-time error model (33) and the Q/R entries of the fusion filter.

    Continuous model ``d' = -beta d + w``, ``w`` white of power spectral density ``q_c``.

    * ``beta_per_s``, ``q_continuous`` -- the *exact* equivalent of (32):
      ``beta = -ln(a)/T``, ``q_c = 2 beta k2 / (1 - a^2)``. Discretised over ``T`` with
      the matrix exponential (Van Loan) it gives back ``a`` and ``k2`` exactly (same
      lag-T correlation and stationary variance). This is what
      ``carfuse.fusion.noise_model.SensorNoise.from_dict`` loads as given.
    * ``beta_paper_per_s``, ``q_continuous_paper`` -- the paper's (33),
      ``d' = (k n)/T + ((a - 1)/T) d``, an Euler reading of (32): ``beta = (1 - a)/T``
      (``0.2/T`` for the tachometer's ``a = 0.8``, (43)) and ``q_c = k2/T``. Discretised
      exactly it does *not* give back (32) (for ``a = 0.8``: pole ``e^-0.2 = 0.819``,
      per-step variance ``0.83 k2``); kept to compare with the paper.

    Both pairs have the same per-step process variance ``q_discrete = k2`` under their
    own discretisation. Random walks: ``beta = 0``, ``q_c = k2/T`` in both.

    Parameters
    ----------
    model : NoiseModel
    unit : str
        Unit of the signal, for the ``units`` entry.

    Returns
    -------
    dict
        ``state`` (bool: the error needs a filter state), ``state_dim``, ``beta_per_s``,
        ``q_continuous``, ``beta_paper_per_s``, ``q_continuous_paper``, ``q_discrete``,
        ``r_white``, ``stationary_std``, ``correlation_time_s``, ``units``; ``None``
        where a quantity does not exist (e.g. the exact pair for ``a <= 0``).
    """
    T = model.T
    out = {
        "state": True,
        "state_dim": 1,
        "beta_per_s": None,
        "q_continuous": None,
        "beta_paper_per_s": None,
        "q_continuous_paper": None,
        "q_discrete": float(model.k2),
        "r_white": float(model.r),
        "stationary_std": None,
        "correlation_time_s": None,
    }
    if model.name == "white":
        # No state: the whole error is measurement noise.
        out.update(
            state=False,
            state_dim=0,
            q_discrete=0.0,
            r_white=float(model.k2),
            stationary_std=math.sqrt(model.k2),
            q_continuous=0.0,
            q_continuous_paper=0.0,
        )
    elif model.integrated:
        q_c = model.k2 / T  # (34)-(35): increment variance k2 per step of T
        out.update(beta_per_s=0.0, q_continuous=q_c, beta_paper_per_s=0.0, q_continuous_paper=q_c)
    elif model.name in ("gauss_markov", "gauss_markov_plus_white"):
        a = model.a
        out["beta_paper_per_s"] = (1.0 - a) / T  # (33)
        out["q_continuous_paper"] = model.k2 / T  # (33): k n / T as white noise, PSD k^2/T
        out["stationary_std"] = math.sqrt(stationary_var_ar1(a, model.k2))
        if 0.0 < a < 1.0:
            beta, out["q_continuous"] = ar1_to_gm(a, model.k2, T)  # exact: exp(-beta T) = a
            out["beta_per_s"] = beta
            out["correlation_time_s"] = 1.0 / beta
    else:  # ar<p>: a p-state shaping filter, no scalar continuous equivalent
        out["state_dim"] = len(model.ar)
        out["stationary_std"] = math.sqrt(model_autocovariance(model, 0)[0])
    u2 = f"({unit})^2"
    out["units"] = {
        "beta_per_s": "1/s",
        "beta_paper_per_s": "1/s",
        "q_continuous": f"{u2}/s",
        "q_continuous_paper": f"{u2}/s",
        "q_discrete": u2,
        "r_white": u2,
        "stationary_std": unit,
        "correlation_time_s": "s",
    }
    return out


def standardized_innovations(model: NoiseModel, d) -> np.ndarray:
    """Standardised one-step prediction errors ``n(i)`` of a log under a model.

    The same sequence the fits return in :attr:`ModelFit.innovations`: for
    ``gauss_markov`` it is (32), ``(d(i) - a d(i-1)) / k``.

    Parameters
    ----------
    model : NoiseModel
    d : array_like, shape (N,)
        The log with the model's mean removed (irrelevant for the random walks).

    Returns
    -------
    ndarray, shape (N - 1,) (``N - p`` for ``ar<p>``)
    """
    d = _check_series(d)
    k = math.sqrt(model.k2)
    if model.name == "white":
        return d[1:] / k
    if model.name == "gauss_markov":
        return inverse_shaping_filter(d, model.a, k)  # (32)
    if model.name == "random_walk":
        return np.diff(d) / k
    if model.name in ("gauss_markov_plus_white", "random_walk_plus_white"):
        diffuse = model.integrated
        e, F = scalar_kalman_innovations(d, model.a, model.k2, model.r, diffuse)
        if not diffuse:
            e, F = e[1:], F[1:]
        return e / np.sqrt(F)
    phi = np.asarray(model.ar, float)
    p = phi.size
    X = np.column_stack([d[p - j : d.size - j] for j in range(1, p + 1)])
    return (d[p:] - X @ phi) / k


def simulate(model: NoiseModel, n: int, rng: np.random.Generator) -> np.ndarray:
    """Draw ``n`` samples of a model (stationary start for stationary models, level 0
    for the random walks). Signal unit.

    Parameters
    ----------
    model : NoiseModel
    n : int
    rng : numpy.random.Generator
    """
    k = math.sqrt(model.k2)
    if model.name == "white":
        return k * rng.standard_normal(n)
    if model.integrated:
        x = np.cumsum(k * rng.standard_normal(n))
    elif model.name in ("gauss_markov", "gauss_markov_plus_white"):
        a = model.a
        x0 = k / math.sqrt(ar1_k2(a, 1.0)) * rng.standard_normal()  # stationary start
        w = k * rng.standard_normal(n)
        x = signal.lfilter([1.0], [1.0, -a], w, zi=[a * x0])[0]
    else:
        phi = np.asarray(model.ar, float)
        rho = float(np.max(np.abs(np.roots(np.r_[1.0, -phi]))))
        burn = int(math.ceil(40.0 / max(1.0 - rho, 1e-3)))
        w = k * rng.standard_normal(n + burn)
        x = signal.lfilter([1.0], np.r_[1.0, -phi], w)[burn:]
    if model.r > 0:
        x = x + math.sqrt(model.r) * rng.standard_normal(n)
    return x
