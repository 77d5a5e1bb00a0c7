r"""The cumulative integral of samples by their not-a-knot cubic spline, compiled.

``CubicSpline(t, f).antiderivative()(t)`` (what
:func:`carfuse.fusion.navigation.cumulative_integral` computed) builds the spline's
(4, N−1, R) coefficients, the antiderivative's (5, N−1, R) and evaluates it back at
the breakpoints: ~35 passes over (N, R) arrays, most of a navigation's time (issue 18).
Here the same arithmetic in one pass:

* the knot slopes :math:`s_i`: scipy's own tridiagonal system (not-a-knot ends) and
  its own LAPACK ``gtsv`` call, the system assembled by the same expressions as
  ``scipy.interpolate.CubicSpline`` (scipy 1.17);
* per interval (numba, no temporaries), the Hermite coefficients
  ``τ = (s_i + s_{i+1} − 2 m_i)/h``, ``c₀ = τ/h``, ``c₁ = (m_i − s_i)/h − τ``,
  ``c₂ = s_i``, ``c₃ = f_i`` (``CubicHermiteSpline``), divided by the rising
  factorials (4, 3, 2, 1) as ``PPoly.antiderivative`` does, the constant term of the
  next interval set to this one's value at its end (``fix_continuity``), and the
  value at each breakpoint summed as ``PPoly`` evaluates a point (``res += c z``,
  ``z *= s``, low order first).

Every operation is the same IEEE operation in the same order, so the result equals
scipy's to the last bit (``tests/test_fusion_navigation.py`` checks it against
``CubicSpline(t, f).antiderivative()(t)``, sign of zeros included). Only finite
samples on a strictly increasing ``t`` with N ≥ 4 take this path; anything else the
caller hands to scipy itself.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from scipy.linalg import solve_banded
from scipy.special import poch

__all__ = ["cumulative_spline_integral", "spline_values"]

# PPoly.antiderivative's divisors of a cubic's coefficients (highest order first)
_FACTOR = np.asarray(poch(np.arange(4, 0, -1), 1), dtype=np.float64)


def _knot_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``CubicSpline``'s not-a-knot derivatives at the knots, shape (N, R): its system,
    assembled by its expressions, solved by its call (``solve_banded`` → ``gtsv``)."""
    n = x.size
    dx = np.diff(x)
    dxr = dx.reshape([dx.shape[0]] + [1] * (y.ndim - 1))
    slope = np.diff(y, axis=0) / dxr
    A = np.zeros((3, n))
    b = np.empty((n, *y.shape[1:]), dtype=y.dtype)
    A[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    A[0, 2:] = dx[:-1]
    A[-1, :-2] = dx[1:]
    b[1:-1] = 3 * (dxr[1:] * slope[:-1] + dxr[:-1] * slope[1:])
    A[1, 0] = dx[1]
    A[0, 1] = x[2] - x[0]
    d = x[2] - x[0]
    b[0] = ((dxr[0] + 2 * d) * dxr[1] * slope[0] + dxr[0] ** 2 * slope[1]) / d
    A[1, -1] = dx[-2]
    A[-1, -2] = x[-1] - x[-3]
    d = x[-1] - x[-3]
    b[-1] = (dxr[-1] ** 2 * slope[-2] + (2 * d + dxr[-1]) * dxr[-2] * slope[-1]) / d
    s = solve_banded(
        (1, 1), A, b.reshape(n, -1), overwrite_ab=True, overwrite_b=True, check_finite=False
    )
    return np.ascontiguousarray(s.reshape(b.shape))


@nb.njit(cache=True)
def _integral_at_knots(x, y, s, fac, out):
    # out[i, j] = the antiderivative of column j's spline at x[i] (module docstring);
    # the columns side by side (contiguous rows), each column's operations in order
    n, R = y.shape
    const = np.zeros(R)  # each column's constant term in interval i (np.zeros at i = 0)
    for i in range(n - 1):
        h = x[i + 1] - x[i]
        for j in range(R):
            m = (y[i + 1, j] - y[i, j]) / h
            tau = (s[i, j] + s[i + 1, j] - 2 * m) / h
            a0 = (tau / h) / fac[0]
            a1 = ((m - s[i, j]) / h - tau) / fac[1]
            a2 = s[i, j] / fac[2]
            a3 = y[i, j] / fac[3]
            c = const[j]
            z = 0.0  # the value at x[i]: offset 0 in interval i
            v = 0.0 + c * 1.0 * 1.0
            v = v + a3 * z * 1.0
            z = z * 0.0
            v = v + a2 * z * 1.0
            z = z * 0.0
            v = v + a1 * z * 1.0
            z = z * 0.0
            out[i, j] = v + a0 * z * 1.0
            z = 1.0  # the value at x[i+1] from interval i: the next constant
            v = 0.0 + c * z * 1.0
            z = z * h
            v = v + a3 * z * 1.0
            z = z * h
            v = v + a2 * z * 1.0
            z = z * h
            v = v + a1 * z * 1.0
            z = z * h
            const[j] = v + a0 * z * 1.0
    for j in range(R):
        out[n - 1, j] = const[j]  # x[N−1] is evaluated in the last interval, at its end


@nb.njit(cache=True)
def _values_at(x, y, s, xe, out):
    # out[p, j] = column j's spline at xe[p], as CubicSpline(x, y)(xe) computes it
    # (CubicHermiteSpline's coefficients, PPoly's interval search and sum; module
    # docstring); the coefficients of each interval computed once
    n, R = y.shape
    c0 = np.empty((n - 1, R))
    c1 = np.empty((n - 1, R))
    for i in range(n - 1):
        h = x[i + 1] - x[i]
        for j in range(R):
            m = (y[i + 1, j] - y[i, j]) / h
            tau = (s[i, j] + s[i + 1, j] - 2 * m) / h
            c0[i, j] = tau / h
            c1[i, j] = (m - s[i, j]) / h - tau
    for p in range(xe.size):
        v = xe[p]
        # PPoly's interval: x[i] <= v < x[i+1], the last one closed (v == x[n−1]),
        # clamped at both ends (extrapolation)
        i = np.searchsorted(x, v, side="right") - 1
        i = min(max(i, 0), n - 2)
        d = v - x[i]
        for j in range(R):
            z = 1.0
            r = 0.0 + y[i, j] * z * 1.0
            z = z * d
            r = r + s[i, j] * z * 1.0
            z = z * d
            r = r + c1[i, j] * z * 1.0
            z = z * d
            out[p, j] = r + c0[i, j] * z * 1.0


def _spline_input(t, f) -> tuple | None:
    # (t, f as (N, R)) when the compiled paths apply (module docstring), else None
    t = np.asarray(t)
    f = np.asarray(f)
    if t.dtype != np.float64 or f.dtype != np.float64 or t.ndim != 1 or f.ndim not in (1, 2):
        return None
    if t.size < 4 or f.shape[0] != t.size or f.size == 0:
        return None
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(f)) and np.all(np.diff(t) > 0)):
        return None
    return np.ascontiguousarray(t), np.ascontiguousarray(f.reshape(t.size, -1))


