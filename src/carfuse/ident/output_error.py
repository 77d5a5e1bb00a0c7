r"""Output-error refinement of the vehicle parameters ρ of (9) and the Stribeck shapes.

The equation-error fit (:mod:`carfuse.ident.vehicle`) differentiates the sensors; with
the tachometer's Gauss–Markov error that leaves the drive inertias and friction
determined only as combinations (errors in variables). Here the model (5)–(8) is
*simulated* from the measured motor torques and compared with the sensors, so no
sensor signal is differentiated:

Drive (5), (7)
    :math:`N_5(δ)\dot ω_1 = τ_d - N_6(δ) ω_1 δ̇ - c_d ω_1|ω_1| - F_d(r ω_1)`, driven by
    ``τ_d`` (motor current × ``n K_m``) and by ``δ, δ̇`` reconstructed from the
    potentiometer (interpolated linearly between samples); output ``ω₁``. Fitted
    twice: then again with the steering fit's simulated ``δ, δ̇`` at its RK4 substeps
    (:func:`_steer_dense`).
Steering (6), (8)
    :math:`J_s \dot ω_δ = τ_s - c_{sa}\sin δ\cos δ\,ω_1|ω_1| - k_c δ - F_s(ω_δ)`, driven
    by ``τ_s`` and the drive fit's simulated ``ω₁`` at every RK4 substep of the drive
    simulation (cubic Hermite between them, :func:`_hermite`; not a chord between
    samples, :func:`_fill_segments`); outputs ``δ``. Each simulated input's uncertainty
    (from the other fit's covariance, :func:`_input_response`) enters the intervals.

The two row types share no parameter, so they are fitted separately. With the motor
models the simulation is driven by the logged *voltage* (armature current (10) a
state), held from one sample to the next by default (``input_hold``,
:data:`INPUT_HOLDS`): a motor command is computed and logged once per sample.

**Multiple shooting.** Each log is cut into segments of ``oe_segment_s``; every
segment starts from its own initial state (``ω₁`` for the drive, ``δ, ω_δ`` for the
steering), estimated with the parameters (nuisance parameters, started from the
Savitzky–Golay reconstruction). Why: the drive axis with measured torque is nearly
an integrator (time constant ``N5/(r F_v) ≈ 30 s``), so one long simulation drifts
with any small torque error and the cost becomes very non-convex; segments keep the
simulation error bounded and the fit well posed.

**Noise model (prediction error).** The tachometer error is first-order Gauss–Markov
(43) with stationary std ``σ`` and correlation time ``τ_c`` (the noise stage's, in
``settings``): the drive residual ``r_k = ω̂_{1,k} − ω_{m,k}`` is whitened by its AR(1)
inverse filter ``e_k = (r_k − a r_{k−1}) / (σ\sqrt{1−a^2})``, ``a = e^{−Δt/τ_c}`` (the
first sample of a segment by ``r_0/σ``): the maximum-likelihood cost of an output
error with that noise. The steering residual ``δ̂ − δ_m`` is scaled by the
potentiometer's white-noise std (floored at 1e-6 rad: a noise-free potentiometer
leaves only model and sampling error, and the scale does not change the estimate).

**Starts.** The equation-error estimate, and the same with the friction shape
``(V_s, α)`` at two fixed points of its declared bounds (:data:`_SHAPE_STARTS`); the
lowest cost after a few iterations is continued (:func:`_multi_start`).

**Physical bounds.** Every parameter except ``c_sa`` (a self-aligning moment may have
either sign) is fitted as ``log θ``: inertias, friction levels, drag, stiffness and
shapes can never come out zero or negative, and an estimate driven towards 0 hits the
bound ``θ ≥ 1e-6 θ_start`` and is reported as not identified (its interval has no
meaning there).

**Jacobian.** Exact, from the forward sensitivities of the RK4 recursion
(:func:`simulate_sens`: ``Ṡ = A S + B`` carried through every RK4 stage, so it is
the derivative of the discrete simulation the residual uses), one compiled pass per
log instead of ``p + n_state`` finite-difference simulations. The RK4 substeps come
from the spectral radius ``ρ`` of the rates' Jacobian (``h ρ ≤ 0.5``,
:meth:`_Problem.stiffness`; re-checked at the optimum).

**Intervals.** From the Jacobian ``J`` of the whitened residuals at the optimum: the
nuisance initial states are eliminated by the Schur complement of the information
matrix ``JᵀJ``; the covariance of the log-parameters is the sandwich ``B⁻¹ S B⁻¹``
with a Newey–West ``S`` (what whitening leaves of model and sampling error is
autocorrelated), plus the motor model's uncertainty (``R, L, K_b, K_m`` with the
motor identification's covariance, :func:`motor_electrics_cov`) propagated through
the estimate's first-order response (:func:`_profile_cov`); ``std_error = θ ·
se(log θ)`` and the 95 % interval ``θ e^{±1.96 se}`` (positive by construction;
``c_sa`` symmetric).

**Identifiability** from the Fisher information of the log-parameters (the inverse of
that covariance): its eigen-directions with relative standard error
``1/\sqrt{λ}`` above ``rse_max`` are *undetermined* combinations, the others
*determined*; a combination is named by its loadings, i.e. the product
``∏ θ_i^{v_i}`` that the log pins down (``m^{0.7} J_d^{0.7}`` ≈ the inertia
``m r² + J_d``). A parameter is identified when its relative standard error is at
most ``rse_max`` and it is not at a bound.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from scipy.linalg import block_diag
from scipy.optimize import least_squares

from carfuse.ident.differentiate import white_noise_std
from carfuse.model.sensor_error import ar1_k2

__all__ = [
    "OE_DRIVE",
    "OE_STEER",
    "simulate_drive",
    "simulate_steer",
    "fit_output_error",
    "OutputErrorFit",
    "INPUT_HOLDS",
]

#: Fitted parameters of each row type, in kernel order (``eps`` is passed separately).
OE_DRIVE: tuple[str, ...] = ("m", "I_z", "J_d", "c_d", "Fk_d", "Fs_d", "Fv_d", "Vs_d", "alpha_d")
OE_STEER: tuple[str, ...] = ("J_s", "c_sa", "k_c", "Fk_s", "Fs_s", "Fv_s", "Vs_s", "alpha_s")
_SIGNED = {"c_sa"}
_LOG_FLOOR = math.log(1e-6)  # θ ≥ 1e-6 θ_start: "driven to zero", reported as at a bound
_LOG_CEIL = math.log(1e3)  # θ ≤ 1e3 θ_start: far beyond any start the LS fit gives
#: How the logged motor voltage is taken between samples by the output-error model:
#: ``zoh`` held from ``t_k`` to ``t_{k+1}`` (a digital controller's command, as the
#: simulator's ``input_hold: zoh`` applies it), ``linear`` interpolated. Why it
#: matters (``bench_ident_family.py``, robot 2 of the seed-1 family, noise-free log
#: of a continuous chirp + steps at arbitrary instants): with the model's input
#: differing from the applied one between samples the errors were m +0.56 %,
#: J_d −0.70 %, I_z +5.1 %; with the applied input equal to the model's, +0.04 %,
#: −0.04 %, +0.19 %: the input between samples, not the noise, set the errors.
INPUT_HOLDS = ("zoh", "linear")

#: A one-row placeholder for the kernels' dense-input arguments ("not given").
_NO_DENSE = np.zeros((1, 1, 2))
_NO_DENSE4 = np.zeros((1, 1, 4))

_NULL_RTOL = 1e-10  # information eigenvalue below this × the largest: not determined at all

# The kernels are compiled with ``error_model="numpy"``: a division by zero gives
# inf/NaN (which the residual turns into a large cost, :meth:`_Problem.residual`)
# instead of raising, so numba needs no zero test before each division. Every finite
# result is bit-identical to the default model's; on the default ident log it made
# simulate_steer 28 % and the drive sensitivities 14 % faster
# (benchmarks/bench_vehicle_id_stage.py).


@numba.njit(cache=True, error_model="numpy")
def _stribeck(v, Fk, Fs, Fv, Vs, alpha, eps):
    e = math.exp(-(abs(v / Vs) ** alpha))
    return (Fk + (Fs - Fk) * e) * math.tanh(v / eps) + Fv * v


@numba.njit(cache=True, error_model="numpy", inline="always")
def _geometry(d, L, wb, b):
    """The steering geometry of (5) at δ = ``d``: ``g1, g2, h`` and their δ-derivatives
    ``dg1, dg2, dh`` (``wb = a + b``); one definition for :func:`_drive_rate`,
    :func:`_drive_jac` and :func:`drive_geometry`."""
    s, c = math.sin(d), math.cos(d)
    return (
        c + L * s / (2 * wb),
        b * s / wb,
        s / wb,
        -s + L * c / (2 * wb),
        b * c / wb,
        c / wb,
    )


@numba.njit(cache=True, error_model="numpy")
def _drive_rate(w, d, dd, tau, th, eps, r, L, a, b):
    """Scalar, compiled mirror of :func:`carfuse.model.vehicle.accelerations` (drive row).

    Why a second copy: the model's functions take a ``VehicleParams`` and arrays, which
    numba cannot compile, and the fit calls this ~1e7 times; the kernels are tested
    against ``accelerations`` (tests/test_ident_output_error.py).
    """
    g1, g2, h, dg1, dg2, dh = _geometry(d, L, a + b, b)
    r2 = r * r
    n5 = th[0] * r2 * (g1 * g1 + g2 * g2) + th[1] * r2 * h * h + th[2]  # N5 (5)
    n6 = th[0] * r2 * (g1 * dg1 + g2 * dg2) + th[1] * r2 * h * dh  # N6 (5)
    fr = _stribeck(r * w, th[4], th[5], th[6], th[7], th[8], eps)  # F_d (7)
    return (tau - n6 * w * dd - th[3] * w * abs(w) - fr) / n5


@numba.njit(cache=True, error_model="numpy")
def _steer_rate(d, wd, w1, tau, th, eps):
    fr = _stribeck(wd, th[3], th[4], th[5], th[6], th[7], eps)  # F_s (8)
    n4 = th[1] * math.sin(d) * math.cos(d) * w1 * abs(w1)  # N4 ω1|ω1| (8)
    return (tau - n4 - th[2] * d - fr) / th[0]  # (6)


@numba.njit(cache=True, error_model="numpy")
def _lerp(x, k, f):
    return x[k] + f * (x[k + 1] - x[k])


@numba.njit(cache=True, error_model="numpy")
def _hermite(q, k, f, dt, c=0):
    """Input ``c`` at sample ``k`` + fraction ``f`` from its dense samples ``q``.

    ``q`` of shape (N, M+1, 2 n): for interval ``k``, input ``c``'s value
    ``q[k, i, 2c]`` and rate ``q[k, i, 2c+1]`` at ``t_k + i Δt/M``, ``i = 0..M``
    (the steering's ``ω₁``; the drive's ``δ, δ̇``); cubic Hermite between neighbouring
    points (interpolation error ``h⁴ max|x⁗| / 384``, ``h = Δt/M``). With ``M = 1``
    and both rates the secant's it is the linear interpolation (:func:`omega1_linear`).
    """
    m = q.shape[1] - 1
    s = f * m
    i = min(int(s), m - 1)
    g = s - i
    hs = dt / m
    g2, g3 = g * g, g * g * g
    return (
        (2 * g3 - 3 * g2 + 1) * q[k, i, 2 * c]
        + (g3 - 2 * g2 + g) * hs * q[k, i, 2 * c + 1]
        + (3 * g2 - 2 * g3) * q[k, i + 1, 2 * c]
        + (g3 - g2) * hs * q[k, i + 1, 2 * c + 1]
    )


@numba.njit(cache=True, error_model="numpy")
def _steer_in(delta, ddelta, qd, k, f, dt):
    """The drive model's ``δ, δ̇`` at sample ``k`` + fraction ``f``: from the steering
    simulation's dense samples ``qd`` (N, M+1, 4) when given, else linear."""
    if qd.shape[0] == delta.size:
        return _hermite(qd, k, f, dt, 0), _hermite(qd, k, f, dt, 1)
    return _lerp(delta, k, f), _lerp(ddelta, k, f)


#: Columns of the drive's input geometry (:func:`drive_geometry`).
_GEO_G, _GEO_GD, _GEO_H, _GEO_DH, _GEO_H2, _GEO_HD, _GEO_DD = range(7)
#: A placeholder for :func:`simulate_drive`'s ``geo`` argument ("compute it").
_NO_GEO = np.zeros((1, 1, 7))


