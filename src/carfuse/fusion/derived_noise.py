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
"""

from __future__ import annotations

import math

from carfuse.fusion.errors import FusionConfigError

__all__ = ["accel_white_position_var"]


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
