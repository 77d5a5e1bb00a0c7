r"""Zero-phase smoothing differentiators for identification logs.

Two families, each with its lag and bias written down and tested:

Savitzky–Golay (state reconstruction)
    :func:`savgol_derivatives` fits, at every sample, a polynomial of degree ``p`` by
    least squares to the ``w = 2M + 1`` samples centred on it and returns the fit's
    value and derivatives at the centre (:func:`scipy.signal.savgol_coeffs`).

    * **Lag**: none in the interior (the kernel is symmetric; odd derivatives have an
      antisymmetric kernel, so the frequency response is real for even and purely
      imaginary for odd derivatives: zero phase error). The first/last ``M`` samples
      use an asymmetric fit (``mode="interp"``) and are flagged by :func:`interior`.
    * **Bias**: exact (to round-off) for polynomials of degree ``≤ p``; for a sinusoid
      of angular frequency ``ω`` the estimate of the ``d``-th derivative is the true
      one times ``H_d(ω) / (iω)^d`` with ``H_d(ω) = Σ_k c_k e^{-iωkΔ}``
      (:func:`savgol_frequency_response`), i.e. a relative amplitude error of order
      ``(ωΔM)^{p+1-d}`` (``p - d`` even: order ``p + 2 - d``).
    * **Noise**: white noise of std ``σ`` gives std ``σ ‖c‖₂`` on the estimate
      (:func:`savgol_noise_gain`).

Gaussian derivative filters (regression prefilter)
    :func:`gaussian_kernels` returns the sampled kernel ``f(s) = φ(s/σ)/σ`` and its first
    two derivatives. Filtering both sides of a linear-in-parameters differential
    equation with ``f`` and moving the derivatives onto the kernel
    (``f * ẋ = f' * x``, ``f * ẍ = f'' * x``) gives an equation in which no pointwise
    derivative of a measured signal is needed (the state-variable-filter idea of
    continuous-time identification).

    * **Lag**: none (symmetric kernel).
    * **Bias**: the filter has the Gaussian frequency response ``e^{-ω²σ²/2}`` and is
      applied *identically* to both sides of the equation, so it biases nothing in the
      linear terms. Sampling the kernel instead of integrating is exact to
      ``O(e^{-2π²σ²/Δ²})`` for ``σ ≥ 2Δ`` (Poisson summation); truncating it at
      ``±c σ`` leaves boundary terms ``f(cσ) x`` in ``f' * x = f * ẋ``, of relative size
      about ``e^{-c²/2}`` (4e-6 for the default ``c = 5``; 1e-14 for ``c = 8``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import savgol_coeffs, savgol_filter

from carfuse.errors import CarfuseError

__all__ = [
    "DifferentiatorError",
    "window_samples",
    "savgol_kernel",
    "savgol_derivatives",
    "savgol_frequency_response",
    "savgol_noise_gain",
    "interior",
    "white_noise_std",
    "select_savgol_window",
    "gaussian_kernels",
    "gaussian_frequency_response",
    "filter_same",
]


class DifferentiatorError(CarfuseError):
    """A differentiator was asked for something it cannot do (names the argument)."""


def window_samples(window_s: float, dt: float, polyorder: int) -> int:
    """Odd number of samples closest to ``window_s`` seconds, at least ``polyorder + 2``.

    Parameters
    ----------
    window_s : float
        Window length [s].
    dt : float
        Sample interval [s].
    polyorder : int
        Polynomial degree of the Savitzky–Golay fit.
    """
    if not (np.isfinite(window_s) and window_s > 0):
        raise DifferentiatorError(
            f"window_s must be a positive number of seconds, got {window_s!r}"
        )
    if not (np.isfinite(dt) and dt > 0):
        raise DifferentiatorError(f"dt must be a positive number of seconds, got {dt!r}")
    n = int(round(window_s / dt))
    n = max(n, polyorder + 2)
    return n if n % 2 == 1 else n + 1


def _check(window: int, polyorder: int, deriv: int) -> None:
    if window < 3 or window % 2 == 0:
        raise DifferentiatorError(f"window must be an odd number of samples >= 3, got {window}")
    if not 0 <= polyorder < window:
        raise DifferentiatorError(f"polyorder must be in [0, window), got {polyorder} for {window}")
    if not 0 <= deriv <= polyorder:
        raise DifferentiatorError(f"deriv must be in [0, polyorder={polyorder}], got {deriv}")


def savgol_kernel(window: int, polyorder: int, deriv: int, dt: float) -> np.ndarray:
    """Centre Savitzky–Golay kernel ``c`` with ``est[n] = Σ_k c[k] x[n − M + k]``.

    Returns
    -------
    ndarray, shape (window,)
        Units ``1/s**deriv``.
    """
    _check(window, polyorder, deriv)
    return savgol_coeffs(window, polyorder, deriv=deriv, delta=dt, use="dot")


def savgol_derivatives(
    x, dt: float, window: int, polyorder: int, derivs: tuple[int, ...] = (0, 1, 2)
) -> tuple[np.ndarray, ...]:
    """Savitzky–Golay smoothed value and derivatives of a uniformly sampled signal.

    Parameters
    ----------
    x : array_like, shape (N,)
        Samples on a uniform grid of interval ``dt`` [s].
    dt : float
        Sample interval [s].
    window : int
        Odd window length in samples (``N >= window``).
    polyorder : int
        Degree of the local polynomial.
    derivs : tuple of int
        Which derivatives to return (0 = smoothed value).

    Returns
    -------
    tuple of ndarray, each shape (N,)
        ``d^k x / dt^k`` for ``k`` in ``derivs`` [units of x / s^k]. The first and last
        ``window // 2`` samples come from an asymmetric fit (see :func:`interior`).
    """
    xa = np.asarray(x, dtype=float)
    if xa.ndim != 1:
        raise DifferentiatorError(f"x must be one-dimensional, got shape {xa.shape}")
    if xa.size < window:
        raise DifferentiatorError(f"x has {xa.size} samples, fewer than the window ({window})")
    out = []
    for d in derivs:
        _check(window, polyorder, d)
        out.append(savgol_filter(xa, window, polyorder, deriv=d, delta=dt, mode="interp"))
    return tuple(out)


def white_noise_std(x, order: int = 6) -> float:
    """Std of the white noise on a smooth signal, from its ``order``-th differences.

    The ``m``-th difference ``Δ^m x`` removes a polynomial of degree ``m − 1`` exactly
    and attenuates a sinusoid of angular frequency ω by ``(2 sin(ωΔ/2))^m`` (1.5 % at
    8 Hz sampled at 100 Hz for m = 6), while white noise of std σ gives it the variance
    ``σ² C(2m, m)``, which is divided out. A median-based scale (``1.4826 MAD``) keeps
    rare transients (input steps) from inflating it. A signal component close to the
    Nyquist frequency is indistinguishable from noise and is counted as noise.

    Parameters
    ----------
    x : array_like, shape (N,)
    order : int
        Difference order ``m`` (≥ 1).
    """
    xa = np.asarray(x, dtype=float)
    if order < 1:
        raise DifferentiatorError(f"order must be >= 1, got {order}")
    if xa.size < 10 * (order + 1):
        raise DifferentiatorError(
            f"white_noise_std needs at least {10 * (order + 1)} samples, got {xa.size}"
        )
    d = np.diff(xa, n=order)
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(math.comb(2 * order, order))


def select_savgol_window(
    x, dt: float, polyorder: int, deriv: int, candidates_s: tuple[float, ...], noise_std=None
) -> tuple[int, dict]:
    """Savitzky–Golay window that minimises the estimated mean squared error of a derivative.

    For each candidate window ``w`` the MSE of the ``deriv``-th derivative is estimated
    as ``bias²(w) + σ² ‖c_w‖²``: the variance term from the white-noise std ``σ``
    (:func:`white_noise_std` unless given) and the kernel norm; the squared bias from
    the mean square difference to the estimate with the shortest candidate ``w₀``
    (nearly unbiased), less the noise part of that difference ``σ² ‖c_w − c_{w₀}‖²``
    (a plug-in rule). Noise-free data thus get the shortest window, noisy data a
    longer one.

    Returns
    -------
    window : int
        Chosen window [samples].
    info : dict
        ``noise_std``, and per candidate ``window``, ``mse``, ``bias2``, ``var``.
    """
    xa = np.asarray(x, dtype=float)
    sigma = white_noise_std(xa) if noise_std is None else float(noise_std)
    wins = sorted({window_samples(c, dt, max(polyorder, deriv)) for c in candidates_s})
    w0 = wins[0]
    half = wins[-1] // 2
    ref = savgol_derivatives(xa, dt, w0, polyorder, (deriv,))[0][half : xa.size - half]
    c0 = np.zeros(wins[-1])
    k = savgol_kernel(w0, polyorder, deriv, dt)
    c0[half - w0 // 2 : half + w0 // 2 + 1] = k
    table = []
    for w in wins:
        est = savgol_derivatives(xa, dt, w, polyorder, (deriv,))[0][half : xa.size - half]
        cw = np.zeros(wins[-1])
        cw[half - w // 2 : half + w // 2 + 1] = savgol_kernel(w, polyorder, deriv, dt)
        var = sigma**2 * float(cw @ cw)
        bias2 = max(float(np.mean((est - ref) ** 2)) - sigma**2 * float((cw - c0) @ (cw - c0)), 0.0)
        table.append({"window": w, "mse": bias2 + var, "bias2": bias2, "var": var})
    best = min(table, key=lambda r: r["mse"])
    return int(best["window"]), {"noise_std": sigma, "candidates": table}


def interior(n: int, half_width: int) -> slice:
    """Slice of the samples whose centred windows of ``2 half_width + 1`` fit in ``[0, n)``."""
    if n <= 2 * half_width:
        raise DifferentiatorError(f"{n} samples leave no interior for a half-width of {half_width}")
    return slice(half_width, n - half_width)


def savgol_frequency_response(
    omega, window: int, polyorder: int, deriv: int, dt: float
) -> np.ndarray:
    """Frequency response ``H_d(ω) = Σ_k c_k e^{iω(k − M)Δ}`` of the centre SG kernel.

    For ``x(t) = e^{iωt}`` the SG estimate of ``d^d x/dt^d`` is ``H_d(ω) e^{iωt}``
    exactly; the ideal is ``(iω)^d e^{iωt}``. ``H_0`` is real, ``H_1`` purely imaginary,
    ``H_2`` real (zero phase).

    Parameters
    ----------
    omega : array_like
        Angular frequency [rad/s].

    Returns
    -------
    ndarray (complex)
    """
    c = savgol_kernel(window, polyorder, deriv, dt)
    m = window // 2
    k = np.arange(window) - m
    w = np.atleast_1d(np.asarray(omega, dtype=float))
    return (c[None, :] * np.exp(1j * w[:, None] * k[None, :] * dt)).sum(axis=1)


def savgol_noise_gain(
    window: int, polyorder: int, deriv: int, dt: float, ar1: float = 0.0
) -> float:
    """Std of the SG estimate per unit std of stationary input noise.

    Parameters
    ----------
    ar1 : float
        Lag-one coefficient ``a`` of AR(1) noise (autocorrelation ``a^|j|``); 0 = white.

    Returns
    -------
    float
        ``sqrt(cᵀ R c)`` with ``R_ij = a^|i−j|`` [1/s^deriv].
    """
    if not -1.0 < ar1 < 1.0:
        raise DifferentiatorError(f"ar1 must be in (-1, 1), got {ar1!r}")
    c = savgol_kernel(window, polyorder, deriv, dt)
    k = np.arange(window)
    R = ar1 ** np.abs(k[:, None] - k[None, :]) if ar1 != 0.0 else np.eye(window)
    return float(np.sqrt(c @ R @ c))


def gaussian_kernels(sigma: float, dt: float, truncate: float = 5.0):
    """Sampled Gaussian smoothing kernel and its first two derivatives, ready to convolve.

    ``f(s) = exp(−s²/(2σ²)) / Z`` normalised so that ``Σ f(kΔ) Δ = 1``; ``f'`` and ``f''``
    are the analytic derivatives sampled on the same grid. Convolving (``filter_same``)
    with ``f Δ``, ``f' Δ``, ``f'' Δ`` gives ``f * x``, ``f * ẋ``, ``f * ẍ``.

    Parameters
    ----------
    sigma : float
        Kernel std [s]; at least ``2 dt`` so that sampling is exact (module docstring).
    dt : float
        Sample interval [s].
    truncate : float
        Half-width in units of ``sigma``.

    Returns
    -------
    half_width : int
        Kernel half-width in samples.
    k0, k1, k2 : ndarray, shape (2 half_width + 1,)
        Weights for the value [-], first [1/s] and second [1/s²] derivative.
    """
    if not (np.isfinite(sigma) and sigma >= 2 * dt):
        raise DifferentiatorError(
            f"Gaussian prefilter sigma must be >= 2 dt = {2 * dt:g} s, got {sigma!r}"
        )
    n = int(np.ceil(truncate * sigma / dt))
    s = np.arange(-n, n + 1) * dt
    f = np.exp(-0.5 * (s / sigma) ** 2)
    f /= f.sum() * dt
    k0 = f * dt
    # the convolution below computes y[n] = Σ_j k[j] x[n − j + half]: the kernel is
    # indexed by the lag s, so derivative kernels are f'(s), f''(s) (convolution, not
    # correlation: (f * x)' = f' * x).
    k1 = (-s / sigma**2) * f * dt
    k2 = (s**2 / sigma**4 - 1.0 / sigma**2) * f * dt
    return n, k0, k1, k2


def gaussian_frequency_response(omega, sigma: float) -> np.ndarray:
    """Ideal response ``e^{−ω²σ²/2}`` of the Gaussian prefilter (real: zero phase)."""
    w = np.asarray(omega, dtype=float)
    return np.exp(-0.5 * (w * sigma) ** 2)


def filter_same(x, kernel) -> np.ndarray:
    """Convolution ``y[n] = Σ_j kernel[j] x[n − j + half]``, output the length of ``x``.

    The first/last ``half`` outputs see zero padding; drop them (:func:`interior`).
    """
    return np.convolve(np.asarray(x, dtype=float), np.asarray(kernel, dtype=float), mode="same")
