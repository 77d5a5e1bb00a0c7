r"""Car-like vehicle: kinematics (1)–(4), dynamics (5)–(8) and the regressor (9).

Geometry (SPEC §1): wheel radius ``r``, track ``L``, wheelbase ``a + b`` with ``b``
from the rear axle to the reference point (the centre of mass) and ``a`` from the
reference point to the front axle. Generalised speeds: the front-left wheel spin
rate ``ω₁`` and the steering rate ``ω_δ``; ``δ`` is the front-left steering angle.

Kinematics
----------
With :math:`g_1(δ) = \cos δ + \frac{L}{2(a+b)}\sin δ`, :math:`g_2(δ) = \frac{b}{a+b}\sin δ`
and :math:`h(δ) = \frac{\sin δ}{a+b}`, the body-frame velocity of the reference point is
:math:`r ω_1 (g_1, g_2)` and the yaw rate :math:`r ω_1 h`, so

.. math::

    \dot X = r ω_1 (g_1\cos θ - g_2 \sin θ),\quad
    \dot Y = r ω_1 (g_1\sin θ + g_2 \cos θ),\quad
    \dot θ = r ω_1 h,\quad \dot δ = ω_δ     \tag{1–4}

Dynamics (derivation of :math:`N_i(δ)`, which the paper leaves to a thesis)
------------------------------------------------------------------------------
Kane's equations for the generalised speed ``ω₁``: the partial velocity of the centre
of mass is :math:`r g` (body frame), its partial angular velocity :math:`r h`. The
acceleration of the centre of mass in body axes is
:math:`a = r\dot ω_1 g + r ω_1 g' ω_δ + Ω \times v` with :math:`Ω = r ω_1 h`; the
centripetal part :math:`Ω\times v = r^2 ω_1^2 h(-g_2, g_1)` is orthogonal to
:math:`g` and drops out of :math:`a\cdot r g`. With the yaw inertia :math:`I_z` and the
drive-train inertia :math:`J_d` reflected to the wheel this gives

.. math::

    N_5(δ) \dot ω_1 + N_6(δ) ω_1 ω_δ + N_7 ω_1|ω_1| + F_{d}(r ω_1) = τ_d      \tag{5, 7}

    N_5 = M(δ) = m r^2 (g_1^2 + g_2^2) + I_z r^2 h^2 + J_d,\qquad
    N_6 = \tfrac12 M'(δ) = m r^2 (g_1 g_1' + g_2 g_2') + I_z r^2 h h'

with :math:`N_7 = c_d` a quadratic rolling/air loss (written :math:`ω_1|ω_1|` so that it
always opposes the motion; the paper's :math:`ω_1^2` is the same for forward driving).
Because :math:`N_6 = \tfrac12 M'`, the kinetic energy :math:`\tfrac12 M ω_1^2` changes only
through the applied torques: the model is energy-consistent (tested).

The steering axis (partial velocity of the centre of mass zero in this model) has
inertia :math:`N_1 = J_s`; we add a tyre self-aligning moment
:math:`N_4(δ) ω_1^2 = c_{sa} \sin δ \cos δ\, ω_1|ω_1|` and a centring stiffness
:math:`k_c δ` (steering linkage and tyre), and take :math:`N_2 = N_3 = Q_3 = 0`:

.. math::

    N_1 \dot ω_δ + N_4(δ) ω_1|ω_1| + k_c δ + F_{s}(ω_δ) = τ_s                  \tag{6, 8}

Friction (Stribeck + Coulomb + viscous, SPEC §2) with a smooth sign
:math:`\operatorname{sgn}_ε(v) = \tanh(v/ε)` (a physical pre-sliding regime, and an
ODE the integrator can step through):

.. math::

    F(v) = [F_k + (F_s - F_k) e^{-|v/V_s|^{α}}]\operatorname{sgn}_ε(v) + F_v v

on the forward speed :math:`V = r ω_1` for the drive and on :math:`δ̇` for the steering.
For fixed :math:`V_s, α, ε` both torques are linear in

.. math::

    ρ = [m, I_z, J_d, c_d, F_{k,d}, F_{s,d}, F_{v,d},\ J_s, c_{sa}, k_c, F_{k,s}, F_{s,s}, F_{v,s}]

and :math:`τ = Y(δ, δ̇, δ̈, ω_1, \dot ω_1)\,ρ` (9), with :func:`regressor`.
All default values are ours (the paper gives none); see ``config/config.yaml``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

from carfuse.errors import ParameterError

__all__ = [
    "VehicleParams",
    "RHO_NAMES",
    "RHO_UNITS",
    "kinematic_factors",
    "body_velocity",
    "pose_rates",
    "mass_matrix_terms",
    "friction",
    "stribeck_basis",
    "steering_torque_terms",
    "accelerations",
    "regressor",
    "specific_force",
    "kinetic_energy",
    "turning_radius",
    "grip_limited_yaw_rate",
]

#: Names of the linear parameters ρ of (9), in regressor column order.
RHO_NAMES: tuple[str, ...] = (
    "m",
    "I_z",
    "J_d",
    "c_d",
    "Fk_d",
    "Fs_d",
    "Fv_d",
    "J_s",
    "c_sa",
    "k_c",
    "Fk_s",
    "Fs_s",
    "Fv_s",
)

#: SI units of the entries of ρ.
RHO_UNITS: dict[str, str] = {
    "m": "kg",
    "I_z": "kg m^2",
    "J_d": "kg m^2",
    "c_d": "N m s^2/rad^2",
    "Fk_d": "N m",
    "Fs_d": "N m",
    "Fv_d": "N m s/m",
    "J_s": "kg m^2",
    "c_sa": "N m s^2/rad^2",
    "k_c": "N m/rad",
    "Fk_s": "N m",
    "Fs_s": "N m",
    "Fv_s": "N m s/rad",
}


@dataclass(frozen=True)
class VehicleParams:
    """Geometry, dynamic and friction parameters of the vehicle (SI units).

    Geometry (known, measured): ``r`` wheel radius [m], ``L`` track [m], ``a``
    reference point to front axle [m], ``b`` rear axle to reference point [m].
    Linear parameters ρ (see :data:`RHO_NAMES`, :data:`RHO_UNITS`). Nonlinear
    friction shape: Stribeck velocities ``Vs_d`` [m/s], ``Vs_s`` [rad/s], exponents
    ``alpha_d``, ``alpha_s`` [-], smooth-sign widths ``eps_d`` [m/s], ``eps_s`` [rad/s].
    """

    r: float = 0.05
    L: float = 0.25
    a: float = 0.15
    b: float = 0.15
    m: float = 5.0
    I_z: float = 0.08
    J_d: float = 1.5e-3
    c_d: float = 1.0e-5
    Fk_d: float = 0.02
    Fs_d: float = 0.03
    Fv_d: float = 0.01
    J_s: float = 2.0e-3
    c_sa: float = 1.0e-4
    k_c: float = 0.5
    Fk_s: float = 0.01
    Fs_s: float = 0.015
    Fv_s: float = 0.01
    Vs_d: float = 0.05
    alpha_d: float = 2.0
    eps_d: float = 0.005
    Vs_s: float = 0.1
    alpha_s: float = 2.0
    eps_s: float = 0.01

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ParameterError(f"VehicleParams.{f.name} must be finite, got {v!r}")
        for name in ("r", "L", "a", "b", "m", "I_z", "J_s", "Vs_d", "Vs_s", "eps_d", "eps_s"):
            if getattr(self, name) <= 0:
                raise ParameterError(
                    f"VehicleParams.{name} must be > 0, got {getattr(self, name)!r}"
                )

    @classmethod
    def from_dict(cls, d: dict) -> VehicleParams:
        """Build from a mapping; unknown keys raise a ``ValueError`` naming them."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ParameterError(
                f"unknown vehicle parameter(s) {unknown}; expected a subset of {sorted(known)}"
            )
        return cls(**{k: float(v) for k, v in d.items()})

    def to_dict(self) -> dict:
        """Plain-dict form (for JSON artifacts)."""
        return asdict(self)

    @property
    def rho(self) -> np.ndarray:
        """The linear parameter vector ρ of (9), shape (13,)."""
        return np.array([getattr(self, n) for n in RHO_NAMES])

    def with_rho(self, rho: np.ndarray) -> VehicleParams:
        """A copy with the linear parameters replaced by ``rho`` (shape (13,))."""
        d = self.to_dict()
        d.update({n: float(v) for n, v in zip(RHO_NAMES, np.asarray(rho, float), strict=True)})
        return VehicleParams(**d)


