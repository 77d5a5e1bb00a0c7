r"""Identification of the DC-motor transfer function (10) from a bench log.

The model is the current-to-voltage transfer function of the paper's equation (10),
in the monic form of :func:`carfuse.model.motor.tf_coefficients`,

.. math::

    G(s) = \frac{I(s)}{V(s)} = \frac{b_1 s + b_0}{s^2 + a_1 s + a_0}, \qquad
    b_1 = \frac1L,\ b_0 = \frac{K_f}{L J},\ a_1 = \frac RL + \frac{K_f}J,\
    a_0 = \frac{K_m K_b + R K_f}{L J},

(``structure="second_order"``), or its limit for an instantaneous electrical pole
(``L -> 0``, ``structure="first_order"``), used when the sample rate cannot resolve
``L/R`` (vehicle-rate logs). Sampled as the bench samples (10) -- the current at ``k dt``
is taken just before ``V_k`` is applied -- it is ``I_k = x_k + b1 V_(k-1)`` with ``x``
the slow state, the exact limit of the sampled (10) as ``L -> 0``:

.. math::

    G(s) = \frac{b_1 s + b_0}{s + a_0}, \qquad
    b_1 = \frac1R,\ b_0 = \frac{K_f}{R J},\ a_0 = \frac{K_f}J + \frac{K_m K_b}{R J}.

Method (output error, as MATLAB's ``tfest`` + ``compare``, in the open)
------------------------------------------------------------------------
1. The input is held between samples (a bench DAC or PWM holds its output), so the
   sampled model is *exactly* the zero-order-hold discretisation of ``G`` (matrix
   exponential of the augmented state matrix, as
   :func:`carfuse.model.motor.simulate_bench_zoh`); no approximation of the
   derivative is involved at any step.
2. Initial guesses: discrete ARX by least squares, refined by Steiglitz-McBride
   iterations (prefiltering by the current denominator, which largely removes the
   equation-error bias under white output noise), converted to continuous time by
   the exact inverse of the ZOH map (``scipy.linalg.logm`` of the augmented discrete
   state matrix); and the best few of a log grid of real poles, each scored exactly
   by linear least squares (the output is linear in the numerator and the initial
   state once the denominator is fixed). The output-error fit runs from each; the
   lowest cost wins (bench logs: all starts agree; messy real logs: they need not).
3. Output-error fit: ``scipy.optimize.least_squares`` (Levenberg-Marquardt) on the
   simulated current, over ``(b1, b0, log a1, log a0)`` -- so ``a1, a0 > 0``, i.e. both
   poles stable (Routh-Hurwitz for a quadratic) -- and the initial state. The
   Jacobian is exact: the output sensitivities are discrete filters of the simulated
   output and the input, chained with the derivative of the ZOH map obtained by the
   complex-step method.
4. Uncertainty: ``cov = sigma^2 (J^T J)^{-1}`` from the Jacobian in the natural
   coefficients at the optimum, ``sigma^2 = SSR / (N - p)``; 95 % intervals with the
   Student-t quantile on ``N - p`` degrees of freedom.
5. Validation: NRMSE fit ``100 (1 - ||y - yhat|| / ||y - mean y||)`` on the estimation
   data and on validation data the fit never saw; residual autocorrelation and
   residual-input cross-correlation with their confidence bands.

Only ``L, R, K_f/J, K_m K_b/J`` are identifiable from current and voltage (``R,
K_f/J, K_m K_b/J`` for the first-order structure); ``J, K_f, K_m, K_b`` follow only
from one more declared fact, see :func:`physical_parameters`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats
from scipy.linalg import expm, logm
from scipy.optimize import least_squares
from scipy.signal import lfilter

from carfuse.errors import CarfuseError
from carfuse.model.motor import MotorParams, tf_coefficients

__all__ = [
    "IdentificationError",
    "STRUCTURES",
    "MotorModel",
    "MotorFit",
    "bench_excitation",
    "fit_motor",
    "fit_motor_from_signals",
    "motor_model_from_dict",
    "motor_metrics",
    "physical_parameters",
    "truth_coefficients",
    "arx_d2c_estimate",
    "nrmse_fit_percent",
    "residual_analysis",
    "simulate_tf_zoh",
    "zoh_discretize",
    "required_sample_rate_hz",
    "excitation_order",
]

#: Coefficient names of each model structure, in the order of vectors and covariances.
STRUCTURES: dict[str, tuple[str, ...]] = {
    "second_order": ("b1", "b0", "a1", "a0"),  # (10)
    "first_order": ("b1", "b0", "a0"),  # (10) with L -> 0
}
_ORDER = {"second_order": 2, "first_order": 1}  # denominator order
# Both sampled structures are q^-1 (n1 + n2 q^-1) / den(q^-1): three numerator taps (the
# first zero) and a two-term initial-condition polynomial (the state, or for the first
# order the state and the voltage held before the log).
_NNUM = 3
_NIC = 2
_DEN_INDEX = {"second_order": (2, 3), "first_order": (2,)}  # coefficients kept positive (log)
_UNITS = {
    "second_order": {"b1": "1/H", "b0": "1/(H s)", "a1": "1/s", "a0": "1/s^2"},
    "first_order": {"b1": "1/ohm", "b0": "1/(ohm s)", "a0": "1/s"},
}
_TF_TEXT = {
    "second_order": "I(s)/V(s) = (b1 s + b0) / (s^2 + a1 s + a0)",
    "first_order": "I(s)/V(s) = (b1 s + b0) / (s + a0)",
}

#: A pole p is resolvable at sample interval dt if |p| dt <= 2 pi / 10, i.e. at least
#: 10 samples per 2 pi time constants (the usual "sample 10x the bandwidth" rule).
RESOLVABLE_POLE_DT = 2.0 * math.pi / 10.0

#: Fewest estimation samples accepted (the model has at most 6 free parameters).
MIN_SAMPLES = 100
#: Fewest validation samples accepted.
MIN_VALIDATION_SAMPLES = 20
#: Condition number of the column-normalised Jacobian above which the data are taken
#: not to determine all parameters (input not persistently exciting). Good bench logs
#: give about 1e2-1e4.
MAX_JACOBIAN_CONDITION = 1e7

_KNOWN_KEYS = ("R", "L", "J", "K_f", "K_m", "K_b", "K_m_equals_K_b", "gear_ratio")
_MODEL_FORMAT = "carfuse.motor_model/1"
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]*$")


class IdentificationError(CarfuseError):
    """A log cannot be identified; the message names the source, the field and why."""


# --------------------------------------------------------------------------------------
# Excitation
# --------------------------------------------------------------------------------------


def bench_excitation(
    rng: np.random.Generator,
    n: int,
    dt: float,
    amplitude: float,
    min_hold_s: float,
    max_hold_s: float,
    *,
    exponent: float = 1.5,
) -> np.ndarray:
    """A PRBS-like bench voltage: ``±amplitude`` held for random durations.

    The sign alternates at every hold and each hold duration ``d`` is drawn from the
    power law ``p(d) ∝ d^(-exponent)`` on ``[min_hold_s, max_hold_s]`` (rounded to
    whole samples, at least one). Why this is persistently exciting across the band
    of both poles:

    * a binary signal has the largest power for a given peak voltage, and alternating
      the sign makes every hold a transition (a random sign would waste half of them);
    * its spectrum is continuous (random switching instants), so the input is
      persistently exciting of every order -- the 4 coefficients and the initial state
      are all determined;
    * a hold of duration ``d`` mostly carries power near ``ω ≈ 1/d``. With
      ``exponent = 1.5`` the power per octave stays within about a factor 3 of flat
      from ``2 / max_hold_s`` to ``1 / (2 min_hold_s)`` (measured, and checked in the
      tests). Log-uniform holds (``exponent = 1``) spend most of the time in long holds
      and lose ~40x of power per octave across that band; ``exponent = 2`` (equal time
      per octave) starves the low frequencies that determine the zero ``b0/b1``.

    Choose ``min_hold_s`` about half the electrical time constant ``L/R`` and
    ``max_hold_s`` a few slow time constants, but well below the length of the
    validation segment (a validation tail covered by one long hold has little current
    variance, so its fit % is set by the noise): for the default bench motors
    (``L/R = 1 ms``, slow poles at 11 and 116 rad/s, zeros at 1 and 2.5 rad/s) and 2 s
    logs, ``0.5 ms`` and ``0.2 s`` (with 0.5 s the worst validation fit over 200 seeds
    dropped to 91 % for the steering motor; with 0.2 s it is 98.8 %, and the relative
    standard error of ``b0`` stays below 0.3 %).

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (seeded by the caller).
    n : int
        Number of samples.
    dt : float
        Sample interval [s].
    amplitude : float
        Voltage level [V] (> 0).
    min_hold_s, max_hold_s : float
        Shortest and longest hold [s]; ``dt <= min_hold_s <= max_hold_s``.
    exponent : float, optional
        Power-law exponent of the hold-duration density (> 0).

    Returns
    -------
    ndarray, shape (n,)
        Voltage [V]; sample ``k`` is held on ``[k dt, (k+1) dt)``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"bench_excitation: rng must be a numpy.random.Generator, got {type(rng)}")
    n = int(n)
    if n < 1:
        raise IdentificationError(f"bench_excitation: n must be >= 1, got {n}")
    for name, val in (("dt", dt), ("amplitude", amplitude), ("exponent", exponent)):
        if not np.isfinite(val) or val <= 0:
            raise IdentificationError(f"bench_excitation: {name} must be > 0, got {val!r}")
    if not np.isfinite(min_hold_s) or min_hold_s < dt * (1 - 1e-9):
        raise IdentificationError(
            f"bench_excitation: min_hold_s = {min_hold_s!r} s is shorter than one sample "
            f"(dt = {dt} s)"
        )
    if not np.isfinite(max_hold_s) or max_hold_s < min_hold_s:
        raise IdentificationError(
            f"bench_excitation: max_hold_s = {max_hold_s!r} s must be >= "
            f"min_hold_s = {min_hold_s} s"
        )
    v = np.empty(n)
    sign = 1.0 if rng.random() < 0.5 else -1.0
    e = 1.0 - exponent
    lo, hi = float(min_hold_s), float(max_hold_s)
    k = 0
    while k < n:
        u = rng.random()
        if abs(e) < 1e-12:  # log-uniform
            d = lo * (hi / lo) ** u
        else:  # inverse CDF of p(d) ∝ d^-exponent on [lo, hi]
            d = (lo**e + u * (hi**e - lo**e)) ** (1.0 / e)
        m = max(1, int(round(d / dt)))
        v[k : k + m] = sign * amplitude
        sign = -sign
        k += m
    return v


# --------------------------------------------------------------------------------------
# Model maps: continuous coefficients -> exact ZOH discrete transfer function
# --------------------------------------------------------------------------------------


def _check_structure(structure: str) -> str:
    if structure not in STRUCTURES:
        raise IdentificationError(
            f"structure must be one of {sorted(STRUCTURES)}, got {structure!r}"
        )
    return structure


def _augmented(theta: np.ndarray, structure: str) -> np.ndarray:
    """``[[A, B], [0, 0]]`` of the observable canonical form (state ``x1 = I``)."""
    dtype = np.result_type(theta, float)
    if structure == "second_order":
        b1, b0, a1, a0 = theta
        M = np.zeros((3, 3), dtype=dtype)
        # (10): x1' = -a1 x1 + x2 + b1 V, x2' = -a0 x1 + b0 V, I = x1
        # gives G = (b1 s + b0) / (s^2 + a1 s + a0); physically x2 = (K_f/J) I - (K_b/L) w
        M[0, 0], M[0, 1], M[1, 0] = -a1, 1.0, -a0
        M[0, 2], M[1, 2] = b1, b0
    else:
        b1, b0, a0 = theta
        M = np.zeros((2, 2), dtype=dtype)
        # (10) with L -> 0: x' = -a0 x + (b0 - a0 b1) V, I = x + b1 V: G = (b1 s + b0)/(s + a0)
        M[0, 0], M[0, 1] = -a0, b0 - a0 * b1
    return M


