r"""Closed-loop actuator models for robots without a motor bench (issue 16 item 3).

Most robots drive through a speed controller (a VESC, an ESC with a governor) and
steer with a servo: what a log holds is a *command* and the response, not a voltage
and a current. Two small output-error models cover that:

Drive train, command → wheel speed (:func:`fit_speed_loop`)
    The speed loop makes the set-point → speed map a low-order closed loop, whatever
    the motor inside it (which is why (10) fitted to such a log misses by percents):
    first order :math:`τ \dot v = K u(t − T_d) − v` or second order
    :math:`\ddot v + 2ζω_n \dot v + ω_n^2 v = ω_n^2 K u(t − T_d)`, with a dead time
    :math:`T_d ≥ 0` (transport, CAN/USB latency). Speed-loop aware: where the log
    shows the loop released (a zero set-point in more than :data:`RELEASE_SHARE` of
    the samples; a VESC then stops driving), the first-order model coasts,
    :math:`τ_c \dot v = −v`, with its own time constant ``tau_coast_s``.
    ``u`` is the command (a speed set-point [m/s], a duty cycle or a voltage), ``v``
    the measured speed [m/s] or wheel rate [rad/s].
Steering actuator, command → steering angle (:func:`fit_steering_actuator`)
    A position servo: :math:`\dot δ = \operatorname{clip}((g\,u(t − T_d) + o − δ)/τ, ±\dot δ_{max})`
    (gain ``g``, offset ``o`` [rad], first-order lag ``τ`` [s], rate limit
    :math:`\dot δ_{max}` [rad/s]). The angle is rarely measured; it is identified from
    a yaw-rate reference (gyro or pose) through the kinematics (3),
    :math:`\dot θ = r ω_1 h(δ) + b_g` (:func:`carfuse.model.vehicle.body_velocity`,
    ``b_g`` a constant gyro bias, estimated too), with the measured wheel rate ``ω₁``.
    With ``tyre="friction_limited"`` (the default) the kinematic rate is corrected
    for understeer and the friction limit
    (:func:`carfuse.model.vehicle.grip_limited_yaw_rate`: characteristic speed
    ``v_char_mps``, lateral-acceleration limit ``a_lat_max``): a car driven near its
    grip turns less than (3) says, and a constant servo gain fitted without it
    absorbs that speed-dependent shortfall (on the F1TENTH runs, 0.3–0.9 by speed).
    ``a_lat_max`` belongs to the surface, not the car: :func:`refit_surface`
    re-estimates it (and the gyro bias) on another log with the servo fixed.

Both are simulated on the log's uniform grid (commands held between samples, the
dead time by linear interpolation of the delayed command), fitted by
:func:`scipy.optimize.least_squares` with positive quantities as logarithms (a lag,
a rate limit, a delay are never negative), intervals from the Jacobian at the
optimum (sandwich with a Newey–West meat: the residuals are autocorrelated), and the
fit % NRMSE of (:func:`carfuse.ident.vehicle.fit_percent`) on any other log by
:func:`predict_speed_loop` / :func:`predict_yaw_rate`.

:func:`actuator_artifact` gives the JSON the fusion stage reads for a steering
command path (schema in ``docs/contracts.md``, kind ``actuator_models``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numba
import numpy as np
from scipy.optimize import least_squares

from carfuse.errors import CarfuseError

__all__ = [
    "ActuatorIdError",
    "fit_speed_loop",
    "predict_speed_loop",
    "fit_steering_actuator",
    "predict_yaw_rate",
    "refit_surface",
    "actuator_artifact",
]

SPEED_PARAMS = {1: ("K", "tau_s", "delay_s"), 2: ("K", "omega_n", "zeta", "delay_s")}
#: Share of exactly-zero commands above which a zero set-point is taken to release the
#: speed loop (the car coasts): teleoperated F1TENTH runs release it 10-30 % of the time.
RELEASE_SHARE = 0.05
STEER_PARAMS = ("gain", "offset_rad", "tau_s", "rate_limit_rad_s", "delay_s", "gyro_bias")
#: Tyre parameters of the friction-limited yaw model, with their boxes: the upper ends
#: (1 km/s, 1000 m/s^2) are the kinematic limit of (3), the lower ends far below any
#: car (a characteristic speed of 0.3 m/s, a friction coefficient of 0.05).
GRIP_PARAMS = {"v_char_mps": (0.3, 1e3), "a_lat_max": (0.5, 1e3)}
TYRES = ("kinematic", "friction_limited")
_LOG = {"tau_s", "omega_n", "zeta", "rate_limit_rad_s", "delay_s", "tau_coast_s"} | set(GRIP_PARAMS)


class ActuatorIdError(CarfuseError):
    """Unusable input for the closed-loop actuator identification (names the signal)."""


def _uniform(t, *signals, where: str):
    t = np.asarray(t, float)
    if t.size < 20 or np.any(np.diff(t) <= 0):
        raise ActuatorIdError(f"{where}: need >= 20 samples with increasing times")
    dt = float(np.median(np.diff(t)))
    grid = np.arange(t[0], t[-1], dt)
    out = []
    for x in signals:
        x = np.asarray(x, float)
        if x.shape != t.shape or not np.all(np.isfinite(x)):
            raise ActuatorIdError(f"{where}: signals must be finite and match t in length")
        out.append(np.interp(grid, t, x))
    return grid, dt, out


def _delayed(u: np.ndarray, dt: float, delay: float) -> np.ndarray:
    """``u(t − delay)`` on the grid (linear between samples, the first value before)."""
    k = np.arange(u.size) - delay / dt
    return np.interp(k, np.arange(u.size), u)


def _sim_speed(u, dt, v0, K, a1, a2, order, tau_coast=0.0, released=None):
    """First order: ``a1 = τ``; second: ``a1 = ω_n``, ``a2 = ζ``; command held per step.

    Both orders step by their exact zero-order-hold discretisation (the first order's
    exponential, the second order's 2×2 matrix exponential), so a stiff loop (a large
    ``ζ ω_n``) is as stable as a slow one. ``released`` (bool, shape (n,)) defaults
    to never released; the compiled kernel needs an array (numba types both branches).
    """
    if released is None:
        released = np.zeros(np.asarray(u).size, dtype=np.bool_)
    if order == 1:
        phi, gam = (
            np.array([[math.exp(-dt / a1), 0.0], [0.0, 1.0]]),
            np.array([1.0 - math.exp(-dt / a1), 0.0]),
        )
    else:
        phi, gam = _zoh_second_order(a1, a2, dt)
    ac = math.exp(-dt / tau_coast) if tau_coast > 0 else 0.0
    return _sim_speed_nb(
        np.asarray(u, float), float(v0), K, phi, gam, order, ac, tau_coast > 0, released
    )


def _zoh_second_order(wn: float, zeta: float, dt: float):
    """Φ (2×2) and Γ (2,) of ``x'' + 2ζω_n x' + ω_n² x = ω_n² w`` held over ``dt``."""
    from scipy.linalg import expm

    M = np.zeros((3, 3))
    M[0, 1] = 1.0
    M[1, 0], M[1, 1], M[1, 2] = -wn * wn, -2.0 * zeta * wn, wn * wn
    E = expm(M * dt)
    return np.ascontiguousarray(E[:2, :2]), np.ascontiguousarray(E[:2, 2])


