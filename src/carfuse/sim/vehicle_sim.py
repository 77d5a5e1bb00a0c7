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

The armature poles (:math:`R/L` ≈ 1000 s⁻¹) bound the step of an explicit method to
a few milliseconds, which at the default sample times is no hardship: the system is
integrated by a compiled (numba, cached) adaptive Dormand–Prince 5(4) method at
``rtol = 1e-9``, restarting at every input discontinuity, with the inputs tabulated
every millisecond between discontinuities and interpolated (4-point Lagrange). The
test suite checks it against scipy's LSODA at ``rtol = 1e-10`` (the former
integrator, ``method="lsoda"``; 20–25× slower): the difference is three orders of
magnitude below the sensor noise. LSODA is itself checked against ``rtol = 1e-12``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numba as nb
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


#: Order of the numbers the compiled right-hand side reads (:func:`_pack_params`).
_VEHICLE_KEYS = (
    "a", "b", "L", "r", "m", "I_z", "J_d", "J_s", "c_d", "c_sa", "k_c",
    "Fk_d", "Fs_d", "Fv_d", "Vs_d", "alpha_d", "eps_d",
    "Fk_s", "Fs_s", "Fv_s", "Vs_s", "alpha_s", "eps_s",
)  # fmt: skip


def _pack_params(p: VehicleParams, drive: MotorParams, steer: MotorParams) -> np.ndarray:
    """Vehicle and motor parameters as one float64 array for :func:`_rhs_kernel`.

    Layout: :data:`_VEHICLE_KEYS`, then per motor (drive, steer) the torque gain
    ``n K_m`` [N m/A], the back-EMF gain ``n K_b`` [V s/rad], ``R`` [Ω], ``L`` [H].
    """
    vals = [float(getattr(p, k)) for k in _VEHICLE_KEYS]
    for m in (drive, steer):
        vals += [m.gear_ratio * m.K_m, m.gear_ratio * m.K_b, m.R, m.L]
    return np.asarray(vals, dtype=float)


@nb.njit(cache=True, inline="always")
def _fric(v, Fk, Fs, Fv, Vs, al, eps):
    """Stribeck + Coulomb + viscous friction (as :func:`carfuse.model.vehicle.friction`)."""
    e = math.exp(-(abs(v / Vs) ** al))
    return (Fk + (Fs - Fk) * e) * math.tanh(v / eps) + Fv * v


@nb.njit(cache=True)
def _rhs_kernel(x, vd, vs, q, out):
    """Right-hand side of the vehicle + motors ODE in scalar arithmetic (compiled).

    ``x`` the state (:data:`STATE_NAMES`), ``vd``, ``vs`` the motor voltages [V] at
    the instant, ``q`` from :func:`_pack_params`; writes ``ẋ`` into ``out``. The
    equations are those of :func:`vehicle_rhs` (``tests/test_sim.py`` checks that
    the two agree).
    """
    a, b, L, r, m, I_z, J_d, J_s, c_d, c_sa, k_c = q[0:11]
    th, d, w, wd, Id, Is = x[2], x[3], x[4], x[5], x[6], x[7]
    wb = a + b
    sd, cd = math.sin(d), math.cos(d)
    g1 = cd + L * sd / (2 * wb)  # (1)–(2)
    g2 = b * sd / wb
    h = sd / wb  # (3)
    dg1 = -sd + L * cd / (2 * wb)
    dg2 = b * cd / wb
    dh = cd / wb
    r2 = r * r
    n5 = m * r2 * (g1 * g1 + g2 * g2) + I_z * r2 * h * h + J_d  # N5
    n6 = m * r2 * (g1 * dg1 + g2 * dg2) + I_z * r2 * h * dh  # N6 = ½ M'
    fd = _fric(r * w, q[11], q[12], q[13], q[14], q[15], q[16])
    fs = _fric(wd, q[17], q[18], q[19], q[20], q[21], q[22])
    kd, ebd, Rd, Ld, ks, ebs, Rs, Ls = q[23:31]
    vx, vy = r * w * g1, r * w * g2
    c, s = math.cos(th), math.sin(th)
    out[0] = vx * c - vy * s  # (1)
    out[1] = vx * s + vy * c  # (2)
    out[2] = r * w * h  # (3)
    out[3] = wd  # (4)
    out[4] = (kd * Id - n6 * w * wd - c_d * w * abs(w) - fd) / n5  # (5), (7)
    out[5] = (ks * Is - c_sa * sd * cd * w * abs(w) - k_c * d - fs) / J_s  # (6), (8)
    out[6] = (vd - Rd * Id - ebd * w) / Ld  # (10) armature, drive
    out[7] = (vs - Rs * Is - ebs * wd) / Ls  # (10) armature, steering
    out[8] = w


