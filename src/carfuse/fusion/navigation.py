r"""Navigation from each sensor alone: odometry (1)–(3), accelerometer (21), compass.

Each position source integrates its sensors' samples (period T = 0.048 s):

* **odometry** (dead reckoning): :math:`\dot θ_o = r ω_m \sin δ_m/(a+b)` (3), then
  :math:`\dot X_o, \dot Y_o` of (1)–(2) with :math:`θ_o`;
* **accelerometer** mechanisation (21): :math:`\dot V_a = R(θ_c)\, a_{mf}`,
  :math:`\dot X_a = V_a` with the compass heading :math:`θ_c`;
* **compass**: :math:`θ_c`, unwrapped.

Integration. The notes (``measured-here.md``) found that Euler at 48 ms leaves 0.01
rad and 0.16 m of pure integration error, and that whatever integration error is
left is an error no term of the error model (49) carries (it shows in the NEES). The
default ``method="spline"`` makes it negligible instead of modelling it: each sampled
input is interpolated by a not-a-knot cubic spline, the rates are evaluated on a grid
``n_sub`` times finer and integrated by the exact antiderivative of the cubic spline
through them. Both are fourth-order, so for a smooth trajectory the error is
:math:`O(T^4)` (measured in the tests: below 1e-5 m / 1e-6 rad on the 20 s paper-like run
where trapezoid leaves ~1e-3 m). The sensor noise is integrated essentially as by the
trapezoidal rule (a spline's integral is the trapezoid's plus end corrections), which
is what the continuous error model assumes. ``"trapezoid"`` and ``"euler"`` on the
samples are available for comparison.

What is left on the default ``paper`` scenario (measured with every sensor noise
switched off, so the navigation error against the truth is pure integration error,
issue 17): the odometry 2.8e-4 m and 1.2e-4 rad at most with the tachometer
interpolated linearly (``tach_model: ar1_linear``; 3.9e-6 m, 1.6e-6 rad with the
spline), the accelerometer mechanisation a velocity error of 1.7e-4 m/s acquired in the
first second (the slope breaks of the drive voltage's fade-in, where the spline through
the samples overshoots) and hence 2.9e-3 m in X_a after 20 s (the trapezoid: 7.5e-4
m/s, 7.0e-4 m). Against the filter's standard deviations on that run (δθ_o 5e-4 to
1.4e-3 rad, δV about 1e-3 m/s) these are 0.1–0.25 σ: not what makes the Monte-Carlo
NEES leave its band (see :mod:`carfuse.fusion.montecarlo`).

Gaps. All signals are put on the time grid of one signal (``tachometer`` by default)
by linear interpolation over their valid samples; a grid point is a *gap* of a
signal when its sample there, or a sample bracketing it, is NaN (the log policy's
mark of a hole), or when it lies more than half a sample period outside the
signal's span (:func:`bracket_gaps`). The navigation integrates through gaps (with
the interpolated inputs); the filter takes no measurement that depends on a gapped
sample.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from carfuse.fusion.errors import FusionInputError
from carfuse.fusion.leapfrog import leapfrog_mechanise
from carfuse.fusion.spline_integral import cumulative_spline_integral, spline_values
from carfuse.model.vehicle import VehicleParams, kinematic_factors, pose_rates

__all__ = [
    "NAV_SIGNALS",
    "NavSolution",
    "signal_arrays",
    "align_signals",
    "cumulative_integral",
    "dead_reckon_odometry",
    "mechanise_accelerometer",
    "compass_heading",
    "navigate",
    "gyro_heading",
    "gnss_on_grid",
    "navsat_to_local",
    "ACCEL_METHODS",
    "bracket_gaps",
    "wrap_angle",
]

#: Sensor signals the navigation needs.
NAV_SIGNALS = ("accel_x", "accel_y", "tachometer", "potentiometer", "compass")
_METHODS = ("spline", "trapezoid", "euler")
#: Schemes of the accelerometer mechanisation: the odometry's, or the leapfrog whose
#: error model is exact (:mod:`carfuse.fusion.leapfrog`).
ACCEL_METHODS = (*_METHODS, "leapfrog")


def wrap_angle(a):
    """Wrap an angle [rad] to [−π, π)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def signal_arrays(signals: Mapping[str, pd.DataFrame], name: str) -> tuple[np.ndarray, np.ndarray]:
    """``t`` and ``value`` of one signal as float arrays (validates the signal).

    Raises
    ------
    FusionInputError
        If the signal is missing, lacks ``t``/``value``, or ``t`` is not finite and
        strictly increasing.
    """
    if name not in signals:
        raise FusionInputError(
            f"signals: '{name}' is required by the fusion; got {sorted(signals)}"
        )
    s = signals[name]
    try:
        t = np.asarray(s["t"], dtype=float).reshape(-1)
        v = np.asarray(s["value"], dtype=float).reshape(-1)
    except (KeyError, TypeError, ValueError) as exc:
        raise FusionInputError(
            f"signal '{name}': needs numeric columns 't' and 'value' ({exc})"
        ) from exc
    if t.size != v.size:
        raise FusionInputError(f"signal '{name}': t has {t.size} samples, value {v.size}")
    if t.size < 2:
        raise FusionInputError(f"signal '{name}': needs at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise FusionInputError(f"signal '{name}': 't' must be finite and strictly increasing")
    return t, v


def bracket_gaps(ts: np.ndarray, vs: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Grid points inside a gap of a signal: a bracketing sample is missing, shape (N,).

    A gap of a recorded log is a NaN sample (the log policy marks every hole longer
    than ``gap_factor`` median intervals so, :func:`carfuse.logs.mark_gaps`). A grid
    point is in the gap when the signal's sample at it, or one of the two samples
    bracketing it, is NaN, or when it lies more than half a median interval outside
    the signal's span. Unlike a nearest-sample distance this does not flag a signal
    that is merely sampled at other instants (another clock, another rate): on the
    F1TENTH logs the nearest-sample rule flagged 9-25 % of the grid for the IMU and
    30-35 % for the steering command, and the filters dropped 40 % of their updates.
    """
    ts = np.asarray(ts, float)
    ok = np.isfinite(np.asarray(vs, float))
    n = ts.size
    i = np.searchsorted(ts, grid, side="left")
    ic = np.clip(i, 0, n - 1)
    exact = (i < n) & (ts[ic] == grid)
    lo, hi = np.clip(i - 1, 0, n - 1), ic
    gap = np.where(exact, ~ok[ic], ~ok[lo] | ~ok[hi])
    half = 0.5 * float(np.median(np.diff(ts))) if n > 1 else 0.0
    return gap | (grid < ts[0] - half) | (grid > ts[-1] + half)


def _to_grid(ts: np.ndarray, vs: np.ndarray, grid: np.ndarray, name: str):
    ok = np.isfinite(vs)
    if ok.sum() < 2:
        raise FusionInputError(f"signal '{name}': fewer than 2 finite samples")
    same = ts.size == grid.size and np.array_equal(ts, grid)
    if same:
        vals = vs.copy()
        gap = ~ok
        if gap.any():
            vals[gap] = np.interp(grid[gap], ts[ok], vs[ok])
        return vals, gap
    return np.interp(grid, ts[ok], vs[ok]), bracket_gaps(ts, vs, grid)


def align_signals(
    signals: Mapping[str, pd.DataFrame],
    names: tuple[str, ...] = NAV_SIGNALS,
    grid_signal: str = "tachometer",
    unwrap: tuple[str, ...] = ("compass",),
) -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Put signals on the time grid of ``grid_signal``.

    Parameters
    ----------
    signals : mapping of DataFrame
        Contracts signals (columns ``t``, ``value``).
    names : tuple of str
        Signals to align.
    grid_signal : str
        The signal whose sample times form the grid.
    unwrap : tuple of str
        Angle signals unwrapped before interpolation.

    Returns
    -------
    t : ndarray, shape (N,)
        Grid [s].
    values : dict of ndarray, shape (N,)
        Aligned values (gaps filled by linear interpolation).
    gaps : dict of ndarray of bool, shape (N,)
        True where the signal had no valid sample near the grid point.
    """
    grid, _ = signal_arrays(signals, grid_signal)
    values, gaps = {}, {}
    for n in names:
        ts, vs = signal_arrays(signals, n)
        if n in unwrap:
            ok = np.isfinite(vs)
            vs = vs.copy()
            vs[ok] = np.unwrap(vs[ok])
        values[n], gaps[n] = _to_grid(ts, vs, grid, n)
    return grid, values, gaps


def _fine_grid(t: np.ndarray, n_sub: int) -> np.ndarray:
    frac = np.arange(n_sub) / n_sub
    tf = (t[:-1, None] + np.diff(t)[:, None] * frac[None, :]).reshape(-1)
    return np.append(tf, t[-1])


def cumulative_integral(t: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Cumulative integral of samples ``f(t)`` by the not-a-knot cubic spline through them.

    Returns an array of the shape of ``f``, starting at 0. Fourth-order accurate
    for smooth ``f``. Computed by :func:`carfuse.fusion.spline_integral.
    cumulative_spline_integral` (the spline's own arithmetic, compiled: bit-identical to
    ``CubicSpline(t, f).antiderivative()(t)``), or by scipy where that does not apply
    (a non-finite sample).
    """
    if t.size < 4:
        return np.concatenate([[0.0], np.cumsum(0.5 * np.diff(t) * (f[1:] + f[:-1]))])
    out = cumulative_spline_integral(t, f)  # the same, compiled (bit-identical)
    if out is not None:
        return out - 0.0
    c = CubicSpline(t, f).antiderivative().c  # (K, N − 1, ...): interval i from t_i
    # its values at the breakpoints, as PPoly.__call__ computes them (each t_i in
    # interval i, t_{N−1} at the end of the last): the same sums in the same order,
    # bit-identical, without the interval search (issue 18)
    head = _ppoly_value(c, 0.0)
    tail = _ppoly_value(c[:, -1:], t[-1] - t[-2])
    return np.concatenate([head, tail]) - 0.0


def _ppoly_value(c: np.ndarray, s) -> np.ndarray:
    """Σ_k c[K−1−k] sᵏ summed as scipy's ``PPoly`` evaluates one point (``res += c z``,
    ``z *= s``, low order first); ``c`` of shape (K, ...), ``s`` the offset in the
    interval."""
    K = c.shape[0]
    res, z = 0.0, 1.0
    for kp in range(K):
        res = res + c[K - kp - 1] * z * 1.0
        if kp < K - 1:
            z = z * s
    return res


def _check_method(method: str, n_sub: int) -> None:
    if method not in _METHODS:
        raise FusionInputError(f"navigation method must be one of {_METHODS}, got {method!r}")
    if int(n_sub) < 1:
        raise FusionInputError(f"navigation n_sub must be >= 1, got {n_sub!r}")


def _interp_inputs(t, arrays, n_sub):
    tf = _fine_grid(t, n_sub)
    if t.size < 4:
        return tf, [np.interp(tf, t, a) for a in arrays]
    return tf, [_spline_at(t, a, tf) for a in arrays]


def _spline_at(t: np.ndarray, f: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``CubicSpline(t, f)(x)``: compiled where :func:`carfuse.fusion.spline_integral.
    spline_values` applies (bit-identical, issue 18), else scipy's."""
    out = spline_values(t, f, x)
    return CubicSpline(t, f)(x) if out is None else out


def _interp_columns(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """``np.interp(x, xp, fp)``, column by column when ``fp`` is 2-D (samples × runs)."""
    if fp.ndim == 1:
        return np.interp(x, xp, fp)
    return np.column_stack([np.interp(x, xp, fp[:, j]) for j in range(fp.shape[1])])


def dead_reckon_odometry(
    t,
    omega,
    delta,
    vehicle: VehicleParams,
    pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
    method: str = "spline",
    n_sub: int = 8,
    omega_interp: str = "spline",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Odometry dead reckoning (1)–(3) from tachometer ω [rad/s] and potentiometer δ [rad].

    Parameters
    ----------
    t : array_like, shape (N,)
    omega, delta : array_like, shape (N,) or (N, R)
        (N, R) with ``method="spline"``: R runs on one grid at once (as R calls, to
        the last bit).
    vehicle : VehicleParams
    pose0 : (X₀ [m], Y₀ [m], θ₀ [rad])
    method : {"spline", "trapezoid", "euler"}
    n_sub : int
        Sub-steps per sample interval for ``spline``.
    omega_interp : {"spline", "linear"}
        Interpolation of the tachometer between its samples for ``spline`` (δ is always
        spline-interpolated). ``linear`` makes the tachometer's error enter exactly as
        the AR(1)-between-samples model of :func:`carfuse.fusion.cdkf.run_cdkf`
        (``odometry_model="ar1_linear"``) assumes; a spline through the rough AR(1)
        samples integrates them with weights that depend on all samples, which no
        causal error model reproduces. The price on the true ω is an O(T²) error
        (∫(ω − ω_lin) = −T²/12 [ω'] + O(T⁴) on the heading; measured on the noise-free
        20 s test run: 5e-4 m and 1e-4 rad, as the trapezoid, against 1e-8 m for
        ``spline``).

    Returns
    -------
    X_o, Y_o, θ_o : ndarray, shape (N,)
    """
    _check_method(method, n_sub)
    if omega_interp not in ("spline", "linear"):
        raise FusionInputError(
            f"navigation omega_interp must be 'spline' or 'linear', got {omega_interp!r}"
        )
    t = np.asarray(t, float)
    w = np.asarray(omega, float)
    d = np.asarray(delta, float)
    x0, y0, th0 = (float(v) for v in pose0)
    if method == "spline":
        if omega_interp == "linear":
            tf, (df,) = _interp_inputs(t, (d,), n_sub)
            wf = _interp_columns(tf, t, w)
        else:
            tf, (wf, df) = _interp_inputs(t, (w, d), n_sub)
        _, _, hf, *_ = kinematic_factors(vehicle, df)
        thf = th0 + cumulative_integral(tf, vehicle.r * wf * hf)  # (3)
        xd, yd, _ = pose_rates(vehicle, thf, df, wf)  # (1)–(2)
        xf = x0 + cumulative_integral(tf, xd)
        yf = y0 + cumulative_integral(tf, yd)
        sl = slice(None, None, n_sub)
        return xf[sl], yf[sl], thf[sl]
    dt = np.diff(t)
    _, _, h, *_ = kinematic_factors(vehicle, d)
    thd = vehicle.r * w * h  # (3)
    if method == "euler":
        th = th0 + np.concatenate([[0.0], np.cumsum(dt * thd[:-1])])
        xd, yd, _ = pose_rates(vehicle, th, d, w)
        x = x0 + np.concatenate([[0.0], np.cumsum(dt * xd[:-1])])
        y = y0 + np.concatenate([[0.0], np.cumsum(dt * yd[:-1])])
        return x, y, th
    th = th0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (thd[1:] + thd[:-1]))])
    xd, yd, _ = pose_rates(vehicle, th, d, w)
    x = x0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (xd[1:] + xd[:-1]))])
    y = y0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (yd[1:] + yd[:-1]))])
    return x, y, th


def mechanise_accelerometer(
    t,
    ax,
    ay,
    theta,
    pos0: tuple[float, float] = (0.0, 0.0),
    vel0: tuple[float, float] = (0.0, 0.0),
    method: str = "spline",
    n_sub: int = 8,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer mechanisation (21), (30)–(31) with a given heading.

    Parameters
    ----------
    t : array_like, shape (N,)
    ax, ay : array_like, shape (N,)
        Body-frame specific force (pre-filtered) [m/s²].
    theta : array_like, shape (N,)
        Heading used for the rotation (the compass's, unwrapped) [rad].
    pos0, vel0 : initial navigation-frame position [m] and velocity [m/s].
    method : {"spline", "trapezoid", "euler", "leapfrog"}
        ``leapfrog``: on the samples, each sample's noise entering once
        (:mod:`carfuse.fusion.leapfrog`); the velocity returned is then the staggered
        :math:`V_{k−½}`. The others: see :func:`dead_reckon_odometry`.
    n_sub : see :func:`dead_reckon_odometry` (unused by ``leapfrog``).

    Returns
    -------
    X_a, Y_a, V_xa, V_ya : ndarray, shape (N,)
    """
    if method == "leapfrog":
        t = np.asarray(t, float)
        axs, ays, th = (np.asarray(a, float) for a in (ax, ay, theta))
        c, s = np.cos(th), np.sin(th)
        return leapfrog_mechanise(t, c * axs - s * ays, s * axs + c * ays, pos0, vel0)  # (21)
    _check_method(method, n_sub)
    t = np.asarray(t, float)
    arrays = [np.asarray(a, float) for a in (ax, ay, theta)]
    if method == "spline":
        tf, (axf, ayf, thf) = _interp_inputs(t, arrays, n_sub)
    else:
        tf, (axf, ayf, thf) = t, arrays
    c, s = np.cos(thf), np.sin(thf)
    anx = c * axf - s * ayf  # (21)
    any_ = s * axf + c * ayf
    if method == "spline":
        vx = vel0[0] + cumulative_integral(tf, anx)
        vy = vel0[1] + cumulative_integral(tf, any_)
        xf = pos0[0] + cumulative_integral(tf, vx)
        yf = pos0[1] + cumulative_integral(tf, vy)
        sl = slice(None, None, n_sub)
        return xf[sl], yf[sl], vx[sl], vy[sl]
    dt = np.diff(tf)
    if method == "euler":
        vx = vel0[0] + np.concatenate([[0.0], np.cumsum(dt * anx[:-1])])
        vy = vel0[1] + np.concatenate([[0.0], np.cumsum(dt * any_[:-1])])
        x = pos0[0] + np.concatenate([[0.0], np.cumsum(dt * vx[:-1])])
        y = pos0[1] + np.concatenate([[0.0], np.cumsum(dt * vy[:-1])])
        return x, y, vx, vy

    def trap(f, f0):
        return f0 + np.concatenate([[0.0], np.cumsum(0.5 * dt * (f[1:] + f[:-1]))])

    vx, vy = trap(anx, vel0[0]), trap(any_, vel0[1])
    return trap(vx, pos0[0]), trap(vy, pos0[1]), vx, vy


def compass_heading(compass) -> np.ndarray:
    """Compass heading, unwrapped [rad]."""
    return np.unwrap(np.asarray(compass, dtype=float))


@dataclass
class NavSolution:
    """The three single-sensor navigation solutions on a common grid (all shape (N,)).

    Attributes
    ----------
    t : time grid [s]
    omega_m, delta_m : tachometer [rad/s], potentiometer [rad]
    ax_m, ay_m : (pre-filtered) accelerometer, body axes [m/s²]
    theta_c : compass heading, unwrapped [rad]
    x_o, y_o, theta_o : odometry pose [m, m, rad]
    x_a, y_a, vx_a, vy_a : accelerometer position [m] and velocity [m/s] (with
        ``accel_method == "leapfrog"`` the velocity is the staggered V_{k−½}, see
        :meth:`velocity_times`)
    gaps : signal name → bool mask of gapped samples
    meas_gap : bool mask (N, 3) of the measurements y₁, y₂, y₃ that are unavailable
    theta_g : gyro-integrated heading θ_g = θ₀ + ∫ω_z,m [rad], when the log has ``gyro_z``
    gnss : (X_g, Y_g, variance) on the grid, NaN except at the grid point nearest each
        fix, when the log has ``gnss_x``, ``gnss_y`` (local east/north [m]) and
        ``gnss_var`` [m²]
    """

    t: np.ndarray
    omega_m: np.ndarray
    delta_m: np.ndarray
    ax_m: np.ndarray
    ay_m: np.ndarray
    theta_c: np.ndarray
    x_o: np.ndarray
    y_o: np.ndarray
    theta_o: np.ndarray
    x_a: np.ndarray
    y_a: np.ndarray
    vx_a: np.ndarray
    vy_a: np.ndarray
    gaps: dict[str, np.ndarray] = field(default_factory=dict)
    meas_gap: np.ndarray | None = None
    theta_g: np.ndarray | None = None
    gnss: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    accel_method: str = "spline"

    def velocity_times(self) -> np.ndarray:
        """Times [s] the accelerometer velocity ``vx_a, vy_a`` refers to, shape (N,).

        The grid itself, except for the leapfrog: midpoints :math:`t_{k−½}` (and
        :math:`t_0` for the initial velocity); its ``V[k]`` is the velocity that moved
        X_a over :math:`[t_{k−1}, t_k]`, whose truth is the true position's secant.
        """
        if self.accel_method != "leapfrog":
            return self.t
        return np.concatenate([self.t[:1], 0.5 * (self.t[1:] + self.t[:-1])])

    def measurements(self) -> np.ndarray:
        """y = [X_o − X_a, Y_o − Y_a, θ_o − θ_c] (46)–(48), shape (N, 3), NaN at gaps."""
        y = np.column_stack(
            [self.x_o - self.x_a, self.y_o - self.y_a, wrap_angle(self.theta_o - self.theta_c)]
        )
        if self.meas_gap is not None:
            y[self.meas_gap] = np.nan
        return y


def navigate(
    signals: Mapping[str, pd.DataFrame],
    vehicle: VehicleParams,
    pose0: tuple[float, float, float] | None = None,
    vel0: tuple[float, float] | None = None,
    prefilter: Callable | None = None,
    method: str = "spline",
    n_sub: int = 8,
    grid_signal: str = "tachometer",
    omega_interp: str = "spline",
    accel_method: str | None = None,
) -> NavSolution:
    """Run the three single-sensor navigations on a log.

    Parameters
    ----------
    signals : mapping of DataFrame
        Needs ``accel_x``, ``accel_y``, ``tachometer``, ``potentiometer``, ``compass``.
    vehicle : VehicleParams
    pose0 : (X₀, Y₀, θ₀), optional
        Initial pose of both position sources; default ``(0, 0, compass[0])``.
    vel0 : (V_x0, V_y0), optional
        Initial navigation-frame velocity of the mechanisation; default (0, 0) (start
        at rest).
    prefilter : callable, optional
        ``prefilter(t, ax, ay) -> (ax_f, ay_f)`` applied before the mechanisation
        (SPEC §5); ``None`` integrates the raw accelerometer.
    method, n_sub : integration (see the module docstring).
    grid_signal : str
        The signal whose sample times form the grid.
    omega_interp : {"spline", "linear"}
        Tachometer interpolation of the odometry (:func:`dead_reckon_odometry`).
    accel_method : str, optional
        Scheme of the accelerometer mechanisation (:data:`ACCEL_METHODS`); default
        ``method``.
    """
    accel_method = method if accel_method is None else accel_method
    if accel_method not in ACCEL_METHODS:
        raise FusionInputError(
            f"navigation accel_method must be one of {ACCEL_METHODS}, got {accel_method!r}"
        )
    t, v, gaps = align_signals(signals, NAV_SIGNALS, grid_signal)
    theta_c = v["compass"]
    if pose0 is None:
        pose0 = (0.0, 0.0, float(theta_c[0]))
    if vel0 is None:
        vel0 = (0.0, 0.0)
    ax, ay = v["accel_x"], v["accel_y"]
    if prefilter is not None:
        ax, ay = prefilter(t, ax, ay)
        ax, ay = np.asarray(ax, float), np.asarray(ay, float)
        if ax.shape != t.shape or ay.shape != t.shape:
            raise FusionInputError(
                f"prefilter returned shapes {ax.shape}, {ay.shape}; expected {t.shape}"
            )
    # keep the compass and the odometry on the same 2π branch as pose0's heading
    theta_c = theta_c - 2 * np.pi * np.round((theta_c[0] - pose0[2]) / (2 * np.pi))
    x_o, y_o, th_o = dead_reckon_odometry(
        t, v["tachometer"], v["potentiometer"], vehicle, pose0, method, n_sub, omega_interp
    )
    x_a, y_a, vx_a, vy_a = mechanise_accelerometer(
        t, ax, ay, theta_c, pose0[:2], vel0, accel_method, n_sub
    )
    g = {k: gaps[k] for k in NAV_SIGNALS}
    odo_gap = g["tachometer"] | g["potentiometer"]
    acc_gap = g["accel_x"] | g["accel_y"] | g["compass"]
    mg = np.column_stack([odo_gap | acc_gap, odo_gap | acc_gap, odo_gap | g["compass"]])
    theta_g = None
    if "gyro_z" in signals:
        _, vg, gg = align_signals(signals, ("gyro_z",), grid_signal, unwrap=())
        g["gyro_z"] = gg["gyro_z"]
        theta_g = pose0[2] + gyro_heading(t, vg["gyro_z"], method, n_sub)
    gnss = gnss_on_grid(signals, t) if "gnss_x" in signals else None
    return NavSolution(
        t=t,
        omega_m=v["tachometer"],
        delta_m=v["potentiometer"],
        ax_m=ax,
        ay_m=ay,
        theta_c=theta_c,
        x_o=x_o,
        y_o=y_o,
        theta_o=th_o,
        x_a=x_a,
        y_a=y_a,
        vx_a=vx_a,
        vy_a=vy_a,
        gaps=g,
        meas_gap=mg,
        theta_g=theta_g,
        gnss=gnss,
        accel_method=accel_method,
    )


def gnss_on_grid(signals: Mapping[str, pd.DataFrame], grid: np.ndarray):
    """GNSS fixes placed at the grid point nearest each fix (within half a grid step).

    Returns ``(x, y, var)`` of shape (N,), NaN where no fix falls (a fix is a
    measurement at its own instant, not a signal to interpolate); fixes outside the
    grid or with a non-finite value or variance are dropped.
    """
    t, x = signal_arrays(signals, "gnss_x")
    y = signal_arrays(signals, "gnss_y")[1]
    var = signal_arrays(signals, "gnss_var")[1]
    out = [np.full(grid.size, np.nan) for _ in range(3)]
    idx = np.clip(np.searchsorted(grid, t), 1, grid.size - 1)
    near = np.where(grid[idx] - t < t - grid[idx - 1], idx, idx - 1)
    half = 0.5 * float(np.median(np.diff(grid)))
    ok = (np.abs(grid[near] - t) <= half) & np.isfinite(x + y + var) & (var > 0)
    for o, v in zip(out, (x, y, var), strict=True):
        o[near[ok]] = v[ok]
    return tuple(out)


def navsat_to_local(lat_deg, lon_deg, lat0_deg: float, lon0_deg: float):
    """Latitude/longitude → local east/north [m] about (lat0, lon0) on the WGS-84 ellipsoid.

    Tangent-plane (equirectangular) form with the ellipsoid's meridian and prime-vertical
    radii at lat0: east = N cos φ₀ Δλ, north = M Δφ. Its error grows as d²/R: below
    1 cm within 5 km of the origin, far below a GNSS fix's.

    Examples
    --------
    >>> e, n = navsat_to_local(48.0 + 1e-3, 11.0 + 1e-3, 48.0, 11.0)
    >>> round(float(e), 1), round(float(n), 1)
    (74.6, 111.2)
    """
    a, f = 6378137.0, 1.0 / 298.257223563  # WGS-84
    e2 = f * (2.0 - f)
    p0 = np.radians(lat0_deg)
    w = 1.0 - e2 * np.sin(p0) ** 2
    Nr = a / np.sqrt(w)
    Mr = a * (1.0 - e2) / w**1.5
    east = Nr * np.cos(p0) * np.radians(np.asarray(lon_deg, float) - lon0_deg)
    north = Mr * np.radians(np.asarray(lat_deg, float) - lat0_deg)
    return east, north


def gyro_heading(t, rate, method: str = "spline", n_sub: int = 8) -> np.ndarray:
    """Heading change ∫ω_z,m dt from a yaw-rate gyro [rad], shape (N,), starting at 0.

    The same integration as the odometry's (3): the spline through the samples on a
    grid ``n_sub`` times finer for ``spline``, the samples otherwise.
    """
    _check_method(method, n_sub)
    t = np.asarray(t, float)
    w = np.asarray(rate, float)
    if method == "spline":
        tf, (wf,) = _interp_inputs(t, (w,), n_sub)
        return cumulative_integral(tf, wf)[::n_sub]
    dt = np.diff(t)
    inc = dt * w[:-1] if method == "euler" else 0.5 * dt * (w[1:] + w[:-1])
    return np.concatenate([[0.0], np.cumsum(inc)])
