r"""The fused 11-state error model (40)–(50) of SPEC §7, evaluated along the navigation.

State (errors are *measured minus true*, e.g. :math:`δX_o = X_o - X`):

.. math::

    δX = [δX_o, δY_o, δθ_o, δω_1, δX_a, δY_a, δV_{xa}, δV_{ya}, δa_x, δa_y, δθ_c]^T  (49)

Dynamics :math:`δ\dot X = A(t)\,δX + v` with the non-zero entries (0-based indices)

* odometry (40)–(42), linearised at the odometry solution :math:`(θ_o, ω_{1,m}, δ_m)`:
  ``A[0,2] = -r ω (g₁ sin θ + g₂ cos θ)``, ``A[0,3] = r (g₁ cos θ − g₂ sin θ)``,
  ``A[1,2] = r ω (g₁ cos θ − g₂ sin θ)``, ``A[1,3] = r (g₁ sin θ + g₂ cos θ)``,
  ``A[2,3] = r sin δ/(a+b)``; tachometer error (43) ``A[3,3] = −β_tach``;
* accelerometer (28)–(31), linearised at :math:`(θ_c, a_{x,mf}, a_{y,mf})`:
  ``A[4,6] = A[5,7] = 1``, ``A[6,8] = cos θ``, ``A[6,9] = −sin θ``,
  ``A[6,10] = −(sin θ a_x + cos θ a_y)``, ``A[7,8] = sin θ``, ``A[7,9] = cos θ``,
  ``A[7,10] = cos θ a_x − sin θ a_y``; bias (34)–(35) ``A[8,8] = −β_ax``, ``A[9,9] = −β_ay``
  (0 for the random walk);
* compass (45): ``A[10,10] = −β_c`` (−1 in the paper).

Signs of (28)–(29). With :math:`θ_m = θ + δθ` (26) and :math:`a_m = a + δa` (19)–(20),
:math:`δ\dot V = R(θ_m) a_m - R(θ) a = R(θ_m) a_m - R(θ_m - δθ)(a_m - δa)
= R(θ_m)δa + R'(θ_m) a_m δθ + O(δ^2)` with
:math:`R'(θ) a = [-\sin θ a_x - \cos θ a_y,\ \cos θ a_x - \sin θ a_y]^T`: the signs of
SPEC §6 (not the OCR's). This module uses them; ``tests/test_fusion_error_model.py``
checks them against finite differences of the nonlinear navigation equations.

Measurements (46)–(48): ``C`` is 3×11 with +1 at (0,0), (1,1), (2,2) and −1 at (0,4),
(1,5), (2,10): :math:`y = [X_o - X_a,\ Y_o - Y_a,\ θ_o - θ_c] = C\,δX + e`.

A(t) is stored sparsely: the fixed pattern :data:`A_PATTERN` (row, column pairs)
and per-sample values, shape (N, nnz).
"""

from __future__ import annotations

import numpy as np

from carfuse.model.vehicle import VehicleParams, kinematic_factors

__all__ = [
    "STATE_NAMES",
    "STATE_UNITS",
    "MEAS_NAMES",
    "N_STATES",
    "N_MEAS",
    "IX_O",
    "IY_O",
    "ITH_O",
    "IW",
    "IX_A",
    "IY_A",
    "IVX",
    "IVY",
    "IAX",
    "IAY",
    "ITH_C",
    "A_PATTERN",
    "measurement_matrix",
    "a_matrix_values",
    "dense_from_values",
    "a_matrix",
    "error_rates_nonlinear",
]

