r"""Noise terms derived from how the navigation integrates sampled sensors (SPEC §7).

The continuous error model (49) treats the accelerometer's white noise as a white
acceleration of power spectral density :math:`r\,T` driving δV (r: its variance per
sample, T: the sample time). The navigation, however, integrates the *samples*
:math:`a_k = a(t_k) + w_k` at T = 48 ms, and what that leaves in the position differs
from the continuous model by a sampling term that is derived here.

Accelerometer white noise integrated at the sample rate
    With the trapezoidal rule on the samples (the navigation's spline integrates a
    white sequence to the same weights up to O(T³) corrections),
    :math:`V_{k+1} = V_k + \tfrac{T}{2}(w_k + w_{k+1})` and
    :math:`X_{k+1} = X_k + \tfrac{T}{2}(V_k + V_{k+1})`. Writing
    :math:`V_k = U_k - \tfrac{T}{2} w_k` with the random walk
    :math:`U_{k+1} = U_k + T w_{k+1}` (increments of variance :math:`r T^2`: exactly
    the model's δV driven by the PSD :math:`r T`), the position is

    .. math:: X_{k+1} = X_k + T U_k + \tfrac{T^2}{4}(w_{k+1} - w_k),

    so :math:`X_k = \tilde X_k + \tfrac{T^2}{4} w_k`: besides the integrated random walk
    the position carries a *white* jitter of variance :math:`r T^4/16` that never
    accumulates. y₁ = X_o − X_a and y₂ = Y_o − Y_a (46)–(47) see it as their
    measurement noise e₁, e₂ — the one part of those "exact" differences that no state
    of (49) carries. At the paper's T = 0.048 s and r = (0.003 m/s²)² its standard
    deviation is 1.7 µm, 60× below the 1e-4 m regulariser it replaces. Measured on the
    paper scenario (20 noise draws, the simulator's own noise model, ``tach_model:
    ar1_linear``): the mean normalised squared innovations of y₁, y₂ go from 0.55 with
    the 1e-4 m regulariser to 0.97 with this term (expected value 1).

What this term does not fix (measured the same way): the one-step residuals of the
accelerometer-side states against the continuous model's discrete Q are 0.46 (δV)
and 0.21 (δX_a, δY_a) of Q — the continuous white acceleration gives the position
:math:`r T^4/3` per step where the sampled noise gives none beyond the jitter — so
the filter stays pessimistic on δV (ANEES ≈ 0.8 n). The exact discrete model
(δV driven by :math:`T w_{k+1}`, position increment :math:`T\,δV_k`, the jitter as
e₁, e₂) is :mod:`carfuse.fusion.sampled_accel` (``accel_noise: sampled``): the
current sample's noise as two states, so this jitter is then part of the state and
not of R₂. It is exact for the trapezoid; for the spline's wider kernel it is not
(measured there, issue 17).

The odometry's secant at an estimate (``linearisation_noise: derived``)
    The filters take A at the midpoint :math:`x_m − \hat δ/2` of the navigation and an
    estimated truth (``build_error_problem``'s ``dx_lin``). For the odometry rates
    :math:`f = (Ẋ, Ẏ)` of (1)–(2), bilinear in ω and a function of θ, the error rate is
    :math:`φ(δ) = f(x_m) − f(x_m − δ) = A(x_m − δ/2)δ + O(δ^3)`, so with
    :math:`δ = \hat δ + ε` (ε the estimate's error) the model's rate is off by

    .. math::

        φ(δ) − A(x_m − \hat δ/2)δ = −\tfrac12 H[ε, \hat δ] − \tfrac12 H[ε, ε] + O(δ^3),
        \quad H[ε, \hat δ] = f_{θθ}\hat δ_θ ε_θ + f_{θω}(\hat δ_ω ε_θ + \hat δ_θ ε_ω)  (D1)

    (:math:`f_{θω} = ∂A_{14}/∂θ = −A_{24}` for Ẋ, :math:`A_{14}` for Ẏ;
    :math:`f_{θθ} = −Ẋ = −A_{23}`, :math:`−Ẏ = A_{13}`): first order in ε, with the
    estimate's own error. Its variance per step, at the estimate's covariance P (the
    smoother's, ε ~ N(0, P)),
    :math:`\tfrac{h^2}{4} g^T P_{(θ,ω)} g`, :math:`g = (f_{θθ}\hat δ_θ + f_{θω}\hat δ_ω,\;
    f_{θω}\hat δ_θ)`, enters Q of δX_o, δY_o (the steps' end values averaged; the
    second-order ½H[ε, ε] and ε's correlation over the tachometer's correlation time
    left out). On ``paper`` with the tachometer's AR(1) unresolved
    (:math:`P_{ωω}` ~ its variance) and δθ_o ~ 0.02 rad it is ~1.6e-7 m per step,
    above the 1e-7 m the position rows trust: the smoother, which carries that
    information through the dynamics, was over-confident by 3× in exactly that
    direction (:mod:`carfuse.fusion.sampled_accel`, "Within a step").
"""