def spline_values(t: np.ndarray, f: np.ndarray, x: np.ndarray) -> np.ndarray | None:
    """``CubicSpline(t, f)(x)`` (not-a-knot), bit-identical: the knot slopes of
    :func:`_knot_slopes`, then per interval ``CubicHermiteSpline``'s coefficients and
    per point ``PPoly``'s evaluation (its interval, half-open but the last, and its sum
    ``res += c z``, ``z *= s``, low order first), compiled.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Strictly increasing knots.
    f : ndarray, shape (N,) or (N, R)
    x : ndarray, shape (M,)
        Finite points (outside [t₀, t_{N−1}]: the end polynomials, as scipy extrapolates).

    Returns
    -------
    ndarray, shape (M,) or (M, R), or None where this path does not apply (as
    :func:`cumulative_spline_integral`; or ``x`` not a finite float64 vector): the
    caller then uses scipy.
    """
    ty = _spline_input(t, f)
    x = np.asarray(x)
    if ty is None or x.dtype != np.float64 or x.ndim != 1 or not np.all(np.isfinite(x)):
        return None
    t, y = ty
    s = np.ascontiguousarray(_knot_slopes(t, y))
    out = np.empty((x.size, y.shape[1]))
    _values_at(t, y, s, np.ascontiguousarray(x), out)
    return out.reshape((x.size, *np.shape(f)[1:]))


def cumulative_spline_integral(t: np.ndarray, f: np.ndarray) -> np.ndarray | None:
    """``CubicSpline(t, f).antiderivative()(t)``, bit-identical (module docstring).

    Parameters
    ----------
    t : ndarray, shape (N,)
        Strictly increasing sample times.
    f : ndarray, shape (N,) or (N, R)

    Returns
    -------
    ndarray of the shape of ``f``, or None where this path does not apply (N < 4, a
    non-finite sample, ``t`` not strictly increasing, other dtypes or shapes): the
    caller then uses scipy.
    """
    ty = _spline_input(t, f)
    if ty is None:
        return None
    t, y = ty
    f = np.asarray(f)
    s = _knot_slopes(t, f).reshape(y.shape)
    out = np.empty_like(y)
    _integral_at_knots(t, y, np.ascontiguousarray(s), _FACTOR, out)
    return out.reshape(f.shape)