#: Names of the 11 error states, in order (49).
STATE_NAMES: tuple[str, ...] = (
    "dX_o",
    "dY_o",
    "dtheta_o",
    "domega1",
    "dX_a",
    "dY_a",
    "dVx_a",
    "dVy_a",
    "dax",
    "day",
    "dtheta_c",
)
#: SI units of the error states.
STATE_UNITS: tuple[str, ...] = (
    "m",
    "m",
    "rad",
    "rad/s",
    "m",
    "m",
    "m/s",
    "m/s",
    "m/s^2",
    "m/s^2",
    "rad",
)
#: Names of the three measurements (46)–(48).
MEAS_NAMES: tuple[str, ...] = ("X_o-X_a", "Y_o-Y_a", "theta_o-theta_c")
N_STATES = 11
N_MEAS = 3
IX_O, IY_O, ITH_O, IW, IX_A, IY_A, IVX, IVY, IAX, IAY, ITH_C = range(N_STATES)

#: Structural non-zeros of A(t), (row, column), 0-based; order of the value columns.
A_PATTERN: tuple[tuple[int, int], ...] = (
    (IX_O, ITH_O),  # (40) δθ_o term
    (IX_O, IW),  # (40) δω₁ term
    (IY_O, ITH_O),  # (41)
    (IY_O, IW),  # (41)
    (ITH_O, IW),  # (42) A₃₄ = r sin δ/(a+b)
    (IW, IW),  # (43) −0.2/T in the paper
    (IX_A, IVX),  # (30)
    (IY_A, IVY),  # (31)
    (IVX, IAX),  # (28)
    (IVX, IAY),  # (28)
    (IVX, ITH_C),  # (28) δθ term, δθ = δθ_c
    (IVY, IAX),  # (29)
    (IVY, IAY),  # (29)
    (IVY, ITH_C),  # (29)
    (IAX, IAX),  # (34) 0 for the random walk
    (IAY, IAY),  # (35)
    (ITH_C, ITH_C),  # (45) −1 in the paper
)


def measurement_matrix() -> np.ndarray:
    """``C`` of (50), shape (3, 11): rows y₁ = δX_o − δX_a, y₂ = δY_o − δY_a, y₃ = δθ_o − δθ_c."""
    C = np.zeros((N_MEAS, N_STATES))
    C[0, IX_O], C[0, IX_A] = 1.0, -1.0  # (46)
    C[1, IY_O], C[1, IY_A] = 1.0, -1.0  # (47)
    C[2, ITH_O], C[2, ITH_C] = 1.0, -1.0  # (48)
    return C


def a_matrix_values(
    vehicle: VehicleParams,
    theta_o,
    omega_m,
    delta_m,
    theta_c,
    ax_m,
    ay_m,
    betas: dict[str, float],
) -> np.ndarray:
    """Values of A(t) on :data:`A_PATTERN` along the navigation solution.

    Parameters
    ----------
    vehicle : VehicleParams
        Geometry ``r, L, a, b``.
    theta_o : array_like, shape (N,)
        Odometry heading θ_o [rad].
    omega_m, delta_m : array_like, shape (N,)
        Measured wheel rate [rad/s] and steering angle [rad].
    theta_c : array_like, shape (N,)
        Compass heading used in the mechanisation (21) [rad].
    ax_m, ay_m : array_like, shape (N,)
        (Pre-filtered) measured specific force, body axes [m/s²].
    betas : dict
        β [1/s] of ``tachometer``, ``accel_x``, ``accel_y``, ``compass``.

    Returns
    -------
    ndarray, shape (N, 17)
        Columns in the order of :data:`A_PATTERN`.
    """
    th = np.atleast_1d(np.asarray(theta_o, dtype=float))
    w = np.broadcast_to(np.asarray(omega_m, dtype=float), th.shape)
    g1, g2, h, *_ = kinematic_factors(
        vehicle, np.broadcast_to(np.asarray(delta_m, float), th.shape)
    )
    tc = np.broadcast_to(np.asarray(theta_c, dtype=float), th.shape)
    ax = np.broadcast_to(np.asarray(ax_m, dtype=float), th.shape)
    ay = np.broadcast_to(np.asarray(ay_m, dtype=float), th.shape)
    r = vehicle.r
    c, s = np.cos(th), np.sin(th)
    cc, sc = np.cos(tc), np.sin(tc)
    fx = g1 * c - g2 * s  # forward factor of (1)
    fy = g1 * s + g2 * c  # forward factor of (2)
    vals = np.empty((th.size, len(A_PATTERN)))
    vals[:, 0] = -r * w * fy  # (40) r ω [−g₁ sin θ − g₂ cos θ]
    vals[:, 1] = r * fx  # (40) r [g₁ cos θ − g₂ sin θ]
    vals[:, 2] = r * w * fx  # (41) r ω [g₁ cos θ − g₂ sin θ]
    vals[:, 3] = r * fy  # (41) r [g₁ sin θ + g₂ cos θ]
    vals[:, 4] = r * h  # (42) r sin δ/(a+b)
    vals[:, 5] = -float(betas["tachometer"])  # (43)
    vals[:, 6] = 1.0  # (30)
    vals[:, 7] = 1.0  # (31)
    vals[:, 8] = cc  # (28)
    vals[:, 9] = -sc  # (28)
    vals[:, 10] = -(sc * ax + cc * ay)  # (28), sign derived in the module docstring
    vals[:, 11] = sc  # (29)
    vals[:, 12] = cc  # (29)
    vals[:, 13] = cc * ax - sc * ay  # (29)
    vals[:, 14] = -float(betas["accel_x"])  # (34)
    vals[:, 15] = -float(betas["accel_y"])  # (35)
    vals[:, 16] = -float(betas["compass"])  # (45)
    return vals


