r"""χ² quantiles and the two-sided consistency bands of NEES and NIS, in one place.

The band of a statistic averaged over ``n_runs`` independent runs (ANEES, ANIS;
Bar-Shalom, Li & Kirubarajan 2001, §5.4): ``n_runs · mean`` is χ² with
``n_runs · dof`` degrees of freedom, so the two-sided band at ``confidence`` is

.. math:: \Big[\frac{χ^2_{n d}(a)}{n},\ \frac{χ^2_{n d}(1 - a)}{n}\Big],
   \qquad a = \frac{1 - \mathrm{confidence}}{2}.

Why a module of its own: the filters' NIS gate, the Monte-Carlo consistency, the
gyro's still-segment gate and the NEES figure all need χ² quantiles, and importing
:mod:`scipy.stats` for them costs a job 0.3–0.8 s of start-up (measured with
``python -X importtime`` on these machines: issue 18). The quantile is the one
:class:`scipy.stats.chi2` computes, :math:`χ^2_k(p) = 2\,P^{-1}(k/2, p)` with
:math:`P^{-1}` the inverse regularised lower incomplete gamma function
(:func:`scipy.special.gammaincinv`), so the numbers are the same to the last bit
(tested).

Examples
--------
>>> round(chi2_ppf(0.95, 1), 4)
3.8415
>>> lo, hi = chi2_band(4, 0.95, n_runs=100)
>>> round(float(lo), 3), round(float(hi), 3)
(3.465, 4.573)
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.special import gammaincinv

__all__ = ["chi2_band", "chi2_ppf"]


def chi2_ppf(p, dof):
    """The ``p`` quantile of χ² with ``dof`` degrees of freedom (elementwise).

    Parameters
    ----------
    p : float or array_like
        Probabilities in [0, 1].
    dof : float or array_like
        Degrees of freedom, > 0 (broadcast against ``p``).

    Returns
    -------
    float or ndarray
        The quantiles (a float for scalar arguments), as :func:`scipy.stats.chi2.ppf`.
    """
    q = 2.0 * gammaincinv(np.multiply(0.5, dof), p)
    return float(q) if np.ndim(q) == 0 else q


def chi2_band(dof, confidence: float = 0.95, n_runs: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided ``confidence`` band of a (run-averaged) χ² statistic, per element.

    Parameters
    ----------
    dof : array_like
        Degrees of freedom per element (instant); an element with dof ≤ 0 (no
        measurement, no error state) gets a NaN band.
    confidence : float
        Probability inside the band, in (0, 1).
    n_runs : int
        Number of independent runs the statistic averages (1: a single run).

    Returns
    -------
    lo, hi : ndarray, shape of ``dof``
        The band's limits of the average (NaN where dof ≤ 0).
    """
    dof = np.asarray(dof, float)
    a = 0.5 * (1.0 - confidence)
    k = n_runs * dof
    # the quantiles of the few distinct dof values, spread back (element-wise the same)
    uk, inv = np.unique(np.where(k > 0, k, 1.0), return_inverse=True)  # dof ≤ 0: NaN below
    qlo, qhi = _quantiles(tuple(uk.tolist()), a)
    with np.errstate(invalid="ignore"):
        lo = np.where(k > 0, (qlo / n_runs)[inv].reshape(k.shape), np.nan)
        hi = np.where(k > 0, (qhi / n_runs)[inv].reshape(k.shape), np.nan)
    return lo, hi


@functools.lru_cache(maxsize=256)
def _quantiles(dofs: tuple[float, ...], a: float) -> tuple[np.ndarray, np.ndarray]:
    """χ²(a) and χ²(1 − a) quantiles of the degrees of freedom ``dofs`` (cached: the
    runs of a Monte-Carlo shard ask for the same few); read-only arrays."""
    uk = np.asarray(dofs, float)
    lo, hi = chi2_ppf(a, uk), chi2_ppf(1.0 - a, uk)
    lo.setflags(write=False)
    hi.setflags(write=False)
    return lo, hi