@numba.njit(cache=True, error_model="numpy")
def drive_geometry(delta, ddelta, qd, dt, n_sub, geom):
    """The drive model's input-only terms at every RK4 point, shape (N, 2 n_sub + 1, 7).

    The drive rate (5), (7) depends on ``δ`` only through ``sin δ, cos δ`` in ``N5,
    N6``; ``δ, δ̇`` are inputs (:func:`_steer_in`), so these terms do not change with
    the parameters or the state and are computed once per fit instead of at each of
    the ``4 n_sub`` rate evaluations per sample of every simulation. Point ``j`` of
    interval ``k`` is the fraction ``f = (j // 2 + 0.5 (j % 2)) / n_sub`` of the
    interval (the RK4 stages' ``f0, f1, f2``, computed as the kernels compute them, so
    the values are bit-identical to computing them in place). Columns: ``G = g1² + g2²``,
    ``GD = g1 g1' + g2 g2'``, ``h``, ``h'``, ``h²``, ``h h'`` and ``δ̇`` (the names of
    :func:`_drive_rate`). The last sample's row (never integrated) is zero.
    """
    L, a, b = geom[1], geom[2], geom[3]
    n = delta.size
    out = np.zeros((n, 2 * n_sub + 1, 7))
    wb = a + b
    for k in range(n - 1):
        for j in range(2 * n_sub + 1):
            i = j // 2
            f = (i + 0.5) / n_sub if j % 2 == 1 else i / n_sub
            d, dd = _steer_in(delta, ddelta, qd, k, f, dt)
            g1, g2, h, dg1, dg2, dh = _geometry(d, L, wb, b)
            o = out[k, j]
            o[0], o[1], o[2], o[3] = g1 * g1 + g2 * g2, g1 * dg1 + g2 * dg2, h, dh
            o[4], o[5], o[6] = h * h, h * dh, dd
    return out


@numba.njit(cache=True, error_model="numpy")
def _drive_rate_geo(w, gk, tau, th, eps, r):
    """:func:`_drive_rate` with the input geometry ``gk`` (a row of
    :func:`drive_geometry`): the same operations in the same order."""
    r2 = r * r
    G, GD, h, dh, dd = gk[0], gk[1], gk[2], gk[3], gk[6]
    n5 = th[0] * r2 * G + th[1] * r2 * h * h + th[2]  # N5 (5)
    n6 = th[0] * r2 * GD + th[1] * r2 * h * dh  # N6 (5)
    fr = _stribeck(r * w, th[4], th[5], th[6], th[7], th[8], eps)  # F_d (7)
    return (tau - n6 * w * dd - th[3] * w * abs(w) - fr) / n5


def omega1_linear(omega1: np.ndarray, dt: float) -> np.ndarray:
    """Dense samples (:func:`_hermite`) of ``ω₁`` linear between its samples, (N, 2, 2).

    The steering kernels' ω₁ input when no drive simulation gives a finer one (the
    last sample's interval, never integrated, holds the last value).
    """
    return _linear_dense([omega1], dt)


def _linear_dense(xs: Sequence[np.ndarray], dt: float) -> np.ndarray:
    """Dense samples (N, 2, 2 n) of the inputs ``xs`` (each (N,)) linear between samples."""
    q = np.empty((np.asarray(xs[0]).size, 2, 2 * len(xs)))
    for c, x in enumerate(xs):
        w = np.asarray(x, float)
        slope = np.append(np.diff(w), 0.0) / dt
        q[:, 0, 2 * c], q[:, 1, 2 * c] = w, np.append(w[1:], w[-1])
        q[:, 0, 2 * c + 1], q[:, 1, 2 * c + 1] = slope, slope
    return q


def _dense_or_linear(q: np.ndarray, xs: Sequence[np.ndarray], dt: float) -> np.ndarray:
    """``q`` (N, M+1, 2 n) where a simulation filled it; elsewhere (NaN: between the
    segments) the chord of ``xs`` on the same substep grid."""
    lin = _linear_dense(xs, dt)
    m = q.shape[1] - 1
    f = (np.arange(m + 1) / m)[None, :]
    chord = np.empty_like(q)
    chord[:, :, 0::2] = lin[:, :1, 0::2] + f[:, :, None] * (lin[:, 1:, 0::2] - lin[:, :1, 0::2])
    chord[:, :, 1::2] = lin[:, :1, 1::2]
    bad = ~np.all(np.isfinite(q), axis=(1, 2))
    return np.where(bad[:, None, None], chord, q)


@numba.njit(cache=True, error_model="numpy")
def _armature(u, cur, speed, mp):
    """(10): ``L İ = V − R I − K_b n ω`` for ``mp = (R, L, K_b, K_m, n)`` [A/s]."""
    return (u - mp[0] * cur - mp[2] * mp[4] * speed) / mp[1]


@numba.njit(cache=True, error_model="numpy")
def simulate_drive(
    th, eps, geom, u, delta, ddelta, dt, n_sub, starts, stops, w0, mp, i0, cur, lin=1.0,
    dense=_NO_DENSE, qd=_NO_DENSE4, geo=_NO_GEO,
):  # fmt: skip
    """ω₁ of (5), (7) per segment by RK4 with ``n_sub`` steps per sample [rad/s].

    ``th`` in :data:`OE_DRIVE` order, ``geom = (r, L, a, b)``; inputs of shape (N,)
    on the sample grid, linear between samples. With ``mp = (R, L, K_b, K_m, n)`` of
    the drive motor and ``mp[1] > 0``, ``u`` is the motor voltage [V] and the armature
    current (10) is a state (starting at ``i0[j]``); with ``mp[1] == 0``, ``u`` is the
    measured torque [N m]. Segment ``j`` covers samples ``starts[j] .. stops[j]-1``
    and starts at ``w0[j]``. Returns shape (N,); the armature current [A] is written
    into ``cur`` (shape (N,)). ``lin`` 1: ``u`` linear between samples; 0: ``u[k]``
    held on ``[t_k, t_{k+1})`` (zero-order hold, :data:`INPUT_HOLDS`). ``dense`` of
    shape (N, n_sub+1, 2), when given, receives ω₁ and ω̇₁ at every substep point of
    every integrated interval (:func:`_hermite`; the steering's ω₁ input), the last
    interval of each segment (up to the next one's start) included. ``qd`` of shape
    (N, M+1, 4), when given, is ``δ, δ̇`` between samples (:func:`_steer_in`).
    ``geo``, when given, is :func:`drive_geometry` of these inputs and ``n_sub``
    (computed here otherwise).
    """
    r = geom[0]
    if geo.shape[0] != u.size:
        geo = drive_geometry(delta, ddelta, qd, dt, n_sub, geom)
    volt = mp[1] > 0.0
    keep = dense.shape[0] == u.size
    gain = mp[3] * mp[4]
    out = np.full(u.size, np.nan)
    h = dt / n_sub
    for j in range(starts.size):
        w, c = w0[j], i0[j]
        out[starts[j]] = w
        cur[starts[j]] = c
        last = stops[j] if keep and stops[j] < u.size else stops[j] - 1
        for k in range(starts[j], last):
            for i in range(n_sub):
                f0, f1, f2 = i / n_sub, (i + 0.5) / n_sub, (i + 1.0) / n_sub
                u0, u1, u2 = _lerp(u, k, lin * f0), _lerp(u, k, lin * f1), _lerp(u, k, lin * f2)
                g0, g1, g2 = geo[k, 2 * i], geo[k, 2 * i + 1], geo[k, 2 * i + 2]
                if volt:
                    k1 = _drive_rate_geo(w, g0, gain * c, th, eps, r)
                    l1 = _armature(u0, c, w, mp)
                    wa, ca = w + 0.5 * h * k1, c + 0.5 * h * l1
                    k2 = _drive_rate_geo(wa, g1, gain * ca, th, eps, r)
                    l2 = _armature(u1, ca, wa, mp)
                    wb_, cb = w + 0.5 * h * k2, c + 0.5 * h * l2
                    k3 = _drive_rate_geo(wb_, g1, gain * cb, th, eps, r)
                    l3 = _armature(u1, cb, wb_, mp)
                    wc, cc = w + h * k3, c + h * l3
                    k4 = _drive_rate_geo(wc, g2, gain * cc, th, eps, r)
                    l4 = _armature(u2, cc, wc, mp)
                    c = c + h / 6.0 * (l1 + 2 * l2 + 2 * l3 + l4)
                else:
                    k1 = _drive_rate_geo(w, g0, u0, th, eps, r)
                    k2 = _drive_rate_geo(w + 0.5 * h * k1, g1, u1, th, eps, r)
                    k3 = _drive_rate_geo(w + 0.5 * h * k2, g1, u1, th, eps, r)
                    k4 = _drive_rate_geo(w + h * k3, g2, u2, th, eps, r)
                if keep:
                    dense[k, i, 0], dense[k, i, 1] = w, k1
                w = w + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            if keep:  # the interval's end, with the rate of the input at its end
                t_end = gain * c if volt else _lerp(u, k, 1.0)
                dense[k, n_sub, 0] = w
                dense[k, n_sub, 1] = _drive_rate_geo(w, geo[k, 2 * n_sub], t_end, th, eps, r)
            if k + 1 < stops[j]:  # else the next segment's first sample
                out[k + 1] = w
                cur[k + 1] = c
    return out


@numba.njit(cache=True, error_model="numpy")
def _steer_all(d, wd, c, u, v, th, eps, mp, volt):
    """Rates of ``(δ, ω_δ, I_s)`` for (6), (8) and (10) (torque input when not ``volt``)."""
    tau = mp[3] * mp[4] * c if volt else u
    di = _armature(u, c, wd, mp) if volt else 0.0
    return wd, _steer_rate(d, wd, v, tau, th, eps), di


@numba.njit(cache=True, error_model="numpy")
def simulate_steer(
    th, eps, u, omega1, dt, n_sub, starts, stops, d0s, wd0s, mp, i0, lin=1.0, dense=_NO_DENSE4
):  # fmt: skip
    """δ of (6), (8) per segment by RK4 with ``n_sub`` steps per sample [rad].

    ``th`` in :data:`OE_STEER` order; ``u`` the steering voltage [V] (armature current
    a state, ``mp`` as in :func:`simulate_drive`) or, with ``mp[1] == 0``, the torque
    [N m]; ``omega1`` [rad/s] as dense samples of shape (N, M+1, 2) (:func:`_hermite`;
    :func:`omega1_linear` for the sampled ω₁ linear between samples); ``u`` of shape
    (N,); segment
    ``j`` starts at ``(d0s[j], wd0s[j], i0[j])``; ``lin`` as in :func:`simulate_drive`.
    ``dense`` of shape (N, n_sub+1, 4), when given, receives ``δ, ω_δ, ω_δ, ω̇_δ`` at
    every substep point as ``dense`` of :func:`simulate_drive` (the drive's input).
    """
    volt = mp[1] > 0.0
    keep = dense.shape[0] == u.size
    out = np.full(u.size, np.nan)
    h = dt / n_sub
    for j in range(starts.size):
        d, wd, c = d0s[j], wd0s[j], i0[j]
        out[starts[j]] = d
        last = stops[j] if keep and stops[j] < u.size else stops[j] - 1
        for k in range(starts[j], last):
            for i in range(n_sub):
                f0, f1, f2 = i / n_sub, (i + 0.5) / n_sub, (i + 1.0) / n_sub
                u0, u1, u2 = _lerp(u, k, lin * f0), _lerp(u, k, lin * f1), _lerp(u, k, lin * f2)
                v0 = _hermite(omega1, k, f0, dt)
                v1, v2 = _hermite(omega1, k, f1, dt), _hermite(omega1, k, f2, dt)
                p1, q1, r1 = _steer_all(d, wd, c, u0, v0, th, eps, mp, volt)
                p2, q2, r2 = _steer_all(
                    d + 0.5 * h * p1, wd + 0.5 * h * q1, c + 0.5 * h * r1, u1, v1, th, eps, mp, volt
                )
                p3, q3, r3 = _steer_all(
                    d + 0.5 * h * p2, wd + 0.5 * h * q2, c + 0.5 * h * r2, u1, v1, th, eps, mp, volt
                )
                p4, q4, r4 = _steer_all(
                    d + h * p3, wd + h * q3, c + h * r3, u2, v2, th, eps, mp, volt
                )
                if keep:
                    dense[k, i, 0], dense[k, i, 1], dense[k, i, 2], dense[k, i, 3] = d, p1, wd, q1
                d += h / 6.0 * (p1 + 2 * p2 + 2 * p3 + p4)
                wd += h / 6.0 * (q1 + 2 * q2 + 2 * q3 + q4)
                c += h / 6.0 * (r1 + 2 * r2 + 2 * r3 + r4)
            if keep:  # the interval's end
                p1, q1, r1 = _steer_all(
                    d, wd, c, _lerp(u, k, lin), omega1[k, -1, 0], th, eps, mp, volt
                )
                dense[k, n_sub, 0], dense[k, n_sub, 1] = d, p1
                dense[k, n_sub, 2], dense[k, n_sub, 3] = wd, q1
            if k + 1 < stops[j]:  # else the next segment's first sample
                out[k + 1] = d
    return out