def dense_from_values(values: np.ndarray, pattern=A_PATTERN, n: int = N_STATES) -> np.ndarray:
    """Dense matrices from pattern values: shape (N, n, n) for values (N, nnz), or (n, n)."""
    v = np.asarray(values, dtype=float)
    single = v.ndim == 1
    v = np.atleast_2d(v)
    A = np.zeros((v.shape[0], n, n))
    for j, (r, c) in enumerate(pattern):
        A[:, r, c] += v[:, j]
    return A[0] if single else A


def a_matrix(vehicle: VehicleParams, theta_o, omega_m, delta_m, theta_c, ax_m, ay_m, betas):
    """Dense A(t) of (49), shape (N, 11, 11); see :func:`a_matrix_values`."""
    return dense_from_values(
        a_matrix_values(vehicle, theta_o, omega_m, delta_m, theta_c, ax_m, ay_m, betas)
    )


def error_rates_nonlinear(
    vehicle: VehicleParams,
    nav_point: dict[str, float],
    dx: np.ndarray,
    betas: dict[str, float],
) -> np.ndarray:
    """Exact time derivative of the error state, from the nonlinear navigation equations.

    With the navigation solution ``nav_point`` (``theta_o, omega_m, delta_m, theta_c,
    ax_m, ay_m``) fixed and the truth defined as navigation minus error, the error
    rate is ``f(nav) − f(nav − δX)`` for the kinematics (1)–(3) and the mechanisation
    (21); the sensor-error rows follow their linear models (43), (34)–(35), (45).
    Its Jacobian in ``dx`` at 0 is A(t) (the test of the linearisation).

    Parameters
    ----------
    vehicle : VehicleParams
    nav_point : dict of float
    dx : ndarray, shape (11,)
    betas : dict of float

    Returns
    -------
    ndarray, shape (11,)
    """
    r = vehicle.r
    th, w, d = nav_point["theta_o"], nav_point["omega_m"], nav_point["delta_m"]
    tc, ax, ay = nav_point["theta_c"], nav_point["ax_m"], nav_point["ay_m"]
    g1, g2, h, *_ = (float(x) for x in kinematic_factors(vehicle, d))

    def odo(theta, omega):  # (1)–(3)
        return np.array(
            [
                r * omega * (g1 * np.cos(theta) - g2 * np.sin(theta)),
                r * omega * (g1 * np.sin(theta) + g2 * np.cos(theta)),
                r * omega * h,
            ]
        )

    def acc(theta, a_x, a_y):  # (21)
        c, s = np.cos(theta), np.sin(theta)
        return np.array([c * a_x - s * a_y, s * a_x + c * a_y])

    out = np.zeros(N_STATES)
    out[[IX_O, IY_O, ITH_O]] = odo(th, w) - odo(th - dx[ITH_O], w - dx[IW])
    out[IX_A] = dx[IVX]  # (30): V_a − V, exactly
    out[IY_A] = dx[IVY]  # (31)
    out[[IVX, IVY]] = acc(tc, ax, ay) - acc(tc - dx[ITH_C], ax - dx[IAX], ay - dx[IAY])
    out[IW] = -betas["tachometer"] * dx[IW]  # (43)
    out[IAX] = -betas["accel_x"] * dx[IAX]  # (34)
    out[IAY] = -betas["accel_y"] * dx[IAY]  # (35)
    out[ITH_C] = -betas["compass"] * dx[ITH_C]  # (45)
    return out