@numba.njit(cache=True)
def _sim_speed_nb(u, v0, K, phi, gam, order, ac, coast, released):
    """The kernel of :func:`_sim_speed`: ``x_{k+1} = Φ x_k + Γ K u_k``.

    With ``coast`` (first order), samples where ``released[k]`` (the command releases
    the loop, e.g. a zero set-point on a VESC) decay by ``ac`` per step instead of
    tracking ``K u``.
    """
    n = u.size
    v = np.empty(n)
    v[0] = v0
    x, xd = v0, 0.0
    for k in range(n - 1):
        if order == 1 and coast and released[k]:
            x = ac * x
        else:
            w = K * u[k]
            x, xd = (
                phi[0, 0] * x + phi[0, 1] * xd + gam[0] * w,
                phi[1, 0] * x + phi[1, 1] * xd + gam[1] * w,
            )
        v[k + 1] = x
    return v


@numba.njit(cache=True)
def _sim_servo(u, dt, d0, gain, offset, tau, rate, n_sub):
    """δ of the rate-limited first-order servo, ``n_sub`` Euler-exact steps per sample."""
    n = u.size
    d = np.empty(n)
    d[0] = d0
    x = d0
    h = dt / n_sub
    a = math.exp(-h / tau)
    for k in range(n - 1):
        target = gain * u[k] + offset
        for _ in range(n_sub):
            step = (1.0 - a) * (target - x)  # exact first-order step ...
            lim = rate * h  # ... clipped by the rate limit
            if step > lim:
                step = lim
            elif step < -lim:
                step = -lim
            x += step
        d[k + 1] = x
    return d