def kinematic_factors(p: VehicleParams, delta):
    """Kinematic factors ``g1, g2, h`` and their derivatives with respect to δ.

    Parameters
    ----------
    p : VehicleParams
    delta : float or ndarray
        Steering angle δ [rad].

    Returns
    -------
    g1, g2, h, dg1, dg2, dh : same shape as ``delta``
        ``g1, g2`` [-], ``h`` [1/m] and their δ-derivatives (per rad).
    """
    d = np.asarray(delta, dtype=float)
    wb = p.a + p.b
    s, c = np.sin(d), np.cos(d)
    g1 = c + p.L * s / (2 * wb)  # (1)–(2) forward factor
    g2 = p.b * s / wb  # (1)–(2) lateral factor
    h = s / wb  # (3)
    dg1 = -s + p.L * c / (2 * wb)
    dg2 = p.b * c / wb
    dh = c / wb
    return g1, g2, h, dg1, dg2, dh


def body_velocity(p: VehicleParams, delta, omega1):
    """Body-frame velocity of the reference point and yaw rate.

    Returns
    -------
    vx, vy : ndarray
        Forward and leftward velocity [m/s].
    yaw_rate : ndarray
        θ̇ [rad/s], equation (3).
    """
    g1, g2, h, *_ = kinematic_factors(p, delta)
    w = np.asarray(omega1, dtype=float)
    return p.r * w * g1, p.r * w * g2, p.r * w * h