# ---------------------------------------------------------------------------------------
# The error-state model assembled from the sensors present (issue 13 item 1)
# ---------------------------------------------------------------------------------------

#: Optional error states, in the order they are appended after the paper's 11 (49):
#: name → (unit, the role that brings it, meaning).
EXTRA_STATES: dict[str, tuple[str, str, str]] = {
    "dscale": ("-", "wheel_scale", "wheel-speed scale-factor error s: ω_m = (1+s)ω + d"),
    "ddelta_off": ("rad", "steering_offset", "steering offset o: δ_m = (1+g)δ + o"),
    "ddelta_gain": ("-", "steering_gain", "steering gain error g"),
    "dtheta_g": ("rad", "gyro_z", "error of the gyro-integrated heading θ_g = ∫ω_z,m"),
    "dbg": ("rad/s", "gyro_z", "gyro bias b_g (random walk)"),
    "dsg": ("-", "gyro_scale", "gyro scale-factor error s_g: ω_z,m = (1+s_g)ω_z + b_g + w"),
    "dtheta_cs": ("rad", "compass_scale", "the compass error's scale part: δθ̇_cs = s_c θ̇_c"),
    "dsc": ("-", "compass_scale", "scale-factor error s_c of a rate-integrating compass"),
    "dw_xa": ("m/s^2", "accel_sampled", "white noise of the current accelerometer sample, nav. x"),
    "dw_ya": ("m/s^2", "accel_sampled", "white noise of the current accelerometer sample, nav. y"),
    "du0_xa": ("m/s^2", "accel_spline", "spline noise kernel state u_k (S3), nav. x"),
    "du1_xa": ("m/s^2", "accel_spline", "spline noise kernel state u_{k-1}, nav. x"),
    "du2_xa": ("m/s^2", "accel_spline", "spline noise kernel state u_{k-2}, nav. x"),
    "du0_ya": ("m/s^2", "accel_spline", "spline noise kernel state u_k (S3), nav. y"),
    "du1_ya": ("m/s^2", "accel_spline", "spline noise kernel state u_{k-1}, nav. y"),
    "du2_ya": ("m/s^2", "accel_spline", "spline noise kernel state u_{k-2}, nav. y"),
    "dv0_w": ("rad/s", "tach_spline", "tachometer spline kernel state v_k (sampled_accel)"),
    "dv1_w": ("rad/s", "tach_spline", "tachometer spline kernel state v_{k-1}"),
}
#: Optional features of the assembled model (keys of :func:`build_model`).
FEATURES = (
    "wheel_scale",
    "steering_offset",
    "steering_gain",
    "gyro_z",
    "gyro_heading",
    "gyro_scale",
    "compass_scale",
    "gnss",
    "accel_sampled",
    "accel_spline",
    "tach_spline",
)
#: The features that use the yaw-rate gyro (they carry its bias state ``dbg``).
GYRO_FEATURES = ("gyro_z", "gyro_heading")


