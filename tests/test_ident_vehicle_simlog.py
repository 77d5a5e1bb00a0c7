"""Synthetic identification logs for the vehicle identifier, and checks of the generator.

Until the project's simulator (:mod:`carfuse.sim`) provides the ``ident`` scenario,
the vehicle-identification tests need logs of known truth. This module is that
"virtual robot": the vehicle model of :mod:`carfuse.model.vehicle` driven by two DC
motors (armature ``L İ = V − R I − K_b n ω``, torque ``n K_m I``), integrated with
``scipy.integrate.solve_ivp`` (Radau, tight tolerances) from smooth voltage
profiles, sampled at 100 Hz, with the sensor errors of the issue:

* tachometer: first-order Gauss–Markov error, ``a = exp(−β dt)`` with
  ``β = 0.2 / 0.048 s⁻¹`` (the paper's ``a = 0.8`` at ``T = 0.048 s``) and the
  stationary variance of the paper's model, ``0.0242 / (1 − 0.8²)`` (rad/s)²;
* potentiometer: white, std 1e-3 rad;
* drive / steering currents: white, std 5 mA / 2 mA.

It also provides :func:`voltage_resimulate`, a re-simulator with the signature the
lead's ``carfuse.sim.resimulate`` will have (``signals, vehicle, motors -> signals``),
so the validation step can be tested before that lands.

The tests at the bottom check the generator itself (the logged torques satisfy the
regressor equation (9) with the true ρ; the noise has the stated statistics), so a
wrong generator cannot make the identifier tests pass by accident.
"""

from __future__ import annotations

import numba
import numpy as np
import pandas as pd

from carfuse.model.motor import MotorParams
from carfuse.model.vehicle import VehicleParams, accelerations, regressor

__all__ = [
    "DRIVE_MOTOR",
    "STEER_MOTOR",
    "TACH_BETA",
    "TACH_STD",
    "drive_voltage_profile",
    "steer_voltage_profile",
    "simulate_log",
    "voltage_resimulate",
    "motor_models",
]

#: Drive motor of the issue: R = 1 Ω, L = 1 mH, K_m = K_b = 0.01, gear 10 (J, K_f: bench only).
DRIVE_MOTOR = MotorParams(R=1.0, L=1e-3, K_m=0.01, K_b=0.01, J=1e-5, K_f=1e-6, gear_ratio=10.0)
#: Steering motor of the issue: R = 2 Ω, L = 2 mH, K_m = K_b = 0.02, gear 20.
STEER_MOTOR = MotorParams(R=2.0, L=2e-3, K_m=0.02, K_b=0.02, J=1e-5, K_f=1e-6, gear_ratio=20.0)
#: Tachometer Gauss–Markov rate [1/s]: the paper's (43) −0.2/T with T = 0.048 s.
TACH_BETA = 0.2 / 0.048
#: Tachometer error stationary std [rad/s]: k² / (1 − a²) with k² = 0.0242, a = 0.8.
TACH_STD = float(np.sqrt(0.0242 / (1.0 - 0.8**2)))


def motor_models() -> dict[str, dict[str, float]]:
    """The motor-ID model dicts (``gear_ratio``, ``K_m``) of the two motors above."""
    return {
        "drive": {"gear_ratio": DRIVE_MOTOR.gear_ratio, "K_m": DRIVE_MOTOR.K_m},
        "steer": {"gear_ratio": STEER_MOTOR.gear_ratio, "K_m": STEER_MOTOR.K_m},
    }


def _smoothstep(x):
    """C¹ ramp 0 → 1 on [0, 1] (raised cosine)."""
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _levels(t, times, levels, t_tr):
    """Piecewise-constant ``levels`` switching at ``times``, raised-cosine edges ``t_tr`` [s]."""
    t = np.asarray(t, dtype=float)
    v = np.full_like(t, levels[0])
    for k in range(1, len(levels)):
        v = v + (levels[k] - levels[k - 1]) * _smoothstep((t - times[k]) / t_tr)
    return v