def pose_rates(p: VehicleParams, theta, delta, omega1):
    """Navigation-frame rates Ẋ, Ẏ, θ̇ of equations (1)–(3) [m/s, m/s, rad/s].

    Examples
    --------
    Heading north (θ = π/2) with the wheel at 10 rad/s (r = 0.05 m): 0.5 m/s along Y.

    >>> import math
    >>> from carfuse.model.vehicle import VehicleParams, pose_rates
    >>> xd, yd, thd = pose_rates(VehicleParams(), math.pi / 2, 0.0, 10.0)
    >>> round(float(xd), 12), round(float(yd), 12), float(thd)
    (0.0, 0.5, 0.0)
    """
    vx, vy, yaw_rate = body_velocity(p, delta, omega1)
    c, s = np.cos(theta), np.sin(theta)
    return vx * c - vy * s, vx * s + vy * c, yaw_rate  # (1), (2), (3)


def mass_matrix_terms(p: VehicleParams, delta):
    """``N5(δ) = M(δ)`` [kg m^2] and ``N6(δ) = M'(δ)/2`` [kg m^2/rad] of (5)."""
    g1, g2, h, dg1, dg2, dh = kinematic_factors(p, delta)
    r2 = p.r**2
    n5 = p.m * r2 * (g1**2 + g2**2) + p.I_z * r2 * h**2 + p.J_d  # N5 = M(δ)
    n6 = p.m * r2 * (g1 * dg1 + g2 * dg2) + p.I_z * r2 * h * dh  # N6 = ½ M'(δ)
    return n5, n6


def stribeck_basis(v, Vs: float, alpha: float, eps: float):
    """Basis functions of the Stribeck friction, linear in ``F_k, F_s, F_v``.

    ``F(v) = F_k φ_k(v) + F_s φ_s(v) + F_v v`` with
    ``φ_k = sgn_ε(v)(1 − e)``, ``φ_s = sgn_ε(v) e``, ``e = exp(−|v/V_s|^α)``.

    Returns
    -------
    phi_k, phi_s, phi_v : ndarray
        Same shape as ``v``.
    """
    v = np.asarray(v, dtype=float)
    e = np.exp(-(np.abs(v / Vs) ** alpha))
    sg = np.tanh(v / eps)
    return sg * (1.0 - e), sg * e, v


def friction(v, Fk: float, Fs: float, Fv: float, Vs: float, alpha: float, eps: float):
    """Stribeck + Coulomb + viscous friction force/torque (SPEC §2, in (7)–(8))."""
    pk, ps, pv = stribeck_basis(v, Vs, alpha, eps)
    return Fk * pk + Fs * ps + Fv * pv


def steering_torque_terms(p: VehicleParams, delta, omega1):
    """Non-inertial, non-friction steering torques: ``N4(δ) ω₁|ω₁| + k_c δ`` [N m]."""
    d = np.asarray(delta, dtype=float)
    w = np.asarray(omega1, dtype=float)
    return p.c_sa * np.sin(d) * np.cos(d) * w * np.abs(w) + p.k_c * d