def zoh_discretize(
    theta: Sequence[float] | np.ndarray, dt: float, structure: str = "second_order"
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation of ``G(s)`` as a discrete transfer function in ``q^-1``.

    Parameters
    ----------
    theta : array_like, shape (p,)
        Coefficients in the order of :data:`STRUCTURES` [structure]. Complex input is
        accepted (used for complex-step derivatives).
    dt : float
        Sample interval [s].
    structure : {"second_order", "first_order"}

    Returns
    -------
    num : ndarray, shape (3,)
        Numerator in ``q^-1``; ``num[0] = 0`` (the current at ``k dt`` does not yet see
        ``V_k``).
    den : ndarray, shape (3,) or (2,)
        Monic denominator in ``q^-1``: ``I_k = (num(q^-1) / den(q^-1)) V_k``.
    """
    theta = np.asarray(theta)
    E = expm(_augmented(theta, structure) * dt)
    if structure == "second_order":
        Ad, Bd = E[:2, :2], E[:2, 2]
        al1 = -(Ad[0, 0] + Ad[1, 1])
        al2 = Ad[0, 0] * Ad[1, 1] - Ad[0, 1] * Ad[1, 0]
        h1 = Bd[0]  # Markov parameters C Ad^(k-1) Bd
        h2 = Ad[0, 0] * Bd[0] + Ad[0, 1] * Bd[1]
        num = np.array([0.0 * h1, h1, h2 + al1 * h1])
        den = np.array([1.0 + 0.0 * al1, al1, al2])
    else:
        b1 = theta[0]
        phi, gam = E[0, 0], E[0, 1]
        # I_k = x_k + b1 V_(k-1), x_(k+1) = phi x_k + gam V_k  (current sampled at k dt^-)
        num = np.array([0.0 * phi, b1 + gam, -b1 * phi])
        den = np.array([1.0 + 0.0 * phi, -phi])
    return num, den


def _zoh_derivative(theta: np.ndarray, dt: float, structure: str) -> np.ndarray:
    """d[den[1:], num] / d theta by the complex-step method (exact to rounding)."""
    p = theta.size
    D = np.empty((_ORDER[structure] + _NNUM, p))
    for j in range(p):
        step = 1e-20 * (abs(theta[j]) if theta[j] != 0 else 1.0)  # no underflow at 0
        tc = theta.astype(complex)
        tc[j] += 1j * step
        num, den = zoh_discretize(tc, dt, structure)
        D[:, j] = np.concatenate([den[1:].imag, num.imag]) / step
    return D


def _shift(x: np.ndarray, i: int) -> np.ndarray:
    if i == 0:
        return x
    out = np.zeros_like(x)
    out[i:] = x[:-i]
    return out


def _simulate(num: np.ndarray, den: np.ndarray, c: np.ndarray, v: np.ndarray) -> np.ndarray:
    # lfilter's direct form II transposed state zi enters as den(q^-1) y = num(q^-1) v + zi(q^-1)
    # (zi nonzero at the first n samples only): exactly the free response of an initial state.
    return lfilter(num, den, v, zi=c)[0]


def simulate_tf_zoh(
    coefficients: Mapping[str, float] | Sequence[float],
    voltage: np.ndarray,
    dt: float,
    structure: str = "second_order",
    x0: Sequence[float] | None = None,
) -> np.ndarray:
    """Current response of ``G(s)`` to a zero-order-held voltage (exact).

    Parameters
    ----------
    coefficients : mapping or sequence
        Coefficients of the structure (names of :data:`STRUCTURES`).
    voltage : ndarray, shape (N,)
        ``voltage[k]`` [V] held on ``[k dt, (k+1) dt)``.
    dt : float
        Sample interval [s].
    structure : {"second_order", "first_order"}
    x0 : sequence of 2, optional
        Initial state. Second order: the observable canonical state, ``x1 = I(0)`` [A]
        and ``x2(0) = (K_f/J) I(0) - (K_b/L) omega(0)`` [A/s]. First order: the slow state
        ``x(0)`` [A] and the voltage held before the log ``V(-1)`` [V]
        (``I(0) = x(0) + b1 V(-1)``). Zeros (at rest) by default.

    Returns
    -------
    ndarray, shape (N,)
        Current [A] at ``k dt``.
    """
    structure = _check_structure(structure)
    theta = _coef_vector(coefficients, structure)
    v = np.asarray(voltage, dtype=float)
    num, den = zoh_discretize(theta, dt, structure)
    c = np.zeros(_NIC) if x0 is None else _x0_to_c(np.asarray(x0, float), theta, dt, structure)
    return _simulate(num, den, c, v)


def _coef_vector(coefficients, structure: str) -> np.ndarray:
    names = STRUCTURES[structure]
    if isinstance(coefficients, Mapping):
        missing = [k for k in names if k not in coefficients]
        if missing:
            raise IdentificationError(
                f"coefficients: missing {missing} for structure {structure!r}"
            )
        return np.array([float(coefficients[k]) for k in names])
    theta = np.asarray(coefficients, dtype=float)
    if theta.shape != (len(names),):
        raise IdentificationError(
            f"coefficients: expected {len(names)} values {names}, got shape {theta.shape}"
        )
    return theta


def _c_to_x0(c: np.ndarray, theta: np.ndarray, dt: float, structure: str) -> np.ndarray:
    """Initial-condition polynomial ``c`` of the discrete filter -> initial state ``x0``."""
    _, den = zoh_discretize(theta, dt, structure)
    if structure == "first_order":
        # c0 = x0 + b1 V(-1), c1 = -phi b1 V(-1)
        phi, b1 = -den[1], theta[0]
        v_prev = -c[1] / (phi * b1) if phi * b1 != 0 else 0.0
        return np.array([c[0] - b1 * v_prev, v_prev])
    Ad = expm(_augmented(theta, structure) * dt)[:2, :2]
    # c0 = C x0, c1 = C Ad x0 + al1 C x0 with C = [1, 0]
    O = np.array([[1.0, 0.0], Ad[0]])
    return np.linalg.solve(O, np.array([c[0], c[1] - den[1] * c[0]]))


def _x0_to_c(x0: np.ndarray, theta: np.ndarray, dt: float, structure: str) -> np.ndarray:
    """Inverse of :func:`_c_to_x0`."""
    if x0.shape != (2,):
        raise IdentificationError(f"x0 must have 2 entries, got shape {x0.shape}")
    _, den = zoh_discretize(theta, dt, structure)
    if structure == "first_order":
        phi, b1 = -den[1], theta[0]
        return np.array([x0[0] + b1 * x0[1], -phi * b1 * x0[1]])
    Ad = expm(_augmented(theta, structure) * dt)[:2, :2]
    g0, g1 = x0[0], Ad[0] @ x0
    return np.array([g0, g1 + den[1] * g0])


# --------------------------------------------------------------------------------------
# Small statistics helpers
# --------------------------------------------------------------------------------------


def nrmse_fit_percent(y: np.ndarray, yhat: np.ndarray) -> float:
    """NRMSE fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%] (MATLAB's ``compare``).

    100 is a perfect fit, 0 is no better than the mean, negative is worse.
    """
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def _xcorr_raw(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``sum_k a_{k+tau} b_k`` for tau = -L..L (by FFT)."""
    n = a.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    r = np.fft.irfft(np.fft.rfft(a, nfft) * np.conj(np.fft.rfft(b, nfft)), nfft)
    return np.concatenate([r[-max_lag:], r[: max_lag + 1]]) if max_lag else r[:1]


def _xcorr(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised ``r_ab(tau) = sum_k a_{k+tau} b_k / sqrt(sum a^2 sum b^2)``, tau = -L..L."""
    return _xcorr_raw(a, b, max_lag) / np.sqrt(np.dot(a, a) * np.dot(b, b))


def residual_analysis(
    residual: np.ndarray,
    voltage: np.ndarray,
    max_lag: int = 25,
    level: float = 0.95,
    param_sensitivity: np.ndarray | None = None,
    param_covariance: np.ndarray | None = None,
) -> dict[str, Any]:
    """Whiteness of the residual and its independence from the input (MATLAB ``resid``).

    Parameters
    ----------
    residual : ndarray, shape (N,)
        Measured minus simulated current [A].
    voltage : ndarray, shape (N,)
        The input over the same samples [V].
    max_lag : int
        Largest lag [samples].
    level : float
        Confidence level of the bands.
    param_sensitivity : ndarray, shape (N, q), optional
        Derivative of the simulated current over these samples with respect to the
        estimated parameters.
    param_covariance : ndarray, shape (q, q), optional
        Their covariance. On validation data the residual is ``e + S dtheta``: the
        estimation error ``dtheta`` of the parameters adds an input-correlated term of
        relative size about ``sqrt(q / N_est)``, comparable to the classical band, so
        that even a correct model leaves many cross-correlation lags outside it. With
        both arguments the band also carries ``Var(u_tau^T S dtheta)`` (exact under the
        linearisation).

    Returns
    -------
    dict
        ``acf_lags`` (0..L), ``acf`` (normalised autocorrelation), ``acf_band``
        (``z / sqrt(N)``: under whiteness each ``acf[tau>0]`` is within it with
        probability ``level``), ``acf_fraction_outside``, ``ljung_box_q``,
        ``ljung_box_p`` (chi-square on L degrees of freedom), ``xcorr_lags`` (-L..L),
        ``xcorr`` (residual-input cross-correlation, residual lagging the input for
        positive lags), ``xcorr_band`` (``z sqrt(sum_k r_e(k) r_u(k) / N)``, Bartlett's
        variance for a residual independent of the input), ``xcorr_fraction_outside``,
        ``xcorr_band_with_parameters`` (per lag; equal to ``xcorr_band`` without the
        optional arguments), ``xcorr_fraction_outside_with_parameters``, ``level``,
        ``n``.
    """
    e = np.asarray(residual, float) - np.mean(residual)
    u = np.asarray(voltage, float) - np.mean(voltage)
    n = e.size
    max_lag = int(min(max_lag, n - 2))
    z = stats.norm.ppf(0.5 + level / 2.0)
    has_e = bool(np.any(e))
    has_u = bool(np.any(u)) and has_e
    ree = _xcorr(e, e, max_lag) if has_e else np.zeros(2 * max_lag + 1)
    ruu = _xcorr(u, u, max_lag) if has_u else np.zeros(2 * max_lag + 1)
    acf = ree[max_lag:]
    band = z / math.sqrt(n)
    lags = np.arange(1, max_lag + 1)
    q = float(n * (n + 2) * np.sum(acf[1:] ** 2 / (n - lags)))
    rxu = _xcorr(e, u, max_lag) if has_u else np.zeros(2 * max_lag + 1)
    xband = z * math.sqrt(max(float(np.dot(ree, ruu)), 0.0) / n)
    xband_p = np.full(rxu.size, xband)
    if has_u and param_sensitivity is not None and param_covariance is not None:
        S = np.asarray(param_sensitivity, float)
        S = S - S.mean(axis=0)
        # s_tau = S^T shift(u, tau): the same correlation as r_eu, column by column
        norm = math.sqrt(np.dot(e, e) * np.dot(u, u))
        St = np.column_stack([_xcorr_raw(S[:, j], u, max_lag) for j in range(S.shape[1])])
        var_p = np.einsum("ij,jk,ik->i", St, np.asarray(param_covariance, float), St) / norm**2
        xband_p = np.sqrt(xband**2 + z**2 * np.clip(var_p, 0.0, None))
    return {
        "n": int(n),
        "level": float(level),
        "acf_lags": np.arange(max_lag + 1),
        "acf": acf,
        "acf_band": float(band),
        "acf_fraction_outside": float(np.mean(np.abs(acf[1:]) > band)),
        "ljung_box_q": q,
        "ljung_box_p": float(stats.chi2.sf(q, max_lag)),
        "xcorr_lags": np.arange(-max_lag, max_lag + 1),
        "xcorr": rxu,
        "xcorr_band": float(xband),
        "xcorr_fraction_outside": float(np.mean(np.abs(rxu) > xband)),
        "xcorr_band_with_parameters": xband_p,
        "xcorr_fraction_outside_with_parameters": float(np.mean(np.abs(rxu) > xband_p)),
    }


def excitation_order(voltage: np.ndarray, dt: float, p: int, omega_c: float) -> int:
    """Order of persistent excitation of an input at a model's time scale (a diagnostic).

    Ljung's definition: ``u`` is persistently exciting of order ``p`` if the ``p x p``
    Toeplitz matrix of its (not demeaned) autocovariance is nonsingular. At a fast
    sample rate neighbouring samples of any held input are almost equal, so the lags
    are spaced by the model's characteristic time ``1 / omega_c`` instead of one
    sample, and finite-sample leakage is tolerated by counting the eigenvalues above
    ``1e-2`` of the largest. Calibrated on 1.4 s at 10 kHz: the default bench excitation
    gives order 4 (smallest ratio 0.08), two sines or a 5 Hz square wave 4, a sine 2
    (3e-4), a step 2 (< 1e-3 beyond).

    Parameters
    ----------
    voltage : ndarray, shape (N,)
    dt : float
        Sample interval [s].
    p : int
        Largest order tested (the number of coefficients).
    omega_c : float
        Characteristic frequency [rad/s] (geometric mean of the pole magnitudes).

    Returns
    -------
    int
        Estimated order, at most ``p``.
    """
    v = np.asarray(voltage, float)
    lag = max(1, int(round(1.0 / (omega_c * dt)))) if omega_c > 0 else 1
    n = v.size
    if (p - 1) * lag >= n:
        lag = max(1, (n - 1) // max(p, 2))
    r = np.array([np.dot(v[: n - k * lag], v[k * lag :]) / n for k in range(p)])
    R = np.array([[r[abs(i - j)] for j in range(p)] for i in range(p)])
    e = np.linalg.eigvalsh(R)
    if e[-1] <= 0:
        return 0
    return int(np.sum(e >= 1e-2 * e[-1]))


def required_sample_rate_hz(pole_rad_s: float) -> float:
    """Smallest sample rate [Hz] that resolves a pole of magnitude ``pole_rad_s`` [rad/s].

    ``|p| dt <= 2 pi / 10`` (:data:`RESOLVABLE_POLE_DT`): at least 10 samples per
    ``2 pi`` time constants.
    """
    return float(abs(pole_rad_s) / RESOLVABLE_POLE_DT)


# --------------------------------------------------------------------------------------
# Physical parameters
# --------------------------------------------------------------------------------------


def _check_known(known: Mapping[str, Any] | None, source: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in (known or {}).items():
        if k not in _KNOWN_KEYS:
            raise IdentificationError(
                f"{source}: known[{k!r}] is not a declarable fact; "
                f"expected one of {list(_KNOWN_KEYS)}"
            )
        if k == "K_m_equals_K_b":
            if not isinstance(v, (bool, np.bool_)):
                raise IdentificationError(
                    f"{source}: known['K_m_equals_K_b'] must be a bool, got {v!r}"
                )
            out[k] = bool(v)
            continue
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise IdentificationError(
                f"{source}: known[{k!r}] must be a number, got {v!r}"
            ) from None
        if not np.isfinite(x) or x < 0 or (x == 0 and k != "K_f"):
            raise IdentificationError(
                f"{source}: known[{k!r}] must be a positive finite number, got {v!r}"
            )
        out[k] = x
    if out.get("K_m_equals_K_b") and "K_m" in out and "K_b" in out and out["K_m"] != out["K_b"]:
        raise IdentificationError(
            f"{source}: known declares K_m_equals_K_b but K_m = {out['K_m']} != K_b = {out['K_b']}"
        )
    return out


def _identifiable(theta: np.ndarray, structure: str) -> dict[str, float]:
    """The parameters (10) determines: ``L, R, K_f/J, K_m K_b/J`` (no ``L`` at first order)."""
    if structure == "second_order":
        b1, b0, a1, a0 = theta
        L = 1.0 / b1
        phi = b0 / b1  # K_f / J
        R = L * (a1 - phi)
        kappa = L * a0 - R * phi  # K_m K_b / J
        return {"L": L, "R": R, "K_f_over_J": phi, "KmKb_over_J": kappa}
    b1, b0, a0 = theta
    R = 1.0 / b1
    phi = b0 / b1
    kappa = R * (a0 - phi)
    return {"R": R, "K_f_over_J": phi, "KmKb_over_J": kappa}


_PHYS_ORDER = ("L", "R", "K_f_over_J", "KmKb_over_J", "J", "K_f", "K_m", "K_b", "KmKb")


def _physical_values(theta: np.ndarray, structure: str, known: Mapping[str, Any]):
    """Values and provenance of every physical quantity (nan where not determined)."""
    ident = _identifiable(theta, structure)
    val = {k: float("nan") for k in _PHYS_ORDER}
    how = {k: "not_identifiable" for k in _PHYS_ORDER}
    for k, v in ident.items():
        val[k], how[k] = v, "identified"
    if structure == "first_order" and "L" in known:
        val["L"], how["L"] = known["L"], "declared"
    phi, kappa = ident["K_f_over_J"], ident["KmKb_over_J"]
    eq = bool(known.get("K_m_equals_K_b", False))
    J = known.get("J")
    Kf, Km, Kb = known.get("K_f"), known.get("K_m"), known.get("K_b")
    if Km is not None and Kb is None and eq:
        Kb = Km
    if Kb is not None and Km is None and eq:
        Km = Kb
    for name, x in (("J", J), ("K_f", Kf), ("K_m", Km), ("K_b", Kb)):
        if x is not None:
            val[name] = x
            how[name] = "declared" if name in known else "declared (K_m = K_b)"
    # the one missing scale: J from K_f, or from a known product K_m K_b
    if J is None:
        if Kf is not None and phi > 0:
            J = Kf / phi
        elif Km is not None and Kb is not None and kappa > 0:
            J = Km * Kb / kappa
        if J is not None:
            val["J"], how["J"] = J, "derived"
    if J is not None:
        if Kf is None:
            val["K_f"], how["K_f"] = phi * J, "derived"
        P = kappa * J
        val["KmKb"], how["KmKb"] = P, "derived"
        if Km is None and Kb is not None:
            val["K_m"], how["K_m"] = P / Kb, "derived"
        elif Kb is None and Km is not None:
            val["K_b"], how["K_b"] = P / Km, "derived"
        elif Km is None and Kb is None and eq and P > 0:
            val["K_m"] = val["K_b"] = math.sqrt(P)
            how["K_m"] = how["K_b"] = "derived (K_m = K_b)"
    return val, how


def physical_parameters(
    coefficients: Mapping[str, float] | Sequence[float],
    covariance: np.ndarray | None = None,
    structure: str = "second_order",
    known: Mapping[str, Any] | None = None,
    source: str = "<coefficients>",
) -> dict[str, Any]:
    """Physical motor parameters from the identified coefficients and declared facts.

    From the monic coefficients of (10): ``L = 1/b1``, ``K_f/J = b0/b1``,
    ``R = L (a1 - K_f/J)``, ``K_m K_b / J = L a0 - R K_f/J`` -- these four are
    identifiable. ``J, K_f, K_m, K_b`` need one more declared fact that fixes the
    scale: ``J``, or ``K_f``, or ``K_m`` and ``K_b`` (or one of them with
    ``K_m_equals_K_b``); with ``J`` (or ``K_f``) alone, ``K_m`` and ``K_b`` also need
    ``K_m_equals_K_b`` or one of them. A declared value that is also identified
    (``R``, ``L``; ``K_f/J`` if both ``J`` and ``K_f`` are declared; ``K_m K_b / J``
    if ``J, K_m, K_b`` all are) is not substituted but checked (``consistency``).

    Parameters
    ----------
    coefficients : mapping or sequence
        Coefficients of the structure.
    covariance : ndarray, shape (p, p), optional
        Their covariance; standard errors by the delta method (declared values exact).
    structure : {"second_order", "first_order"}
    known : mapping, optional
        Declared facts, keys among ``R, L, J, K_f, K_m, K_b`` (SI) and
        ``K_m_equals_K_b`` (bool); ``gear_ratio`` is accepted and ignored here.
    source : str
        Named in error messages.

    Returns
    -------
    dict
        ``parameters``: name -> ``{"value", "se", "status"}`` for ``L, R, K_f_over_J,
        KmKb_over_J, J, K_f, K_m, K_b, KmKb`` (value/se ``None`` where not
        determined; status ``identified``, ``declared``, ``derived`` or
        ``not_identifiable``); ``not_identifiable``: list of names; ``statement``: a
        plain-language summary; ``consistency``: list of checks of declared against
        identified values (``quantity, declared, identified, se, z``).
    """
    structure = _check_structure(structure)
    theta = _coef_vector(coefficients, structure)
    kn = _check_known(known, source)
    val, how = _physical_values(theta, structure, kn)
    se = {k: None for k in _PHYS_ORDER}
    if covariance is not None:
        C = np.asarray(covariance, float)
        G = np.zeros((len(_PHYS_ORDER), theta.size))
        for j in range(theta.size):
            h = 1e-6 * max(abs(theta[j]), 1e-12)
            tp, tm = theta.copy(), theta.copy()
            tp[j] += h
            tm[j] -= h
            vp, _ = _physical_values(tp, structure, kn)
            vm, _ = _physical_values(tm, structure, kn)
            G[:, j] = [(vp[k] - vm[k]) / (2 * h) for k in _PHYS_ORDER]
        var = np.einsum("ij,jk,ik->i", G, C, G)
        for i, k in enumerate(_PHYS_ORDER):
            if how[k].startswith("declared"):
                se[k] = 0.0
            elif np.isfinite(val[k]) and np.isfinite(var[i]):
                se[k] = float(math.sqrt(max(var[i], 0.0)))
    params = {
        k: {
            "value": float(val[k]) if np.isfinite(val[k]) else None,
            "se": se[k] if np.isfinite(val[k]) else None,
            "status": how[k],
        }
        for k in _PHYS_ORDER
    }
    missing = [k for k in _PHYS_ORDER if params[k]["value"] is None]
    consistency = []
    ident = _identifiable(theta, structure)
    checks = [(k, kn[k]) for k in ("R", "L") if k in kn and k in ident]
    if "J" in kn and "K_f" in kn:
        checks.append(("K_f_over_J", kn["K_f"] / kn["J"]))
    Km = kn.get("K_m", kn.get("K_b") if kn.get("K_m_equals_K_b") else None)
    Kb = kn.get("K_b", kn.get("K_m") if kn.get("K_m_equals_K_b") else None)
    if "J" in kn and Km is not None and Kb is not None:
        checks.append(("KmKb_over_J", Km * Kb / kn["J"]))
    for q, declared in checks:
        s = params[q]["se"]
        z = (ident[q] - declared) / s if s else None
        consistency.append(
            {"quantity": q, "declared": declared, "identified": ident[q], "se": s, "z": z}
        )
    ident_names = ", ".join(ident)
    statement = (
        f"Identified from current and voltage alone: {ident_names} "
        f"(K_f_over_J = K_f/J, KmKb_over_J = K_m K_b / J)."
    )
    if missing:
        statement += (
            f" Not identifiable without more declared facts: {', '.join(missing)}"
            " (declare J, or K_f, or K_m with K_m_equals_K_b, to fix the mechanical scale)."
        )
    if structure == "first_order" and "L" not in kn:
        statement += (
            " L is not identifiable: the electrical pole is faster than the sampling resolves."
        )
    return {
        "parameters": params,
        "not_identifiable": missing,
        "statement": statement,
        "consistency": consistency,
    }


def truth_coefficients(p: MotorParams, structure: str = "second_order") -> dict[str, float]:
    """Coefficients of the structure for known physical parameters (for scoring).

    ``second_order`` is :func:`carfuse.model.motor.tf_coefficients`; ``first_order`` is
    its ``L -> 0`` limit, ``b1 = 1/R``, ``b0 = K_f/(R J)``, ``a0 = K_f/J + K_m K_b/(R J)``.
    """
    structure = _check_structure(structure)
    if structure == "second_order":
        c = tf_coefficients(p)
        return {k: float(c[k]) for k in STRUCTURES[structure]}
    return {
        "b1": 1.0 / p.R,
        "b0": p.K_f / (p.R * p.J),
        "a0": p.K_f / p.J + p.K_m * p.K_b / (p.R * p.J),
    }


# --------------------------------------------------------------------------------------
# Model object
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotorModel:
    """An identified motor transfer function (10) with its uncertainty.

    Attributes
    ----------
    motor : str
        Motor name (``drive``, ``steer``, ...).
    structure : {"second_order", "first_order"}
    coefficients : dict
        Name -> value, names of :data:`STRUCTURES` [structure], SI units.
    covariance : ndarray, shape (p, p)
        Covariance of the coefficients in that order.
    dof : int
        Residual degrees of freedom ``N - p_total`` of the fit (for t intervals).
    noise_std : float
        Residual standard deviation of the current [A].
    sample_time_s : float
        Sample interval of the estimation data [s].
    physical : dict
        Output of :func:`physical_parameters`.
    K_m : float or None
        Torque constant [N m / A] if determined (identified with declared facts or
        declared), else ``None``.
    gear_ratio : float or None
        Declared gear ratio (motor turns per wheel or steering-axis turn).
    input_delay_samples : int
        Extra input delay the model was fitted with, in samples of ``sample_time_s``
        (the model sees ``V_(k-d)``); not part of ``G(s)``.
    """

    motor: str
    structure: str
    coefficients: dict[str, float]
    covariance: np.ndarray
    dof: int
    noise_std: float
    sample_time_s: float
    physical: dict = field(default_factory=dict)
    K_m: float | None = None
    gear_ratio: float | None = None
    input_delay_samples: int = 0

    # -- transfer function ------------------------------------------------------------
    @property
    def theta(self) -> np.ndarray:
        """Coefficient vector in the order of :data:`STRUCTURES`."""
        return _coef_vector(self.coefficients, self.structure)

    @property
    def num(self) -> np.ndarray:
        """Continuous numerator in descending powers of ``s``: ``[b1, b0]``."""
        c = self.coefficients
        return np.array([c["b1"], c["b0"]])

    @property
    def den(self) -> np.ndarray:
        """Continuous monic denominator: ``[1, a1, a0]`` (or ``[1, a0]``)."""
        c = self.coefficients
        if self.structure == "second_order":
            return np.array([1.0, c["a1"], c["a0"]])
        return np.array([1.0, c["a0"]])

    def poles(self) -> np.ndarray:
        """Poles [rad/s] (complex array, sorted slowest first)."""
        r = np.roots(self.den).astype(complex)
        return r[np.argsort(np.abs(r))]

    def zero(self) -> float:
        """The zero ``-b0/b1`` [rad/s] (``-K_f/J``)."""
        return float(-self.coefficients["b0"] / self.coefficients["b1"])

    def dc_gain(self) -> float:
        """Steady-state current per volt ``b0 / a0`` [A/V]."""
        return float(self.coefficients["b0"] / self.coefficients["a0"])

    def standard_errors(self) -> dict[str, float]:
        """Standard error of each coefficient."""
        se = np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))
        return dict(zip(STRUCTURES[self.structure], map(float, se), strict=True))

    def confidence_intervals(self, level: float = 0.95) -> dict[str, tuple[float, float]]:
        """Student-t intervals ``coef ± t_{(1+level)/2, dof} se``."""
        t = stats.t.ppf(0.5 + level / 2.0, max(self.dof, 1))
        se = self.standard_errors()
        return {k: (v - t * se[k], v + t * se[k]) for k, v in self.coefficients.items()}

    def frequency_response(self, omega: np.ndarray) -> np.ndarray:
        """``G(j omega)`` [A/V] for ``omega`` [rad/s] (complex, same shape)."""
        s = 1j * np.asarray(omega, float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def frequency_response_band(
        self, omega: np.ndarray, n_samples: int = 400, seed: int = 0, level: float = 0.95
    ) -> dict[str, np.ndarray]:
        """Pointwise uncertainty band of the Bode plot from sampling the covariance.

        Coefficient vectors are drawn from ``N(theta, covariance)`` with
        ``np.random.default_rng(seed)``; draws with an unstable denominator are
        discarded (the fit enforces stability). The band is the pointwise
        ``(1 -+ level)/2`` quantiles.

        Returns
        -------
        dict
            ``omega``, ``mag`` [A/V] and ``phase_deg`` of the estimate, ``mag_lo``,
            ``mag_hi``, ``phase_lo_deg``, ``phase_hi_deg``, ``n_used``.
        """
        omega = np.asarray(omega, float)
        rng = np.random.default_rng(seed)
        draws = rng.multivariate_normal(self.theta, self.covariance, size=int(n_samples))
        den_idx = list(_DEN_INDEX[self.structure])
        draws = draws[np.all(draws[:, den_idx] > 0, axis=1)]
        s = 1j * omega
        G0 = self.frequency_response(omega)
        ph0 = np.unwrap(np.angle(G0))
        mags, phs = [], []
        for th in draws:
            num = th[:2]  # [b1, b0]
            den = np.concatenate([[1.0], th[2:]])  # [1, a1, a0] or [1, a0]
            G = np.polyval(num, s) / np.polyval(den, s)
            ph = np.unwrap(np.angle(G))
            ph += 2 * np.pi * np.round((ph0[0] - ph[0]) / (2 * np.pi))  # same branch as G0
            mags.append(np.abs(G))
            phs.append(ph)
        q = [(1 - level) / 2, (1 + level) / 2]
        mags, phs = np.array(mags), np.array(phs)
        mlo, mhi = np.quantile(mags, q, axis=0)
        plo, phi = np.quantile(phs, q, axis=0)
        return {
            "omega": omega,
            "mag": np.abs(G0),
            "phase_deg": np.degrees(ph0),
            "mag_lo": mlo,
            "mag_hi": mhi,
            "phase_lo_deg": np.degrees(plo),
            "phase_hi_deg": np.degrees(phi),
            "n_used": int(len(draws)),
        }

    def simulate(
        self, voltage: np.ndarray, dt: float, x0: Sequence[float] | None = None
    ) -> np.ndarray:
        """Current [A] for a zero-order-held voltage, see :func:`simulate_tf_zoh`.

        The model's input delay (``input_delay_samples * sample_time_s``, rounded to
        samples of ``dt``) is applied with the motor at rest before the log.
        """
        v = np.asarray(voltage, float)
        d = int(round(self.input_delay_samples * self.sample_time_s / dt))
        if d > 0:
            v = np.concatenate([np.zeros(d), v[:-d]])
        elif d < 0:  # an advance: the last input is held
            v = np.concatenate([v[-d:], np.full(-d, v[-1])])
        return simulate_tf_zoh(self.coefficients, v, dt, self.structure, x0)

    def to_control(self):
        """The model as a ``control.TransferFunction`` (python-control), ``I(s)/V(s)``."""
        import control  # local import: python-control is only needed for this export

        return control.TransferFunction(self.num.tolist(), self.den.tolist())

    # -- torque ---------------------------------------------------------------------
    def torque_per_amp(self) -> float:
        """Output-shaft torque per ampere ``gear_ratio * K_m`` [N m / A]."""
        if self.K_m is None:
            raise IdentificationError(
                f"motor model '{self.motor}': K_m is not identifiable from current and voltage "
                "alone; declare J (or K_f, or K_m) and K_m_equals_K_b when fitting"
            )
        if self.gear_ratio is None:
            raise IdentificationError(
                f"motor model '{self.motor}': gear_ratio was not declared (known['gear_ratio'])"
            )
        return float(self.gear_ratio * self.K_m)

    def torque(self, current: np.ndarray | float) -> np.ndarray | float:
        """Output-shaft torque ``gear_ratio * K_m * current`` [N m] (drive (7), steering (8))."""
        k = self.torque_per_amp()
        return k * np.asarray(current, float) if np.ndim(current) else k * float(current)

    # -- serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (plain floats, lists); inverse :func:`motor_model_from_dict`."""
        names = STRUCTURES[self.structure]
        se = self.standard_errors()
        ci = self.confidence_intervals(0.95)
        poles = self.poles()
        return {
            "format": _MODEL_FORMAT,
            "motor": self.motor,
            "structure": self.structure,
            "equation": "(10)",
            "transfer_function": _TF_TEXT[self.structure],
            "coefficient_names": list(names),
            "coefficients": {k: float(self.coefficients[k]) for k in names},
            "coefficient_units": dict(_UNITS[self.structure]),
            "covariance": np.asarray(self.covariance, float).tolist(),
            "standard_errors": se,
            "ci95": {k: [float(a), float(b)] for k, (a, b) in ci.items()},
            "dof": int(self.dof),
            "noise_std_A": float(self.noise_std),
            "sample_time_s": float(self.sample_time_s),
            "poles_rad_s": [[float(p.real), float(p.imag)] for p in poles],
            "zero_rad_s": self.zero(),
            "dc_gain_A_per_V": self.dc_gain(),
            "physical": _plain(self.physical),
            "K_m": None if self.K_m is None else float(self.K_m),
            "gear_ratio": None if self.gear_ratio is None else float(self.gear_ratio),
            "input_delay_samples": int(self.input_delay_samples),
            "input_delay_s": float(self.input_delay_samples * self.sample_time_s),
            "torque_per_amp_Nm_per_A": (
                None if self.K_m is None or self.gear_ratio is None else self.torque_per_amp()
            ),
        }


def _plain(obj):
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj)
    return obj