def _make_fast_rhs(
    p: VehicleParams, drive: MotorParams, steer: MotorParams, vd: Callable, vs: Callable
):
    """``rhs(t, x)`` for scipy's solvers: :func:`_rhs_kernel` with scalar inputs ``V(t)``."""
    q = _pack_params(p, drive, steer)

    def rhs(t, x):
        out = np.empty(9)
        _rhs_kernel(np.asarray(x, dtype=float), vd(t), vs(t), q, out)
        return out

    return rhs


# Dormand–Prince 5(4) (Dormand & Prince 1980; Hairer, Nørsett & Wanner, Solving
# ODEs I, table II.5.2): nodes, stage matrix, 5th-order weights, and the error
# weights (5th minus embedded 4th order).
_DP_C = np.array([0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0])
_DP_A = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [1 / 5, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3 / 40, 9 / 40, 0.0, 0.0, 0.0, 0.0],
        [44 / 45, -56 / 15, 32 / 9, 0.0, 0.0, 0.0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0.0, 0.0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656, 0.0],
        [35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84],
    ]
)
_DP_E = np.array(
    [
        35 / 384 - 5179 / 57600,
        0.0,
        500 / 1113 - 7571 / 16695,
        125 / 192 - 393 / 640,
        -2187 / 6784 + 92097 / 339200,
        11 / 84 - 187 / 2100,
        -1 / 40,
    ]
)

#: Default (rtol, atol) per method of :func:`simulate_vehicle`. LSODA at 1e-10 was
#: the simulator's reference; Dormand–Prince at the tolerances here stays within
#: 1e-7 m / 1e-8 rad of it on the default scenarios (``tests/test_sim.py``).
TOLERANCES = {"dopri": (1e-9, 1e-11), "lsoda": (1e-10, 1e-12)}

#: Spacing of the input tables the compiled integrator interpolates [s]: 4-point
#: Lagrange interpolation of a smooth input (between breakpoints) at 1 ms has a
#: relative error ~ (2π f · 1 ms)⁴ / 100, 2e-10 for the fastest default input
#: (a 2 Hz chirp), far below the integration tolerance.
INPUT_TABLE_DT = 1e-3


@nb.njit(cache=True)
def _table_at(tab, t0, dt, t):
    """4-point Lagrange interpolation of ``tab[j] = u(t0 + j dt)`` at ``t``."""
    n = tab.size - 1
    u = (t - t0) / dt
    k = min(max(int(math.floor(u)) - 1, 0), n - 3)
    s = u - k
    l0 = -(s - 1.0) * (s - 2.0) * (s - 3.0) / 6.0
    l1 = s * (s - 2.0) * (s - 3.0) / 2.0
    l2 = -s * (s - 1.0) * (s - 3.0) / 2.0
    l3 = s * (s - 1.0) * (s - 2.0) / 6.0
    return l0 * tab[k] + l1 * tab[k + 1] + l2 * tab[k + 2] + l3 * tab[k + 3]


@nb.njit(cache=True)
def _dopri_segment(x, a, b, t_out, out, row0, tab_d, tab_s, q, rtol, atol, h):
    """Integrate from ``a`` to ``b`` with adaptive Dormand–Prince 5(4) steps (compiled).

    The inputs are the tables ``tab_d``, ``tab_s`` on a uniform grid over [a, b]
    (:func:`_table_at`). Steps end exactly on every ``t_out[i]`` (sorted, in
    (a, b]) and the state there goes to ``out[row0 + i]``. The step is accepted when
    the RMS of ``err / (atol + rtol |x|)`` is ≤ 1 and resized by the usual
    ``0.9 err^(-1/5)`` (within [0.2, 5]). Returns the state at ``b``, the next step
    size and the number of steps taken.
    """
    dt_tab = (b - a) / (tab_d.size - 1)
    nx = x.size
    k = np.empty((7, nx))
    y = np.empty(nx)
    xn = np.empty(nx)
    _rhs_kernel(x, _table_at(tab_d, a, dt_tab, a), _table_at(tab_s, a, dt_tab, a), q, k[0])
    t = a
    i = 0
    steps = 0
    while t < b:
        target = t_out[i] if i < t_out.size else b
        hit = t + h >= target
        hs = target - t if hit else h
        for st in range(1, 7):
            for j in range(nx):
                acc = x[j]
                for m in range(st):
                    acc += hs * _DP_A[st, m] * k[m, j]
                y[j] = acc
            ts = t + _DP_C[st] * hs
            if st == 6:
                ts = target if hit else t + hs
                xn[:] = y
            vd = _table_at(tab_d, a, dt_tab, ts)
            vs = _table_at(tab_s, a, dt_tab, ts)
            _rhs_kernel(y, vd, vs, q, k[st])
        err = 0.0
        for j in range(nx):
            e = 0.0
            for m in range(7):
                e += _DP_E[m] * k[m, j]
            sc = atol + rtol * max(abs(x[j]), abs(xn[j]))
            err += (hs * e / sc) ** 2
        err = math.sqrt(err / nx)
        fac = 5.0 if err == 0.0 else min(5.0, max(0.2, 0.9 * err ** (-0.2)))
        steps += 1
        if err <= 1.0:
            t = target if hit else t + hs
            x[:] = xn
            k[0, :] = k[6, :]  # first same as last
            if hit and i < t_out.size:
                out[row0 + i, :] = x
                i += 1
            h = max(h, hs * fac) if hit else hs * fac
        else:
            h = hs * fac
    return x, h, steps