def _unpack(names, z):
    return {n: (math.exp(v) if n in _LOG else v) for n, v in zip(names, z, strict=True)}


def _pack(names, p):
    return np.array([math.log(p[n]) if n in _LOG else p[n] for n in names], float)


def _intervals(sol, names, groups_dt: float) -> dict[str, dict]:
    """Sandwich covariance of the packed parameters -> value, se, ci95 per name."""
    from carfuse.ident.vehicle import _hac_meat

    J, e = sol.jac, sol.fun
    B = J.T @ J
    Binv = np.linalg.pinv(B, rcond=1e-12, hermitian=True)
    S, _ = _hac_meat(J, e, np.zeros(e.size, int), max(1, int(2.0 / groups_dt)))
    C = Binv @ S @ Binv
    se_z = np.sqrt(np.clip(np.diag(C), 0, None))
    out = {}
    for i, n in enumerate(names):
        z = float(sol.x[i])
        if n in _LOG:
            v = math.exp(z)
            f = math.exp(min(1.96 * se_z[i], 700.0))
            out[n] = {"value": v, "std_error": float(v * se_z[i]), "ci95": [v / f, v * f]}
        else:
            out[n] = {"value": z, "std_error": float(se_z[i]),
                      "ci95": [z - 1.96 * se_z[i], z + 1.96 * se_z[i]]}  # fmt: skip
    return out


def _fit_percent(y, yhat) -> float:
    from carfuse.ident.vehicle import fit_percent

    return fit_percent(y, yhat)


def predict_speed_loop(model: Mapping, t, command) -> tuple[np.ndarray, np.ndarray]:
    """Simulate a fitted speed loop on a log: ``(grid, speed)``; starts at speed ``K u(0)``
    unless ``model["v0"]`` is given."""
    grid, dt, (u,) = _uniform(t, command, where="predict_speed_loop")
    p, order = model["parameters"], int(model["order"])
    ud = _delayed(u, dt, p["delay_s"]["value"])
    a1 = p["tau_s"]["value"] if order == 1 else p["omega_n"]["value"]
    a2 = 0.0 if order == 1 else p["zeta"]["value"]
    v0 = model.get("v0", p["K"]["value"] * u[0])
    tc = p["tau_coast_s"]["value"] if "tau_coast_s" in p else 0.0
    rel = np.ascontiguousarray(_delayed((u == 0).astype(float), dt, p["delay_s"]["value"]) > 0.5)
    return grid, _sim_speed(ud, dt, float(v0), p["K"]["value"], a1, a2, order, tc, rel)


