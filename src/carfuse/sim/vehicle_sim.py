r"""Integration of the vehicle with its two DC motors (the "virtual robot").

State :math:`x = [X, Y, θ, δ, ω_1, ω_δ, I_d, I_s, φ]` (position [m], heading [rad],
steering angle [rad], wheel rate [rad/s], steering rate [rad/s], drive and steering
armature currents [A], wheel rotation angle [rad]). The motors drive the wheel and
the steering axis through their gears (:mod:`carfuse.model.motor`):

.. math::

    L_d \dot I_d = V_d - R_d I_d - K_{b,d} n_d ω_1,\qquad τ_d = n_d K_{m,d} I_d

    L_s \dot I_s = V_s - R_s I_s - K_{b,s} n_s ω_δ,\qquad τ_s = n_s K_{m,s} I_s      (10)

and the mechanics follow (1)–(8) (:mod:`carfuse.model.vehicle`). The motor rotor
inertia and viscous friction reflected through the gear are part of the vehicle's
``J_d``/``F_v,d`` (and ``J_s``/``F_v,s``): identification sees them there.

The armature poles (:math:`R/L` ≈ 1000 s⁻¹) make the system stiff, so it is integrated
with LSODA at tight tolerances (``rtol = 1e-10``), restarting at every input
discontinuity; the test suite checks the result against a run at ``rtol = 1e-12``
(difference far below the sensor noise).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from carfuse.model.motor import MotorParams
from carfuse.model.vehicle import (
    VehicleParams,
    accelerations,
    kinematic_factors,
    pose_rates,
    specific_force,
)

__all__ = ["STATE_NAMES", "VehicleTrajectory", "simulate_vehicle", "vehicle_rhs"]

STATE_NAMES = (
    "x",
    "y",
    "theta",
    "delta",
    "omega1",
    "omega_delta",
    "drive_current",
    "steer_current",
    "wheel_angle",
)


def vehicle_rhs(
    t: float,
    x: np.ndarray,
    p: VehicleParams,
    drive: MotorParams,
    steer: MotorParams,
    vd: Callable,
    vs: Callable,
) -> np.ndarray:
    """Right-hand side of the coupled vehicle + motors ODE (see module docstring).

    Vectorised-model form: built from :mod:`carfuse.model.vehicle`, it is the
    reference that the scalar fast path :func:`_make_fast_rhs` is tested against.
    """
    X, Y, th, d, w, wd, Id, Is, _ = x
    tau_d = drive.gear_ratio * drive.K_m * Id
    tau_s = steer.gear_ratio * steer.K_m * Is
    w_dot, wd_dot = accelerations(p, d, w, wd, tau_d, tau_s)  # (5)–(8)
    xd, yd, thd = pose_rates(p, th, d, w)  # (1)–(3)
    Id_dot = (vd(t) - drive.R * Id - drive.K_b * drive.gear_ratio * w) / drive.L  # (10) armature
    Is_dot = (vs(t) - steer.R * Is - steer.K_b * steer.gear_ratio * wd) / steer.L
    return np.array([xd, yd, thd, wd, w_dot, wd_dot, Id_dot, Is_dot, w])


def _make_fast_rhs(
    p: VehicleParams, drive: MotorParams, steer: MotorParams, vd: Callable, vs: Callable
):
    """The same right-hand side in scalar ``math`` (numpy on scalars is ~10x slower).

    Equations as in :func:`vehicle_rhs`; ``tests/test_sim.py`` checks the two agree.
    """
    wb = p.a + p.b
    r, r2 = p.r, p.r * p.r
    kd = drive.gear_ratio * drive.K_m
    ks = steer.gear_ratio * steer.K_m
    ebd = drive.K_b * drive.gear_ratio
    ebs = steer.K_b * steer.gear_ratio
    sin, cos, exp, tanh = math.sin, math.cos, math.exp, math.tanh

    def fric(v, Fk, Fs, Fv, Vs, al, eps):
        e = exp(-(abs(v / Vs) ** al))
        return (Fk + (Fs - Fk) * e) * tanh(v / eps) + Fv * v

    def rhs(t, x):
        _, _, th, d, w, wd, Id, Is, _ = x
        sd, cd = sin(d), cos(d)
        g1 = cd + p.L * sd / (2 * wb)  # (1)–(2)
        g2 = p.b * sd / wb
        h = sd / wb  # (3)
        dg1 = -sd + p.L * cd / (2 * wb)
        dg2 = p.b * cd / wb
        dh = cd / wb
        n5 = p.m * r2 * (g1 * g1 + g2 * g2) + p.I_z * r2 * h * h + p.J_d  # N5
        n6 = p.m * r2 * (g1 * dg1 + g2 * dg2) + p.I_z * r2 * h * dh  # N6 = ½ M'
        fd = fric(r * w, p.Fk_d, p.Fs_d, p.Fv_d, p.Vs_d, p.alpha_d, p.eps_d)
        fs = fric(wd, p.Fk_s, p.Fs_s, p.Fv_s, p.Vs_s, p.alpha_s, p.eps_s)
        w_dot = (kd * Id - n6 * w * wd - p.c_d * w * abs(w) - fd) / n5  # (5), (7)
        wd_dot = (ks * Is - p.c_sa * sd * cd * w * abs(w) - p.k_c * d - fs) / p.J_s  # (6), (8)
        vx, vy = r * w * g1, r * w * g2
        c, s = cos(th), sin(th)
        return [
            vx * c - vy * s,  # (1)
            vx * s + vy * c,  # (2)
            r * w * h,  # (3)
            wd,  # (4)
            w_dot,
            wd_dot,
            (vd(t) - drive.R * Id - ebd * w) / drive.L,  # (10) armature, drive
            (vs(t) - steer.R * Is - ebs * wd) / steer.L,  # (10) armature, steering
            w,
        ]

    return rhs


@dataclass
class VehicleTrajectory:
    """Sampled ground truth of a vehicle run (all arrays shape (N,), SI units)."""

    t: np.ndarray
    states: dict[str, np.ndarray]
    derived: dict[str, np.ndarray]


def simulate_vehicle(
    p: VehicleParams,
    drive: MotorParams,
    steer: MotorParams,
    drive_voltage: Callable[[np.ndarray], np.ndarray],
    steer_voltage: Callable[[np.ndarray], np.ndarray],
    t_samples: np.ndarray,
    x0: Mapping[str, float] | None = None,
    breakpoints: np.ndarray | None = None,
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> VehicleTrajectory:
    """Integrate the vehicle + motors and sample the truth.

    Parameters
    ----------
    p, drive, steer
        Vehicle and motor parameters.
    drive_voltage, steer_voltage : callable
        ``V(t)`` [V], vectorised or scalar.
    t_samples : ndarray, shape (N,)
        Increasing sample instants [s], starting at the initial time.
    x0 : mapping, optional
        Initial values by :data:`STATE_NAMES` (missing ones are 0).
    breakpoints : ndarray, optional
        Input discontinuities [s]; the integrator restarts there.
    rtol, atol : float
        LSODA tolerances.

    Returns
    -------
    VehicleTrajectory
        ``states`` by :data:`STATE_NAMES`; ``derived`` holds ``omega1_dot``,
        ``omega_delta_dot`` [rad/s²], ``tau_d``, ``tau_s`` [N m], ``accel_x``,
        ``accel_y`` (true specific force) [m/s²], ``vx``, ``vy`` [m/s], ``yaw_rate``
        [rad/s], ``drive_voltage``, ``steer_voltage`` [V].
    """
    t_samples = np.asarray(t_samples, dtype=float)
    if t_samples.ndim != 1 or t_samples.size < 2 or np.any(np.diff(t_samples) <= 0):
        raise ValueError("t_samples must be a strictly increasing 1-D array of at least 2 instants")
    x = np.zeros(len(STATE_NAMES))
    for k, v in (x0 or {}).items():
        if k not in STATE_NAMES:
            raise ValueError(
                f"unknown initial-state key {k!r}; expected one of {list(STATE_NAMES)}"
            )
        x[STATE_NAMES.index(k)] = float(v)

    def vd(t):
        return float(drive_voltage(np.asarray(t, dtype=float)))

    def vs(t):
        return float(steer_voltage(np.asarray(t, dtype=float)))

    rhs = _make_fast_rhs(p, drive, steer, vd, vs)
    t0, t1 = t_samples[0], t_samples[-1]
    bps = np.asarray([] if breakpoints is None else breakpoints, dtype=float)
    edges = np.unique(np.concatenate([[t0], bps[(bps > t0) & (bps < t1)], [t1]]))
    out = np.empty((t_samples.size, x.size))
    out[0] = x
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (t_samples > a) & (t_samples <= b)
        # Always evaluate at b too, so the next segment restarts from the exact state there.
        t_eval = np.unique(np.append(t_samples[sel], b))
        sol = solve_ivp(rhs, (a, b), x, method="LSODA", t_eval=t_eval, rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"vehicle integration failed on [{a}, {b}] s: {sol.message}")
        n_sel = int(sel.sum())
        if n_sel:
            out[sel] = sol.y[:, :n_sel].T
        x = sol.y[:, -1].copy()
    states = {n: out[:, i] for i, n in enumerate(STATE_NAMES)}
    Vd = np.array([vd(t) for t in t_samples])
    Vs = np.array([vs(t) for t in t_samples])
    tau_d = drive.gear_ratio * drive.K_m * states["drive_current"]
    tau_s = steer.gear_ratio * steer.K_m * states["steer_current"]
    w_dot, wd_dot = accelerations(
        p, states["delta"], states["omega1"], states["omega_delta"], tau_d, tau_s
    )
    ax, ay = specific_force(p, states["delta"], states["omega1"], states["omega_delta"], w_dot)
    r = p.r * states["omega1"]
    g1, g2, h, *_ = kinematic_factors(p, states["delta"])
    derived = {
        "omega1_dot": w_dot,
        "omega_delta_dot": wd_dot,
        "tau_d": tau_d,
        "tau_s": tau_s,
        "accel_x": ax,
        "accel_y": ay,
        "vx": r * g1,
        "vy": r * g2,
        "yaw_rate": r * h,
        "drive_voltage": Vd,
        "steer_voltage": Vs,
    }
    return VehicleTrajectory(t=t_samples, states=states, derived=derived)