def _input_table(fn: Callable, a: float, b: float) -> np.ndarray:
    """``fn`` on a uniform grid over [a, b] (≥ 3 intervals of ≤ :data:`INPUT_TABLE_DT`).

    The last node is taken just before ``b``: the input's value as the segment ends,
    not after the jump that a breakpoint at ``b`` marks.
    """
    n = max(3, math.ceil((b - a) / INPUT_TABLE_DT - 1e-9))
    nodes = np.linspace(a, b, n + 1)
    nodes[-1] = np.nextafter(b, a)
    return _evaluate(fn, nodes)


def _evaluate(fn: Callable, t: np.ndarray) -> np.ndarray:
    """``fn(t)`` for an input that is vectorised, or else called per instant."""
    vals = np.asarray(fn(t), dtype=float)
    if vals.shape != t.shape:  # a scalar-only callable
        vals = np.array([float(fn(np.asarray(v))) for v in t])
    return vals


@dataclass
class VehicleTrajectory:
    """Sampled ground truth of a vehicle run (all arrays shape (N,), SI units)."""

    t: np.ndarray
    states: dict[str, np.ndarray]
    derived: dict[str, np.ndarray]


def _integrate_dopri(x, fd, fs, t_samples, edges, p, drive, steer, rtol, atol) -> np.ndarray:
    """States at ``t_samples`` by :func:`_dopri_segment`, restarting at each edge."""
    q = _pack_params(p, drive, steer)
    out = np.empty((t_samples.size, x.size))
    out[0] = x
    h = 1e-4  # first trial step [s]; the controller adapts it within a few steps
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = np.flatnonzero((t_samples > a) & (t_samples <= b))
        x, h, _ = _dopri_segment(
            x, a, b, t_samples[sel], out, sel[0] if sel.size else 0,
            _input_table(fd, a, b), _input_table(fs, a, b), q, rtol, atol, h,
        )  # fmt: skip
    return out


def _integrate_lsoda(x, rhs, t_samples, edges, rtol, atol) -> np.ndarray:
    """States at ``t_samples`` by scipy's LSODA (the reference), restarting at each edge."""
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
    return out


def simulate_vehicle(
    p: VehicleParams,
    drive: MotorParams,
    steer: MotorParams,
    drive_voltage: Callable[[np.ndarray], np.ndarray],
    steer_voltage: Callable[[np.ndarray], np.ndarray],
    t_samples: np.ndarray,
    x0: Mapping[str, float] | None = None,
    breakpoints: np.ndarray | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    method: str = "dopri",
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
    rtol, atol : float, optional
        Tolerances (default :data:`TOLERANCES` of the method).
    method : {"dopri", "lsoda"}
        ``dopri``: the compiled adaptive Dormand–Prince 5(4) integrator (default);
        ``lsoda``: scipy's LSODA, the reference it is tested against.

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

    if method not in TOLERANCES:
        raise ValueError(f"method must be one of {sorted(TOLERANCES)}, got {method!r}")
    rtol = TOLERANCES[method][0] if rtol is None else rtol
    atol = TOLERANCES[method][1] if atol is None else atol
    t0, t1 = t_samples[0], t_samples[-1]
    bps = np.asarray([] if breakpoints is None else breakpoints, dtype=float)
    edges = np.unique(np.concatenate([[t0], bps[(bps > t0) & (bps < t1)], [t1]]))
    if method == "dopri":
        out = _integrate_dopri(
            x, drive_voltage, steer_voltage, t_samples, edges, p, drive, steer, rtol, atol
        )
    else:
        rhs = _make_fast_rhs(p, drive, steer, vd, vs)
        out = _integrate_lsoda(x, rhs, t_samples, edges, rtol, atol)
    states = {n: out[:, i] for i, n in enumerate(STATE_NAMES)}
    Vd = _evaluate(drive_voltage, t_samples)
    Vs = _evaluate(steer_voltage, t_samples)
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