def fit_speed_loop(t, command, speed, *, order: int = 1, where: str = "log") -> dict:
    """Fit the command → speed model of a drive with a speed loop (module docstring).

    Parameters
    ----------
    t : array_like, shape (N,)
        Times [s] (increasing; resampled onto a uniform grid at their median step).
    command : array_like, shape (N,)
        Set-point (or duty cycle / voltage).
    speed : array_like, shape (N,)
        Measured speed on the same times.
    order : {1, 2}
    where : str
        Log name, for messages.

    Returns
    -------
    dict
        ``order``, ``parameters`` (name → value, std_error, ci95; ``K`` [speed/command],
        ``tau_s`` or ``omega_n`` [rad/s] and ``zeta``, ``delay_s``), ``fit_percent``
        (estimation log), ``residual_rms``, ``sample_time_s``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 20, 0.02)
    >>> u = np.where((t % 4) < 2, 2.0, 0.5)
    >>> v = np.zeros_like(u)
    >>> for k in range(1, t.size):  # tau = 0.3 s, K = 0.9, no delay
    ...     v[k] = v[k - 1] + (0.9 * u[k - 1] - v[k - 1]) * (1 - np.exp(-0.02 / 0.3))
    >>> m = fit_speed_loop(t, u, v)
    >>> round(m["parameters"]["K"]["value"], 3), round(m["parameters"]["tau_s"]["value"], 2)
    (0.9, 0.3)
    """
    if order not in (1, 2):
        raise ActuatorIdError(f"{where}: order must be 1 or 2, got {order!r}")
    grid, dt, (u, v) = _uniform(t, command, speed, where=where)
    coast = order == 1 and float(np.mean(u == 0)) > RELEASE_SHARE
    names = SPEED_PARAMS[order] + (("tau_coast_s",) if coast else ())
    denom = float(np.dot(u, u)) or 1.0
    start = {"K": float(np.dot(u, v) / denom), "tau_s": 0.2, "omega_n": 5.0, "zeta": 0.8}
    start.update(delay_s=dt, tau_coast_s=2.0)
    zero = (u == 0).astype(float)

    def sim(z):
        p = _unpack(names, z)
        ud = _delayed(u, dt, p["delay_s"])
        rel = np.ascontiguousarray(_delayed(zero, dt, p["delay_s"]) > 0.5)
        a1 = p["tau_s"] if order == 1 else p["omega_n"]
        a2 = 0.0 if order == 1 else p["zeta"]
        tc = p.get("tau_coast_s", 0.0)
        return _sim_speed(ud, dt, float(v[0]), p["K"], a1, a2, order, tc, rel)

    z0 = _pack(names, {n: start[n] for n in names})
    box = {"K": (-np.inf, np.inf), "tau_s": (1e-3, 10.0), "omega_n": (0.1, 100.0),
           "zeta": (0.05, 5.0), "delay_s": (1e-4, 1.0), "tau_coast_s": (0.05, 1e3)}  # fmt: skip
    lo = np.array([box[n][0] if n not in _LOG else math.log(box[n][0]) for n in names])
    hi = np.array([box[n][1] if n not in _LOG else math.log(box[n][1]) for n in names])
    sol = least_squares(lambda z: sim(z) - v, np.clip(z0, lo + 1e-9, hi - 1e-9),
                        bounds=(lo, hi), method="trf", x_scale="jac", max_nfev=200)  # fmt: skip
    res = {
        "order": order,
        "parameters": _intervals(sol, names, dt),
        "fit_percent": _fit_percent(v, sim(sol.x)),
        "residual_rms": float(np.sqrt(np.mean(sol.fun**2))),
        "sample_time_s": dt,
        "input": "command (speed set-point, duty cycle or voltage)",
        "released_by_zero_command": bool(coast),
    }
    return res


def _yaw_model(p, vehicle, omega1):
    from carfuse.model.vehicle import body_velocity, grip_limited_yaw_rate

    def yaw(delta):
        rate = body_velocity(vehicle, delta, omega1)[2]  # (3)
        if "a_lat_max" in p:
            v = vehicle.r * np.asarray(omega1, float)
            rate = grip_limited_yaw_rate(rate, v, p["v_char_mps"], p["a_lat_max"])
        return rate + p["gyro_bias"]

    return yaw


def _servo_n_sub(dt: float, tau: float) -> int:
    return int(min(max(math.ceil(4 * dt / tau), 1), 200))


def _servo_yaw(u, w, dt, p, vehicle, n_sub=None):
    """Yaw rate through the servo and the yaw model for the parameters ``p`` (a dict)."""
    ud = _delayed(u, dt, p["delay_s"])
    n_sub = _servo_n_sub(dt, p["tau_s"]) if n_sub is None else n_sub
    d = _sim_servo(ud, dt, p["gain"] * ud[0] + p["offset_rad"], p["gain"], p["offset_rad"],
                   p["tau_s"], p["rate_limit_rad_s"], n_sub)  # fmt: skip
    return d, _yaw_model(p, vehicle, w)(d)