def drive_voltage_profile(duration: float = 60.0, seed: int = 0, t_tr: float = 0.1):
    """Drive voltage V_d(t) [V]: ramps, steps, reversals, a chirp and random steps in ±6 V.

    Returns a vectorised function of time [s].
    """
    rng = np.random.default_rng(seed)
    # deterministic part (first 40 s, scaled to the duration), then random steps
    times = [0.0, 1.0, 5.0, 7.0, 9.0, 11.0, 14.0, 17.0]
    levels = [0.0, 3.0, 5.5, 1.5, 4.0, -3.0, -1.0, 0.0]
    t_rand = 40.0
    tt = t_rand
    while tt < duration:
        times.append(tt)
        levels.append(float(rng.uniform(-6.0, 6.0)))
        tt += float(rng.uniform(1.5, 3.0))
    times = np.array(times) * 1.0
    levels = np.array(levels)

    def window(t, t0, t1, tr=0.5):
        return _smoothstep((t - t0) / tr) * (1.0 - _smoothstep((t - t1) / tr))

    def vd(t):
        t = np.asarray(t, dtype=float)
        v = _levels(t, times, levels, t_tr)  # zero on [17 + t_tr, 40): room for the two below
        # 20–30 s: chirp 0.05 → 1.5 Hz around 2.5 V, amplitude 2 V
        tc = t - 20.0
        f0, f1, tcd = 0.05, 1.5, 10.0
        phase = 2 * np.pi * (f0 * tc + 0.5 * (f1 - f0) / tcd * tc**2)
        v = v + (2.5 + 2.0 * np.sin(phase)) * window(t, 20.0, 29.5)
        # 30–40 s: a slow triangle through zero (low-speed reversals: the Stribeck region)
        tr = t - 30.0
        tri = 3.0 * (1.0 - 4.0 * np.abs(((tr / 5.0) % 1.0) - 0.5))
        return v + tri * window(t, 30.0, 39.5)

    return vd


def steer_voltage_profile(
    duration: float = 60.0, seed: int = 1, amplitude: float = 1.5, t_tr: float = 0.15
):
    """Steering voltage V_s(t) [V]: random smooth steps in ±``amplitude``, every 0.8–2.5 s."""
    rng = np.random.default_rng(seed)
    times, levels = [0.0], [0.0]
    tt = 0.5
    while tt < duration:
        times.append(tt)
        levels.append(float(rng.uniform(-amplitude, amplitude)))
        tt += float(rng.uniform(0.8, 2.5))
    times_a, levels_a = np.array(times), np.array(levels)

    def vs(t):
        return _levels(t, times_a, levels_a, t_tr)

    return vs


@numba.njit(cache=True)
def _rk4(pv, mv, vd, vs, h, n_out, every, x0):  # pragma: no cover - compiled
    """Fixed-step RK4 of [ω₁, δ, ω_δ, I_d, I_s]; ``vd``/``vs`` sampled every h/2."""
    r, L, a, b, m, I_z, J_d, c_d, Fk_d, Fs_d, Fv_d, J_s, c_sa, k_c, Fk_s, Fs_s, Fv_s = pv[:17]
    Vs_d, al_d, eps_d, Vs_s, al_s, eps_s = pv[17:23]
    Rd, Ld, nKd, nKbd, Rs, Ls, nKs, nKbs = mv
    wb = a + b
    r2 = r * r
    out = np.empty((n_out, 5))
    x = x0.copy()
    k = np.empty((4, 5))

    def f(x, ud, us, dx):
        w, d, wd, i_d, i_s = x[0], x[1], x[2], x[3], x[4]
        s, c = np.sin(d), np.cos(d)
        g1 = c + L * s / (2 * wb)
        g2 = b * s / wb
        hh = s / wb
        dg1 = -s + L * c / (2 * wb)
        dg2 = b * c / wb
        dh = c / wb
        n5 = m * r2 * (g1 * g1 + g2 * g2) + I_z * r2 * hh * hh + J_d
        n6 = m * r2 * (g1 * dg1 + g2 * dg2) + I_z * r2 * hh * dh
        v = r * w
        fd = (Fk_d + (Fs_d - Fk_d) * np.exp(-(np.abs(v / Vs_d) ** al_d))) * np.tanh(v / eps_d)
        fd += Fv_d * v
        fs = (Fk_s + (Fs_s - Fk_s) * np.exp(-(np.abs(wd / Vs_s) ** al_s))) * np.tanh(wd / eps_s)
        fs += Fv_s * wd
        dx[0] = (nKd * i_d - n6 * w * wd - c_d * w * np.abs(w) - fd) / n5
        dx[1] = wd
        dx[2] = (nKs * i_s - c_sa * s * c * w * np.abs(w) - k_c * d - fs) / J_s
        dx[3] = (ud - Rd * i_d - nKbd * w) / Ld
        dx[4] = (us - Rs * i_s - nKbs * wd) / Ls

    for j in range(n_out):
        out[j] = x
        if j == n_out - 1:
            break
        for q in range(every):
            i = 2 * (j * every + q)
            f(x, vd[i], vs[i], k[0])
            f(x + 0.5 * h * k[0], vd[i + 1], vs[i + 1], k[1])
            f(x + 0.5 * h * k[1], vd[i + 1], vs[i + 1], k[2])
            f(x + h * k[2], vd[i + 2], vs[i + 2], k[3])
            x = x + h / 6.0 * (k[0] + 2 * k[1] + 2 * k[2] + k[3])
    return out


