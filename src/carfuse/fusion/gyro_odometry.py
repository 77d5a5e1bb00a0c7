r"""Odometry whose heading comes from the yaw-rate gyro (feature ``gyro_heading``).

The paper's odometry integrates the heading from the wheels and the steering angle (3),
:math:`\dot θ = r ω_1 \sin δ/(a+b)`. On a robot whose steering signal is a command
(the F1TENTH servo) or whose wheels slip, that heading is the weakest part of the
odometry. With a gyro the heading is instead

.. math::

    θ_o(t) = θ_0 + \int_{t_0}^t ω_{z,m}\,dt ,

and the positions follow (1)–(2) with that heading: the speed comes from the wheels,
the steering only sets the direction of the reference point's velocity in the body
(g₁, g₂ of :func:`carfuse.model.vehicle.kinematic_factors`). The integration is the
navigation's own (:mod:`carfuse.fusion.navigation`: the spline through the samples
on a grid ``n_sub`` times finer, or the trapezoid/Euler rule on the samples), so the
heading is exactly :attr:`NavSolution.theta_g`. Its error model is
:class:`carfuse.fusion.error_model.ErrorStateModel` with ``gyro_heading``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import pandas as pd

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.navigation import (
    NavSolution,
    _interp_inputs,
    align_signals,
    cumulative_integral,
)
from carfuse.model.vehicle import VehicleParams, pose_rates

__all__ = ["gyro_odometry"]


def _integrate(t, f, method: str) -> np.ndarray:
    """∫f from t[0] on the samples (trapezoid or Euler), shape (N,)."""
    dt = np.diff(t)
    inc = dt * f[:-1] if method == "euler" else 0.5 * dt * (f[1:] + f[:-1])
    return np.concatenate([[0.0], np.cumsum(inc)])


def gyro_odometry(
    nav: NavSolution,
    signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    method: str = "spline",
    n_sub: int = 8,
    grid_signal: str = "tachometer",
    omega_interp: str = "spline",
) -> NavSolution:
    """``nav`` with the odometry (X_o, Y_o, θ_o) re-integrated with the gyro's heading.

    Parameters
    ----------
    nav : NavSolution
        The navigation of :func:`carfuse.fusion.navigation.navigate` on ``signals``
        (its start pose and ``theta_g`` are used).
    signals : mapping of DataFrame
        Needs ``gyro_z`` [rad/s].
    vehicle : VehicleParams
    method, n_sub, grid_signal, omega_interp
        As for :func:`carfuse.fusion.navigation.navigate` (the same integration).

    Returns
    -------
    NavSolution
        ``x_o, y_o, theta_o`` replaced (θ_o = θ_g), the odometry's measurement gaps
        widened by the gyro's.
    """
    if nav.theta_g is None or "gyro_z" not in signals:
        raise FusionInputError("fusion.gyro 'heading': the log has no 'gyro_z' signal")
    t = nav.t
    _, vg, _ = align_signals(signals, ("gyro_z",), grid_signal, unwrap=())
    wz = vg["gyro_z"]
    x0, y0, th0 = float(nav.x_o[0]), float(nav.y_o[0]), float(nav.theta_o[0])
    if method == "spline":
        tf, (wf, df, gf) = _interp_inputs(t, (nav.omega_m, nav.delta_m, wz), n_sub)
        if omega_interp == "linear":
            wf = np.interp(tf, t, nav.omega_m)
        thf = th0 + cumulative_integral(tf, gf)
        xd, yd, _ = pose_rates(vehicle, thf, df, wf)  # (1)-(2) at the gyro's heading
        sl = slice(None, None, n_sub)
        x, y = x0 + cumulative_integral(tf, xd)[sl], y0 + cumulative_integral(tf, yd)[sl]
    else:
        th = th0 + _integrate(t, wz, method)
        xd, yd, _ = pose_rates(vehicle, th, nav.delta_m, nav.omega_m)
        x, y = x0 + _integrate(t, xd, method), y0 + _integrate(t, yd, method)
    gap = nav.gaps.get("gyro_z", np.zeros(t.size, bool))
    mg = None if nav.meas_gap is None else nav.meas_gap | gap[:, None]
    return dataclasses.replace(nav, x_o=x, y_o=y, theta_o=nav.theta_g.copy(), meas_gap=mg)