# --------------------------------------------------------------------------- sensitivities


@numba.njit(cache=True, error_model="numpy")
def _stribeck_grad(v, Fk, Fs, Fv, Vs, alpha, eps, g):
    """:func:`_stribeck` with its partials: ``g[:] = ∂F/∂(Fk, Fs, Fv, Vs, α, ε)``.

    Returns ``(F, ∂F/∂v)``. With ``q = |v/V_s|``, ``e = exp(−q^α)``, ``T = tanh(v/ε)``:
    ``∂e/∂V_s = e α q^α / V_s``, ``∂e/∂α = −e q^α ln q``, ``∂e/∂v = −e α q^α / v``
    (0 at ``v = 0``, where ``T`` vanishes too).
    """
    q = abs(v / Vs)
    qa = q**alpha
    e = math.exp(-qa)
    T = math.tanh(v / eps)
    A = Fk + (Fs - Fk) * e
    sech2 = 1.0 - T * T
    g[0] = (1.0 - e) * T
    g[1] = e * T
    g[2] = v
    g[3] = (Fs - Fk) * T * e * alpha * qa / Vs
    g[4] = -(Fs - Fk) * T * e * qa * math.log(q) if q > 0.0 else 0.0
    g[5] = -A * sech2 * v / (eps * eps)
    de_T = -e * alpha * qa * T / v if v != 0.0 else 0.0
    return A * T + Fv * v, A * sech2 / eps + (Fs - Fk) * de_T + Fv


@numba.njit(cache=True, error_model="numpy")
def _drive_jac(x, d, dd, u, th, eps, geom, mp, volt, f, A, B, g):
    """Rates ``f`` of ``x = (ω₁, I_d)`` ((5), (7), (10)) with ``A = ∂f/∂x``, ``B = ∂f/∂θ``.

    Same model as :func:`_drive_rate` / :func:`_armature`; with ``volt`` false the
    input ``u`` is the torque and the current's rate is 0.
    """
    L, a, b = geom[1], geom[2], geom[3]
    g1, g2, h, dg1, dg2, dh = _geometry(d, L, a + b, b)
    G, H2, GD, HD = g1 * g1 + g2 * g2, h * h, g1 * dg1 + g2 * dg2, h * dh
    _drive_jac_terms(x, G, H2, GD, HD, dd, u, th, eps, geom[0], mp, volt, f, A, B, g)


@numba.njit(cache=True, error_model="numpy")
def _drive_jac_terms(x, G, H2, GD, HD, dd, u, th, eps, r, mp, volt, f, A, B, g):
    """:func:`_drive_jac` from the input geometry (:func:`drive_geometry`'s columns)."""
    w, c = x[0], x[1]
    r2 = r * r
    n5 = th[0] * r2 * G + th[1] * r2 * H2 + th[2]
    n6 = th[0] * r2 * GD + th[1] * r2 * HD
    gain = mp[3] * mp[4]
    tau = gain * c if volt else u
    fr, dfr = _stribeck_grad(r * w, th[4], th[5], th[6], th[7], th[8], eps, g)
    acc = (tau - n6 * w * dd - th[3] * w * abs(w) - fr) / n5
    f[0] = acc
    A[0, 0] = (-n6 * dd - 2.0 * th[3] * abs(w) - r * dfr) / n5
    A[0, 1] = gain / n5 if volt else 0.0
    B[0, 0] = (-r2 * GD * w * dd - acc * r2 * G) / n5
    B[0, 1] = (-r2 * HD * w * dd - acc * r2 * H2) / n5
    B[0, 2] = -acc / n5
    B[0, 3] = -w * abs(w) / n5
    for i in range(5):
        B[0, 4 + i] = -g[i] / n5
    if volt:
        f[1] = (u - mp[0] * c - mp[2] * mp[4] * w) / mp[1]
        A[1, 0] = -mp[2] * mp[4] / mp[1]
        A[1, 1] = -mp[0] / mp[1]
    else:
        f[1] = 0.0
        A[1, 0] = 0.0
        A[1, 1] = 0.0
    for i in range(B.shape[1]):
        B[1, i] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _steer_jac(x, w1, u, th, eps, mp, volt, f, A, B, g):
    """Rates of ``x = (δ, ω_δ, I_s)`` ((6), (8), (10)), ``A = ∂f/∂x``, ``B = ∂f/∂θ``.

    ``θ`` in :data:`OE_STEER` order, with ``ε_s`` as a 9th entry when it is fitted.
    """
    d, wd, c = x[0], x[1], x[2]
    p = th.size
    e_s = th[8] if p == 9 else eps
    gain = mp[3] * mp[4]
    tau = gain * c if volt else u
    fr, dfr = _stribeck_grad(wd, th[3], th[4], th[5], th[6], th[7], e_s, g)
    sc, ww = math.sin(d) * math.cos(d), w1 * abs(w1)
    J = th[0]
    acc = (tau - th[1] * sc * ww - th[2] * d - fr) / J
    f[0] = wd
    f[1] = acc
    for i in range(3):
        A[0, i] = 0.0
    A[0, 1] = 1.0
    A[1, 0] = (-th[1] * math.cos(2.0 * d) * ww - th[2]) / J
    A[1, 1] = -dfr / J
    A[1, 2] = gain / J if volt else 0.0
    for i in range(p):
        B[0, i] = 0.0
        B[2, i] = 0.0
    B[1, 0] = -acc / J
    B[1, 1] = -sc * ww / J
    B[1, 2] = -d / J
    for i in range(5):
        B[1, 3 + i] = -g[i] / J
    if p == 9:
        B[1, 8] = -g[5] / J
    if volt:
        f[2] = (u - mp[0] * c - mp[2] * mp[4] * wd) / mp[1]
        A[2, 0] = 0.0
        A[2, 1] = -mp[2] * mp[4] / mp[1]
        A[2, 2] = -mp[0] / mp[1]
    else:
        f[2] = 0.0
        for i in range(3):
            A[2, i] = 0.0


@numba.njit(cache=True, error_model="numpy")
def _rates(side, x, k, fr, u, in1, in2, th, eps, geom, mp, volt, f, A, B, g, lin, q, dt, geo, j):
    """The side's rates at sample ``k`` + fraction ``fr`` (``u`` held when ``lin`` is 0;
    the steering's ω₁ from its dense samples ``q``, :func:`_hermite`; the drive's
    input geometry from ``geo[k, j]``, :func:`drive_geometry`)."""
    uu = _lerp(u, k, lin * fr)
    if side == 0:
        gk = geo[k, j]
        _drive_jac_terms(
            x, gk[_GEO_G], gk[_GEO_H2], gk[_GEO_GD], gk[_GEO_HD], gk[_GEO_DD], uu, th, eps,
            geom[0], mp, volt, f, A, B, g,
        )  # fmt: skip
    else:
        _steer_jac(x, _hermite(q, k, fr, dt), uu, th, eps, mp, volt, f, A, B, g)


@numba.njit(cache=True, error_model="numpy")
def _jacobian_stack(side, th, eps, geom, u, in1, in2, xs, mp):
    """``∂f/∂x`` of the side's rates at every sample ``k`` (state ``xs[k]``), (N, nx, nx)."""
    nx = xs.shape[1]
    volt = mp[1] > 0.0
    out = np.empty((xs.shape[0], nx, nx))
    f, A, B, g = np.zeros(nx), np.zeros((nx, nx)), np.zeros((nx, th.size)), np.zeros(6)
    for k in range(xs.shape[0]):
        x = xs[k].copy()
        if side == 0:
            _drive_jac(x, in1[k], in2[k], u[k], th, eps, geom, mp, volt, f, A, B, g)
        else:
            _steer_jac(x, in1[k], u[k], th, eps, mp, volt, f, A, B, g)
        out[k] = A
    return out


@numba.njit(cache=True, error_model="numpy")
def _stage(x, S, h, kx, KS, xo, So):
    """``xo = x + h kx``, ``So = S + h KS``."""
    for i in range(x.size):
        xo[i] = x[i] + h * kx[i]
        for j in range(S.shape[1]):
            So[i, j] = S[i, j] + h * KS[i, j]


@numba.njit(cache=True, error_model="numpy")
def _sens_rate(A, B, S, KS):
    """``KS = A S + [B, 0]``: the rate of the sensitivities (parameters, then states)."""
    nx, ncol, p = S.shape[0], S.shape[1], B.shape[1]
    for i in range(nx):
        # column loops innermost (they vectorise); each entry still sums B, then the
        # terms m = 0 .. nx-1 in that order: the same rounding as a dot product per entry
        for j in range(p):
            KS[i, j] = B[i, j]
        for j in range(p, ncol):
            KS[i, j] = 0.0
        for m in range(nx):
            a = A[i, m]
            for j in range(ncol):
                KS[i, j] += a * S[m, j]


@numba.njit(cache=True, error_model="numpy")
def simulate_sens(
    side, th, eps, geom, u, in1, in2, dt, n_sub, starts, stops, x0, mp, i0, Y, D, lin=1.0,
    q=_NO_DENSE, geo=_NO_GEO,
):  # fmt: skip
    """Outputs and their exact derivatives of the RK4 recursion (forward mode).

    ``side`` 0 (drive: state ``(ω₁, I_d)``, inputs ``in1 = δ``, ``in2 = δ̇``) or 1
    (steering: state ``(δ, ω_δ, I_s)``, ``in1 = ω₁`` at the samples, ``q`` its dense
    samples, :func:`_hermite`); ``x0`` of shape
    ``(segments, n0)`` the free initial states (``ω₁``; ``δ, ω_δ``), ``i0`` the
    initial currents (given). Writes ``Y`` (N, 2): the outputs (drive ``ω₁, I_d``;
    steering ``δ, ω_δ``) and ``D`` (N, 2, p + n0): their derivatives with respect to
    ``θ`` (p) and the segment's initial state (n0). The same RK4 scheme as
    :func:`simulate_drive` / :func:`simulate_steer` with the sensitivity equations
    ``Ṡ = A S + B`` carried through every stage, so ``D`` is the derivative of the
    discrete ``Y`` (no truncation mismatch with the residual). ``geo``: the drive's
    :func:`drive_geometry` (computed here when not given).
    """
    if side == 0 and geo.shape[0] != u.size:
        geo = drive_geometry(in1, in2, q, dt, n_sub, geom)
    nx = 2 if side == 0 else 3
    n0 = x0.shape[1]
    p = th.size
    ncol = p + n0
    volt = mp[1] > 0.0
    x, xa = np.zeros(nx), np.zeros(nx)
    S, Sa = np.zeros((nx, ncol)), np.zeros((nx, ncol))
    k1, k2, k3, k4 = np.zeros(nx), np.zeros(nx), np.zeros(nx), np.zeros(nx)
    K1, K2, K3, K4 = (np.zeros((nx, ncol)), np.zeros((nx, ncol)), np.zeros((nx, ncol)),
                      np.zeros((nx, ncol)))  # fmt: skip
    A, B, g = np.zeros((nx, nx)), np.zeros((nx, p)), np.zeros(6)
    h = dt / n_sub
    for j in range(starts.size):
        x[:] = 0.0
        S[:, :] = 0.0
        for i in range(n0):
            x[i] = x0[j, i]
            S[i, p + i] = 1.0
        x[nx - 1] = i0[j]
        for k in range(starts[j], stops[j]):
            Y[k, 0], Y[k, 1] = x[0], x[1]
            D[k, 0, :], D[k, 1, :] = S[0, :], S[1, :]
            if k == stops[j] - 1:
                break
            for i in range(n_sub):
                f0, f1, f2 = i / n_sub, (i + 0.5) / n_sub, (i + 1.0) / n_sub
                _rates(
                    side, x, k, f0, u, in1, in2, th, eps, geom, mp, volt, k1, A, B, g, lin, q, dt,
                    geo, 2 * i,
                )  # fmt: skip
                _sens_rate(A, B, S, K1)
                _stage(x, S, 0.5 * h, k1, K1, xa, Sa)
                _rates(
                    side, xa, k, f1, u, in1, in2, th, eps, geom, mp, volt, k2, A, B, g, lin, q, dt,
                    geo, 2 * i + 1,
                )  # fmt: skip
                _sens_rate(A, B, Sa, K2)
                _stage(x, S, 0.5 * h, k2, K2, xa, Sa)
                _rates(
                    side, xa, k, f1, u, in1, in2, th, eps, geom, mp, volt, k3, A, B, g, lin, q, dt,
                    geo, 2 * i + 1,
                )  # fmt: skip
                _sens_rate(A, B, Sa, K3)
                _stage(x, S, h, k3, K3, xa, Sa)
                _rates(
                    side, xa, k, f2, u, in1, in2, th, eps, geom, mp, volt, k4, A, B, g, lin, q, dt,
                    geo, 2 * i + 2,
                )  # fmt: skip
                _sens_rate(A, B, Sa, K4)
                for m in range(nx):
                    x[m] += h / 6.0 * (k1[m] + 2 * k2[m] + 2 * k3[m] + k4[m])
                    for c in range(ncol):
                        S[m, c] += h / 6.0 * (K1[m, c] + 2 * K2[m, c] + 2 * K3[m, c] + K4[m, c])
    return Y