def motor_model_from_dict(d: Mapping[str, Any], source: str = "<dict>") -> MotorModel:
    """Rebuild a :class:`MotorModel` from :meth:`MotorModel.to_dict` output.

    Parameters
    ----------
    d : mapping
        The dict (e.g. the ``data`` of a ``motor_model`` JSON artifact).
    source : str
        Named in error messages (a file path).
    """
    if not isinstance(d, Mapping):
        raise IdentificationError(
            f"{source}: a motor model must be a mapping, got {type(d).__name__}"
        )
    if d.get("format") != _MODEL_FORMAT:
        raise IdentificationError(
            f"{source}: field 'format' is {d.get('format')!r}, expected {_MODEL_FORMAT!r}"
        )
    for key in (
        "motor",
        "structure",
        "coefficients",
        "covariance",
        "dof",
        "noise_std_A",
        "sample_time_s",
    ):
        if key not in d:
            raise IdentificationError(f"{source}: motor model lacks field {key!r}")
    structure = d["structure"]
    if structure not in STRUCTURES:
        raise IdentificationError(
            f"{source}: field 'structure' is {structure!r}, expected one of {sorted(STRUCTURES)}"
        )
    names = STRUCTURES[structure]
    coefs = d["coefficients"]
    try:
        coefficients = {k: float(coefs[k]) for k in names}
    except (KeyError, TypeError, ValueError):
        raise IdentificationError(
            f"{source}: field 'coefficients' must hold numbers {list(names)}"
        ) from None
    cov = np.asarray(d["covariance"], dtype=float)
    if cov.shape != (len(names), len(names)):
        raise IdentificationError(
            f"{source}: field 'covariance' has shape {cov.shape}, "
            f"expected {(len(names), len(names))}"
        )
    return MotorModel(
        motor=str(d["motor"]),
        structure=structure,
        coefficients=coefficients,
        covariance=cov,
        dof=int(d["dof"]),
        noise_std=float(d["noise_std_A"]),
        sample_time_s=float(d["sample_time_s"]),
        physical=dict(d.get("physical") or {}),
        K_m=None if d.get("K_m") is None else float(d["K_m"]),
        gear_ratio=None if d.get("gear_ratio") is None else float(d["gear_ratio"]),
        input_delay_samples=int(d.get("input_delay_samples", 0)),
    )


