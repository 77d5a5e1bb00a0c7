r"""Smooth kinematic test trajectories with exactly known truth (tests, benchmarks).

Not the paper's scenario (that is :func:`carfuse.sim.simulate` with the identified
dynamics): a purely kinematic run of (1)–(4) with analytic, smooth inputs

.. math::

    ω_1(t) = W (1 - e^{-t/τ}) (1 + m \sin(2π t / P_w)),\qquad
    δ(t) = D \sin(2π t / P_δ),

integrated by the cubic-spline antiderivative on a fine grid (``fine_dt``), with the
specific force from :func:`carfuse.model.vehicle.specific_force` and analytic
derivatives. The sensors are drawn by :func:`carfuse.sim.sensors.apply_sensor_models`
(SPEC §6). Because the inputs are smooth (no jumps between samples), the only error
of a navigation solution from noise-free samples is the integration's.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from carfuse.model.vehicle import VehicleParams, body_velocity, pose_rates, specific_force

__all__ = ["SENSORS", "KinematicProfile", "kinematic_truth", "kinematic_log"]

#: A sensor set for kinematic test runs (config section ``sensors`` shape): noisier
#: than the paper's accelerometer and compass, the paper's tachometer (43), an
#: error-free potentiometer. Tests and benchmarks share it instead of copying it.
SENSORS: dict = {
    "accelerometer": {
        "white_std": 0.005,
        "bias_rw_density": 2e-4,
        "bias_init": {"x": 0.0, "y": 0.0},
    },
    "tachometer": {"a": 0.8, "k2": 0.0242, "reference_dt_s": 0.048},
    "compass": {"beta_per_s": 1.0, "stationary_std": 0.01},
    "potentiometer": {"white_std": 0.0},
}


class KinematicProfile:
    """Smooth wheel-rate and steering profiles with analytic derivatives.

    Parameters
    ----------
    W : float
        Cruise wheel rate [rad/s].
    tau : float
        Start-up time constant [s].
    m : float
        Relative modulation of the wheel rate [-].
    P_w : float
        Period of the modulation [s].
    D : float
        Steering amplitude [rad].
    P_d : float
        Steering period [s].
    """

    def __init__(self, W=20.0, tau=1.0, m=0.2, P_w=5.0, D=0.2, P_d=10.0):
        self.W, self.tau, self.m, self.P_w, self.D, self.P_d = W, tau, m, P_w, D, P_d

    def omega(self, t):
        """ω₁(t) [rad/s] and ω̇₁(t) [rad/s²]."""
        t = np.asarray(t, float)
        e = np.exp(-t / self.tau)
        k = 2 * np.pi / self.P_w
        g = 1 + self.m * np.sin(k * t)
        w = self.W * (1 - e) * g
        wd = self.W * (e / self.tau) * g + self.W * (1 - e) * self.m * k * np.cos(k * t)
        return w, wd

    def delta(self, t):
        """δ(t) [rad] and ω_δ(t) [rad/s]."""
        t = np.asarray(t, float)
        k = 2 * np.pi / self.P_d
        return self.D * np.sin(k * t), self.D * k * np.cos(k * t)


def kinematic_truth(
    vehicle: VehicleParams,
    profile: KinematicProfile,
    duration: float,
    dt: float,
    fine_dt: float = 1e-3,
) -> dict[str, np.ndarray]:
    """Truth of a kinematic run sampled every ``dt`` (``t = k dt``, k = 0 … ⌊duration/dt⌋).

    Returns
    -------
    dict of ndarray, shape (N,)
        ``t, x, y, theta, delta, omega1, omega_delta, vx, vy, yaw_rate, accel_x, accel_y``.
    """
    n = int(np.floor(round(duration / dt, 9))) + 1
    t = np.arange(n) * dt
    nf = int(np.ceil(t[-1] / fine_dt)) + 1
    tf = np.linspace(0.0, t[-1], nf)
    wf, _ = profile.omega(tf)
    df, _ = profile.delta(tf)
    _, _, yr = body_velocity(vehicle, df, wf)
    th_f = CubicSpline(tf, yr).antiderivative()(tf)  # (3)
    xd, yd, _ = pose_rates(vehicle, th_f, df, wf)  # (1)–(2)
    x_f = CubicSpline(tf, xd).antiderivative()(tf)
    y_f = CubicSpline(tf, yd).antiderivative()(tf)
    w, wdot = profile.omega(t)
    d, dd = profile.delta(t)
    vx, vy, yaw = body_velocity(vehicle, d, w)
    ax, ay = specific_force(vehicle, d, w, dd, wdot)
    return {
        "t": t,
        "x": np.interp(t, tf, x_f),
        "y": np.interp(t, tf, y_f),
        "theta": np.interp(t, tf, th_f),
        "delta": d,
        "omega1": w,
        "omega_delta": dd,
        "vx": vx,
        "vy": vy,
        "yaw_rate": yaw,
        "accel_x": ax,
        "accel_y": ay,
    }


def kinematic_log(
    vehicle: VehicleParams,
    profile: KinematicProfile,
    duration: float,
    dt: float,
    sensors: Mapping,
    seed: int,
    fine_dt: float = 1e-3,
) -> dict[str, pd.DataFrame]:
    """A contracts log (sensors + ``truth_*``) of a kinematic run.

    Parameters
    ----------
    vehicle, profile, duration, dt, fine_dt : see :func:`kinematic_truth`
    sensors : mapping
        The config section ``sensors`` (:mod:`carfuse.sim.sensors`).
    seed : int
    """
    from carfuse.sim.sensors import apply_sensor_models

    tr = kinematic_truth(vehicle, profile, duration, dt, fine_dt)
    meas, _ = apply_sensor_models(tr, dt, sensors, seed)
    t = tr["t"]
    sig = {
        k: pd.DataFrame({"t": t, "value": meas[k]})
        for k in ("accel_x", "accel_y", "tachometer", "potentiometer", "compass")
    }
    for k in ("x", "y", "theta", "delta", "omega1", "omega_delta", "vx", "vy", "yaw_rate"):
        sig[f"truth_{k}"] = pd.DataFrame({"t": t, "value": tr[k]})
    sig["truth_accel_x"] = pd.DataFrame({"t": t, "value": tr["accel_x"]})
    sig["truth_accel_y"] = pd.DataFrame({"t": t, "value": tr["accel_y"]})
    return sig