class ErrorStateModel:
    """The error-state model of the sensors a robot carries: states, A's pattern, C.

    The paper's 11 states (49) and measurements (46)–(48) always come first (their
    indices are :data:`IX_O` … :data:`ITH_C`); each optional feature appends its
    states (:data:`EXTRA_STATES`), its non-zeros of A and its measurement rows:

    ``wheel_scale``
        δs, constant (or a slow random walk): the tachometer error is
        :math:`ω_m - ω = sω + d ≈ s ω_m + d`, so δs enters (40)–(42) through the
        δω₁ columns times :math:`ω_m`: ``A[X_o, s] = r f_x ω_m`` etc.
    ``steering_offset``, ``steering_gain``
        :math:`δ_m - δ = o + gδ ≈ o + g δ_m`; with :math:`∂_δ` of (1)–(3),
        ``A[X_o, o] = rω (g₁' cos θ − g₂' sin θ)``, ``A[Y_o, o] = rω (g₁' sin θ + g₂' cos θ)``,
        ``A[θ_o, o] = rω h'``, and the gain's columns are the offset's times δ_m.
    ``gnss``
        Position aiding (off unless configured: the paper's point is positioning
        without it): rows :math:`X_o - X_g = δX_o - e_g`, :math:`Y_o - Y_g = δY_o - e_g`
        with the receiver's own variance per fix; no state. It makes the position
        sums observable.
    ``gyro_z``
        The gyro heading :math:`θ_g = θ_0 + ∫ ω_{z,m}` is a fourth navigation
        solution: :math:`δ\\dot θ_g = δb_g + w_g` (white part as process noise),
        :math:`δ\\dot b_g = w_b`; measurement row :math:`θ_o - θ_g = δθ_o - δθ_g`.
    ``gyro_heading``
        The odometry's heading is propagated by the gyro instead of (3):
        :math:`\\dot θ_o = ω_{z,m}`, positions by (1)–(2) with that heading (the
        steering enters only through the direction factors g₁, g₂). Then
        :math:`δ\\dot θ_o = δb_g + w_g`: ``A[θ_o, ω₁] = 0``, ``A[θ_o, b_g] = 1`` (and
        the wheel-scale and steering columns of θ_o vanish); no extra row (θ_o is the
        gyro heading). Excludes ``gyro_z``.
    ``gyro_scale``
        The gyro's scale-factor error δs_g, a random constant (a MEMS gyro's
        sensitivity tolerance): :math:`ω_{z,m} - ω_z = s_g ω_z + b_g + w_g ≈ s_g ω_{z,m}
        + b_g + w_g`, so δs_g enters the gyro-integrated heading through the measured
        rate: ``A[θ, s_g] = ω_{z,m}`` with θ = θ_o (``gyro_heading``) or θ_g
        (``gyro_z``). Its effect on the heading is s_g ∫ω_z: it is observable only
        against a heading source whose scale is independent of the gyro's (a compass,
        a magnetometer), through the turns. Needs ``gyro_z`` or ``gyro_heading``.
    ``compass_scale``
        A compass role played by a heading that integrates a rate (an IMU's own yaw
        output: the F1TENTH's VESC yaw is its gyro integrated with a 4–7 % scale error)
        has a scale-factor error s_c of its own: its error is
        :math:`δθ_c + δθ_{cs}` with :math:`δ\\dot θ_{cs} = s_c \\dot θ_{c,m}` (s_c a random
        constant). The part δθ_cs is a state of its own (no diagonal: the closed form's
        shape), fed by δs_c (``A[θ_cs, s_c] = θ̇_c,m``), entering the mechanisation (28)–(29)
        like δθ_c (``A[V, θ_cs] = A[V, θ_c]``) and y₃ with −1. Without it the rows
        θ_o − θ_c read the compass's scale as the gyro's (``gyro_scale``).

    ``accel_sampled``
        The accelerometer's white noise as it is sampled and integrated: the states
        ``dw_xa``, ``dw_ya`` carry the current sample's noise (navigation frame), an
        AR(1) with a = 0 between samples. They have no entry of A: their discrete
        dynamics, the velocity's moving-average noise (S1)–(S2) of
        :mod:`carfuse.fusion.sampled_accel`, is written into F and Q by
        :func:`carfuse.fusion.sampled_accel.sampled_accel_block`
        (``FusionConfig.accel_noise: sampled`` with the trapezoid).
    ``accel_spline``
        As ``accel_sampled`` for the spline mechanisation: three states per axis
        (``du0_*``, ``du1_*``, ``du2_*``), the causal equivalent (S3) of the spline's
        two-sided noise kernel (:mod:`carfuse.fusion.sampled_accel`).
    ``tach_spline``
        The tachometer's AR(1) samples through the odometry's spline, likewise: with
        δω₁ (its output) the kernel's other two states ``dv0_w``, ``dv1_w``
        (``tach_model: sampled``, :func:`carfuse.fusion.sampled_accel.sampled_tach_block`).

    With no feature the model is exactly the paper's: :attr:`pattern` is
    :data:`A_PATTERN` and :attr:`C` is :func:`measurement_matrix` (so the filter's
    closed-form propagation and every number of the paper run are unchanged).

    Examples
    --------
    >>> m = build_model(("steering_offset", "gyro_z"))
    >>> m.n, m.states[11:], m.meas_names[3:]
    (14, ('ddelta_off', 'dtheta_g', 'dbg'), ('theta_o-theta_g',))
    >>> build_model(()).pattern == A_PATTERN
    True
    """

    def __init__(self, features=()):
        bad = [f for f in features if f not in FEATURES]
        if bad:
            from carfuse.fusion.errors import FusionConfigError

            raise FusionConfigError(f"error model: unknown feature(s) {bad}; expected {FEATURES}")
        self.features = tuple(f for f in FEATURES if f in features)
        if set(GYRO_FEATURES) <= set(self.features):
            from carfuse.fusion.errors import FusionConfigError

            raise FusionConfigError(
                "error model: 'gyro_z' (gyro heading as a fourth source) and 'gyro_heading' "
                "(the odometry's heading from the gyro) exclude each other"
            )
        self.gyro_heading = "gyro_heading" in self.features
        if "gyro_scale" in self.features and not set(GYRO_FEATURES) & set(self.features):
            from carfuse.fusion.errors import FusionConfigError

            raise FusionConfigError(
                "error model: 'gyro_scale' needs the gyro in the model ('gyro_z' or "
                "'gyro_heading': a log with a 'gyro_z' signal and its noise model)"
            )
        roles = set(self.features) | ({"gyro_z"} if self.gyro_heading else set())
        extra = [
            s
            for s, (_, role, _) in EXTRA_STATES.items()
            if role in roles and not (self.gyro_heading and s == "dtheta_g")
        ]
        self.states = STATE_NAMES + tuple(extra)
        self.units = STATE_UNITS + tuple(EXTRA_STATES[s][0] for s in extra)
        self.index = {s: i for i, s in enumerate(self.states)}
        self.n = len(self.states)
        pat = list(A_PATTERN)
        ix = self.index
        for s in ("dscale", "ddelta_off", "ddelta_gain"):
            if s in ix:
                pat += [(IX_O, ix[s]), (IY_O, ix[s]), (ITH_O, ix[s])]
        if "gyro_z" in self.features:
            pat.append((ix["dtheta_g"], ix["dbg"]))
        if self.gyro_heading:
            pat.append((ITH_O, ix["dbg"]))
        if "dsg" in ix:  # the heading the gyro integrates: θ_o or θ_g
            pat.append((ITH_O if self.gyro_heading else ix["dtheta_g"], ix["dsg"]))
        if "dsc" in ix:  # (28)-(29) see θ_cs as δθ_c; θ_cs integrates s_c θ̇_c
            pat += [(IVX, ix["dtheta_cs"]), (IVY, ix["dtheta_cs"]), (ix["dtheta_cs"], ix["dsc"])]
        self.pattern = tuple(pat)
        meas = list(MEAS_NAMES)
        if "gyro_z" in self.features:
            meas.append("theta_o-theta_g")
        if "gnss" in self.features:
            meas += ["X_o-X_g", "Y_o-Y_g"]
        self.meas_names = tuple(meas)
        self.m = len(meas)

    @property
    def is_paper(self) -> bool:
        """Whether this is the paper's 11-state model (49)."""
        return not self.features

    def measurement_matrix(self) -> np.ndarray:
        """C, shape (m, n): (46)–(48) then the rows of the optional features."""
        C = np.zeros((self.m, self.n))
        C[:N_MEAS, :N_STATES] = measurement_matrix()
        if "dtheta_cs" in self.index:  # y₃ = δθ_o − (δθ_c + δθ_cs)
            C[2, self.index["dtheta_cs"]] = -1.0
        row = N_MEAS
        if "gyro_z" in self.features:
            C[row, ITH_O], C[row, self.index["dtheta_g"]] = 1.0, -1.0
            row += 1
        if "gnss" in self.features:
            C[row, IX_O] = C[row + 1, IY_O] = 1.0
        return C

    def a_values(self, vehicle: VehicleParams, lin: dict, betas: dict[str, float]) -> np.ndarray:
        """Values of A(t) on :attr:`pattern`, shape (N, nnz).

        ``lin`` holds the linearisation point (arrays of shape (N,)): ``theta_o``,
        ``omega_m``, ``delta_m``, ``theta_c``, ``ax_m``, ``ay_m`` (as
        :func:`a_matrix_values`), ``omega_z`` (the gyro's rate [rad/s]) with
        ``gyro_scale`` and ``omega_c`` (the compass heading's rate [rad/s]) with
        ``compass_scale``; the extra columns use the same point.
        """
        keys = ("theta_o", "omega_m", "delta_m", "theta_c", "ax_m", "ay_m")
        base = a_matrix_values(vehicle, *(lin[k] for k in keys), betas)
        if self.is_paper:
            return base
        th = np.asarray(lin["theta_o"], float)
        w = np.broadcast_to(np.asarray(lin["omega_m"], float), th.shape)
        d = np.broadcast_to(np.asarray(lin["delta_m"], float), th.shape)
        _, _, _, dg1, dg2, dh = kinematic_factors(vehicle, d)
        c, s = np.cos(th), np.sin(th)
        r = vehicle.r
        cols = [base]
        if "wheel_scale" in self.features:  # δω₁ columns (40)–(42) times ω_m
            cols.append(np.column_stack([base[:, 1], base[:, 3], base[:, 4]]) * w[:, None])
        off = r * w[:, None] * np.column_stack([dg1 * c - dg2 * s, dg1 * s + dg2 * c, dh])
        if "steering_offset" in self.features:
            cols.append(off)
        if "steering_gain" in self.features:
            cols.append(off * d[:, None])
        if "gyro_z" in self.features or self.gyro_heading:
            cols.append(np.ones((th.size, 1)))
        if "dsg" in self.index:  # δθ̇ = s_g ω_z,m + δb_g
            cols.append(np.broadcast_to(np.asarray(lin["omega_z"], float), th.shape)[:, None])
        if "dsc" in self.index:  # A[V, θ_cs] = A[V, θ_c] (28)-(29); δθ̇_cs = s_c θ̇_c
            wc = np.broadcast_to(np.asarray(lin["omega_c"], float), th.shape)
            cols.append(np.column_stack([base[:, 10], base[:, 13], wc]))
        vals = np.column_stack(cols)
        if self.gyro_heading:  # θ_o no longer depends on ω₁, δ: only on the gyro's errors
            gyro_cols = {self.index[s] for s in ("dbg", "dsg") if s in self.index}
            for j, (row, col) in enumerate(self.pattern):
                if row == ITH_O and col not in gyro_cols:
                    vals[:, j] = 0.0
        return vals

    def dense(self, values: np.ndarray) -> np.ndarray:
        """Dense A from :meth:`a_values`, shape (N, n, n)."""
        return dense_from_values(values, self.pattern, self.n)


def build_model(features=()) -> ErrorStateModel:
    """The error-state model with the given optional features (see :class:`ErrorStateModel`)."""
    return ErrorStateModel(tuple(features))