# --------------------------------------------------------------------------------------
# Fit result
# --------------------------------------------------------------------------------------


@dataclass
class MotorFit:
    """Result of :func:`fit_motor`: the model and everything needed to judge it.

    Attributes
    ----------
    model : MotorModel
    source : str
        The log named by the caller.
    initial_guess : dict
        Coefficients of the Steiglitz-McBride/ARX initial guess (or the caller's).
    x0 : ndarray
        Estimated initial state (observable canonical form, ``x0[0] = I(0)`` [A]).
    fit_percent_estimation, fit_percent_validation : float
        NRMSE fit [%]; validation is ``None`` without validation data.
    validation_kind : str
        ``"continuation"`` (held-out tail of the log, simulated on from the estimation
        data's state), ``"separate_log"`` (initial state re-estimated by linear least
        squares, as ``compare`` does) or ``"none"``.
    residuals : dict
        :func:`residual_analysis` on the validation data (estimation data without it).
    warnings : list of str
        Conditions a reader should know about (poorly determined coefficients, slow
        dynamics beyond the log length, residual tests failed).
    optimizer : dict
        ``nfev``, ``status``, ``message``, ``cost`` (half the sum of squared
        residuals), ``jacobian_condition``, ``excitation_order`` (:func:`excitation_order`),
        ``initial_guess_kind``, ``n_starts``, ``start_costs`` (no wall time: the report
        is deterministic).
    t_val, current_val, simulated_val, voltage_val : ndarray
        Validation time base [s], measured and simulated current [A] and the voltage
        [V] (estimation data if there is no validation data) -- for the figures.
    n_estimation, n_validation : int
    """

    model: MotorModel
    source: str
    initial_guess: dict
    x0: np.ndarray
    fit_percent_estimation: float
    fit_percent_validation: float | None
    validation_kind: str
    residuals: dict
    warnings: list
    optimizer: dict
    t_val: np.ndarray
    current_val: np.ndarray
    simulated_val: np.ndarray
    voltage_val: np.ndarray
    n_estimation: int
    n_validation: int

    @property
    def coefficients(self) -> dict[str, float]:
        return dict(self.model.coefficients)

    @property
    def standard_errors(self) -> dict[str, float]:
        return self.model.standard_errors()

    @property
    def ci95(self) -> dict[str, tuple[float, float]]:
        return self.model.confidence_intervals(0.95)

    def report(self) -> dict[str, Any]:
        """JSON-ready report: the model dict plus fit quality and diagnostics."""
        r = self.residuals
        return {
            "source": self.source,
            "model": self.model.to_dict(),
            "initial_guess": {k: float(v) for k, v in self.initial_guess.items()},
            "x0": [float(x) for x in self.x0],
            "fit_percent_estimation": float(self.fit_percent_estimation),
            "fit_percent_validation": (
                None if self.fit_percent_validation is None else float(self.fit_percent_validation)
            ),
            "validation_kind": self.validation_kind,
            "n_estimation": int(self.n_estimation),
            "n_validation": int(self.n_validation),
            "residuals": {
                "on": "validation" if self.n_validation else "estimation",
                "level": r["level"],
                "acf_band": r["acf_band"],
                "acf": [float(x) for x in r["acf"]],
                "acf_fraction_outside": r["acf_fraction_outside"],
                "ljung_box_q": r["ljung_box_q"],
                "ljung_box_p": r["ljung_box_p"],
                "xcorr_band": r["xcorr_band"],
                "xcorr_lags": [int(x) for x in r["xcorr_lags"]],
                "xcorr": [float(x) for x in r["xcorr"]],
                "xcorr_fraction_outside": r["xcorr_fraction_outside"],
            },
            "warnings": list(self.warnings),
            "optimizer": _plain(self.optimizer),
        }