def accelerations(p: VehicleParams, delta, omega1, omega_delta, tau_d, tau_s):
    """Solve (5)–(6) for ``ω̇₁`` and ``ω̇_δ`` [rad/s^2] given the torques [N m]."""
    n5, n6 = mass_matrix_terms(p, delta)
    w = np.asarray(omega1, dtype=float)
    wd = np.asarray(omega_delta, dtype=float)
    fd = friction(p.r * w, p.Fk_d, p.Fs_d, p.Fv_d, p.Vs_d, p.alpha_d, p.eps_d)
    fs = friction(wd, p.Fk_s, p.Fs_s, p.Fv_s, p.Vs_s, p.alpha_s, p.eps_s)
    omega1_dot = (tau_d - n6 * w * wd - p.c_d * w * np.abs(w) - fd) / n5  # (5) with (7)
    omega_delta_dot = (tau_s - steering_torque_terms(p, delta, w) - fs) / p.J_s  # (6) with (8)
    return omega1_dot, omega_delta_dot


def regressor(p: VehicleParams, delta, delta_dot, delta_ddot, omega1, omega1_dot) -> np.ndarray:
    """The regressor ``Y`` of (9): ``[τ_d, τ_s] = Y ρ``.

    Only the geometry and the nonlinear friction shape of ``p`` are used; the linear
    parameters ρ (:data:`RHO_NAMES`) are what ``Y`` multiplies.

    Parameters
    ----------
    p : VehicleParams
    delta, delta_dot, delta_ddot : array_like, shape (N,)
        δ [rad], δ̇ = ω_δ [rad/s], δ̈ [rad/s^2].
    omega1, omega1_dot : array_like, shape (N,)
        ω₁ [rad/s], ω̇₁ [rad/s^2].

    Returns
    -------
    Y : ndarray, shape (N, 2, 13)
        Row 0 gives τ_d (7), row 1 gives τ_s (8).
    """
    d = np.atleast_1d(np.asarray(delta, dtype=float))
    dd = np.atleast_1d(np.asarray(delta_dot, dtype=float))
    ddd = np.atleast_1d(np.asarray(delta_ddot, dtype=float))
    w = np.atleast_1d(np.asarray(omega1, dtype=float))
    wdot = np.atleast_1d(np.asarray(omega1_dot, dtype=float))
    g1, g2, h, dg1, dg2, dh = kinematic_factors(p, d)
    r2 = p.r**2
    pk_d, ps_d, pv_d = stribeck_basis(p.r * w, p.Vs_d, p.alpha_d, p.eps_d)
    pk_s, ps_s, pv_s = stribeck_basis(dd, p.Vs_s, p.alpha_s, p.eps_s)
    Y = np.zeros((d.size, 2, len(RHO_NAMES)))
    # drive row (7): N5 ω̇₁ + N6 ω₁ω_δ + N7 ω₁|ω₁| + F_d, split by parameter
    Y[:, 0, 0] = r2 * (g1**2 + g2**2) * wdot + r2 * (g1 * dg1 + g2 * dg2) * w * dd  # m
    Y[:, 0, 1] = r2 * h**2 * wdot + r2 * h * dh * w * dd  # I_z
    Y[:, 0, 2] = wdot  # J_d
    Y[:, 0, 3] = w * np.abs(w)  # c_d = N7
    Y[:, 0, 4] = pk_d  # F_k,d
    Y[:, 0, 5] = ps_d  # F_s,d
    Y[:, 0, 6] = pv_d  # F_v,d (on V = r ω₁)
    # steering row (8): N1 ω̇_δ + N4(δ) ω₁|ω₁| + k_c δ + F_s
    Y[:, 1, 7] = ddd  # J_s = N1
    Y[:, 1, 8] = np.sin(d) * np.cos(d) * w * np.abs(w)  # c_sa (N4)
    Y[:, 1, 9] = d  # k_c
    Y[:, 1, 10] = pk_s  # F_k,s
    Y[:, 1, 11] = ps_s  # F_s,s
    Y[:, 1, 12] = pv_s  # F_v,s
    return Y