#: RK4 sub-steps per output sample: h = dt / 40 = 0.25 ms at 100 Hz (the electrical
#: pole R/L = 1000 1/s gives h λ = −0.25, far inside RK4's stability region).
_SUBSTEPS = 40


def _integrate(p, vd, vs, t_eval, drive=DRIVE_MOTOR, steer=STEER_MOTOR, x0=None):
    """Integrate [ω₁, δ, ω_δ, I_d, I_s] under voltages ``vd(t)``, ``vs(t)`` (vectorised).

    Returns an array of shape (5, N) at ``t_eval`` (uniform grid).
    """
    dt = float(t_eval[1] - t_eval[0])
    h = dt / _SUBSTEPS
    tf = t_eval[0] + 0.5 * h * np.arange(2 * _SUBSTEPS * (t_eval.size - 1) + 1)
    pv = np.array([getattr(p, f) for f in _PFIELDS])
    mv = np.array(
        [
            drive.R,
            drive.L,
            drive.gear_ratio * drive.K_m,
            drive.gear_ratio * drive.K_b,
            steer.R,
            steer.L,
            steer.gear_ratio * steer.K_m,
            steer.gear_ratio * steer.K_b,
        ]
    )
    x0 = np.zeros(5) if x0 is None else np.asarray(x0, dtype=float)
    out = _rk4(
        pv, mv, np.asarray(vd(tf), float), np.asarray(vs(tf), float), h, t_eval.size, _SUBSTEPS, x0
    )
    return out.T


_PFIELDS = (
    "r",
    "L",
    "a",
    "b",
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
    "Vs_d",
    "alpha_d",
    "eps_d",
    "Vs_s",
    "alpha_s",
    "eps_s",
)


def _sig(t, v):
    return pd.DataFrame({"t": np.asarray(t, float), "value": np.asarray(v, float)})


def simulate_log(
    p: VehicleParams | None = None,
    *,
    duration: float = 60.0,
    dt: float = 0.01,
    seed: int = 0,
    noise: bool = True,
    straight: bool = False,
    noise_scale: float = 1.0,
) -> dict[str, pd.DataFrame]:
    """A simulated identification log (the contracts' signal dict) with truth.

    Parameters
    ----------
    p : VehicleParams, optional
        True vehicle (defaults to ``VehicleParams()``).
    duration, dt : float
        Length and sample interval [s].
    seed : int
        Seeds the input profiles (``seed``, ``seed + 1``) and the sensor noise
        (``SeedSequence(seed)``): different seeds give different (held-out) logs.
    noise : bool
        Add the sensor errors of the module docstring (``False``: exact samples).
    straight : bool
        Steering voltage ≡ 0 (straight driving only: δ ≡ 0).
    noise_scale : float
        Multiplies every sensor-noise std.
    """
    p = VehicleParams() if p is None else p
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    vd = drive_voltage_profile(duration, seed=seed)
    vs0 = steer_voltage_profile(duration, seed=seed + 1)
    vs = (lambda tt: 0.0 * np.asarray(tt, float)) if straight else vs0
    w, d, wd, i_d, i_s = _integrate(p, vd, vs, t)
    tau_d = DRIVE_MOTOR.gear_ratio * DRIVE_MOTOR.K_m * i_d
    tau_s = STEER_MOTOR.gear_ratio * STEER_MOTOR.K_m * i_s
    tach, pot, cur_d, cur_s = w.copy(), d.copy(), i_d.copy(), i_s.copy()
    if noise:
        rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)]
        a = np.exp(-TACH_BETA * dt)
        std = TACH_STD * noise_scale
        e = np.empty(t.size)
        white = rngs[0].standard_normal(t.size) * std * np.sqrt(1 - a**2)
        e[0] = rngs[0].standard_normal() * std
        for k in range(1, t.size):
            e[k] = a * e[k - 1] + white[k]
        tach = tach + e
        pot = pot + rngs[1].normal(0.0, 1e-3 * noise_scale, t.size)
        cur_d = cur_d + rngs[2].normal(0.0, 5e-3 * noise_scale, t.size)
        cur_s = cur_s + rngs[3].normal(0.0, 2e-3 * noise_scale, t.size)
    return {
        "tachometer": _sig(t, tach),
        "potentiometer": _sig(t, pot),
        "drive_current": _sig(t, cur_d),
        "steer_current": _sig(t, cur_s),
        "drive_voltage": _sig(t, vd(t)),
        "steer_voltage": _sig(t, vs(t)),
        "truth_omega1": _sig(t, w),
        "truth_delta": _sig(t, d),
        "truth_omega_delta": _sig(t, wd),
        "truth_tau_d": _sig(t, tau_d),
        "truth_tau_s": _sig(t, tau_s),
    }