def predict_yaw_rate(model: Mapping, t, command, omega1, vehicle) -> tuple[np.ndarray, ...]:
    """Yaw rate [rad/s] predicted from a steering command through the fitted servo and (3).

    Returns ``(grid, delta, yaw_rate)``; the servo starts at its steady state. A model
    with ``v_char_mps`` and ``a_lat_max`` uses the friction-limited yaw rate.
    """
    grid, dt, (u, w) = _uniform(t, command, omega1, where="predict_yaw_rate")
    p = {n: e["value"] for n, e in model["parameters"].items()}
    d, yaw = _servo_yaw(u, w, dt, p, vehicle)
    return grid, d, yaw


def _box(names):
    """Lower and upper bounds of the packed steering parameters."""
    box = {"tau_s": (1e-3, 5.0), "rate_limit_rad_s": (0.05, 100.0), "delay_s": (1e-4, 1.0),
           **GRIP_PARAMS}  # fmt: skip
    lo = [math.log(box[n][0]) if n in _LOG else -np.inf for n in names]
    hi = [math.log(box[n][1]) if n in _LOG else np.inf for n in names]
    return np.array(lo), np.array(hi)


def _fit_steer(grid_data, vehicle, names, start, fixed=None, where="log"):
    """Least-squares fit of the steering parameters ``names`` (the others ``fixed``)."""
    (u, w, y), dt, scored = grid_data
    fixed = dict(fixed or {})
    n_sub = _servo_n_sub(dt, min(0.01, fixed.get("tau_s", 0.01)))

    def pred(z):
        return _servo_yaw(u, w, dt, {**fixed, **_unpack(names, z)}, vehicle, n_sub)[1]

    lo, hi = _box(names)
    z0 = np.clip(_pack(names, start), lo + 1e-9, hi - 1e-9)
    sol = least_squares(lambda z: (pred(z) - y)[scored], z0, bounds=(lo, hi), method="trf",
                        x_scale="jac", max_nfev=300)  # fmt: skip
    params = _intervals(sol, names, dt)
    for n, (blo, bhi) in GRIP_PARAMS.items():
        if n in params:  # at its box the value is the box's, not a measurement
            v = params[n]["value"]
            params[n]["at_bound"] = bool(v <= blo * 1.001 or v >= bhi * 0.999)
    return {
        "parameters": params,
        "fit_percent": _fit_percent(y[scored], pred(sol.x)[scored]),
        "residual_rms": float(np.sqrt(np.mean(sol.fun**2))),
        "sample_time_s": dt,
    }


def _steer_data(t, command, omega1, yaw_rate, vehicle, where, min_speed):
    grid, dt, (u, w, y) = _uniform(t, command, omega1, yaw_rate, where=where)
    scored = np.abs(vehicle.r * w) >= min_speed
    if scored.sum() < 20:
        raise ActuatorIdError(f"{where}: fewer than 20 samples above {min_speed} m/s")
    return (u, w, y), dt, scored