# --------------------------------------------------------------------------------------
# Input checks
# --------------------------------------------------------------------------------------


def _as_series(x, field_name: str, source: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise IdentificationError(f"{source}: field '{field_name}' is not numeric") from None
    if a.ndim != 1:
        raise IdentificationError(
            f"{source}: field '{field_name}' must be 1-D, got shape {a.shape}"
        )
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.flatnonzero(bad)
        raise IdentificationError(
            f"{source}: field '{field_name}' has {idx.size} NaN/inf value(s) (first at sample "
            f"{idx[0]}); clean or cut the log before identification"
        )
    return a


def _check_pair(v, y, dt, source, v_name, y_name, min_n, what):
    v = _as_series(v, v_name, source)
    y = _as_series(y, y_name, source)
    if v.size != y.size:
        raise IdentificationError(
            f"{source}: fields '{v_name}' ({v.size} samples) and '{y_name}' ({y.size} samples) "
            "differ in length"
        )
    if v.size < min_n:
        raise IdentificationError(
            f"{source}: too few samples in '{v_name}'/'{y_name}' for {what}: {v.size} "
            f"(need at least {min_n})"
        )
    return v, y


def _align(v: np.ndarray, y: np.ndarray, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Pair ``y_k`` with ``v_(k-delay)`` (dropping the samples without a partner)."""
    if delay > 0:
        return v[:-delay], y[delay:]
    if delay < 0:
        return v[-delay:], y[:delay]
    return v, y


#: Largest relative standard error of a coefficient of (10) that passes without a
#: warning: its 3σ interval within ±5 % (the vehicle identification's ``rse_max``).
COEFFICIENT_RSE_WARN = 0.05 / 3.0


def _uncertainty_warnings(theta, se, names, pe_order: int) -> list[str]:
    """Excitation judged by the result: warn when a coefficient's achieved relative
    standard error exceeds :data:`COEFFICIENT_RSE_WARN` (issue 16 item 4).

    The spectral order ``pe_order`` (:func:`excitation_order`) is named in the warning
    as a hint only: a random-step input with 3–350 ms holds is "exciting of order 2"
    by that rule yet gave every coefficient within 0.25 %, so the rule alone is no
    reason to warn.
    """
    out = []
    for k, name in enumerate(names):
        rse = se[k] / abs(theta[k]) if theta[k] != 0 else math.inf
        if rse > COEFFICIENT_RSE_WARN:
            out.append(
                f"{name} is poorly determined: relative standard error {rse:.3g} "
                f"(> {COEFFICIENT_RSE_WARN:.3g}; value {theta[k]:.4g}, se {se[k]:.3g}); "
                f"the input is persistently exciting of order {pe_order} at the model's time "
                "scale: lengthen the log or broaden the input (bench_excitation)"
            )
    return out


def _check_excitation(v: np.ndarray, source: str, v_name: str) -> None:
    span = float(np.ptp(v))
    if span <= 1e-12 * max(1.0, float(np.max(np.abs(v)))):
        raise IdentificationError(
            f"{source}: field '{v_name}' is constant ({v[0]:g} V): the input is not persistently "
            "exciting, so the transfer function (10) cannot be identified; excite the motor with "
            "a PRBS-like voltage (see bench_excitation)"
        )


# --------------------------------------------------------------------------------------
# Initial guess (Steiglitz-McBride) and the exact inverse of the ZOH map
# --------------------------------------------------------------------------------------


def _fix_discrete_poles(den: np.ndarray) -> tuple[np.ndarray, bool]:
    """Move poles into the part of the unit disc the ZOH map reaches (``logm`` exists)."""
    z = np.roots(den).astype(complex)
    changed = False
    for i, zi in enumerate(z):
        if abs(zi) >= 0.9999:
            z[i] = 0.9999 * zi / abs(zi)
            changed = True
        if abs(zi.imag) < 1e-12 and zi.real <= 1e-3:
            z[i] = 1e-3  # a real non-positive pole is not a sampled continuous pole
            changed = True
    return np.real(np.poly(z)), changed


def _d2c(num: np.ndarray, den: np.ndarray, dt: float, structure: str) -> np.ndarray:
    """Exact inverse of :func:`zoh_discretize` via the matrix logarithm."""
    if structure == "second_order":
        # observable canonical discrete form of (num[1] q^-1 + num[2] q^-2) / den
        Ad = np.array([[-den[1], 1.0], [-den[2], 0.0]])
        Bd = np.array([num[1], num[2]])
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2], M[2, 2] = Ad, Bd, 1.0
        Lg = np.real(logm(M)) / dt
        A, B = Lg[:2, :2], Lg[:2, 2]
        a1, a0 = -np.trace(A), np.linalg.det(A)
        b1 = B[0]
        b0 = A[0] @ B + a1 * B[0]  # C A B + a1 C B
        return np.array([b1, b0, a1, a0])
    phi = -den[1]
    a0 = -math.log(phi) / dt
    b1 = -num[2] / phi  # num = [0, b1 + gam, -b1 phi]
    gam = num[1] - b1
    b0 = a0 * b1 + gam * a0 / (1.0 - phi)  # gam = (1 - phi) (b0 - a0 b1) / a0
    return np.array([b1, b0, a0])


def _regress_discrete(v, y, den_f, structure):
    """One Steiglitz-McBride step: least squares on data prefiltered by 1/den_f."""
    n = _ORDER[structure]
    N = y.size
    yf = lfilter([1.0], den_f, y)
    vf = lfilter([1.0], den_f, v)
    imp = np.zeros(N)
    imp[0] = 1.0
    hf = lfilter([1.0], den_f, imp)
    cols = [-_shift(yf, i) for i in range(1, n + 1)]
    cols += [_shift(vf, i) for i in range(1, _NNUM)]
    cols += [_shift(hf, j) for j in range(_NIC)]  # unknown initial state, exactly linear
    X = np.column_stack(cols)
    sc = np.linalg.norm(X, axis=0)
    sc[sc == 0] = 1.0
    sol = np.linalg.lstsq(X / sc, yf, rcond=None)[0] / sc
    den = np.concatenate([[1.0], sol[:n]])
    num = np.concatenate([[0.0], sol[n : n + _NNUM - 1]])
    return num, den


def _initial_guess(v, y, dt, structure, n_iter=30) -> np.ndarray:
    den_f = np.ones(1)
    num = den = None
    for _ in range(n_iter):
        num, den_new = _regress_discrete(v, y, den_f, structure)
        den_new, _ = _fix_discrete_poles(den_new)
        converged = den is not None and np.max(np.abs(den_new - den)) < 1e-12
        den = den_new
        den_f = den
        if converged:
            break
    # numerator again for the (possibly corrected) denominator, then d2c
    num, _ = _regress_fixed_den(v, y, den, structure)
    theta = _d2c(num, den, dt, structure)
    for i in _DEN_INDEX[structure]:
        if not np.isfinite(theta[i]) or theta[i] <= 0:
            theta[i] = 1.0 / dt * 1e-3  # keep the log-parameterisation defined
    return theta


def _regress_fixed_den(v, y, den, structure):
    """Numerator and initial-condition polynomial for a fixed denominator (linear LS)."""
    N = y.size
    vf = lfilter([1.0], den, v)
    imp = np.zeros(N)
    imp[0] = 1.0
    hf = lfilter([1.0], den, imp)
    cols = [_shift(vf, i) for i in range(1, _NNUM)] + [_shift(hf, j) for j in range(_NIC)]
    X = np.column_stack(cols)
    sc = np.linalg.norm(X, axis=0)
    sc[sc == 0] = 1.0
    sol = np.linalg.lstsq(X / sc, y, rcond=None)[0] / sc
    return np.concatenate([[0.0], sol[: _NNUM - 1]]), sol[_NNUM - 1 :]


def _grid_guesses(v, y, dt, structure, n_grid: int = 8) -> list[tuple[float, np.ndarray]]:
    """Candidate starts: real poles on a log grid, numerator and initial state by linear LS.

    For a fixed denominator the simulated current is linear in ``(b1, b0)`` and the
    initial state, so every candidate is scored exactly by one small least-squares
    problem. Poles span ``1 / duration`` to the fastest resolvable ``2 pi / (10 dt)``.

    Returns
    -------
    list of (ssr, theta), best first.
    """
    lo = 1.0 / (v.size * dt)
    hi = RESOLVABLE_POLE_DT / dt
    grid = np.geomspace(lo, hi, n_grid)
    if structure == "second_order":
        cands = [(p1 + p2, p1 * p2) for i, p1 in enumerate(grid) for p2 in grid[i:]]
    else:
        cands = [(p1,) for p1 in grid]
    imp = np.zeros(v.size)
    imp[0] = 1.0
    out = []
    for den_c in cands:
        cols = []
        for unit in ((1.0, 0.0), (0.0, 1.0)):
            num, den = zoh_discretize(np.array([*unit, *den_c]), dt, structure)
            cols.append(lfilter(num, den, v))
        h = lfilter([1.0], den, imp)
        X = np.column_stack([*cols, h, _shift(h, 1)])
        sc = np.linalg.norm(X, axis=0)
        sc[sc == 0] = 1.0
        sol, *_ = np.linalg.lstsq(X / sc, y, rcond=None)
        sol = sol / sc
        r = y - X @ sol
        out.append((float(r @ r), np.array([sol[0], sol[1], *den_c])))
    out.sort(key=lambda z: z[0])
    return out


def arx_d2c_estimate(
    voltage: np.ndarray, current: np.ndarray, dt: float, structure: str = "second_order"
) -> dict[str, float]:
    """Independent reference estimator: discrete ARX by least squares, then ``logm``.

    The equation-error model ``den(q^-1) I_k = num(q^-1) V_k + e_k`` is fitted by
    ordinary least squares (no prefiltering, no iteration) and converted to
    continuous time by the exact inverse of the ZOH map (matrix logarithm of the
    augmented discrete state matrix). Unbiased only for noise-free data: white
    current noise enters the regressors, which biases ARX -- strongly at high sample
    rates, where the discrete poles crowd near 1. Used by the benchmark as the
    comparison for :func:`fit_motor`.

    Returns
    -------
    dict
        The coefficients of the structure (``nan`` where ``logm`` has no real
        continuous counterpart).
    """
    structure = _check_structure(structure)
    v = np.asarray(voltage, float)
    y = np.asarray(current, float)
    n = _ORDER[structure]
    k0 = max(n, _NNUM - 1)  # first row with a full regressor
    cols = [-y[k0 - i : y.size - i] for i in range(1, n + 1)]
    cols += [v[k0 - i : v.size - i] for i in range(1, _NNUM)]
    X = np.column_stack(cols)
    sol = np.linalg.lstsq(X, y[k0:], rcond=None)[0]
    den = np.concatenate([[1.0], sol[:n]])
    num = np.concatenate([[0.0], sol[n:]])
    z = np.roots(den)
    names = STRUCTURES[structure]
    if np.any(np.abs(z) >= 1) or np.any((np.abs(z.imag) < 1e-12) & (z.real <= 0)):
        return {k: float("nan") for k in names}
    theta = _d2c(num, den, dt, structure)
    return dict(zip(names, map(float, theta), strict=True))


# --------------------------------------------------------------------------------------
# Output-error fit
# --------------------------------------------------------------------------------------


def _sensitivities(theta: np.ndarray, c: np.ndarray, v: np.ndarray, dt: float, structure: str):
    """Simulated current and its exact derivatives with respect to theta and c.

    With ``den y = num v + c`` (``c`` the initial-condition polynomial),
    ``dy/d den_i = -q^-i y / den``, ``dy/d num_i = q^-i v / den`` and
    ``dy/d c_j = q^-j delta / den``: three filters, chained with the complex-step
    derivative of the ZOH map.

    Returns
    -------
    yhat : ndarray, shape (N,)
    Jt : ndarray, shape (N, p)
        d yhat / d theta.
    Jc : ndarray, shape (N, 2)
        d yhat / d c.
    """
    n = _ORDER[structure]
    num, den = zoh_discretize(theta, dt, structure)
    yhat = _simulate(num, den, c, v)
    imp = np.zeros(v.size)
    imp[0] = 1.0
    w = lfilter([1.0], den, yhat)
    wv = lfilter([1.0], den, v)
    h = lfilter([1.0], den, imp)
    Jd = np.column_stack(
        [-_shift(w, i) for i in range(1, n + 1)] + [_shift(wv, i) for i in range(_NNUM)]
    )
    Jt = Jd @ _zoh_derivative(theta, dt, structure)
    Jc = np.column_stack([_shift(h, j) for j in range(_NIC)])
    return yhat, Jt, Jc


def _oe_fit(v, y, dt, structure, theta0, max_nfev):
    p = theta0.size
    is_log = np.zeros(p, bool)
    is_log[list(_DEN_INDEX[structure])] = True  # a1, a0 > 0: stable poles (Routh-Hurwitz)
    scale = np.where(is_log, 1.0, np.maximum(np.abs(theta0), 1e-12))

    def to_theta(x):
        return np.where(is_log, np.exp(np.where(is_log, x[:p], 0.0)), x[:p] * scale)

    def resid(x):
        num, den = zoh_discretize(to_theta(x), dt, structure)
        return _simulate(num, den, x[p:], v) - y

    def jac(x):
        theta = to_theta(x)
        _, Jt, Jc = _sensitivities(theta, x[p:], v, dt, structure)
        return np.hstack([Jt * np.where(is_log, theta, scale), Jc])

    # initial state for the initial guess by linear least squares (the output is linear in c)
    yfree, _, Jc0 = _sensitivities(theta0, np.zeros(_NIC), v, dt, structure)
    c0 = np.linalg.lstsq(Jc0, y - yfree, rcond=None)[0]
    x0 = np.concatenate(
        [np.where(is_log, np.log(np.where(is_log, theta0, 1.0)), theta0 / scale), c0]
    )
    res = least_squares(
        resid,
        x0,
        jac=jac,
        method="lm",
        x_scale="jac",
        ftol=1e-14,
        xtol=1e-14,
        gtol=1e-14,
        max_nfev=max_nfev,
    )
    theta, c = to_theta(res.x), res.x[p:]
    yhat, Jt, Jc = _sensitivities(theta, c, v, dt, structure)
    return theta, c, yhat, np.hstack([Jt, Jc]), res


def _covariance(Jn: np.ndarray, ssr: float, source: str, names) -> tuple:
    """``sigma^2 (J^T J)^-1`` over coefficients and initial state, via a scaled SVD."""
    N, p = Jn.shape
    sc = np.linalg.norm(Jn, axis=0)
    if np.any(sc == 0):
        k = int(np.flatnonzero(sc == 0)[0])
        label = (list(names) + ["initial state"] * p)[k]
        raise IdentificationError(
            f"{source}: the data carry no information on {label}: input not persistently exciting"
        )
    _, S, Vt = np.linalg.svd(Jn / sc, full_matrices=False)
    cond = float(S[0] / S[-1])
    dof = N - p
    sigma2 = ssr / dof
    cov_full = (Vt.T / S**2) @ Vt / np.outer(sc, sc) * sigma2
    return cov_full, cond, dof, sigma2


def fit_motor(
    voltage: np.ndarray,
    current: np.ndarray,
    dt: float,
    *,
    motor: str = "motor",
    source: str = "<arrays>",
    structure: str = "second_order",
    validation: tuple[np.ndarray, np.ndarray] | None = None,
    validation_fraction: float = 0.3,
    known: Mapping[str, Any] | None = None,
    fastest_time_constant_s: float | None = None,
    initial_guess: Mapping[str, float] | Sequence[float] | None = None,
    max_lag: int = 25,
    max_nfev: int = 200,
    n_starts: int = 3,
    input_delay_samples: int = 0,
    voltage_field: str = "voltage",
    current_field: str = "current",
) -> MotorFit:
    """Fit the transfer function (10) to a uniformly sampled bench log by output error.

    Parameters
    ----------
    voltage : ndarray, shape (N,)
        Applied voltage [V]; sample ``k`` held on ``[k dt, (k+1) dt)``.
    current : ndarray, shape (N,)
        Measured current [A] at ``k dt``.
    dt : float
        Sample interval [s].
    motor : str
        Motor name (lower case, ``[a-z][a-z0-9_]*``; used in metric keys).
    source : str
        The log's name (a file path), named in every error message.
    structure : {"second_order", "first_order"}
        (10), or its ``L -> 0`` limit when the sample rate cannot resolve ``L/R``.
    validation : (voltage, current), optional
        A separate validation log at the same ``dt``. Without it the last
        ``validation_fraction`` of the log is held out (and simulated on from the
        state the estimation data end in).
    validation_fraction : float
        Held-out fraction when ``validation`` is not given; 0 for none.
    known : mapping, optional
        Declared facts, see :func:`physical_parameters`; also ``gear_ratio``.
    fastest_time_constant_s : float, optional
        The shortest time constant the model must resolve (e.g. ``L/R`` from a
        datasheet) [s]; defaults to ``known L / known R`` when both are declared. The
        second-order structure is refused before fitting if ``dt`` is too slow for it.
    initial_guess : mapping or sequence, optional
        Starting coefficients instead of the Steiglitz-McBride/ARX guess.
    max_lag : int
        Largest lag of the residual tests [samples].
    max_nfev : int
        Evaluation budget of the optimiser (per start).
    n_starts : int
        Output-error runs: from the Steiglitz-McBride guess and from the
        ``n_starts - 1`` best candidates of a log grid of real poles (each scored by
        linear least squares); the lowest cost wins. Ignored with ``initial_guess``.
    input_delay_samples : int
        Extra input delay in samples: the model's input at step ``k`` is the logged
        ``V_(k-d)`` (like ``tfest``'s ``InputDelay``). Both structures already take the
        current at ``k dt`` as sampled just before ``V_k`` acts (the bench convention);
        ``d = -1`` suits telemetry that reports the current *averaged over the interval
        ending* at ``k dt`` together with the voltage applied during it (VESC).
    voltage_field, current_field : str
        Names of the two series in error messages.

    Returns
    -------
    MotorFit

    Raises
    ------
    IdentificationError
        NaN/inf, mismatched lengths, too few samples, constant (not persistently
        exciting) input, a sample rate too slow for the model's fastest pole (with the
        rate needed), or data that do not determine every parameter.
    """
    structure = _check_structure(structure)
    if not isinstance(motor, str) or not _NAME_RE.match(motor):
        raise IdentificationError(f"{source}: motor name {motor!r} must match [a-z][a-z0-9_]*")
    if not np.isfinite(dt) or dt <= 0:
        raise IdentificationError(f"{source}: sample interval dt must be > 0, got {dt!r}")
    kn = _check_known(known, source)
    names = STRUCTURES[structure]
    delay, v_all, y_all = _delayed_log(
        voltage, current, dt, input_delay_samples, source, (voltage_field, current_field)
    )
    v_est, y_est, v_val, y_val, kind = _split_validation(
        v_all,
        y_all,
        validation,
        validation_fraction,
        dt,
        delay,
        source,
        (voltage_field, current_field),
    )
    _check_excitation(v_est, source, voltage_field)
    tau = fastest_time_constant_s
    if tau is None and "L" in kn and "R" in kn:
        tau = kn["L"] / kn["R"]
    _check_rate_resolves(tau, dt, structure, source)

    f = _output_error_fit(
        v_est, y_est, dt, structure, (initial_guess, n_starts, max_nfev), source, voltage_field
    )
    theta, c, yhat_est, cov_full, cov = f["theta"], f["c"], f["yhat"], f["cov_full"], f["cov"]
    warnings = _uncertainty_warnings(theta, np.sqrt(np.diag(cov)), names, f["pe_order"])
    warnings += _duration_warnings(f["slowest"], v_est.size * dt)
    data = (v_all, v_est, y_est, yhat_est, v_val, y_val)
    val = _validate(theta, c, cov_full, cov, data, kind, dt, structure, delay, max_lag)
    warnings += _residual_warnings(val["residuals"])
    phys = physical_parameters(theta, cov, structure, kn, source)
    warnings += _sign_warnings(phys)
    model = MotorModel(
        motor=motor,
        structure=structure,
        coefficients=dict(zip(names, map(float, theta), strict=True)),
        covariance=cov,
        dof=int(f["dof"]),
        noise_std=float(math.sqrt(f["sigma2"])),
        sample_time_s=float(dt),
        physical=phys,
        K_m=phys["parameters"]["K_m"]["value"],
        gear_ratio=kn.get("gear_ratio"),
        input_delay_samples=delay,
    )
    fit_est = nrmse_fit_percent(y_est, yhat_est)
    return _motor_fit(model, source, f, val, kind, warnings, fit_est, int(v_est.size))


def _motor_fit(model, source, f, val, kind, warnings, fit_est, n_est) -> MotorFit:
    """:class:`MotorFit` of a fitted ``model`` from the fit ``f`` and the validation ``val``.

    ``f``: :func:`_output_error_fit`'s dict; ``val``: :func:`_validate`'s; ``kind``
    the validation kind; ``fit_est`` the estimation fit [%]; ``n_est`` the estimation
    samples.
    """
    names, theta, dt = list(model.coefficients), f["theta"], model.sample_time_s
    return MotorFit(
        model=model,
        source=source,
        initial_guess=dict(zip(names, map(float, f["theta0"]), strict=True)),
        x0=_c_to_x0(f["c"], theta, dt, model.structure),
        fit_percent_estimation=fit_est,
        fit_percent_validation=val["fit_percent"],
        validation_kind=kind,
        residuals=val["residuals"],
        warnings=warnings,
        optimizer={
            "nfev": int(f["res"].nfev),
            "status": int(f["res"].status),
            "message": str(f["res"].message),
            "cost": float(f["res"].cost),
            "jacobian_condition": f["cond"],
            "excitation_order": f["pe_order"],
            "initial_guess_kind": f["guess_kind"],
            "n_starts": f["n_starts"],
            "start_costs": f["costs"],
        },
        t_val=val["t"],
        current_val=val["current"],
        simulated_val=val["simulated"],
        voltage_val=val["voltage"],
        n_estimation=n_est,
        n_validation=val["n"],
    )


def _output_error_fit(v_est, y_est, dt, structure, search, source, voltage_field) -> dict:
    """Output-error fit of (10) from the best of several starts, checked and with its covariance.

    Parameters
    ----------
    v_est, y_est : ndarray, shape (N,)
        Estimation voltage [V] and current [A].
    dt : float
        Sample interval [s].
    structure : str
    search : (initial_guess, n_starts, max_nfev)
        See :func:`fit_motor`.
    source, voltage_field : str
        Named in error messages.

    Returns
    -------
    dict
        ``theta``, ``c`` (initial-condition coefficients), ``yhat`` (simulated current),
        ``res`` (the optimiser's result), ``cov_full`` / ``cov`` (covariance of
        ``(theta, c)`` / of ``theta``), ``cond``, ``dof``, ``sigma2``, ``pe_order``,
        ``slowest`` (slowest pole [rad/s]), ``costs``, ``guess_kind``, ``theta0``,
        ``n_starts``.
    """
    initial_guess, n_starts, max_nfev = search
    names = STRUCTURES[structure]
    starts = _starts(v_est, y_est, dt, structure, initial_guess, n_starts, source)
    costs, guess_kind, theta0, (theta, c, yhat_est, Jn, res) = _best_start(
        v_est, y_est, dt, structure, starts, max_nfev
    )
    r_est = y_est - yhat_est
    ssr = float(r_est @ r_est)
    if not np.all(np.isfinite(theta)) or not np.isfinite(ssr):
        raise IdentificationError(
            f"{source}: the output-error fit diverged (non-finite coefficients)"
        )
    cov_full, cond, dof, sigma2 = _covariance(Jn, ssr, source, names)
    poles = np.roots(np.concatenate([[1.0], theta[list(_DEN_INDEX[structure])]]))
    _check_fitted_model(poles, cond, theta.size, dt, structure, source, voltage_field)
    omega_c = float(np.sqrt(np.prod(np.abs(poles))) ** (2.0 / poles.size))
    return {
        "theta": theta,
        "c": c,
        "yhat": yhat_est,
        "res": res,
        "cov_full": cov_full,
        "cov": cov_full[: theta.size, : theta.size],
        "cond": cond,
        "dof": dof,
        "sigma2": sigma2,
        "pe_order": excitation_order(v_est, dt, theta.size, omega_c),
        "slowest": float(np.min(np.abs(poles))),
        "costs": costs,
        "guess_kind": guess_kind,
        "theta0": theta0,
        "n_starts": len(starts),
    }


def _delayed_log(voltage, current, dt, input_delay_samples, source, fields):
    """The checked log of :func:`fit_motor`, aligned for its input delay.

    Returns
    -------
    delay : int
        ``input_delay_samples``, refused unless a whole number.
    v_all, y_all : ndarray
        Voltage [V] and current [A], the voltage shifted by ``delay`` samples.
    """
    voltage_field, current_field = fields
    delay = input_delay_samples
    if int(delay) != delay:
        raise IdentificationError(
            f"{source}: input_delay_samples must be an integer, got {delay!r}"
        )
    delay = int(delay)
    v_all, y_all = _check_pair(
        voltage,
        current,
        dt,
        source,
        voltage_field,
        current_field,
        MIN_SAMPLES + abs(delay),
        "estimation",
    )
    return (delay, *_align(v_all, y_all, delay))


def _duration_warnings(slowest: float, duration: float) -> list[str]:
    """Warn when the slowest pole ``slowest`` [rad/s] is slower than the log ``duration`` [s]."""
    if 1.0 / slowest > duration:
        return [
            f"slowest time constant {1 / slowest:.3g} s exceeds the estimation log "
            f"({duration:.3g} s): the low-frequency coefficients rest on few data"
        ]
    return []


def _split_validation(v_all, y_all, validation, validation_fraction, dt, delay, source, fields):
    """Estimation and validation data of :func:`fit_motor`, and the validation's kind.

    Parameters
    ----------
    v_all, y_all : ndarray, shape (N,)
        The log's voltage [V] and current [A], already aligned for the input delay.
    validation : (voltage, current) or None
        A separate validation log; without it the last ``validation_fraction`` of the
        log is held out.
    validation_fraction : float
        In [0, 1).
    dt : float
        Sample interval [s].
    delay : int
        Input delay [samples] (applied to the separate validation log too).
    source : str
        Named in error messages.
    fields : (str, str)
        Names of the voltage and current series in error messages.

    Returns
    -------
    v_est, y_est, v_val, y_val : ndarray
    kind : {"separate_log", "continuation", "none"}
    """
    voltage_field, current_field = fields
    if validation is not None:
        v_val, y_val = _check_pair(
            validation[0],
            validation[1],
            dt,
            source,
            f"validation {voltage_field}",
            f"validation {current_field}",
            MIN_VALIDATION_SAMPLES + abs(delay),
            "validation",
        )
        v_val, y_val = _align(v_val, y_val, delay)
        return v_all, y_all, v_val, y_val, "separate_log"
    if not 0.0 <= validation_fraction < 1.0:
        raise IdentificationError(
            f"{source}: validation_fraction must be in [0, 1), got {validation_fraction!r}"
        )
    n_val = int(round(validation_fraction * v_all.size))
    n_est = v_all.size - n_val
    if n_val and n_val < MIN_VALIDATION_SAMPLES:
        raise IdentificationError(
            f"{source}: too few samples for validation: {n_val} (need {MIN_VALIDATION_SAMPLES})"
        )
    if n_est < MIN_SAMPLES:
        raise IdentificationError(
            f"{source}: too few samples in '{voltage_field}'/'{current_field}' for estimation "
            f"after holding out {n_val} for validation: {n_est} (need at least {MIN_SAMPLES})"
        )
    kind = "continuation" if n_val else "none"
    return v_all[:n_est], y_all[:n_est], v_all[n_est:], y_all[n_est:], kind


def _check_rate_resolves(tau: float | None, dt: float, structure: str, source: str) -> None:
    """Refuse the second-order structure when ``dt`` [s] cannot resolve ``tau`` [s]."""
    if tau is not None and structure == "second_order" and dt / tau > RESOLVABLE_POLE_DT:
        raise IdentificationError(
            f"{source}: sample rate {1 / dt:.4g} Hz (dt = {dt:.4g} s) is too slow to resolve the "
            f"electrical pole of (10) (time constant {tau:.3g} s, {1 / tau:.4g} rad/s): it needs "
            f"at least {required_sample_rate_hz(1 / tau):.4g} Hz. Log the bench faster, or fit "
            "structure='first_order' (electrical pole taken as instantaneous; L not identifiable)"
        )


def _starts(v_est, y_est, dt, structure, initial_guess, n_starts, source):
    """Starting coefficient vectors of the output-error fit, ``[(kind, theta), ...]``.

    The caller's ``initial_guess``, else the Steiglitz-McBride guess and the
    ``n_starts - 1`` best candidates of the real-pole grid; every start must have
    stable (positive) denominator coefficients.
    """
    names = STRUCTURES[structure]
    if initial_guess is not None:
        starts = [("caller", _coef_vector(initial_guess, structure))]
    else:
        starts = [("steiglitz_mcbride", _initial_guess(v_est, y_est, dt, structure))]
        if n_starts > 1:
            grid = _grid_guesses(v_est, y_est, dt, structure)
            starts += [("pole_grid", th) for _, th in grid[: n_starts - 1]]
    for kind_s, th in starts:
        for i in _DEN_INDEX[structure]:
            if not th[i] > 0:
                raise IdentificationError(
                    f"{source}: initial guess ({kind_s}) {names[i]} = {th[i]!r} must be > 0 "
                    "(stable poles)"
                )
    return starts


def _best_start(v_est, y_est, dt, structure, starts, max_nfev):
    """Output-error fit from every start; the lowest cost wins (the first on a tie).

    Returns
    -------
    costs : list of float
        The final cost of each start (inf where the fit diverged).
    kind : str
        The winning start's kind.
    theta0 : ndarray
        The winning start.
    out : tuple
        :func:`_oe_fit`'s result for the winner.
    """
    best = None
    costs = []
    for kind_s, th in starts:
        out = _oe_fit(v_est, y_est, dt, structure, th, max_nfev)
        cost = float(out[4].cost) if np.all(np.isfinite(out[0])) else float("inf")
        costs.append(cost)
        # keep the first start unless another is better by more than rounding
        if best is None or cost < best[0] * (1 - 1e-9):
            best = (cost, kind_s, th, out)
    return costs, best[1], best[2], best[3]


def _check_fitted_model(poles, cond, n_coef, dt, structure, source, voltage_field) -> None:
    """Refuse a fitted model with a pole faster than ``dt`` resolves, or an ill-posed fit.

    ``poles`` [rad/s] of the fitted model, ``cond`` the condition number of the
    normalised Jacobian, ``n_coef`` the number of coefficients.
    """
    fastest = float(np.max(np.abs(poles)))
    if fastest * dt > RESOLVABLE_POLE_DT:
        hint = (
            " or fit structure='first_order' (electrical pole taken as instantaneous; L not "
            "identifiable)"
            if structure == "second_order"
            else ""
        )
        raise IdentificationError(
            f"{source}: the fitted model has a pole at {fastest:.4g} rad/s, faster than the sample "
            f"rate {1 / dt:.4g} Hz (dt = {dt:.4g} s) resolves; resolving it needs at least "
            f"{required_sample_rate_hz(fastest):.4g} Hz. Log faster{hint}"
        )
    if cond > MAX_JACOBIAN_CONDITION:
        raise IdentificationError(
            f"{source}: field '{voltage_field}' is not persistently exciting for (10): the data "
            f"do not determine all {n_coef} coefficients and the initial state (condition "
            f"number of the normalised Jacobian {cond:.3g} > {MAX_JACOBIAN_CONDITION:.0e}). "
            "Excite the motor over the band of both poles (see bench_excitation)"
        )


def _validate(theta, c, cov_full, cov, data, kind, dt, structure, delay, max_lag):
    """Simulation on the validation data and the residual tests of :func:`fit_motor`.

    Parameters
    ----------
    theta, c : ndarray
        Fitted coefficients and initial-condition coefficients.
    cov_full, cov : ndarray
        Covariance of ``(theta, c)`` and of ``theta`` alone.
    data : tuple of ndarray
        ``(v_all, v_est, y_est, yhat_est, v_val, y_val)``.
    kind : {"separate_log", "continuation", "none"}
    dt : float
        Sample interval [s].
    structure : str
    delay : int
        Input delay [samples].
    max_lag : int
        Largest lag of the residual tests.

    Returns
    -------
    dict
        ``fit_percent`` (None without validation data), ``residuals`` (the residual
        analysis), ``t`` [s], ``current``, ``simulated``, ``voltage`` (the series shown
        as validation: the estimation data when there is none) and ``n`` (validation
        samples).
    """
    v_all, v_est, y_est, yhat_est, v_val, y_val = data
    # S_val: sensitivity of the validation prediction to the estimated parameters, so
    # that the residual-input test can allow for their uncertainty.
    if kind == "continuation":
        yhat_all, Jt_all, Jc_all = _sensitivities(theta, c, v_all, dt, structure)
        yhat_val = yhat_all[v_est.size :]
        S_val, C_val = np.hstack([Jt_all, Jc_all])[v_est.size :], cov_full
    elif kind == "separate_log":
        # initial state of the separate log re-estimated by linear least squares, as
        # MATLAB's compare does; its sensitivity is projected out of S_val accordingly
        forced, Jt_v, H = _sensitivities(theta, np.zeros(_NIC), v_val, dt, structure)
        c_val = np.linalg.lstsq(H, y_val - forced, rcond=None)[0]
        yhat_val = forced + H @ c_val
        S_val = Jt_v - H @ np.linalg.lstsq(H, Jt_v, rcond=None)[0]
        C_val = cov
    else:
        yhat_val = np.empty(0)
    out = {"fit_percent": nrmse_fit_percent(y_val, yhat_val) if yhat_val.size else None}
    if yhat_val.size:
        ra = residual_analysis(y_val - yhat_val, v_val, max_lag, 0.95, S_val, C_val)
        offset = max(delay, 0) + (v_est.size if kind == "continuation" else 0)
        t_val = (np.arange(v_val.size) + offset) * dt
        out.update(current=y_val, simulated=yhat_val, voltage=v_val)
    else:
        # on the estimation data the residual is orthogonal to the sensitivities by
        # construction, so the classical band is the one that applies
        ra = residual_analysis(y_est - yhat_est, v_est, max_lag)
        t_val = (np.arange(v_est.size) + max(delay, 0)) * dt
        out.update(current=y_est, simulated=yhat_est, voltage=v_est)
    out.update(residuals=ra, t=t_val, n=int(yhat_val.size))
    return out


def _residual_warnings(ra: Mapping[str, Any]) -> list[str]:
    """Warnings of the residual analysis ``ra``: not white, or correlated with the input."""
    warnings = []
    if ra["ljung_box_p"] < 0.01:
        warnings.append(
            f"residuals are not white (Ljung-Box p = {ra['ljung_box_p']:.2g} "
            f"over {ra['acf_lags'][-1]} lags)"
        )
    if ra["xcorr_fraction_outside_with_parameters"] > 0.2:
        pct = 100 * ra["xcorr_fraction_outside_with_parameters"]
        warnings.append(
            f"residuals correlate with the input beyond the parameter uncertainty ({pct:.0f} % "
            "of lags outside the band): unmodelled dynamics"
        )
    return warnings


def _sign_warnings(phys: Mapping[str, Any]) -> list[str]:
    """Warnings for physical parameters identified negative (impossible for (10))."""
    warnings = []
    for q in ("L", "R", "K_f_over_J", "KmKb_over_J"):
        val = phys["parameters"][q]["value"]
        if val is not None and val < 0:
            warnings.append(
                f"identified {q} = {val:.3g} < 0 is physically impossible: the log is not "
                "described by (10) (unmodelled load, control loop or nonlinearity)"
            )
    return warnings


# --------------------------------------------------------------------------------------
# Signal-dict wrapper and resampling
# --------------------------------------------------------------------------------------


def _signal_arrays(signals: Mapping[str, pd.DataFrame], name: str, source: str):
    if name not in signals:
        raise IdentificationError(f"{source}: signal '{name}' is missing (have {sorted(signals)})")
    df = signals[name]
    if not isinstance(df, pd.DataFrame) or "t" not in df.columns or "value" not in df.columns:
        raise IdentificationError(
            f"{source}: signal '{name}' must be a DataFrame with columns t, value"
        )
    t = _as_series(df["t"].to_numpy(), f"{name}.t", source)
    x = _as_series(df["value"].to_numpy(), f"{name}.value", source)
    if t.size > 1 and np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise IdentificationError(
            f"{source}: signal '{name}': time stamps not increasing at sample {k + 1}"
        )
    return t, x


def _uniform_dt(t: np.ndarray) -> float | None:
    """Median interval if every interval is within 0.1 % of it, else ``None``.

    0.1 % of a sample is far below what the ZOH model resolves and still accepts
    stamps quantised to 1 ns at 10 kHz (1e-5 of a sample).
    """
    d = np.diff(t)
    med = float(np.median(d))
    if np.max(np.abs(d - med)) <= 1e-3 * med:
        return med
    return None


def _resampled(sig, names, times, dt, max_gap_s, source):
    """Voltage and current linearly interpolated onto one uniform grid of step ``dt`` [s].

    A gap longer than ``max_gap_s`` (default ``5 dt``) would be bridged by a straight
    line that no one measured, so it is refused (split the log at its gaps first,
    :func:`carfuse.logs.timebase.uniform_segments`). The grid starts at the later
    first sample and ends at the earlier of the two series' last grid points
    ``t_0 + k dt``; the interpolation is :func:`carfuse.logs.timebase.resample_signals`.

    Parameters
    ----------
    sig : mapping of DataFrame
        The log.
    names : (str, str)
        Voltage and current signal names.
    times : (ndarray, ndarray)
        Their checked sample times [s].
    dt, max_gap_s : float
        Grid step and longest accepted interval [s].
    source : str
        Named in error messages.

    Returns
    -------
    voltage, current : ndarray, shape (M,)
    """
    from carfuse.logs.timebase import resample_signals

    if not np.isfinite(dt) or dt <= 0:
        raise IdentificationError(f"{source}: resample dt must be > 0, got {dt!r}")
    gap = 5.0 * dt if max_gap_s is None else float(max_gap_s)
    ends = []
    for name, t in zip(names, times, strict=True):
        d = np.diff(t)
        if d.size and np.max(d) > gap:
            k = int(np.argmax(d))
            raise IdentificationError(
                f"{source} '{name}': gap of {d[k]:.3g} s between samples at t = {t[k]:.6g} s "
                f"and {t[k + 1]:.6g} s exceeds max_gap_s = {gap:.3g} s; split the log at its "
                "gaps (carfuse.logs.timebase.uniform_segments)"
            )
        ends.append(t[0] + dt * math.floor((t[-1] - t[0]) / dt + 1e-9))
    lo, hi = max(times[0][0], times[1][0]), min(ends)
    grid = resample_signals(sig, dt, "linear", t0=lo, t1=hi, max_gap_s=gap, names=list(names))
    return grid[names[0]].to_numpy(), grid[names[1]].to_numpy()


def fit_motor_from_signals(
    signals: Mapping[str, pd.DataFrame],
    motor: str,
    *,
    source: str = "<signals>",
    validation_signals: Mapping[str, pd.DataFrame] | None = None,
    resample_dt: float | None = None,
    max_gap_s: float | None = None,
    **kwargs: Any,
) -> MotorFit:
    """:func:`fit_motor` on the contracts' signal dict.

    Reads ``<motor>_voltage`` [V] and ``<motor>_current`` [A] (DataFrames with ``t``
    [s] and ``value``). They must share one uniform time base (every interval within
    0.1 % of the median), unless
    ``resample_dt`` is given: then both are linearly interpolated onto a uniform grid
    (:func:`carfuse.logs.timebase.resample_signals`; gaps longer than ``max_gap_s`` are
    refused).

    Parameters
    ----------
    signals : mapping of DataFrame
        The log.
    motor : str
        ``drive``, ``steer``, ...
    source : str
        The log's name, in error messages.
    validation_signals : mapping of DataFrame, optional
        A separate validation log (same layout, same sample interval).
    resample_dt : float, optional
        Resample jittery logs onto this grid step [s].
    max_gap_s : float, optional
        Longest accepted interval between samples [s] when resampling; default
        ``5 resample_dt``.
    **kwargs
        Passed to :func:`fit_motor` (``structure``, ``known``, ...).
    """

    def arrays(sig, src):
        vn, cn = f"{motor}_voltage", f"{motor}_current"
        tv, v = _signal_arrays(sig, vn, src)
        tc, c = _signal_arrays(sig, cn, src)
        if resample_dt is not None:
            vr, cr = _resampled(sig, (vn, cn), (tv, tc), resample_dt, max_gap_s, src)
            return vr, cr, float(resample_dt)
        if tv.size != tc.size or np.max(np.abs(tv - tc)) > 1e-9:
            raise IdentificationError(
                f"{src}: signals '{vn}' and '{cn}' are not sampled at the same instants; "
                "pass resample_dt"
            )
        if tv.size < 2:
            raise IdentificationError(f"{src}: too few samples in '{vn}': {tv.size}")
        d = _uniform_dt(tv)
        if d is None:
            dd = np.diff(tv)
            raise IdentificationError(
                f"{src}: signal '{vn}' is not uniformly sampled (intervals {dd.min():.4g} to "
                f"{dd.max():.4g} s); pass resample_dt to interpolate onto a uniform grid"
            )
        return v, c, d

    v, c, dt = arrays(signals, source)
    validation = None
    if validation_signals is not None:
        vv, cv, dtv = arrays(validation_signals, f"{source} (validation)")
        if abs(dtv - dt) > 1e-6 * dt:
            raise IdentificationError(
                f"{source}: validation log sample interval {dtv:.6g} s differs from {dt:.6g} s"
            )
        validation = (vv, cv)
    return fit_motor(
        v,
        c,
        dt,
        motor=motor,
        source=source,
        validation=validation,
        voltage_field=f"{motor}_voltage",
        current_field=f"{motor}_current",
        **kwargs,
    )


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------


def motor_metrics(
    fit: MotorFit, motor: str | None = None, truth: MotorParams | Mapping[str, float] | None = None
) -> dict[str, Any]:
    """Flat metrics ``motor_id.<motor>.*`` of one fit.

    Keys: ``fit_percent_estimation``, ``fit_percent_validation`` (if validated),
    ``noise_std_a``, ``ljung_box_p``, ``xcorr_fraction_outside``, and the coefficients
    ``coef_<name>``; with ``truth`` (physical parameters or coefficients):
    ``coef_max_rel_error`` (largest ``|est - true| / |true|``), ``ci95_covers_truth``
    (all intervals cover) and ``ci95_covered_count``.
    """
    m = fit.model
    name = motor or m.motor
    if not _NAME_RE.match(name):
        raise IdentificationError(f"motor_metrics: motor name {name!r} must match [a-z][a-z0-9_]*")
    pre = f"motor_id.{name}."
    out: dict[str, Any] = {
        pre + "fit_percent_estimation": float(fit.fit_percent_estimation),
        pre + "noise_std_a": float(m.noise_std),
        pre + "ljung_box_p": float(fit.residuals["ljung_box_p"]),
        pre + "xcorr_fraction_outside": float(fit.residuals["xcorr_fraction_outside"]),
    }
    if fit.fit_percent_validation is not None:
        out[pre + "fit_percent_validation"] = float(fit.fit_percent_validation)
    for k, v in m.coefficients.items():
        out[pre + f"coef_{k}"] = float(v)
    if truth is not None:
        tc = (
            truth_coefficients(truth, m.structure)
            if isinstance(truth, MotorParams)
            else {k: float(truth[k]) for k in STRUCTURES[m.structure]}
        )
        rel = [abs(m.coefficients[k] - tc[k]) / abs(tc[k]) for k in STRUCTURES[m.structure]]
        ci = m.confidence_intervals(0.95)
        covered = [ci[k][0] <= tc[k] <= ci[k][1] for k in STRUCTURES[m.structure]]
        out[pre + "coef_max_rel_error"] = float(max(rel))
        out[pre + "ci95_covers_truth"] = bool(all(covered))
        out[pre + "ci95_covered_count"] = int(sum(covered))
    return out