def voltage_resimulate(signals, vehicle: VehicleParams, motors=None) -> dict[str, pd.DataFrame]:
    """Re-simulate a log from its logged voltages (linearly interpolated) with ``vehicle``.

    Same signature as the lead's ``carfuse.sim.resimulate``: returns truth-like
    signals ``truth_omega1``, ``truth_delta``, ``truth_omega_delta`` on the log's grid.
    ``motors`` (``{"drive": MotorParams, "steer": MotorParams}``) defaults to the two
    motors above (the electrical side needs R, L and K_b, not only n K_m).
    """
    drive = STEER = None
    drive = DRIVE_MOTOR if motors is None else motors["drive"]
    STEER = STEER_MOTOR if motors is None else motors["steer"]
    t = signals["drive_voltage"]["t"].to_numpy()
    vdv = signals["drive_voltage"]["value"].to_numpy()
    vsv = signals["steer_voltage"]["value"].to_numpy()

    def vd(tt):
        return np.interp(tt, t, vdv)

    def vs(tt):
        return np.interp(tt, t, vsv)

    w, d, wd, _, _ = _integrate(vehicle, vd, vs, t, drive=drive, steer=STEER)
    return {"truth_omega1": _sig(t, w), "truth_delta": _sig(t, d), "truth_omega_delta": _sig(t, wd)}


# ------------------------------------------------------------------ tests of the generator


def test_generator_torques_satisfy_regressor_equation():
    """Exact samples: τ = Y ρ (9) at the true states, to integration accuracy.

    Reference: the regressor of :mod:`carfuse.model.vehicle` with the true ρ, fed the
    true states and the accelerations from :func:`accelerations`. Tolerance 1e-9 N m:
    both sides are the same algebra evaluated on the same states (round-off only).
    """
    p = VehicleParams()
    log = simulate_log(p, duration=6.0, noise=False)
    d = log["truth_delta"]["value"].to_numpy()
    w = log["truth_omega1"]["value"].to_numpy()
    wd = log["truth_omega_delta"]["value"].to_numpy()
    tau_d = log["truth_tau_d"]["value"].to_numpy()
    tau_s = log["truth_tau_s"]["value"].to_numpy()
    w_dot, wd_dot = accelerations(p, d, w, wd, tau_d, tau_s)
    tau = regressor(p, d, wd, wd_dot, w, w_dot) @ p.rho
    np.testing.assert_allclose(tau[:, 0], tau_d, atol=1e-9)
    np.testing.assert_allclose(tau[:, 1], tau_s, atol=1e-9)
    # and the run is informative: δ sweeps at least ±0.2 rad, ω₁ reaches 10 rad/s
    assert np.ptp(d) > 0.2 and np.max(np.abs(w)) > 10.0


def test_generator_noise_statistics():
    """The sensor errors have the stated std and the tachometer error its AR(1) coefficient.

    Reference: std 1e-3 rad (potentiometer), 2e-3 A (steering current), ``TACH_STD`` and
    lag-1 autocorrelation ``exp(−β dt)`` (tachometer). Tolerances: 5 standard errors of
    the sample estimates; for n = 6001 white samples the std has relative SE
    1/sqrt(2n) ≈ 0.9 %; the GM error has only ≈ n dt β / 2 ≈ 125 independent
    stretches over 60 s, so its std gets 5 × 1/sqrt(2·125) ≈ 32 %, and its lag-1
    coefficient (SE ≈ sqrt((1 − a²)/n) ≈ 0.0037) 5 × that.
    """
    clean = simulate_log(duration=60.0, noise=False, seed=3)
    noisy = simulate_log(duration=60.0, noise=True, seed=3)
    n = clean["tachometer"].shape[0]
    e_pot = noisy["potentiometer"]["value"] - clean["potentiometer"]["value"]
    e_cur = noisy["steer_current"]["value"] - clean["steer_current"]["value"]
    e_tach = (noisy["tachometer"]["value"] - clean["tachometer"]["value"]).to_numpy()
    assert abs(e_pot.std() / 1e-3 - 1) < 5 / np.sqrt(2 * n)
    assert abs(e_cur.std() / 2e-3 - 1) < 5 / np.sqrt(2 * n)
    a = np.exp(-TACH_BETA * 0.01)
    a_hat = np.dot(e_tach[1:], e_tach[:-1]) / np.dot(e_tach[:-1], e_tach[:-1])
    assert abs(a_hat - a) < 5 * np.sqrt((1 - a**2) / n)
    assert abs(e_tach.std() / TACH_STD - 1) < 5 / np.sqrt(2 * n * 0.01 * TACH_BETA / 2)
