r"""Synthetic still logs with known IEEE 952 terms (tests, benchmark, datasheet check).

:func:`still_log` draws a sensor reading at rest as the sum of

* white noise of density ``N`` [unit·√s] (per-sample std :math:`N/\sqrt{T}`);
* flicker noise of bias-instability coefficient ``B`` [unit]: one-sided PSD
  :math:`S(f) = B^2/(π f)` (IEEE 952's two-sided :math:`B^2/(2πf)`), whose Allan
  deviation is :math:`B\sqrt{2\ln 2/π} = 0.664 B`, drawn by spectral shaping over
  twice the length (so the circular wrap of the FFT stays out of the log) — *not* a
  sum of Gauss–Markov processes, so a fit by the model family is not circular;
* a bias random walk of coefficient ``K`` [unit/√s] (increment variance :math:`K^2T`);
* a rate ramp of slope ``R`` [unit/s] (deterministic);
* a quantiser of step ``quant_step`` [unit] (rounding), last.

Examples
--------
>>> import numpy as np
>>> y = still_log(100_000, 0.01, np.random.default_rng(0), N=0.01)
>>> round(float(np.std(y) * np.sqrt(0.01) / 0.01), 2)      # white: std·√T = N
1.0
"""

from __future__ import annotations

import math

import numpy as np

from carfuse.noise.errors import NoiseError

__all__ = ["DATASHEET_MEMS", "flicker_noise", "still_log"]

#: The issue-15 MEMS datasheet, in SI: gyro ARW 2 °/√h and bias instability 0.007 °/s;
#: accelerometer VRW 0.2 m/s/√h, bias instability 0.2 mg, quantiser 3.3 mg.
DATASHEET_MEMS = {
    "gyro": {
        "unit": "rad/s",
        "N": math.radians(2.0) / 60.0,  # 2 °/√h = 2/60 °/√s
        "B": math.radians(0.007),
    },
    "accel": {
        "unit": "m/s^2",
        "N": 0.2 / 60.0,  # 0.2 m/s/√h = 0.2/60 m/s/√s
        "B": 0.2e-3 * 9.80665,
        "quant_step": 3.3e-3 * 9.80665,
    },
}


def flicker_noise(n: int, T: float, B: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` samples of flicker noise of IEEE 952 bias instability ``B`` at sample time ``T``.

    Spectral shaping of complex Gaussian noise by :math:`\\sqrt{S(f)}`,
    :math:`S(f) = B^2/(πf)` one-sided, over ``2n`` samples (first ``n`` kept); the DC
    bin is zero. Shape (n,), unit of ``B``.
    """
    if n < 2 or not T > 0 or not B >= 0:
        raise NoiseError(f"flicker_noise: need n >= 2, T > 0, B >= 0; got {n}, {T}, {B}")
    L = 2 * n
    f = np.fft.rfftfreq(L, T)
    amp = np.zeros(f.size)
    amp[1:] = np.sqrt(B * B / (math.pi * f[1:]) * L / T / 2.0)
    Z = (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size)) / math.sqrt(2.0)
    return np.fft.irfft(amp * Z, L)[:n]


def still_log(
    n: int,
    T: float,
    rng: np.random.Generator,
    *,
    N: float = 0.0,
    B: float = 0.0,
    K: float = 0.0,
    R: float = 0.0,
    quant_step: float = 0.0,
    offset: float = 0.0,
) -> np.ndarray:
    """A still log of ``n`` samples at ``T`` [s] with the given IEEE 952 terms, shape (n,).

    See the module docstring for the terms and their units; ``offset`` is a constant
    bias (so that a quantiser does not sit symmetrically on zero).
    """
    y = np.full(n, float(offset))
    if N:
        y += N / math.sqrt(T) * rng.standard_normal(n)
    if B:
        y += flicker_noise(n, T, B, rng)
    if K:
        y += np.cumsum(K * math.sqrt(T) * rng.standard_normal(n))
    if R:
        y += R * T * np.arange(n)
    if quant_step:
        y = quant_step * np.round(y / quant_step)
    return y