@dataclass
class OutputErrorFit:
    """Result of :func:`fit_output_error` for one row type.

    Attributes
    ----------
    names : tuple of str
        Parameter names (:data:`OE_DRIVE` or :data:`OE_STEER`).
    estimate : ndarray, shape (p,)
    cov_log : ndarray, shape (p, p)
        Covariance of ``log θ`` (of ``θ / scale`` for the signed ``c_sa``).
    std_error : ndarray, shape (p,)
        Delta-method standard errors of θ (``inf`` at a bound).
    ci95 : ndarray, shape (p, 2)
    at_bound : list of str
    fisher_eig : list of dict
        Eigen-directions of the Fisher information: ``rel_std_error``,
        ``combination`` (name → loading), ``determined``.
    info : dict
        Cost before/after, evaluations, segments, residual rms, HAC lag, substeps.
    simulated, measured : list of ndarray
        Per log, the simulated and measured output at the optimum.
    dense : list of ndarray or None
        Per log, the simulated inputs of the other row type at every RK4 substep point
        (NaN where not simulated): drive ``ω₁, ω̇₁`` (N, n_sub+1, 2)
        (:func:`simulate_drive`), steering ``δ, ω_δ, ω_δ, ω̇_δ`` (N, n_sub+1, 4).
    input_dirs : list
        The uncertainty of the simulated inputs of the other row type (drive ω₁,
        steering ``δ, δ̇``; :func:`_input_response`).
    """

    names: tuple
    estimate: np.ndarray
    cov_log: np.ndarray
    std_error: np.ndarray
    ci95: np.ndarray
    at_bound: list
    fisher_eig: list
    info: dict
    simulated: list
    measured: list
    dense: list | None = None
    input_dirs: list | None = None


def _segments(n: int, seg: int, steps=()) -> tuple[np.ndarray, np.ndarray]:
    """Start/stop indices of the shooting segments of a log of ``n`` samples.

    Nodes every ``seg`` samples and at every input step: a step between samples
    ``k`` and ``k+1`` ends a segment at ``k`` and starts one at ``k+1``, so the
    unknown instant of the step inside the interval is absorbed by the new segment's
    free initial state instead of biasing the parameters (the state is complete and
    the input known after the step). Segments shorter than 5 samples are dropped.
    """
    nodes = set(range(0, n, seg)) | {int(k) + 1 for k in steps if 0 <= int(k) + 1 < n}
    starts = np.array(sorted(nodes), dtype=np.int64)
    stops = np.append(starts[1:], n).astype(np.int64)
    keep = stops - starts >= 5
    return starts[keep], stops[keep]


def _substeps(rate_bound: float, dt: float, h_rho: float = 0.5) -> int:
    """RK4 substeps so that ``h λ ≤ h_rho`` for the stiffest linearised rate ``λ`` [1/s]."""
    return int(min(max(math.ceil(dt * rate_bound / h_rho), 1), 400))


class _Problem:
    """One row type's whitened residual as a function of the packed unknowns."""

    def __init__(
        self, side, logs, theta0, eps, geom, noise, seg_samples, motor=None, omega1=None,
        step_threshold=10.0, input_hold="zoh", delta_dense=None,
    ):  # fmt: skip
        self.side, self.logs, self.eps, self.geom = side, logs, float(eps), np.asarray(geom, float)
        self.step_threshold = step_threshold
        key = "voltage_d" if side == "drive" else "voltage_s"
        usable = motor is not None and all(getattr(lg, key) is not None for lg in logs)
        # mp[1] = L = 0 selects the torque-input kernels
        self.mp = np.asarray(motor, float) if usable else np.zeros(5)
        if input_hold not in INPUT_HOLDS:
            raise ValueError(f"input_hold must be one of {INPUT_HOLDS}, got {input_hold!r}")
        # the voltage (a command) is held or linear; a sampled torque is always linear
        self.lin = 0.0 if (usable and input_hold == "zoh") else 1.0
        # with the voltage driving the drive model, the simulated armature current is a
        # second output: I = (V − K_b n ω₁ − L İ)/R sees ω₁ through the back-EMF with the
        # current sensor's white noise (0.05 rad/s per sample on the default robot,
        # against the tachometer's 0.57 rad/s correlated error)
        self.n_out = 2 if (side == "drive" and usable and all(
            lg.current_d is not None for lg in logs)) else 1  # fmt: skip
        self.current_std = [
            max(white_noise_std(lg.current_d), 1e-6) if self.n_out == 2 else 1.0 for lg in logs
        ]
        self.last_current = [None] * len(logs)
        # the steering's ω₁: dense samples (N, M+1, 2) of a drive simulation, or the
        # sampled ω₁ (given, else the reconstruction) linear between samples
        q1 = omega1 if omega1 is not None else [lg.omega for lg in logs]
        self.omega1_q = [
            np.ascontiguousarray(w, dtype=float) if np.ndim(w) == 3 else omega1_linear(w, lg.dt)
            for w, lg in zip(q1, logs, strict=True)
        ]
        self.omega1 = [np.ascontiguousarray(w[:, 0, 0]) for w in self.omega1_q]
        # the drive's δ, δ̇ between samples: a steering simulation's dense samples, or
        # (the placeholder) the reconstruction linear between samples
        self.delta_q = [
            np.ascontiguousarray(d, dtype=float) if d is not None else _NO_DENSE4
            for d in (delta_dense if delta_dense is not None else [None] * len(logs))
        ]
        self.names = OE_DRIVE if side == "drive" else OE_STEER
        if len(theta0) == len(self.names) + 1:  # the smooth-sign width is fitted too
            self.names = (*self.names, "eps_s" if side == "steer" else "eps_d")
        self.scale = np.array([abs(v) if v != 0 else 1.0 for v in theta0], float)
        self.signed = np.array([n in _SIGNED for n in self.names])
        self.segs = [_segments(lg.t.size, seg_samples, self._steps(lg)) for lg in logs]
        self.n_state = 1 if side == "drive" else 2
        self.noise = noise
        self.n_sub = self._n_sub(np.asarray(theta0, float))

    def _steps(self, lg) -> np.ndarray:
        """Input steps of a log (of the voltage when it drives the model, else the current)."""
        from carfuse.ident.vehicle import step_positions

        d, sfx = ("voltage", "d") if self.side == "drive" else ("voltage", "s")
        x = getattr(lg, f"{d}_{sfx}") if self.mp[1] > 0 else getattr(lg, f"current_{sfx}")
        if x is None:
            return np.zeros(0, dtype=np.int64)
        return step_positions(np.asarray(x, float), self.step_threshold)

    def _n_sub(self, th) -> int:
        """RK4 substeps for ``h ρ ≤ 0.5``, ``ρ`` = :meth:`stiffness` at ``θ``.

        RK4 is stable up to ``h ρ ≈ 2.8`` on the negative real axis; 0.5 leaves room
        for the parameters to move during the fit (re-checked at the optimum,
        :func:`fit_output_error`) and keeps the integration error orders of magnitude
        below the sensor noise (measured on the default 60 s ident log against 8x the
        substeps, benchmarks/bench_output_error.py: ``ω₁`` max 1.4e-8 rad/s against a
        tachometer std of 0.26 rad/s; ``δ`` rms 1.9e-7 rad, max 3.9e-6 rad at the
        smooth-sign transitions of the steering friction; the parameter estimates
        agreed to 5 digits with 143 substeps).
        """
        return _substeps(self.stiffness(th), self.logs[0].dt)

    def stiffness(self, th) -> float:
        """Largest modulus [1/s] of the eigenvalues of the rates' Jacobian ``∂f/∂x``
        over the samples of the logs, at the measured state and with the sliding speed
        set to 0 (where the smooth-sign friction is steepest)."""
        th = np.asarray(th, float)
        rho = 0.0
        for q, lg in enumerate(self.logs):
            volt = self.mp[1] > 0
            if self.side == "drive":
                u = lg.voltage_d if volt else lg.tau_d
                cur = lg.current_d if lg.current_d is not None else np.zeros(u.size)
                x = np.column_stack([lg.omega, cur])
                in1, in2, side, iv = lg.delta, lg.delta_dot, 0, 0
            else:
                u = lg.voltage_s if volt else lg.tau_s
                cur = lg.current_s if lg.current_s is not None else np.zeros(u.size)
                x = np.column_stack([lg.delta, lg.delta_dot, cur])
                in1, in2, side, iv = self.omega1[q], lg.delta, 1, 1
            for still in (False, True):
                xs = x.copy()
                if still:
                    xs[:, iv] = 0.0
                A = _jacobian_stack(
                    side, th, self.eps, self.geom, np.ascontiguousarray(u, dtype=float),
                    np.ascontiguousarray(in1, dtype=float), np.ascontiguousarray(in2, dtype=float),
                    np.ascontiguousarray(xs), self.mp,
                )  # fmt: skip
                ok = np.all(np.isfinite(A), axis=(1, 2))
                if ok.any():
                    rho = max(rho, float(np.max(np.abs(np.linalg.eigvals(A[ok])))))
        return rho

    def theta(self, z: np.ndarray) -> np.ndarray:
        p = len(self.names)
        return np.where(self.signed, z[:p] * self.scale, np.exp(z[:p]) * self.scale)

    def pack(self, theta0, x0s) -> np.ndarray:
        th = np.asarray(theta0, float)
        z = np.where(self.signed, th / self.scale, np.log(np.maximum(th, 1e-300) / self.scale))
        return np.concatenate([z, *x0s])

    def simulate(self, z: np.ndarray, dense: list | None = None) -> list[np.ndarray]:
        """Simulated outputs per log; ``dense`` (a list) receives per log the dense input
        samples of :func:`simulate_drive` (ω₁) or :func:`simulate_steer` (δ, δ̇), NaN
        where not simulated."""
        th = self.theta(z)
        self.last_current = [None] * len(self.logs)
        p, out, off = len(self.names), [], 0
        for q, (lg, (st, sp)) in enumerate(zip(self.logs, self.segs, strict=True)):
            ns = st.size
            x0 = z[p + off : p + off + self.n_state * ns]
            off += self.n_state * ns
            volt = self.mp[1] > 0
            if self.side == "drive":
                u = lg.voltage_d if volt else lg.tau_d
                i0 = lg.current_d[st] if lg.current_d is not None else np.zeros(ns)
                cur = np.full(u.size, np.nan)
                q1 = np.full((u.size if dense is not None else 1, self.n_sub + 1, 2), np.nan)
                y = simulate_drive(
                    th, self.eps, self.geom, u, lg.delta, lg.delta_dot, lg.dt,
                    self.n_sub, st, sp, x0.copy(), self.mp, np.ascontiguousarray(i0), cur,
                    self.lin, q1, self.delta_q[q], self._geometry(q),
                )  # fmt: skip
                self.last_current[q] = cur
                if dense is not None:
                    dense.append(q1)
            else:
                u = lg.voltage_s if volt else lg.tau_s
                i0 = lg.current_s[st] if lg.current_s is not None else np.zeros(ns)
                q4 = np.full((u.size if dense is not None else 1, self.n_sub + 1, 4), np.nan)
                y = simulate_steer(
                    th, th[8] if th.size == 9 else self.eps, u, self.omega1_q[q], lg.dt,
                    self.n_sub, st, sp,
                    x0[:ns].copy(), x0[ns:].copy(), self.mp, np.ascontiguousarray(i0),
                    self.lin, q4,
                )  # fmt: skip
                if dense is not None:
                    dense.append(q4)
            out.append(y)
        return out

    def measured(self) -> list[np.ndarray]:
        return [lg.omega_raw if self.side == "drive" else lg.delta_raw for lg in self.logs]

    def residual(self, z: np.ndarray) -> np.ndarray:
        """Whitened residuals of the samples inside segments, segment after segment."""
        res = []
        sims = self.simulate(z)
        for q, (y, ym, (st, sp)) in enumerate(zip(sims, self.measured(), self.segs, strict=True)):
            r = y - ym
            rc = self.last_current[q] - self.logs[q].current_d if self.n_out == 2 else None
            for s0, s1 in zip(st, sp, strict=True):
                rs = r[s0:s1]
                if self.side == "drive":
                    std, a = self.noise
                    e = np.empty_like(rs)
                    e[0] = rs[0] / std
                    # innovation spread: std times that of the unit-variance AR(1)
                    e[1:] = (rs[1:] - a * rs[:-1]) / (std * math.sqrt(ar1_k2(a, 1.0)))
                else:
                    e = rs / self.noise[0]
                res.append(e)
                if rc is not None:  # the current: a white-noise view of ω₁ via the back-EMF
                    res.append(rc[s0:s1] / self.current_std[q])
        out = np.concatenate(res)
        return np.where(np.isfinite(out), out, 1e6)  # a diverged step costs, not crashes

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """Exact Jacobian of :meth:`residual` from the forward sensitivities of the RK4
        recursion (:func:`simulate_sens`), one compiled pass per log.

        Columns: ``∂e/∂z`` with ``∂θ/∂z = θ`` (log-parameters) or the scale (signed),
        then each segment's initial state (non-zero on that segment's rows only). The
        whitening filter of :meth:`residual` is applied to the sensitivity rows.
        """
        th = self.theta(z)
        p, n0 = len(self.names), self.n_state
        dth = np.where(self.signed, self.scale, th)
        n_rows = self.n_out * sum(int(np.sum(sp - st)) for st, sp in self.segs)
        J = np.zeros((n_rows, z.size))
        off, row0 = p, 0
        for q, (lg, (st, sp)) in enumerate(zip(self.logs, self.segs, strict=True)):
            ns = st.size
            x0 = z[off : off + n0 * ns].reshape(n0, ns).T.copy()
            D = self._sensitivities(q, lg, th, st, sp, x0)
            for j, (s0, s1) in enumerate(zip(st, sp, strict=True)):
                n = int(s1 - s0)
                for o in range(self.n_out):
                    W = D[s0:s1, o, :]
                    if o == 1:  # the drive current, white
                        W = W / self.current_std[q]
                    elif self.side == "drive":
                        std, a = self.noise
                        W = np.vstack(
                            [W[:1] / std, (W[1:] - a * W[:-1]) / math.sqrt(ar1_k2(a, std * std))]
                        )
                    else:
                        W = W / self.noise[0]
                    J[row0 : row0 + n, :p] = W[:, :p] * dth
                    J[row0 : row0 + n, off + j + ns * np.arange(n0)] = W[:, p:]
                    row0 += n
            off += n0 * ns
        return np.where(np.isfinite(J), J, 0.0)

    def _sensitivities(self, q, lg, th, st, sp, x0) -> np.ndarray:
        """``D`` of :func:`simulate_sens` for log ``q``, shape (N, 2, p + n_state)."""
        volt = self.mp[1] > 0
        if self.side == "drive":
            side, u, in1, in2 = 0, lg.voltage_d if volt else lg.tau_d, lg.delta, lg.delta_dot
            cur = lg.current_d
        else:
            side, u, in1, in2 = 1, lg.voltage_s if volt else lg.tau_s, self.omega1[q], lg.delta
            cur = lg.current_s
        i0 = np.ascontiguousarray(cur[st] if cur is not None else np.zeros(st.size), dtype=float)
        Y = np.full((u.size, 2), np.nan)
        D = np.zeros((u.size, 2, th.size + self.n_state))
        simulate_sens(
            side, th, self.eps, self.geom, np.ascontiguousarray(u, dtype=float),
            np.ascontiguousarray(in1, dtype=float), np.ascontiguousarray(in2, dtype=float),
            lg.dt, self.n_sub, st, sp, x0, self.mp, i0, Y, D, self.lin,
            self.omega1_q[q] if self.side == "steer" else self.delta_q[q],
            self._geometry(q) if self.side == "drive" else _NO_GEO,
        )  # fmt: skip
        return D

    def _geometry(self, q: int) -> np.ndarray:
        """:func:`drive_geometry` of log ``q`` for the current ``n_sub`` and ``δ, δ̇``
        input, kept until either changes (``delta_q`` is replaced, not edited in place,
        by :func:`_input_jacobian`)."""
        cache = self.__dict__.setdefault("_geo_cache", {})
        key = (self.n_sub, self.delta_q[q])
        hit = cache.get(q)
        if hit is None or hit[0] != key[0] or hit[1] is not key[1]:
            lg = self.logs[q]
            geo = drive_geometry(
                np.ascontiguousarray(lg.delta, dtype=float),
                np.ascontiguousarray(lg.delta_dot, dtype=float),
                self.delta_q[q], lg.dt, self.n_sub, self.geom,
            )  # fmt: skip
            hit = cache[q] = (key[0], key[1], geo)
        return hit[2]

    def jacobian_fd(self, z: np.ndarray, step: float = 1e-6) -> np.ndarray:
        """Forward-difference Jacobian, the segments' initial states perturbed together.

        A segment's initial state moves that segment's residuals only, so one
        simulation per state component (not per segment) gives all of their columns:
        ``p + n_state`` simulations instead of ``p + n_state × segments``.
        """
        f0 = self.residual(z)
        p = len(self.names)
        J = np.zeros((f0.size, z.size))
        for i in range(p):
            h = step * max(1.0, abs(z[i]))
            zi = z.copy()
            zi[i] += h
            J[:, i] = (self.residual(zi) - f0) / h
        row_seg = _segment_groups(self)
        off, seg0, row0 = p, 0, 0
        for st, sp in self.segs:
            ns, nrow = st.size, self.n_out * int(np.sum(sp - st))
            rows = np.arange(row0, row0 + nrow)
            seg = row_seg[rows] - seg0
            for c in range(self.n_state):
                cols = off + c * ns + np.arange(ns)
                h = step * np.maximum(1.0, np.abs(z[cols]))
                zc = z.copy()
                zc[cols] += h
                d = self.residual(zc) - f0
                J[rows, cols[seg]] = d[rows] / h[seg]
            off += self.n_state * ns
            seg0 += ns
            row0 += nrow
        return J