def specific_force(p: VehicleParams, delta, omega1, omega_delta, omega1_dot):
    """Specific force of the reference point in body axes (what a 2-axis accelerometer reads).

    ``a = d/dt(v_body) + Ω × v_body`` on flat ground (gravity is along z, outside the
    sensor's x–y plane), including the centripetal terms.

    Returns
    -------
    ax, ay : ndarray
        Forward and leftward specific force [m/s^2].
    """
    g1, g2, h, dg1, dg2, _ = kinematic_factors(p, delta)
    w = np.asarray(omega1, dtype=float)
    wd = np.asarray(omega_delta, dtype=float)
    wdot = np.asarray(omega1_dot, dtype=float)
    yaw_rate = p.r * w * h
    vx, vy = p.r * w * g1, p.r * w * g2
    ax = p.r * (wdot * g1 + w * dg1 * wd) - yaw_rate * vy
    ay = p.r * (wdot * g2 + w * dg2 * wd) + yaw_rate * vx
    return ax, ay


def kinetic_energy(p: VehicleParams, delta, omega1, omega_delta):
    """Kinetic energy ``½ M(δ) ω₁² + ½ J_s ω_δ²`` [J] of the model above."""
    n5, _ = mass_matrix_terms(p, delta)
    return 0.5 * n5 * np.asarray(omega1) ** 2 + 0.5 * p.J_s * np.asarray(omega_delta) ** 2


def turning_radius(p: VehicleParams, delta):
    """Radius [m] of the circle the reference point follows at constant δ ≠ 0.

    ``|v| / θ̇ = sqrt(g1² + g2²) / h`` from (1)–(3), independent of ω₁.
    """
    g1, g2, h, *_ = kinematic_factors(p, delta)
    return np.sqrt(g1**2 + g2**2) / np.abs(h)


def grip_limited_yaw_rate(yaw_kin, speed, v_char: float, a_lat_max: float):
    r"""Yaw rate of a car whose tyres slip: (3) with understeer and a friction limit.

    The kinematics (3) assume rolling without side slip, which holds while the
    lateral acceleration :math:`v\dot θ` is small against the friction limit
    :math:`μ g`. Beyond that a real car turns less than (3) says. Two standard
    corrections of the single-track model (Gillespie, *Fundamentals of Vehicle
    Dynamics*, §6), applied in turn to the kinematic rate :math:`\dot θ_k`:

    .. math::

        \dot θ_u = \frac{\dot θ_k}{1 + (v / v_{ch})^2}, \qquad
        \dot θ = \frac{a_{max}}{v} \tanh\!\left(\frac{v \dot θ_u}{a_{max}}\right)

    the first the steady-state yaw gain of an understeering car (characteristic
    speed :math:`v_{ch}`), the second a smooth saturation of the lateral acceleration
    at :math:`a_{max} ≈ μ g`. Both tend to (3) as :math:`v_{ch}, a_{max} → ∞`, and at
    :math:`v → 0`.

    Parameters
    ----------
    yaw_kin : array_like, shape (N,)
        Kinematic yaw rate :math:`\dot θ_k` of (3) [rad/s].
    speed : array_like, shape (N,)
        Forward speed :math:`v = r ω_1` [m/s].
    v_char : float
        Characteristic speed [m/s] (> 0).
    a_lat_max : float
        Lateral-acceleration limit [m/s²] (> 0); a property of tyre and surface.

    Returns
    -------
    ndarray, shape (N,)
        Yaw rate [rad/s].

    Examples
    --------
    Slow, the kinematic rate; at 4 m/s on a 1 rad/s kinematic turn the lateral
    acceleration of 4 m/s² is held near a 3 m/s² limit.

    >>> import numpy as np
    >>> r = grip_limited_yaw_rate(np.array([1.0, 1.0]), np.array([0.01, 4.0]), 1e9, 3.0)
    >>> round(float(r[0]), 4), round(float(r[1] * 4.0), 3)
    (1.0, 2.61)
    """
    yk = np.asarray(yaw_kin, dtype=float)
    v = np.asarray(speed, dtype=float)
    yu = yk / (1.0 + (v / v_char) ** 2)
    x = v * yu / a_lat_max
    small = np.abs(x) < 1e-8
    # tanh(x)/x, written so that x -> 0 gives 1 without a 0/0
    ratio = np.where(small, 1.0, np.tanh(x) / np.where(small, 1.0, x))
    return yu * ratio