from __future__ import annotations

import math

import numpy as np

from carfuse.fusion.errors import FusionConfigError, FusionInputError

__all__ = ["accel_white_position_var", "odometry_secant_residual_var"]


def accel_white_position_var(r_white: float, sample_time_s: float) -> float:
    """Variance of the position jitter that sampled white accelerometer noise leaves [m²].

    Parameters
    ----------
    r_white : float
        Variance of the accelerometer's white noise per sample [(m/s²)²], ≥ 0 (for two
        axes with different values, their mean: the navigation frame mixes them).
    sample_time_s : float
        Sample time T of the integrated accelerometer [s], > 0.

    Returns
    -------
    float
        :math:`r T^4 / 16` (module docstring), the variance of e₁, e₂ of (46)–(47).

    Examples
    --------
    >>> f"{accel_white_position_var(0.003**2, 0.048):.3e}"
    '2.986e-12'
    """
    r, T = float(r_white), float(sample_time_s)
    if not (math.isfinite(r) and r >= 0.0):
        raise FusionConfigError(
            f"accel_white_position_var: r_white must be finite and >= 0, got {r!r}"
        )
    if not (math.isfinite(T) and T > 0.0):
        raise FusionConfigError(
            f"accel_white_position_var: sample_time_s must be finite and > 0, got {T!r}"
        )
    return r * T**4 / 16.0


def odometry_secant_residual_var(A_vals, pattern, t, xhat, P, idx) -> np.ndarray:
    """Per-step variance of (D1) on δX_o and δY_o (module docstring), shape (N−1, 2).

    Parameters
    ----------
    A_vals : ndarray, shape (N, nnz)
        A(t_k) at the linearisation point, on ``pattern``.
    pattern : sequence of (row, col)
        A's pattern (``ErrorStateModel.pattern``).
    t : array_like, shape (N,)
        Sample times [s].
    xhat, P : ndarray, shapes (N, n), (N, n, n)
        The estimate the problem is linearised at and its covariance.
    idx : (int, int, int, int)
        Indices of δX_o, δY_o, δθ_o, δω₁.

    Returns
    -------
    ndarray, shape (N−1, 2)
        [m²] per interval, to add to Q of δX_o, δY_o.
    """
    ix, iy, ith, iw = (int(i) for i in idx)
    t = np.asarray(t, float)
    x, P = np.asarray(xhat, float), np.asarray(P, float)
    N = t.size
    if x.shape[0] != N or P.shape[0] != N or A_vals.shape[0] != N:
        raise FusionInputError(
            f"odometry_secant_residual_var: {N} samples, got x {x.shape}, P {P.shape}, "
            f"A {A_vals.shape}"
        )
    col = {rc: j for j, rc in enumerate(pattern)}
    a13, a23 = A_vals[:, col[(ix, ith)]], A_vals[:, col[(iy, ith)]]
    a14, a24 = A_vals[:, col[(ix, iw)]], A_vals[:, col[(iy, iw)]]
    dth, dw = x[:, ith], x[:, iw]
    Ptt, Pww, Ptw = P[:, ith, ith], P[:, iw, iw], P[:, ith, iw]
    out = np.empty((N - 1, 2))
    # (40)–(41): Ẋ = A₂₃, Ẏ = −A₁₃, so f_θθ = (−A₂₃, A₁₃); f_θω = (−A₂₄, A₁₄)
    for j, (f_tt, f_tw) in enumerate(((-a23, -a24), (a13, a14))):
        g_t = f_tt * dth + f_tw * dw  # coefficient of ε_θ
        g_w = f_tw * dth  # coefficient of ε_ω
        v = 0.25 * (g_t * g_t * Ptt + g_w * g_w * Pww + 2.0 * g_t * g_w * Ptw)
        out[:, j] = 0.5 * (v[1:] + v[:-1]) * np.diff(t) ** 2
    return out