def _initial_states(side, logs, segs) -> list[np.ndarray]:
    x0s = []
    for lg, (st, _) in zip(logs, segs, strict=True):
        if side == "drive":
            x0s.append(lg.omega[st].astype(float))
        else:
            x0s.append(np.concatenate([lg.delta[st], lg.delta_dot[st]]).astype(float))
    return x0s


def _bounds(problem: _Problem, n_total: int, shape_bounds) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the packed unknowns: log-parameters within [1e-6, 1e3] × start, the
    Stribeck shapes within the declared ``shape_bounds`` (as the equation error)."""
    p = len(problem.names)
    lo, hi = np.full(n_total, -np.inf), np.full(n_total, np.inf)
    lo[:p] = np.where(problem.signed, -np.inf, _LOG_FLOOR)
    hi[:p] = np.where(problem.signed, np.inf, _LOG_CEIL)
    for i, n in enumerate(problem.names):
        if shape_bounds and n in shape_bounds:
            b0, b1 = shape_bounds[n]
            lo[i] = math.log(b0 / problem.scale[i])
            hi[i] = math.log(b1 / problem.scale[i])
    return lo, hi


def _segment_groups(problem: _Problem) -> np.ndarray:
    """Segment number of every residual row (both outputs of a segment share it)."""
    g, k = [], 0
    for st, sp in problem.segs:
        for s0, s1 in zip(st, sp, strict=True):
            g.append(np.full(problem.n_out * (s1 - s0), k))
            k += 1
    return np.concatenate(g)


def _project_states(J: np.ndarray, p: int, groups) -> np.ndarray:
    """The first ``p`` columns of ``J = [J_θ, J_x]`` with the nuisance block profiled out.

    ``J_θ`` is projected on the orthogonal complement of ``J_x`` *per segment* (each
    segment's initial state acts on that segment only): ``J̃_θᵀ J̃_θ`` is the Schur
    complement of ``JᵀJ``.
    """
    Jt = J[:, :p].copy()
    Jx = J[:, p:]
    for gid in np.unique(groups):
        rows = groups == gid
        cols = np.nonzero(np.any(Jx[rows] != 0.0, axis=0))[0]
        if cols.size:
            X = Jx[np.ix_(rows, cols)]
            coef, *_ = np.linalg.lstsq(X, Jt[rows], rcond=None)
            Jt[rows] -= X @ coef
    return Jt


def _pinv_info(B: np.ndarray):
    """Pseudo-inverse of the information ``B`` and the mask of its null eigen-directions."""
    lam, V = np.linalg.eigh(0.5 * (B + B.T))
    null = lam <= _NULL_RTOL * max(float(lam.max()), 1e-300)
    Vk = V[:, ~null] / np.sqrt(lam[~null])
    return Vk @ Vk.T, V, null


def _profile_cov(J: np.ndarray, e: np.ndarray, p: int, groups, max_lag: int, Jm=None, cov_m=None):
    """Sandwich covariance of the first ``p`` unknowns with the rest profiled out.

    ``B⁻¹ S B⁻¹`` with ``B = J̃_θᵀ J̃_θ`` (:func:`_project_states`) and the Newey–West
    ``S``. With ``Jm`` (rows × q: the residual's derivatives with respect to fixed
    inputs of the model, the motor's ``R, L, K_b, K_m``) and their covariance
    ``cov_m`` (q × q), the estimate's first-order response ``G = −B⁻¹ J̃_θᵀ J̃_m``
    (implicit function theorem at the optimum) adds ``G cov_m Gᵀ``: the motor model's
    own uncertainty, which no residual shows.
    """
    from carfuse.ident.vehicle import _hac_meat  # one Newey–West estimator

    Jt = _project_states(J, p, groups)
    B = Jt.T @ Jt
    Binv, V, null = _pinv_info(B)
    S, L = _hac_meat(Jt, e, groups, max_lag)
    C = Binv @ S @ Binv
    if Jm is not None and cov_m is not None:
        Jmt = _project_states(np.hstack([Jm, J[:, p:]]), Jm.shape[1], groups)
        G = -Binv @ (Jt.T @ Jmt)
        C = C + G @ cov_m @ G.T
    # a direction the log does not inform at all has infinite, not zero, variance
    for k in np.nonzero(null)[0]:
        bad = np.abs(V[:, k]) >= 1e-3
        C[np.ix_(bad, bad)] = np.inf
    return C, B, L


def _fisher_directions(cov_log: np.ndarray, names, rse_max: float) -> list[dict]:
    """Eigen-directions of the relative covariance, least determined first.

    Parameters in a null direction of the Fisher matrix carry an infinite variance
    (:func:`_profile_cov`): they are reported together as one undetermined combination
    (relative standard error None: none is finite), and the eigen-analysis runs on the
    others.
    """
    C = 0.5 * (cov_log + cov_log.T)
    finite = np.all(np.isfinite(C), axis=1)
    out = []
    if not finite.all():
        idx = np.flatnonzero(~finite)
        w = round(1.0 / math.sqrt(idx.size), 3)
        # None: no finite standard error (JSON has no infinity)
        out.append({"rel_std_error": None, "combination": {names[i]: w for i in idx},
                    "determined": False})  # fmt: skip
    keep = np.flatnonzero(finite)
    if keep.size == 0:
        return out
    lam, vec = np.linalg.eigh(C[np.ix_(keep, keep)])
    for k in np.argsort(-lam):
        v = vec[:, k] / np.linalg.norm(vec[:, k])
        v = v * np.sign(v[np.argmax(np.abs(v))])
        comb = {
            names[keep[i]]: round(float(v[i]), 3)
            for i in np.argsort(-np.abs(v))
            if abs(v[i]) >= 0.1
        }
        rel = float(math.sqrt(max(lam[k], 0.0)))
        out.append({"rel_std_error": rel, "combination": comb, "determined": rel <= rse_max})
    return out


def _positive_start(theta0, names) -> np.ndarray:
    """``theta0`` with each non-positive entry of a positive parameter replaced.

    By 10 % of its magnitude (1e-6 at 0), so that the log-parametrised fit can start.
    """
    th0 = np.array(theta0, dtype=float)
    for i, n in enumerate(names):
        if n not in _SIGNED and not th0[i] > 0:
            th0[i] = 0.1 * abs(th0[i]) if th0[i] != 0 else 1e-6
    return th0


def _errors(prob, th, cov, names, bound):
    """Standard errors, 95 % intervals and relative covariance of the output-error estimate.

    Positive parameters are fitted as logarithms (their intervals are asymmetric), the
    signed ones (``c_sa``) scaled; an estimate at a bound gets an infinite standard error.

    Parameters
    ----------
    prob : _Problem
    th : ndarray, shape (p,)
        Estimate.
    cov : ndarray, shape (p, p)
        Covariance of the fitted (log or scaled) coordinates.
    names : sequence of str
    bound : list of str
        Parameters at a bound.

    Returns
    -------
    se : ndarray, shape (p,)
    ci : ndarray, shape (p, 2)
    cov_rel : ndarray, shape (p, p)
        Covariance of the relative errors (the signed rows rescaled by ``1/|θ|``).
    """
    se_z = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    se = np.where(prob.signed, se_z * prob.scale, se_z * th)
    ci = np.where(
        prob.signed[:, None],
        np.column_stack([th - 1.96 * se, th + 1.96 * se]),
        np.column_stack([th * np.exp(-1.96 * se_z), th * np.exp(1.96 * se_z)]),
    )
    for n in bound:
        se[names.index(n)] = np.inf
    # the signed c_sa's relative error is se/|θ|: rescale its row/column for the eigen-test
    rel = np.where(prob.signed, prob.scale / np.maximum(np.abs(th), 1e-300), 1.0)
    return se, ci, cov * np.outer(rel, rel)


def _motor_jacobian(prob: _Problem, z: np.ndarray, f0: np.ndarray) -> np.ndarray | None:
    """``∂e/∂(R, L, K_b, K_m)`` of the motor driving the simulation, central differences
    (relative step 1e-5); None in torque-input mode (no motor in the model)."""
    if prob.mp[1] <= 0:
        return None
    mp0 = prob.mp.copy()
    J = np.zeros((f0.size, 4))
    for i in range(4):
        h = 1e-5 * mp0[i]
        prob.mp = mp0.copy()
        prob.mp[i] = mp0[i] + h
        fp = prob.residual(z)
        prob.mp[i] = mp0[i] - h
        J[:, i] = (fp - prob.residual(z)) / (2 * h)
    prob.mp = mp0
    return J


def motor_electrics_cov(model: Mapping) -> np.ndarray | None:
    """Covariance (4, 4) of ``(R, L, K_b, K_m)`` of a motor-ID model [SI].

    The delta method through :func:`carfuse.ident.motor.physical_parameters` (the one
    map from the coefficients of (10) to the physical parameters) with the model's
    coefficient covariance; the declared facts are those the model marks
    ``declared`` (and ``K_m = K_b`` where it says so). None when the model lacks the
    coefficients, their covariance or a parameter.
    """
    from carfuse.ident.motor import physical_parameters

    names, coefs = model.get("coefficient_names"), model.get("coefficients")
    cov, phys = model.get("covariance"), (model.get("physical") or {}).get("parameters")
    if not (names and coefs and cov is not None and phys):
        return None
    status = {k: str((phys.get(k) or {}).get("status", "")) for k in phys}
    known = {
        k: phys[k]["value"]
        for k in ("R", "L", "J", "K_f", "K_m", "K_b")
        if status.get(k) == "declared"
    }
    if any("K_m = K_b" in v for v in status.values()):
        known["K_m_equals_K_b"] = True
    theta = np.array([float(coefs[n]) for n in names])
    structure = model.get("structure", "second_order")
    G = np.zeros((4, theta.size))
    for j in range(theta.size):
        h = 1e-6 * max(abs(theta[j]), 1e-12)
        vals = []
        for sgn in (1.0, -1.0):
            t = theta.copy()
            t[j] += sgn * h
            par = physical_parameters(dict(zip(names, t, strict=True)), None, structure, known)[
                "parameters"
            ]
            vals.append([par[k]["value"] for k in ("R", "L", "K_b", "K_m")])
        if any(v is None for row in vals for v in row):
            return None
        G[:, j] = (np.array(vals[0]) - np.array(vals[1])) / (2 * h)
    return G @ np.asarray(cov, float) @ G.T


#: Stop when a step lowers the cost by less than this fraction of the residual variance
#: ``σ̂² = 2F/n``: near the optimum such a step moves the estimate by
#: ``sqrt(2 × 1e-3) ≈ 0.045`` standard errors (Mahalanobis), far inside its interval.
#: Measured on the default ident log: 15 instead of 24 drive Jacobians, every ρ within
#: 0.02 standard errors of the tightly converged (ftol 1e-10) estimate.
_FTOL_VAR = 1e-3


def _solve(prob: _Problem, z0, lo, hi, max_nfev: int, warm=None):
    """Bounded Gauss–Newton (``trf``) on the whitened residual, analytic Jacobian.

    ``warm``: what is known at a point (a previous :func:`_solve` result, whose
    ``fun`` and ``jac`` are at its ``x``; or a :class:`_Known`): reused for the first
    evaluation there instead of simulating again (the same numbers), only when the
    point is bit-identical.
    """
    n = prob.n_out * sum(int(np.sum(sp - st)) for st, sp in prob.segs)
    fun, jac = prob.residual, prob.jacobian
    if warm is not None:
        fun = _reuse_at(warm.x, warm.fun, fun)
        if warm.jac is not None:
            jac = _reuse_at(warm.x, warm.jac, jac)
    return least_squares(
        fun, z0, jac=jac, bounds=(lo, hi), method="trf",
        x_scale="jac", max_nfev=max_nfev, xtol=1e-10, ftol=2.0 * _FTOL_VAR / n, gtol=1e-10,
    )  # fmt: skip


@dataclass
class _Known:
    """The residual ``fun`` (and the Jacobian ``jac``, or None) already computed at ``x``."""

    x: np.ndarray
    fun: np.ndarray
    jac: np.ndarray | None


def _reuse_at(z_known: np.ndarray, value: np.ndarray, f):
    """``f``, except that its first call at exactly ``z_known`` returns a copy of ``value``."""
    pending = [True]

    def g(z, *args):
        if pending[0] and np.array_equal(z, z_known):
            pending[0] = False
            return np.array(value, dtype=float, copy=True)
        return f(z, *args)

    return g


#: Friction-shape starts tried besides the equation error's: ``(V_s, α)`` at these
#: fractions of their declared bounds on a log scale (the geometric centre, and V_s at
#: the lower quarter). Why: from the equation error's shape the fit stalled in a local
#: minimum on 3 robots of the seed-1 family (bench_ident_family.py): robot 0's drive
#: (V_s at its upper bound, c_d +80 %, F_k +124 %, z ≈ 40), robots 4 and 7's steering
#: (V_s_s ≈ 1 m against 0.12–0.16, F_v_s → 0, F_k_s +122–152 %).
_SHAPE_STARTS = ((0.5, 0.5), (0.25, 0.5))
#: Evaluations of each start before the lowest cost is continued.
_START_NFEV = 10


def _multi_start(prob: _Problem, z0, lo, hi, max_nfev: int, r0=None):
    """:func:`_solve` from ``z0`` and from the shape starts :data:`_SHAPE_STARTS` (the
    other unknowns as in ``z0``); the lowest cost after :data:`_START_NFEV` evaluations
    is continued to convergence (deterministic). ``r0``: the residual at ``z0`` when
    known (reused, not simulated again)."""
    known = None if r0 is None else _Known(z0, r0, None)
    vs = [i for i, n in enumerate(prob.names) if n.startswith("Vs_")]
    al = [i for i, n in enumerate(prob.names) if n.startswith("alpha_")]
    idx = vs[:1] + al[:1]
    if len(idx) < 2 or not np.all(np.isfinite(np.r_[lo[idx], hi[idx]])):
        return _solve(prob, z0, lo, hi, max_nfev, known)
    starts = [z0]
    for fr in _SHAPE_STARTS:
        z = z0.copy()
        z[idx] = lo[idx] + np.asarray(fr) * (hi[idx] - lo[idx])
        starts.append(z)
    best = min(
        (_solve(prob, z, lo, hi, _START_NFEV, known if i == 0 else None)
         for i, z in enumerate(starts)),
        key=lambda r: r.cost,
    )  # fmt: skip
    return best if best.status != 0 else _solve(prob, best.x, lo, hi, max_nfev, warm=best)


def _input_response(prob: _Problem, z: np.ndarray, cov_log: np.ndarray) -> list:
    """The simulated inputs of the other row type: their response to the parameters'
    uncertainty, per log (drive: ``ω₁``; steering: ``δ, δ̇``).

    For each eigen-direction ``v_k`` (variance ``λ_k``) of the log-parameters'
    covariance (the finite block; a parameter at a bound is left out), the change of
    the simulated input at the samples for a one-σ move ``±√λ_k v_k`` (central
    difference, the segments' initial states held; 0 where not simulated). The other
    row type's input then has covariance ``Σ_k d_k d_kᵀ`` (:func:`_input_jacobian`).
    Why: without it the steering's intervals took the simulated ω₁ as exact, and
    ``c_sa`` (which sees it through ``c_sa ω₁|ω₁|``) missed the truth at errors below
    0.01 % (robots 2 and 8 of the seed-1 family, bench_ident_family.py: z = 5.1 and
    6.5); the same for the drive's ``m, J_d`` through ``δ, δ̇``.

    Returns
    -------
    list of list of ndarray
        ``[direction][log]`` arrays of shape (N, 1) [rad/s] or (N, 2) [rad, rad/s].
    """
    ok = np.isfinite(np.diag(cov_log))
    if not ok.any():
        return []
    C = cov_log[np.ix_(ok, ok)]
    lam, V = np.linalg.eigh(np.where(np.isfinite(C), C, 0.0))
    out = []
    for k in np.nonzero(lam > 0)[0]:
        dz = np.zeros_like(z)
        dz[np.nonzero(ok)[0]] = math.sqrt(lam[k]) * V[:, k]
        qp, qm = [], []
        prob.simulate(z + dz, qp)
        prob.simulate(z - dz, qm)
        out.append(
            [
                np.nan_to_num(0.5 * (a[:, 0, 0::2] - b[:, 0, 0::2]))
                for a, b in zip(qp, qm, strict=True)
            ]
        )
    return out


def _input_jacobian(prob: _Problem, z: np.ndarray, dirs: Sequence) -> np.ndarray:
    """``∂e/∂c_k`` for the dense input (steering: ω₁; drive: ``δ, δ̇``) moved by
    ``c_k d_k`` (``d_k`` of :func:`_input_response`, chord between samples), central
    differences at ``c = ±1``; ``c`` has unit covariance."""
    attr = "omega1_q" if prob.side == "steer" else "delta_q"
    q0 = getattr(prob, attr)
    cols = []
    for d in dirs:
        dq = [
            _dense_or_linear(np.full(q.shape, np.nan), list(x.T), lg.dt)
            for q, x, lg in zip(q0, d, prob.logs, strict=True)
        ]
        setattr(prob, attr, [q + e for q, e in zip(q0, dq, strict=True)])
        fp = prob.residual(z)
        setattr(prob, attr, [q - e for q, e in zip(q0, dq, strict=True)])
        cols.append(0.5 * (fp - prob.residual(z)))
    setattr(prob, attr, q0)
    return np.column_stack(cols)


def _external_inputs(prob: _Problem, sol, motor_cov, input_dirs):
    """The residual's Jacobian and covariance of the model's fixed inputs, for
    :func:`_profile_cov`: the motor's ``R, L, K_b, K_m`` (``motor_cov``) and the
    simulated input of the other row type (``input_dirs``, unit variance each);
    ``(None, None)`` without any."""
    blocks, covs = [], []
    Jm = _motor_jacobian(prob, sol.x, sol.fun) if motor_cov is not None else None
    if Jm is not None:
        blocks.append(Jm)
        covs.append(np.asarray(motor_cov, float))
    usable = prob.side == "steer" or prob.delta_q[0].shape[0] > 1  # a dense input
    if input_dirs and usable:
        blocks.append(_input_jacobian(prob, sol.x, input_dirs))
        covs.append(np.eye(len(input_dirs)))
    if not blocks:
        return None, None
    return np.hstack(blocks), block_diag(*covs)


def _fit_info(prob: _Problem, sol, cost0: float, groups, seg: int, lag: int, std: float, a: float):
    """The ``info`` dict of an :class:`OutputErrorFit` (cost, iterations, set-up)."""
    return {
        "cost_start": cost0,
        "cost": float(sol.cost),
        "nfev": int(sol.nfev),
        "status": int(sol.status),
        "segments": int(groups.max() + 1),
        "segment_samples": seg,
        "substeps": prob.n_sub,
        "residual_rms_whitened": float(np.sqrt(np.mean(sol.fun**2))),
        "hac_lag_samples": int(lag),
        "noise_std": std,
        "noise_ar1_pole": a,
        "input": "voltage (armature current simulated)" if prob.mp[1] > 0 else "torque",
        "outputs": ["omega1", "current"]
        if prob.n_out == 2
        else ["omega1" if prob.side == "drive" else "delta"],
    }


def fit_output_error(
    side: str,
    logs: Sequence,
    theta0: Sequence[float],
    eps: float,
    geometry: Mapping[str, float],
    *,
    noise_std: float,
    noise_corr_time_s: float = 0.0,
    segment_s: float = 4.0,
    max_nfev: int = 60,
    rse_max: float = 0.05 / 3.0,
    hac_max_lag_s: float = 2.0,
    motor: Sequence[float] | None = None,
    shape_bounds: Mapping[str, Sequence[float]] | None = None,
    omega1: Sequence[np.ndarray] | None = None,
    step_threshold: float | None = 10.0,
    motor_cov: np.ndarray | None = None,
    input_hold: str = "zoh",
    input_dirs: Sequence | None = None,
    delta_dense: Sequence[np.ndarray] | None = None,
    input_response: bool = True,
) -> OutputErrorFit:
    """Output-error fit of one row type (module docstring).

    Parameters
    ----------
    side : {"drive", "steer"}
    logs : sequence of :class:`carfuse.ident.vehicle.PreparedLog`
        Aligned logs with reconstructed states and torques, one sample interval.
    theta0 : sequence of float
        Start (the equation-error estimate) in :data:`OE_DRIVE` / :data:`OE_STEER`
        order; a non-positive entry of a positive parameter is replaced by 10 % of its
        magnitude (or 1e-6) so the fit can start.
    eps : float
        Smooth-sign width of that side (``eps_d`` [m/s] or ``eps_s`` [rad/s]).
    geometry : mapping
        ``r, L, a, b`` [m].
    noise_std : float
        Tachometer error std [rad/s] (drive) or potentiometer white std [rad] (steer).
    noise_corr_time_s : float
        Tachometer error correlation time [s] (drive; 0: white).
    segment_s : float
        Multiple-shooting segment length [s].
    max_nfev : int
        Cap on the Jacobian evaluations of the Gauss–Newton (``trf``) iteration.
    rse_max : float
        Relative standard error below which a parameter / combination is determined.
    hac_max_lag_s : float
        Newey–West lag cap [s].
    motor : sequence of float, optional
        ``(R, L, K_b, K_m, n)`` of the side's motor: with it (and the logs' voltages)
        the armature current (10) is simulated from the voltage, so the motor's
        back-EMF damping is part of the model instead of hidden in a sampled current
        (the steering's electrical damping is ~8x its friction, and its 26 ms mode is
        not resolved by 100 Hz current samples).
    shape_bounds : mapping, optional
        ``name -> (low, high)`` of the Stribeck shapes (``VehicleIdSettings``).
    omega1 : sequence of ndarray, optional
        Steering only: the wheel rate driving the self-aligning moment, per log
        (the drive fit's simulated ``ω₁``: the tachometer's error would enter
        ``c_sa ω₁|ω₁|`` and leave a mrad-level steering error otherwise).
    step_threshold : float or None
        Input steps (first differences above this many robust stds) start a new
        shooting segment (:func:`_segments`); None: no step nodes.
    motor_cov : ndarray, shape (4, 4), optional
        Covariance of the motor's ``(R, L, K_b, K_m)`` (:func:`motor_electrics_cov`):
        propagated into the intervals (:func:`_profile_cov`) when the voltage drives
        the simulation. Why: on the default robot the steering parameters are
        determined ~100x better than the motor's ``K_m/R`` (the torque scale), so
        without it their intervals missed the truth by the motor-ID error.
    input_hold : {"zoh", "linear"}
        How the logged voltage is taken between samples (:data:`INPUT_HOLDS`).
    input_dirs : sequence, optional
        The uncertainty of the simulated input (``omega1``; ``delta_dense``): the
        other fit's ``OutputErrorFit.input_dirs``, propagated into the intervals like
        ``motor_cov`` (:func:`_input_jacobian`).
    delta_dense : sequence of ndarray, optional
        Drive only: per log, ``δ, δ̇`` between samples from a steering fit
        (:func:`_steer_dense`) instead of the reconstruction linear between samples.
    input_response : bool
        Compute ``input_dirs`` (:func:`_input_response`, two simulations per
        parameter direction); False when no other fit will use them (the result's
        ``input_dirs`` is then None).

    Returns
    -------
    OutputErrorFit
    """
    if side not in ("drive", "steer"):
        raise ValueError(f"side must be 'drive' or 'steer', got {side!r}")
    names = OE_DRIVE if side == "drive" else OE_STEER
    if side == "steer" and len(theta0) == len(names) + 1:
        names = (*names, "eps_s")
    th0 = _positive_start(theta0, names)
    dt = logs[0].dt
    a = math.exp(-dt / noise_corr_time_s) if noise_corr_time_s > 0 else 0.0
    std = max(float(noise_std), 1e-6)
    geom = [float(geometry[k]) for k in ("r", "L", "a", "b")]
    seg = max(int(round(segment_s / dt)), 10)
    prob = _Problem(
        side, list(logs), th0, eps, geom, (std, a), seg, motor, omega1, step_threshold,
        input_hold, delta_dense,
    )  # fmt: skip
    z0 = prob.pack(th0, _initial_states(side, prob.logs, prob.segs))
    lo, hi = _bounds(prob, z0.size, shape_bounds)
    z0 = np.clip(z0, lo + 1e-9, hi - 1e-9)
    r0 = prob.residual(z0)
    cost0 = 0.5 * float(np.sum(r0**2))
    sol = _multi_start(prob, z0, lo, hi, max_nfev, r0)
    if _substeps(prob.stiffness(prob.theta(sol.x)), dt, 1.0) > prob.n_sub:
        # the optimum is stiffer than the start: h ρ > 1 there; refit with h ρ ≤ 0.5
        prob.n_sub = prob._n_sub(prob.theta(sol.x))
        sol = _solve(prob, sol.x, lo, hi, max_nfev)
    p = len(names)
    groups = _segment_groups(prob)
    Jm, cov_m = _external_inputs(prob, sol, motor_cov, input_dirs)
    cov, B, lag = _profile_cov(
        sol.jac, sol.fun, p, groups, max(1, int(hac_max_lag_s / dt)), Jm, cov_m
    )
    th = prob.theta(sol.x)
    zt = sol.x[:p]
    bound = [
        n
        for i, n in enumerate(names)
        if not prob.signed[i] and (zt[i] - lo[i] < 1e-3 or hi[i] - zt[i] < 1e-3)
    ]
    se, ci, cov_rel = _errors(prob, th, cov, names, bound)
    info = _fit_info(prob, sol, cost0, groups, seg, lag, std, a)
    dense = []
    dirs = _input_response(prob, sol.x, cov_rel) if input_response else None
    return OutputErrorFit(
        names=names,
        estimate=th,
        cov_log=cov_rel,
        std_error=se,
        ci95=ci,
        at_bound=bound,
        fisher_eig=_fisher_directions(cov_rel, list(names), rse_max),
        info=info,
        simulated=prob.simulate(sol.x, dense),
        measured=prob.measured(),
        dense=dense,
        input_dirs=dirs,
    )


# --------------------------------------------------------------------------- into the result


def _start(result: Mapping, names: Sequence[str]) -> list[float]:
    out = []
    for n in names:
        group = "rho" if n in result["rho"] else "shape"
        out.append(float(result[group][n]["estimate"]))
    for fs, fk in (("Fs_d", "Fk_d"), ("Fs_s", "Fk_s")):
        # a peak the equation error reduced away (Fs = Fk) restarts just above Fk, so
        # that the shape (V_s, α) is not flat at the start
        if fs in names and result["rho"][fs].get("reduced_to") and fk in names:
            out[list(names).index(fs)] = 1.2 * out[list(names).index(fk)]
    return out


def _shape_at_bound(name: str, at_bound: Sequence[str]) -> list[str]:
    """The friction shape parameters at a bound that the peak ``name`` (``Fs_*``) is
    conditional on (empty for any other parameter).

    The peak ``Fs`` is the height of the Stribeck curve whose width and form are
    ``(V_s, α)``: with either at a bound the optimum is no stationary point in it, and
    the interval of ``Fs`` (from the local quadratic model of the cost) is that of the
    height of a curve of the wrong shape. Measured (bench_ident_family.py with
    benchmarks/overlays/ident_lowspeed.yaml, robot 3): ``V_s,d`` at its upper bound
    1 m/s (truth 0.025), ``F_v,d`` driven to 0, and ``F_s,d`` reported identified at
    −21 % with z = −19.6.
    """
    if not name.startswith("Fs_"):
        return []
    sfx = name[3:]
    return [n for n in (f"Vs_{sfx}", f"alpha_{sfx}") if n in at_bound]


def _entry(fit: OutputErrorFit, i: int, unit: str, rse_max: float) -> dict:
    est, se = float(fit.estimate[i]), float(fit.std_error[i])
    rse = se / abs(est) if est != 0 and math.isfinite(se) else math.inf
    n = fit.names[i]
    shape_bound = _shape_at_bound(n, fit.at_bound)
    out = {
        "estimate": est,
        "std_error": se if math.isfinite(se) else None,
        "ci95": [float(fit.ci95[i, 0]), float(fit.ci95[i, 1])] if math.isfinite(se) else None,
        "rel_std_error": rse if math.isfinite(rse) else None,
        "unit": unit,
        "identified": bool(rse <= rse_max and n not in fit.at_bound and not shape_bound),
        "at_bound": n in fit.at_bound,
        "method": "output_error",
    }
    if shape_bound:
        out["conditional_on_bound"] = shape_bound
    return out


def _fill_segments(fit: OutputErrorFit, prepared: Sequence) -> list[np.ndarray]:
    """The drive fit's simulated ω₁ per log as the steering's dense input (:func:`_hermite`).

    At every RK4 substep point of the drive simulation, so that the steering model sees
    ω₁ between samples as the drive model has it, not a chord: linear between samples
    it was off by 0.016–0.048 rad/s on the seed-1 family (bench_ident_family.py), an
    error of ``2 Δω₁/ω₁`` in the self-aligning moment ``c_sa ω₁|ω₁|``. Where the
    drive was not simulated (between segments, NaN) the sampled ω₁ (the simulated one,
    else the reconstruction) linear between samples.
    """
    return [
        _dense_or_linear(q, [np.where(np.isfinite(y), y, lg.omega)], lg.dt)
        for y, q, lg in zip(fit.simulated, fit.dense, prepared, strict=True)
    ]


def _side_motor_cov(motors, side: str) -> np.ndarray | None:
    """:func:`motor_electrics_cov` of the side's motor-ID model (None if not a model dict)."""
    m = (motors or {}).get(side, (motors or {}).get("steering") if side == "steer" else None)
    return motor_electrics_cov(m) if isinstance(m, Mapping) else None


def _natural_cov(fit: OutputErrorFit) -> np.ndarray:
    """Covariance of θ from that of the relative (log) coordinates."""
    d = np.abs(fit.estimate)
    C = fit.cov_log * np.outer(d, d)
    for n in fit.at_bound:
        i = fit.names.index(n)
        C[i, :] = C[:, i] = 0.0
        C[i, i] = np.inf
    return C


def _inertia_floor(start: list, names, side: str, motors) -> None:
    """Raise the start of the side's inertia (``J_d``, ``J_s``) to the motor rotor
    reflected through the gear, ``n² J``, where the equation error left it below.

    The axis carries at least the rotor (the wheel, gear and shaft add to it), so a
    start below is impossible; from the 10 %-of-magnitude replacement of a negative
    equation-error ``J_s`` (:func:`_positive_start`) the steering fit stalled 60x below
    the truth, at the RK4 substep cap (robot 0 of the seed-1 family,
    bench_ident_family.py: J_s −82 %, c_sa −0.46 %, z −3.8). No motor ``J``: no change.
    """
    key = "J_d" if side == "drive" else "J_s"
    m = (motors or {}).get(side) or (motors or {}).get("steering" if side == "steer" else "")
    if key not in names or m is None:
        return
    get = m.get if isinstance(m, Mapping) else (lambda k: getattr(m, k, None))
    phys = (get("physical") or {}).get("parameters") or {} if isinstance(m, Mapping) else {}
    J = (phys.get("J") or {}).get("value") if isinstance(phys.get("J"), Mapping) else get("J")
    n = get("gear_ratio")
    if J is None or n is None or not (float(J) > 0 and float(n) > 0):
        return
    i = list(names).index(key)
    start[i] = max(float(start[i]), float(n) ** 2 * float(J))


def _side_fitter(result, prepared, vehicle, s, motors, noise):
    """``fit(side, start=None, **inputs) -> (OutputErrorFit, names)``
    with the settings ``s`` (start: the equation error's, :func:`_start`; ``last``:
    no later fit uses this one's ``input_dirs``, so they are not computed)."""
    from carfuse.ident.vehicle import motor_electrics

    def fit(side, start=None, omega1=None, input_dirs=None, delta_dense=None, last=False):
        names = OE_DRIVE if side == "drive" else OE_STEER
        eps = vehicle.eps_d if side == "drive" else vehicle.eps_s
        use_voltage = getattr(s, f"oe_voltage_input_{side}")
        start = list(start) if start is not None else _start(result, names)
        _inertia_floor(start, names, side, motors)
        bounds = dict(s.shape_bounds)
        if side == "steer" and s.oe_fit_eps_steer:
            names = (*names, "eps_s")
            start = start if len(start) == len(names) else [*start, eps]
            bounds["eps_s"] = (eps / 30.0, eps * 30.0)
        f = fit_output_error(
            side, prepared, start, eps, result["geometry"],
            noise_std=noise[side],
            noise_corr_time_s=s.noise_corr_time_tachometer_s if side == "drive" else 0.0,
            segment_s=s.oe_segment_s, max_nfev=s.oe_max_nfev, rse_max=s.rse_max,
            hac_max_lag_s=s.hac_max_lag_s,
            motor=motor_electrics(motors, side) if motors is not None and use_voltage else None,
            motor_cov=_side_motor_cov(motors, side) if use_voltage else None,
            shape_bounds=bounds, omega1=omega1, step_threshold=s.step_threshold,
            input_hold=s.oe_input_hold, input_dirs=input_dirs, delta_dense=delta_dense,
            input_response=not last,
        )  # fmt: skip
        return f, names

    return fit


def _steer_dense(fit: OutputErrorFit, prepared: Sequence) -> list[np.ndarray]:
    """The steering fit's simulated ``δ, δ̇`` per log as the drive's dense input.

    The drive model sees the steering through ``N₅(δ)`` and ``N₆(δ) ω₁ δ̇`` (5), the
    only terms that separate ``m`` from ``J_d``; ``δ̇`` moves on the steering's fast
    mode (tens of ms) after each step, which the reconstruction between samples
    misses. Where the steering was not simulated, the reconstruction, linear.
    Measured (robot 9 of the seed-1 family, bench_ident_family.py): m +0.32 % (z 5.9),
    J_d −0.31 % (z −5.3) with the reconstruction; −0.04 %, +0.06 % with this. The
    kernels simulate each segment's last interval too (up to the next segment's start)
    for these dense inputs: filled with the chord there instead, the step intervals
    (where the steering transient starts) gave m −0.65 % (z −13).
    """
    return [
        _dense_or_linear(q, [lg.delta, lg.delta_dot], lg.dt)
        for q, lg in zip(fit.dense, prepared, strict=True)
    ]


def refine_result(
    result: dict, prepared: Sequence, vehicle, s, motors=None, traces: list | None = None
) -> dict:
    """Replace the equation-error estimates of ``result`` by the output-error ones.

    ``result`` is the dict of :func:`carfuse.ident.vehicle.identify_vehicle` (modified in
    place and returned): ``rho``/``shape`` entries get the output-error estimate,
    standard error, 95 % interval and ``identified`` flag (the equation-error values
    move to ``least_squares``); ``covariance``/``correlation`` become the output-error
    ones; ``identifiability`` gets the new ``identified``/``not_identified`` lists, the
    Fisher eigen-directions (``determined_combinations``,
    ``undetermined_combinations``) and ``output_error`` (fit information per row type).
    ``traces``, when a list, receives per log the measured and simulated ``ω₁`` and
    ``δ`` (:func:`_traces`) for the identification figures.
    """
    from carfuse.ident.vehicle import RHO_UNITS, SHAPE_UNITS

    names_all = list(result["parameter_names"])
    cov = np.array(
        [[np.nan if v is None else v for v in row] for row in result["covariance"]], float
    )
    result["least_squares"] = {
        g: {n: dict(e) for n, e in result[g].items()} for g in ("rho", "shape")
    }
    oe_info, determined, undetermined, at_bound = {}, [], [], []
    noise = {
        "drive": (
            float(s.noise_std_tachometer)
            if s.noise_std_tachometer is not None
            else float(np.mean([lg.noise_std_tach for lg in prepared]))
        ),
        "steer": float(np.mean([lg.noise_std_pot for lg in prepared])),
    }
    fit_side = _side_fitter(result, prepared, vehicle, s, motors, noise)
    drive_fit, drive_names = fit_side("drive")
    steer_fit, steer_names = fit_side(
        "steer", omega1=_fill_segments(drive_fit, prepared), input_dirs=drive_fit.input_dirs
    )
    # the drive again, with δ, δ̇ between samples from the steering simulation, from its
    # first optimum (a parameter at its bound from the equation error's start again)
    ee = _start(result, OE_DRIVE)
    restart = [
        ee[i] if n in drive_fit.at_bound else float(drive_fit.estimate[i])
        for i, n in enumerate(OE_DRIVE)
    ]
    drive_fit, drive_names = fit_side(
        "drive",
        start=restart,
        delta_dense=_steer_dense(steer_fit, prepared),
        input_dirs=steer_fit.input_dirs,
        last=True,  # no fit after this one uses its input_dirs
    )
    for side, fit, names in (("drive", drive_fit, drive_names), ("steer", steer_fit, steer_names)):
        for i, n in enumerate(names):
            group, units = ("rho", RHO_UNITS) if n in result["rho"] else ("shape", SHAPE_UNITS)
            extra = {k: v for k, v in result[group][n].items() if k in ("bounds",)}
            unit = units.get(n, "rad/s")  # eps_s
            result[group][n] = {**_entry(fit, i, unit, s.rse_max), **extra}
            if n == "eps_s":
                result[group][n]["known"] = False
        idx = [names_all.index(n) for n in names if n in names_all]
        keep = [i for i, n in enumerate(names) if n in names_all]
        sub = _natural_cov(fit)[np.ix_(keep, keep)]
        cov[idx, :] = 0.0
        cov[:, idx] = 0.0
        cov[np.ix_(idx, idx)] = sub
        for d in fit.fisher_eig:
            (determined if d["determined"] else undetermined).append({"row_type": side, **d})
        at_bound += fit.at_bound
        oe_info[side] = {**fit.info, "at_bound": list(fit.at_bound)}
    _write_identifiability(result, cov, names_all, determined, undetermined, at_bound, oe_info)
    result["identifiability"]["warnings"] += _stribeck_hints(result, prepared, drive_fit)
    per_log = _traces(prepared, drive_fit, steer_fit)
    if traces is not None:
        traces.extend(per_log)
    for lg_info, tr in zip(result.get("logs", []), per_log, strict=False):
        lg_info["output_error_fit_percent_omega"] = tr["fit_percent_omega"]
        lg_info["output_error_fit_percent_delta"] = tr["fit_percent_delta"]
    return result


#: A Stribeck peak is seen where the sliding speed is below this many ``V_s``: there
#: ``e^{-(v/V_s)^α}`` is above ``e^{-3^α}`` (0.05 at α = 1); above it the peak has
#: decayed into the Coulomb level.
STRIBECK_SPEEDS = 3.0


def _stribeck_hints(result: Mapping, prepared: Sequence, drive: OutputErrorFit) -> list[str]:
    """What to log when a row type's Stribeck peak (``Fs, Vs, alpha``) is not identified.

    The peak is seen only at sliding speeds ``|v| < 3 V_s``; the hint gives the time the
    logs spent there (drive: the output-error simulated ``r ω₁``, the reconstruction
    outside the segments; steering: the reconstructed ``δ̇``). Measured on the default
    robot (bench_ident_seeds.py): an ident log that crosses zero speed only in
    transients left ``Fs_d`` +33 % (relative standard error 47 %, correlation −0.99 with
    the shape); a second log of slow holds both ways determined it to 0.07 %.
    """
    out = []
    r = float(result["geometry"]["r"])
    for side, sfx, unit in (("drive", "d", "m/s"), ("steer", "s", "rad/s")):
        names = (f"Fs_{sfx}", f"Vs_{sfx}", f"alpha_{sfx}")
        entries = [result["rho"].get(n) or result["shape"].get(n) for n in names]
        if all(e.get("identified") for e in entries) or entries[0].get("reduced_to"):
            continue
        vs = float(entries[1]["estimate"])
        if side == "drive":
            speeds = [
                r * np.where(np.isfinite(y), y, lg.omega)
                for y, lg in zip(drive.simulated, prepared, strict=True)
            ]
        else:
            speeds = [lg.delta_dot for lg in prepared]
        slow = sum(float(np.sum(np.abs(v) < STRIBECK_SPEEDS * vs)) * lg.dt
                   for v, lg in zip(speeds, prepared, strict=True))  # fmt: skip
        total = sum(float(lg.t[-1] - lg.t[0]) for lg in prepared)
        out.append(
            f"the {side} Stribeck peak ({', '.join(names)}) is not identified: the logs spend "
            f"{slow:.1f} s of {total:.1f} s below {STRIBECK_SPEEDS:g} V_s = "
            f"{STRIBECK_SPEEDS * vs:.3g} {unit}; a log holding the {side} at slow speeds in "
            "both directions determines it"
        )
    return out


def _traces(prepared, drive: OutputErrorFit, steer: OutputErrorFit) -> list[dict]:
    """Per log: ``t``, measured/simulated ``omega1`` and ``delta`` and their fit %.

    The simulated traces are those of the multiple-shooting fit (each segment from
    its fitted initial state; samples outside every segment are NaN and not scored).
    """
    from carfuse.ident.vehicle import fit_percent

    out = []
    for q, lg in enumerate(prepared):
        tr = {"name": lg.name, "t": lg.t, "reference": "measured"}
        for key, label, fit in (("omega", "omega1", drive), ("delta", "delta", steer)):
            y, ym = fit.simulated[q], fit.measured[q]
            ok = np.isfinite(y)
            tr[f"{label}_reference"], tr[f"{label}_simulated"] = ym, y
            tr[f"fit_percent_{key}"] = fit_percent(ym[ok], y[ok]) if ok.sum() > 2 else float("nan")
        out.append(tr)
    return out


def _write_identifiability(result, cov, names, determined, undetermined, at_bound, oe_info):
    from carfuse.ident.vehicle import _nan_to_none

    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(se, se)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    np.fill_diagonal(corr, 1.0)
    result["covariance"] = _nan_to_none(cov)
    result["correlation"] = _nan_to_none(corr)
    ident = result["identifiability"]
    entries = {**result["rho"], **{n: result["shape"][n] for n in names if n in result["shape"]}}
    identified = [n for n in names if entries[n].get("identified")]
    ident["least_squares_identified"] = list(ident.get("identified", []))
    ident["identified"] = identified
    ident["not_identified"] = [n for n in names if n not in identified]
    ident["at_bound"] = sorted(set(ident.get("at_bound", [])) | set(at_bound), key=names.index)
    ident["rel_std_errors"] = {n: entries[n].get("rel_std_error") for n in names}
    ident["determined_combinations"] = determined
    ident["undetermined_combinations"] = undetermined
    ident["output_error"] = oe_info
    ident["method"] = "output_error (multiple shooting, AR(1) tachometer noise), from LS start"
    ident["warnings"] = [w for w in ident.get("warnings", []) if not w.startswith("not identified")]
    if ident["not_identified"]:
        parts = []
        for n in ident["not_identified"]:
            e = entries[n]
            why = (
                "at a bound"
                if e.get("at_bound")
                else f"its shape {e['conditional_on_bound']} at a bound"
                if e.get("conditional_on_bound")
                else f"rel. std error {e.get('rel_std_error')}"
            )
            parts.append(f"{n} ({why})")
        ident["warnings"].append(
            f"not identified to a relative standard error <= {ident['rse_max']:.3g} "
            "(output error): " + "; ".join(parts)
        )