def fit_steering_actuator(
    t,
    command,
    omega1,
    yaw_rate,
    vehicle,
    *,
    where: str = "log",
    min_speed: float = 0.0,
    tyre: str = "friction_limited",
) -> dict:
    """Fit the servo (gain, offset, lag, rate limit, delay) from a yaw-rate reference.

    Parameters
    ----------
    t : array_like, shape (N,)
        Times [s].
    command : array_like, shape (N,)
        Steering command (an angle [rad] or a normalised servo command).
    omega1 : array_like, shape (N,)
        Wheel rate ω₁ [rad/s] (the tachometer; ``r ω₁`` the wheel's forward speed).
    yaw_rate : array_like, shape (N,)
        Measured yaw rate [rad/s] (gyro z, or the pose's heading rate).
    vehicle : carfuse.model.vehicle.VehicleParams
        Geometry ``r, L, a, b`` of (3).
    min_speed : float
        Samples with ``|r ω₁|`` below this [m/s] are not scored (at rest the yaw rate
        carries no information on the angle).
    tyre : {"friction_limited", "kinematic"}
        The yaw model: (3) with understeer and a friction limit (module docstring),
        or (3) alone.

    Returns
    -------
    dict
        ``parameters`` (``gain``, ``offset_rad``, ``tau_s``, ``rate_limit_rad_s``,
        ``delay_s``, ``gyro_bias`` [rad/s], with ``tyre="friction_limited"`` also
        ``v_char_mps`` and ``a_lat_max`` [m/s²] flagged ``at_bound`` where the log
        did not reach them: value, std_error, ci95), ``fit_percent`` of the yaw rate
        on the estimation log, ``residual_rms`` [rad/s], ``sample_time_s``, ``tyre``.
    """
    if tyre not in TYRES:
        raise ActuatorIdError(f"{where}: tyre must be one of {TYRES}, got {tyre!r}")
    data = _steer_data(t, command, omega1, yaw_rate, vehicle, where, min_speed)
    names = STEER_PARAMS + (tuple(GRIP_PARAMS) if tyre == "friction_limited" else ())
    # starts: a unit servo, a lag and delay of one sample, tyres at 10 m/s and 1 g
    start = {"gain": 1.0, "offset_rad": 0.0, "tau_s": 0.05, "rate_limit_rad_s": 5.0,
             "delay_s": data[1], "gyro_bias": 0.0,
             "v_char_mps": 10.0, "a_lat_max": 9.81}  # fmt: skip
    out = _fit_steer(data, vehicle, names, start, where=where)
    return {**out, "min_speed_mps": float(min_speed), "tyre": tyre,
            "yaw_reference": "measured yaw rate through kinematics (3)"}  # fmt: skip


def refit_surface(model: Mapping, t, command, omega1, yaw_rate, vehicle, *,
                  where: str = "log", min_speed: float = 0.0) -> dict:  # fmt: skip
    """Re-estimate what belongs to the log, not the car: friction limit and gyro bias.

    The servo (gain, offset, lag, rate limit, delay) and the understeer of ``model``
    (a :func:`fit_steering_actuator` result with ``tyre="friction_limited"``) are
    kept; ``a_lat_max`` (the surface's grip) and ``gyro_bias`` (the gyro's bias on
    that day) are fitted on the new log. Returns the same dict shape as the fit.
    """
    p = {n: e["value"] for n, e in model["parameters"].items()}
    if "a_lat_max" not in p:
        raise ActuatorIdError(f"{where}: refit_surface needs a friction-limited model")
    data = _steer_data(t, command, omega1, yaw_rate, vehicle, where, min_speed)
    names = ("gyro_bias", "a_lat_max")
    fixed = {n: v for n, v in p.items() if n not in names}
    out = _fit_steer(data, vehicle, names, p, fixed=fixed, where=where)
    kept = {n: dict(model["parameters"][n]) for n in fixed}
    return {**out, "parameters": {**kept, **out["parameters"]}, "tyre": "friction_limited",
            "min_speed_mps": float(min_speed), "refit_of": sorted(names)}  # fmt: skip


def actuator_artifact(
    steering: Mapping | None, drive: Mapping | None, sources: Sequence[str] = ()
) -> dict[str, Any]:
    """The ``actuator_models`` JSON the fusion stage reads (docs/contracts.md).

    ``steering``: the result of :func:`fit_steering_actuator` (its ``delta`` path:
    ``δ = servo(command)``); ``drive``: of :func:`fit_speed_loop`; either may be None.
    """
    out: dict[str, Any] = {"sources": list(sources)}
    if steering is not None:
        out["steering"] = {
            "model": "rate-limited first-order servo: d(delta)/dt = clip((gain*u(t-delay) + "
            "offset - delta)/tau, +-rate_limit)",
            "tyre": steering.get("tyre", "kinematic"),
            **{k: steering[k] for k in ("parameters", "fit_percent", "sample_time_s")},
        }
    if drive is not None:
        out["drive"] = {
            "model": f"speed loop, order {drive['order']}, with dead time",
            **{k: drive[k] for k in ("order", "parameters", "fit_percent", "sample_time_s")},
        }
    return out
